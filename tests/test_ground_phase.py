"""The take-off's ground phase (vehicles/mavlink/ground_phase.py): pure functions, checked against
a rigid body lifting off a ground with the hover calibration wrong by -10..+10 %, and against a
ground like ArduCopter SITL's, which holds the frame until it is released at speed; and the
mission's side of it (mission/executor.py): the "liftoff" wait and the take-off from the lift-off
state."""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable

import pytest
from aeromanip.controller.heading import attitude_from
from aeromanip.controller.types import VehicleState
from aeromanip.controller.vec3 import norm, sub
from aeromanip.mission.events import LiftedOff, MissionEvent
from aeromanip.mission.executor import (
    LIFTOFF_WAIT,
    MissionExecutor,
    liftoff_acceleration,
    state_carried,
    tip_fence_floor,
)
from aeromanip.mission.mission_file import load_example
from aeromanip.mission.runner import mission_controller
from aeromanip.vehicles.mavlink.frames import (
    attitude_from_quaternion_ned_frd,
    quaternion_ned_frd_from_attitude,
    tilt_from_quaternion,
    yaw_ned_from_quaternion,
)
from aeromanip.vehicles.mavlink.ground_phase import (
    GRAVITY,
    STANDING_TILT_LIMIT,
    GroundPhase,
    GroundPhaseParams,
    ground_thrust,
    onset_lag_s,
    standing_attitude,
)
from aeromanip.vehicles.simulator import rest_state
from hypothesis import given, settings
from hypothesis import strategies as st

DT = 0.02  # the control period [s]


EstimateError = Callable[[float], tuple[float, float]]


def lift_off(params: GroundPhaseParams, hover_cal: float, hover_true: float, held_until_m_s: float = 0.0,
             limit_s: float = 40.0, estimate_error: EstimateError | None = None,
             rose: list[float] | None = None) -> tuple[GroundPhase, float, list[float]]:  # fmt: skip
    """Fly the ground phase on a rigid body (1 kg) standing on a rigid ground: it rises once its
    thrust exceeds its weight (``hover_true``, normalised). ``held_until_m_s`` > 0: a ground like
    ArduCopter SITL's, which holds the body (position clamped, the upward velocity kept) until
    that speed. ``estimate_error(t)``: what the reported height and climb rate are off by.
    Returns the final phase, the time and the thrust sent at every step; ``rose`` receives the
    time the body first rose 1 cm."""
    phase = GroundPhase(0.0)
    z = vz = hidden = 0.0
    thrusts = []
    t = 0.0
    while t < limit_s:
        dz, dvz = (0.0, 0.0) if estimate_error is None else estimate_error(t)
        phase = ground_thrust(params, phase, t, z + dz, vz + dvz, hover_cal)
        if rose is not None and not rose and z >= 0.01:
            rose.append(t)
        if phase.lifted_off:
            return phase, t, thrusts
        thrusts.append(phase.thrust_norm)
        acc = GRAVITY * (phase.thrust_norm / hover_true - 1.0)
        for _ in range(4):  # 5 ms physics steps
            if hidden < held_until_m_s:  # held: only an upward velocity accumulates
                hidden = max(hidden, hidden + acc * 5e-3)
                if hidden >= held_until_m_s:
                    vz = hidden
                continue
            vz += acc * 5e-3
            z += vz * 5e-3
            if z < 0.0:  # the ground
                z, vz = 0.0, max(vz, 0.0)
        t += DT
    return phase, t, thrusts


@settings(max_examples=30, deadline=None)
@given(error=st.floats(-0.10, 0.10))
def test_the_ramp_lifts_off_and_measures_the_hover_thrust_whatever_the_calibration(error: float) -> None:
    """A calibration 10 % off either way: the vehicle lifts off below ``cap_frac`` of it and the
    measured hover thrust is within 1.5 % of the true one (the calibration's error is then seen)."""
    true = 0.36
    cal = true * (1.0 + error)
    params = GroundPhaseParams(spool_s=2.5)
    phase, t, thrusts = lift_off(params, cal, true)
    assert phase.lifted_off, f"no lift-off in {t:.1f} s"
    assert max(thrusts) <= params.cap_frac * cal + 1e-12
    assert phase.hover_norm is not None
    assert abs(phase.hover_norm / true - 1.0) < 0.015, (phase.hover_norm, true)


def px4_sih_ground_estimate(t: float) -> tuple[float, float]:
    """What EKF2's height and climb rate are off by on PX4 SIH's ground after arming, after four
    ULogs against the truth: the climb rate rises to 0.3 m/s over 2.5 s, holds until 9 s and
    decays over 1 s (height +2.5 m), with a 0.05 m/s, 2 s wander on top."""
    w = math.pi
    wander_z, wander_v = 0.05 / w * math.sin(w * t), 0.05 * math.cos(w * t)
    if t < 2.5:
        return 0.06 * t * t + wander_z, 0.12 * t + wander_v
    if t < 9.0:
        return 0.375 + 0.3 * (t - 2.5) + wander_z, 0.3 + wander_v
    s = min(t - 9.0, 1.0)
    return 2.325 + 0.3 * s - 0.15 * s * s + wander_z, 0.3 * (1.0 - s) + wander_v


@pytest.mark.parametrize("cal_error", [-0.08, 0.0, 0.08])
def test_a_drifting_estimate_ends_the_phase_only_after_the_lift_off_whatever_the_calibration(cal_error: float) -> None:
    """EKF2's ground drift on PX4 SIH with the hover calibration 8 % off either way: handed over
    only after the body has really risen, within 2 s of it."""
    true = 0.4905
    rose: list[float] = []
    phase, t, _ = lift_off(GroundPhaseParams(spool_s=1.0), true * (1.0 + cal_error), true,
                           estimate_error=px4_sih_ground_estimate, rose=rose)  # fmt: skip
    assert phase.lifted_off and rose, f"no lift-off in {t:.1f} s"
    assert rose[0] <= t <= rose[0] + 2.0, (rose, t)


def test_an_estimate_that_wanders_on_the_ground_does_not_end_the_phase_before_the_lift_off() -> None:
    """PX4 SIH's numbers (hover 0.4905, calibration 0.5, 1 s spool-up) with EKF2's ground drift:
    handed over only after the body has really risen, within 2 s of it, the thrust below the cap;
    the onset cannot be told from the wander, so no hover thrust is claimed and the ramp does not
    slow. Without the floor
    (``floor_frac`` 0, no noise allowance) the same estimate ends the phase on the ground."""
    params = GroundPhaseParams(spool_s=1.0)
    rose: list[float] = []
    phase, t, thrusts = lift_off(params, 0.5, 0.4905, estimate_error=px4_sih_ground_estimate, rose=rose)
    assert phase.lifted_off and rose, f"no lift-off in {t:.1f} s"
    assert rose[0] <= t <= rose[0] + 2.0, (rose, t)
    assert max(thrusts) <= params.cap_frac * 0.5 + 1e-12
    assert phase.hover_norm is None
    assert phase.ground_spread_m > 0.3 and phase.ground_speed_m_s > 0.3
    rise_k = round(rose[0] / DT)  # the ramp never slowed: the rise it waits for cannot be seen
    assert thrusts[rise_k] == pytest.approx(0.5 * (params.start_frac + params.ramp_frac_per_s * (rose[0] - 1.0)))
    naive = GroundPhaseParams(spool_s=1.0, floor_frac=0.0, noise_factor=0.0)
    rose = []
    early, t_early, _ = lift_off(naive, 0.5, 0.4905, estimate_error=px4_sih_ground_estimate, rose=rose)
    assert early.lifted_off and not rose and t_early < 5.0


@settings(max_examples=20, deadline=None)
@given(error=st.floats(-0.09, 0.09), noise=st.floats(0.0, 0.004), freq=st.floats(3.0, 13.0))
def test_a_quiet_estimate_still_measures_the_hover_thrust(error: float, noise: float, freq: float) -> None:
    """An estimate that wanders up to 4 mm on the ground, its climb rate with it (ArduCopter
    SITL's: 0.1 mm; a motion capture over the bridge: 3 mm) is quiet: the hover thrust is
    measured within 1.5 %."""
    params = GroundPhaseParams(spool_s=2.5)
    true = 0.36

    def quiet(t: float) -> tuple[float, float]:
        return noise * math.sin(freq * t), noise * freq * math.cos(freq * t)

    phase, _, _ = lift_off(params, true * (1.0 + error), true, estimate_error=quiet)
    assert phase.lifted_off and phase.hover_norm is not None
    assert abs(phase.hover_norm / true - 1.0) < 0.015


def test_nothing_above_the_start_thrust_before_the_motors_have_spooled_up() -> None:
    params = GroundPhaseParams(spool_s=2.5)
    phase = GroundPhase(10.0)
    for k in range(125):
        phase = ground_thrust(params, phase, 10.0 + k * DT, 0.0, 0.0, 0.4)
        assert phase.thrust_norm == pytest.approx(params.start_frac * 0.4)
    phase = ground_thrust(params, phase, 13.0, 0.0, 0.0, 0.4)
    assert phase.thrust_norm == pytest.approx((params.start_frac + 0.5 * params.ramp_frac_per_s) * 0.4)


def test_lift_off_waits_for_the_release_of_a_ground_that_holds_the_frame() -> None:
    """The SITL-like ground releases the body at 1.3 m/s: no lift-off before that, and the thrust
    stops ramping once launched."""
    params = GroundPhaseParams(spool_s=0.0)
    phase, t, thrusts = lift_off(params, 0.369, 0.36, held_until_m_s=1.3)
    assert phase.lifted_off
    assert phase.climb_rate >= 1.0
    assert phase.hover_norm is not None and thrusts[-1] == thrusts[-2] == pytest.approx(phase.hover_norm)


def test_a_launched_vehicle_is_lifted_off_once_its_climb_rate_has_settled() -> None:
    """Released at speed: not lifted off while the climb rate still jumps (up or down by more
    than settled_acc_m_s2), then lifted off; the thrust is the measured hover meanwhile."""
    params = GroundPhaseParams()
    phase = GroundPhase(0.0, 1.0, 0.4, 0.38, True, 0.2)
    faster = ground_thrust(params, phase, 1.02, 0.05, 0.3, 0.4)
    assert not faster.lifted_off and faster.thrust_norm == pytest.approx(0.38)  # the measured hover
    catching_up = ground_thrust(params, faster, 1.04, 0.06, 0.25, 0.4)  # -2.5 m/s^2
    assert not catching_up.lifted_off and catching_up.thrust_norm == pytest.approx(0.38)
    t, phase = 1.04, catching_up
    while t < 1.04 + params.settle_s - 1e-9:  # settled, not yet for settle_s
        t += DT
        phase = ground_thrust(params, phase, t, 0.07, 0.26, 0.4)
        assert not phase.lifted_off
    phase = ground_thrust(params, phase, t + DT, 0.08, 0.26, 0.4)
    assert phase.lifted_off
    high = ground_thrust(params, GroundPhase(0.0, 1.0, 0.4), 1.02, params.liftoff_rise_m, 0.0, 0.4)
    assert high.lifted_off


def test_a_launched_vehicle_that_slows_below_the_lift_off_speed_still_lifts_off() -> None:
    """Launched at 0.25 m/s on a measured hover a little below the true one, it slows gently: the
    launch holds, and it is handed over once settled."""
    params = GroundPhaseParams()
    phase = GroundPhase(0.0, 1.0, 0.4, 0.38, True, 0.2)
    t, v = 1.0, 0.25
    for _ in range(20):
        t += DT
        phase = ground_thrust(params, phase, t, 0.05, v, 0.4)
        if phase.lifted_off:
            break
        v -= 0.2 * DT
    assert phase.lifted_off and v < params.liftoff_speed_m_s


def test_onset_lag_is_the_rigid_body_rise_time() -> None:
    """z(t) = (g r / h) t^3 / 6 reaches onset_m at the lag."""
    params = GroundPhaseParams()
    h = 0.37
    lag = onset_lag_s(params, h)
    r = params.ramp_frac_per_s * h
    assert GRAVITY * r / h * lag**3 / 6.0 == pytest.approx(params.onset_m)


@settings(max_examples=60, deadline=None)
@given(tilt=st.floats(0.0, 0.5), azimuth=st.floats(-math.pi, math.pi), heading=st.floats(-math.pi, math.pi),
       scale=st.floats(0.5, 2.0))
def test_the_ground_phase_holds_the_attitude_the_vehicle_stands_at_up_to_the_tilt_limit(
        tilt: float, azimuth: float, heading: float, scale: float) -> None:
    """The tilt of a MAVLink quaternion is the angle of the body z axis from the vertical (the
    rotation matrix's, any frame); up to STANDING_TILT_LIMIT the ground phase's target is the
    estimate itself (normalised: no attitude error for the rate loop to integrate on the ground),
    beyond it level at the estimate's yaw."""
    r_dir = (math.sin(tilt) * math.cos(azimuth), math.sin(tilt) * math.sin(azimuth), math.cos(tilt))
    q = quaternion_ned_frd_from_attitude(attitude_from(r_dir, heading))
    assert tilt_from_quaternion(q) == pytest.approx(tilt, abs=1e-7)
    m = attitude_from_quaternion_ned_frd(q)
    assert math.cos(tilt_from_quaternion(q)) == pytest.approx(m[2][2], abs=1e-12)
    held = standing_attitude(tuple(scale * c for c in q))  # type: ignore[arg-type]
    if tilt <= STANDING_TILT_LIMIT - 1e-9:
        assert held == pytest.approx(q, abs=1e-12)
    elif tilt > STANDING_TILT_LIMIT + 1e-9:
        assert tilt_from_quaternion(held) == pytest.approx(0.0, abs=1e-7)
        assert math.cos(yaw_ned_from_quaternion(held) - yaw_ned_from_quaternion(q)) == pytest.approx(1.0, abs=1e-9)
    with pytest.raises(ValueError, match="non-zero quaternion"):
        standing_attitude((0.0, 0.0, 0.0, 0.0))


def test_bad_ground_phase_parameters_are_refused() -> None:
    with pytest.raises(ValueError, match="start_frac"):
        GroundPhaseParams(start_frac=1.2)
    with pytest.raises(ValueError, match="onset_m"):
        GroundPhaseParams(onset_m=0.5)
    with pytest.raises(ValueError, match="floor_frac"):
        GroundPhaseParams(floor_frac=1.5)


# -- the mission's side: the "liftoff" wait and the take-off from the lift-off state -------------
def _executor(events: list[MissionEvent]) -> MissionExecutor:
    mission = load_example("sitl-ardupilot")
    return MissionExecutor(mission, mission_controller(mission), 0.0, events.append, ground_phase=True)


def _state(pos: tuple[float, float, float], vel: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> VehicleState:
    s = rest_state(pos, (0.0, 0.0, 1.0), 0.1)
    return VehicleState(s.quad_pos, vel, s.load_pos, vel, s.attitude)


def test_the_mission_waits_on_the_ground_then_takes_off_from_the_lift_off_state() -> None:
    events: list[MissionEvent] = []
    ex = _executor(events)
    assert ex.reference.phase.name == "liftoff"
    t = 0.0
    for k in range(200):  # 4 s on the ground, then climbing 0.6 m on the ground phase's thrust
        t = k * DT
        z = 0.0 if k < 150 else 0.012 * (k - 150)
        ex.update(t, _state((0.01, -0.01, z), (0.0, 0.0, 0.6 if k >= 150 else 0.0)), (0.0, 0.0, 0.0))
    assert ex.reference.phase.name == "liftoff" and not ex.progress.aborted  # the climb is no tracking error
    assert ex.progress.peak_pos_err_m == 0.0 and ex.progress.phases[0].peak_pos_err_m > 0.5
    lift = _state((0.01, -0.01, 0.6), (0.02, 0.0, 1.2))
    ex.lifted_off(t, lift)
    assert ex.reference.phase.name == "takeoff"
    ref = ex.reference.sample(t)
    assert norm(sub(ref.quad_pos[0], lift.quad_pos)) < 1e-9 and norm(sub(ref.quad_pos[1], lift.quad_vel)) < 1e-9
    end = ex.reference.phase.end_pos
    assert end == (0.0, 0.0, ex.mission.profile.cruise_altitude)
    lifted = [e.payload for e in events if isinstance(e.payload, LiftedOff)]
    assert len(lifted) == 1 and lifted[0].ground_s == pytest.approx(t) and lifted[0].velocity == lift.quad_vel
    ex.lifted_off(t + DT, lift)  # a second report changes nothing
    assert ex.reference.phase.name == "takeoff" and len([e for e in events if isinstance(e.payload, LiftedOff)]) == 1


def test_the_take_off_starts_at_the_acceleration_the_vehicle_lifted_off_with() -> None:
    """The ground phase cuts its thrust as the vehicle climbs: handed over decelerating, the take-off
    reference starts with that deceleration (the reported velocity's change over LAUNCH_ACC_WINDOW),
    not at zero acceleration, which the vehicle then lags (ArduCopter SITL: 5.4 cm below it)."""
    ex = _executor([])
    t, z, vz = 0.0, 0.0, 0.0
    for k in range(200):
        t = k * DT
        if k >= 150:  # launched at 1.5 m/s, then braking at 1.3 m/s^2 on the cut thrust
            vz = 1.5 - 1.3 * (k - 150) * DT
            z += vz * DT
        ex.update(t, _state((0.0, 0.0, z), (0.0, 0.0, vz)), (0.0, 0.0, 0.0))
    ex.lifted_off(t, _state((0.0, 0.0, z), (0.0, 0.0, vz)))
    acc = ex.reference.sample(t).quad_pos[2]
    assert acc == pytest.approx((0.0, 0.0, -1.3), abs=1e-9)
    assert liftoff_acceleration(deque([(0.0, (0.0, 0.0, 0.0))]), 0.05, (0.0, 0.0, 1.0)) == (0.0, 0.0, 0.0)


@pytest.mark.parametrize("delay", [0.0, 0.1])
def test_a_late_state_launches_the_take_off_from_where_the_vehicle_is_now(delay: float) -> None:
    """A compensation stage's state is ``delay`` old: the take-off starts from it carried over the
    delay at its velocity and the lift-off acceleration, which for a vehicle climbing at constant
    acceleration is its true state at the tick (the reported one is where it was)."""
    ex = _executor([])
    acc, t = -1.3, 0.0

    def truth(time: float) -> VehicleState:  # launched at 1.5 m/s at t = 3 s, braking at 1.3 m/s^2
        tau = max(0.0, time - 3.0)
        return _state((0.02, 0.0, 1.5 * tau + 0.5 * acc * tau * tau), (0.0, 0.0, 1.5 + acc * tau))

    for k in range(200):
        t = k * DT
        ex.update(t, truth(t - delay), (0.0, 0.0, 0.0))
    ex.lifted_off(t, truth(t - delay), delay)
    ref = ex.reference.sample(t)
    now = truth(t)
    assert norm(sub(ref.quad_pos[0], now.quad_pos)) < 1e-9 and norm(sub(ref.quad_pos[1], now.quad_vel)) < 1e-9
    with pytest.raises(ValueError, match="state delay"):
        state_carried(now, (0.0, 0.0, 0.0), -0.1)


@settings(max_examples=40, deadline=None)
@given(s1=st.floats(0.0, 0.3), s2=st.floats(0.0, 0.3), az=st.floats(-5.0, 5.0), vz=st.floats(-2.0, 2.0))
def test_carrying_a_state_twice_is_carrying_it_once_over_both_delays(s1: float, s2: float, az: float,
                                                                     vz: float) -> None:
    """Constant acceleration: carried s1 then s2 is carried s1 + s2; the link keeps its length."""
    a = (0.3, -0.2, az)
    start = _state((0.1, 0.2, 0.5), (0.4, 0.0, vz))
    twice = state_carried(state_carried(start, a, s1), a, s2)
    once = state_carried(start, a, s1 + s2)
    for x, y in zip((*twice.quad_pos, *twice.quad_vel, *twice.load_pos), (*once.quad_pos, *once.quad_vel,
                                                                          *once.load_pos), strict=True):
        assert x == pytest.approx(y, abs=1e-12)
    assert norm(sub(once.quad_pos, once.load_pos)) == pytest.approx(norm(sub(start.quad_pos, start.load_pos)),
                                                                     abs=1e-12)


def test_no_lift_off_within_the_wait_aborts_and_lands() -> None:
    events: list[MissionEvent] = []
    ex = _executor(events)
    t = 0.0
    while t <= LIFTOFF_WAIT + 1.0:
        ex.update(t, _state((0.0, 0.0, 0.0)), (0.0, 0.0, 0.0))
        t += DT
    assert ex.progress.aborted and ex.progress.reason == f"no lift-off within {LIFTOFF_WAIT:g} s"


def test_a_horizontal_drift_on_the_ground_phase_is_still_held_to_max_pos_err() -> None:
    ex = _executor([])
    ex.update(0.0, _state((0.6, 0.0, 0.3)), (0.0, 0.0, 0.0))
    assert ex.progress.aborted and "max_pos_err" in (ex.progress.reason or "")


def test_waiting_for_the_lift_off_the_fence_has_no_floor_and_after_it_the_floor_holds() -> None:
    """PX4 SIH's EKF2 sank 0.65 m on the ground after arming: the link tip read below the fence's
    (tip) floor while the vehicle stood, and the mission aborted in its lift-off wait. Waiting there, a
    position below the floor is the estimate drifting (the walls and the ceiling still hold); once
    the vehicle has lifted off the floor holds again."""
    mission = load_example("sitl-ardupilot")
    fence = mission.world.geofence
    floor = tip_fence_floor(fence.min[2], mission.world.ground_z)
    sunk = (0.0, 0.0, floor - 0.05 + 0.1)  # the tip (0.1 m below in _state) 5 cm below the tip's floor
    assert _state(sunk).load_pos[2] == pytest.approx(floor - 0.05)
    ex = _executor([])
    ex.update(0.0, _state(sunk), (0.0, 0.0, 0.0))
    assert not ex.progress.aborted, ex.progress.reason
    wall = _executor([])
    wall.update(0.0, _state((fence.max[0] + 0.1, 0.0, 0.0)), (0.0, 0.0, 0.0))
    assert wall.progress.aborted and "quadrotor" in (wall.progress.reason or "")
    ex.lifted_off(DT, _state((0.0, 0.0, 0.3), (0.0, 0.0, 0.5)))
    ex.update(2 * DT, _state(sunk), (0.0, 0.0, 0.0))
    assert ex.progress.aborted and "link tip" in (ex.progress.reason or ""), ex.progress.reason
