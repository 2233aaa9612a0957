"""The failsafe monitor (vehicles/mavlink/failsafe.py) on the pymavlink backend against the sim
vehicle: each cause trips with its reason and commands the safe action (a take-over commands
nothing), the trip is latched, a landing is left to the autopilot, and bad limits are refused."""

from __future__ import annotations

import time

import pytest
from aeromanip.controller.types import Command
from aeromanip.mission.executor import tip_fence_floor
from aeromanip.mission.mavlink_run import failsafe_limits
from aeromanip.mission.mission_file import load_example
from aeromanip.vehicles.mavlink.backend import SafeAction
from aeromanip.vehicles.mavlink.failsafe import FailsafeCause, FailsafeLimits, FailsafeMonitor
from aeromanip.vehicles.mavlink.link import MavlinkLink, mavlink
from aeromanip.vehicles.mavlink.mission_vehicle import MissionVehicle
from aeromanip.vehicles.vehicle import LAND
from mavlink_sim import altitude_hold, fly, take_off, wait_for

pytestmark = pytest.mark.usefixtures("no_leftover_threads")

FENCE_MIN, FENCE_MAX = (-5.0, -5.0, -0.5), (5.0, 5.0, 3.0)


def limits(**kw: object) -> FailsafeLimits:
    values: dict[str, object] = dict(max_state_age_s=0.25, loop_stall_s=1.0, battery_min=0.2,
                                     geofence_min=FENCE_MIN, geofence_max=FENCE_MAX, safe_action=SafeAction.LAND)
    values.update(kw)
    return FailsafeLimits(**values)  # type: ignore[arg-type]


def test_all_well_is_no_trip_and_the_geofence_trips_with_the_safe_action(sim, connect) -> None:
    srv, port = sim("ardupilot")
    v = MissionVehicle(connect(port))
    monitor = FailsafeMonitor(v, limits())
    for _ in range(5):
        assert monitor.check(v.state()) is None
        time.sleep(0.01)
    assert v.backend.streaming
    fenced = FailsafeMonitor(v, limits(geofence_min=(1.0, 1.0, 0.0), geofence_max=(2.0, 2.0, 1.0)))
    trip = fenced.check(v.state())
    assert trip is not None and trip.cause is FailsafeCause.GEOFENCE and "quadrotor at (0.00, 0.00" in trip.reason
    assert trip.action is SafeAction.LAND and "land commanded" in trip.result
    assert not v.backend.streaming
    assert wait_for(lambda: srv.mode == "LAND", 2.0)


def test_before_lift_off_the_geofence_has_no_floor_and_after_it_the_floor_holds(sim, connect) -> None:
    """A vehicle standing in its ground phase below the fence's floor (an estimate drifting down,
    as PX4 SIH's EKF2 does) trips nothing; once lifted off, the same floor trips."""
    srv, port = sim("px4")
    v = MissionVehicle(connect(port))
    floor_above = limits(geofence_min=(-5.0, -5.0, 0.5))
    v.backend.enter_control_mode(Command(0.0, (0.0, 0.0, 0.0)))
    v.backend.arm()
    assert v.backend.in_ground_phase and v.state().quad_pos[2] < 0.5
    assert FailsafeMonitor(v, floor_above).check(v.state()) is None
    end = v.backend.time + 20.0
    while v.backend.in_ground_phase and v.backend.time < end:
        fly(v.backend, 0.1, altitude_hold(1.0))
    assert not v.backend.in_ground_phase, "no lift-off"
    fly(v.backend, 2.0, altitude_hold(1.0))
    trip = FailsafeMonitor(v, limits(geofence_min=(-5.0, -5.0, 2.0))).check(v.state())
    assert trip is not None and trip.cause is FailsafeCause.GEOFENCE and "quadrotor at" in trip.reason


def test_without_a_floor_the_walls_and_the_ceiling_still_hold() -> None:
    lim = limits()
    assert lim.inside((0.0, 0.0, -9.0), floor=False) and not lim.inside((0.0, 0.0, -9.0))
    for p in ((5.1, 0.0, -9.0), (0.0, -5.1, -9.0), (0.0, 0.0, 3.1)):
        assert not lim.inside(p, floor=False), p


def test_a_trip_is_latched_and_commands_once(sim, connect) -> None:
    srv, port = sim("px4")
    v = MissionVehicle(connect(port))
    monitor = FailsafeMonitor(v, limits(geofence_min=(1.0, 1.0, 0.0), geofence_max=(2.0, 2.0, 1.0),
                                        safe_action=SafeAction.HOLD))  # fmt: skip
    first = monitor.check(v.state())
    assert first is not None and first.action is SafeAction.HOLD and "hold commanded" in first.result
    assert wait_for(lambda: srv.mode == "AUTO_LOITER", 2.0)
    modes = sum(1 for e in srv.events if e.kind == "mode")
    assert monitor.check(v.state()) is first and monitor.tripped is first
    time.sleep(0.2)
    assert sum(1 for e in srv.events if e.kind == "mode") == modes


def test_ctrl_c_trips_once_and_a_second_one_raises(sim, connect) -> None:
    _srv, port = sim("ardupilot")
    v = MissionVehicle(connect(port))
    monitor = FailsafeMonitor(v, limits())
    monitor.interrupt()
    trip = monitor.check(v.state())
    assert trip is not None and trip.cause is FailsafeCause.INTERRUPT and trip.reason == "interrupted (Ctrl-C)"
    with pytest.raises(KeyboardInterrupt):
        monitor.interrupt()


def test_a_stalled_loop_trips(sim, connect) -> None:
    _srv, port = sim("ardupilot")
    v = MissionVehicle(connect(port))
    monitor = FailsafeMonitor(v, limits(loop_stall_s=0.1))
    assert monitor.check(v.state()) is None
    time.sleep(0.3)
    trip = monitor.check(v.state())
    assert trip is not None and trip.cause is FailsafeCause.LOOP_STALL
    gap = dict(trip.details)["gap_s"]
    assert isinstance(gap, float) and gap >= 0.3


def test_stale_state_trips_with_its_age(sim, connect) -> None:
    srv, port = sim("ardupilot")
    v = MissionVehicle(connect(port))
    monitor = FailsafeMonitor(v, limits())
    assert monitor.check(v.state()) is None
    srv.stall_telemetry(4.0)  # 1 s of wall time at 4x
    assert wait_for(lambda: v.sample().age_s > 0.3, 2.0)
    trip = monitor.check(v.state())
    assert trip is not None and trip.cause is FailsafeCause.STALE_STATE
    age = dict(trip.details)["age_s"]
    assert isinstance(age, float) and age > 0.25


@pytest.mark.parametrize(("mode_number", "mode", "cause"), [(5, "LOITER", FailsafeCause.TAKEOVER),
                                                          (9, "LAND", FailsafeCause.AUTOPILOT),
                                                          (6, "RTL", FailsafeCause.AUTOPILOT)])
def test_a_mode_change_from_outside_stops_the_stream_and_commands_nothing(
    sim, connect, mode_number: int, mode: str, cause: FailsafeCause
) -> None:
    """Another mode than the commanded one: a pilot's (LOITER) is a take-over; one of the modes the
    autopilot's own failsafes land in (LAND, RTL) is the autopilot's failsafe. Either way the stream
    stops and nothing is commanded after it."""
    srv, port = sim("ardupilot")
    v = MissionVehicle(connect(port))
    v.backend.enter_control_mode(Command(0.0, (0.0, 0.0, 0.0)))
    assert wait_for(lambda: v.backend.mode == "GUIDED_NOGPS", 2.0)
    monitor = FailsafeMonitor(v, limits())
    assert monitor.check(v.state()) is None
    pilot = MavlinkLink(f"udpout:127.0.0.1:{port}", system_id=254)
    try:
        pilot.send(pilot.mav.command_long_encode(1, 1, mavlink.MAV_CMD_DO_SET_MODE, 0, 1, mode_number, 0, 0, 0, 0, 0))
        assert wait_for(lambda: v.backend.health().takeover is not None, 2.0)
    finally:
        pilot.close()
    trip = monitor.check(v.state())
    assert trip is not None and trip.cause is cause and trip.action is None
    assert mode in trip.reason and dict(trip.details)["mode"] == mode
    assert not v.backend.streaming
    time.sleep(0.2)
    assert srv.mode == mode  # nothing commanded after the mode change


@pytest.mark.slow
def test_nothing_trips_while_the_autopilot_lands(sim, connect) -> None:
    srv, port = sim("px4")
    v = MissionVehicle(connect(port))
    take_off(v.backend, 1.0, 2.0)
    monitor = FailsafeMonitor(v, limits(geofence_min=(1.0, 1.0, 0.0), geofence_max=(2.0, 2.0, 1.0),
                                        loop_stall_s=0.05))  # fmt: skip
    v.start_action(LAND)
    for _ in range(3):
        assert monitor.check(v.state()) is None  # outside the fence and slow: the autopilot has it
        time.sleep(0.1)
    assert wait_for(lambda: v.action_outcome() is not None, 10.0)
    assert not srv.armed
    monitor.interrupt()
    assert monitor.check(v.state()) is not None  # Ctrl-C still counts


def test_bad_limits_are_refused() -> None:
    with pytest.raises(ValueError, match="loop_stall_s"):
        limits(loop_stall_s=0.0)
    with pytest.raises(ValueError, match="battery_min"):
        limits(battery_min=1.5)
    with pytest.raises(ValueError, match="geofence"):
        limits(geofence_min=(1.0, 0.0, 0.0), geofence_max=(0.0, 1.0, 1.0))
    assert limits().inside(FENCE_MIN) and limits().inside(FENCE_MAX) and not limits().inside((0.0, 0.0, 3.01))


def test_the_hover_command_keeps_the_state_fresh_while_checked(sim, connect) -> None:
    """A loop that applies and checks at its rate is never stale or stalled on a quiet link."""
    _srv, port = sim("ardupilot")
    v = MissionVehicle(connect(port))
    monitor = FailsafeMonitor(v, limits(loop_stall_s=0.5))
    for _ in range(50):
        assert monitor.check(v.state()) is None
        v.apply(Command(0.0, (0.0, 0.0, 0.0)))
        v.advance(0.02)


def test_the_link_tip_has_its_own_floor_and_the_quadrotor_the_fences() -> None:
    lim = limits(geofence_min=(-5.0, -5.0, 0.0), tip_floor=-0.05)
    resting_tip = (1.0, 0.6, -0.03)  # PX4 SIH over the bridge: a gripper on the ground read 3 cm low
    assert lim.inside(resting_tip, tip=True)
    assert not lim.inside(resting_tip)  # the quadrotor there has left the fence
    assert not lim.inside((1.0, 0.6, -0.06), tip=True)
    assert limits(geofence_min=(-5.0, -5.0, 0.0)).inside((0.0, 0.0, 0.0), tip=True)
    assert not limits(geofence_min=(-5.0, -5.0, 0.0)).inside(resting_tip, tip=True)


def test_the_missions_failsafe_limits_give_the_tip_the_executors_floor() -> None:
    mission = load_example("pick-and-place")
    lim = failsafe_limits(mission, 1.0)
    assert lim.tip_floor == tip_fence_floor(mission.world.geofence.min[2], mission.world.ground_z) == -0.05
