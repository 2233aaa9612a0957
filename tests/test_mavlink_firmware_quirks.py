"""What the real firmware does that its SITL checks cannot show on demand, fed to the backend as
real pymavlink messages (encoded and decoded by pymavlink, through the backend's own dispatch):

- PX4 re-sends ATTITUDE_TARGET with the stamp frozen at the start of OFFBOARD and stamps
  SCALED_PRESSURE ~190 ms late: the vehicle clock must follow the attitude stream alone;
- the clock itself must survive repeated, late and out-of-order stamps and a reboot;
- PX4 answers DO_GRIPPER with IN_PROGRESS, then ACCEPTED ~1 s later: one gripper operation, not
  a failure at the first non-zero ACK;
- the landing is done only when the vehicle disarms (PX4 takes up to 11.6 s after NAV_LAND);
- a vehicle not at world.home or not facing world.home_heading is refused with one line that
  gives the measured values (PX4's yaw 0, north, is pi/2 in the mission frame).
"""

from __future__ import annotations

import math
import random
import time
from collections.abc import Iterator

import pytest
from aeromanip.vehicles.mavlink.backend import MavlinkConfig
from aeromanip.vehicles.mavlink.frames import heading_enu_from_quaternion, level_quaternion_ned
from aeromanip.vehicles.mavlink.link import MavlinkLink, mavlink
from aeromanip.vehicles.mavlink.mission_vehicle import GripperOperation, LandingOperation
from aeromanip.vehicles.mavlink.preflight import LinkSnapshot, PreflightCode, PreflightLimits, home_finding
from aeromanip.vehicles.mavlink.pymavlink_backend import MavlinkVehicle
from aeromanip.vehicles.mavlink.telemetry import VehicleClock
from mavlink_sim import free_port

PX4_SYSTEM = 1
ARMED_OFFBOARD = (mavlink.MAV_MODE_FLAG_SAFETY_ARMED | mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 6 << 16)
DISARMED_LOITER = (mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, (4 << 16) | (3 << 24))


class Px4Side:
    """The vehicle's end of a loopback UDP link: it encodes what PX4 sends and reads what we send."""

    def __init__(self) -> None:
        port = free_port()
        self.rx = MavlinkLink(f"udpin:127.0.0.1:{port}", system_id=PX4_SYSTEM, component_id=1)
        self.ours = MavlinkLink(f"udpout:127.0.0.1:{port}")
        self.mav = self.rx.mav  # pymavlink's encoder, PX4's system id
        self._parser = mavlink.MAVLink(None)

    def message(self, build: object) -> object:
        """A message as it arrives: encoded by pymavlink, then decoded from its bytes."""
        msg = build
        buf = msg.pack(self.mav)  # type: ignore[attr-defined]
        decoded = self._parser.parse_char(buf)
        assert decoded is not None
        return decoded

    def heartbeat(self, base_mode: int, custom_mode: int) -> object:
        return self.message(self.mav.heartbeat_encode(mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4,
                                                      base_mode, custom_mode, mavlink.MAV_STATE_ACTIVE))

    def sent_commands(self, timeout_s: float = 0.5) -> list[int]:
        """The COMMAND_LONG ids we sent that arrived within ``timeout_s``."""
        out: list[int] = []
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            msg = self.rx.recv(0.05)
            if msg is not None and msg.get_type() == "COMMAND_LONG":
                out.append(int(msg.command))
        return out

    def close(self) -> None:
        self.ours.close()
        self.rx.close()


@pytest.fixture
def px4() -> Iterator[tuple[Px4Side, MavlinkVehicle]]:
    side = Px4Side()
    backend = MavlinkVehicle(MavlinkConfig("udpout:127.0.0.1:9", mass_cal_kg=1.0, link_length_m=0.1), side.ours)
    backend._dispatch(side.heartbeat(*ARMED_OFFBOARD))
    try:
        yield side, backend
    finally:
        side.close()


# -- the vehicle clock ---------------------------------------------------------------------------
def test_backend_clock_follows_the_attitude_stream_not_frozen_or_late_stamps(px4) -> None:
    side, backend = px4
    frozen_ms = 12_148  # PX4: the ATTITUDE_TARGET stamp when OFFBOARD began, re-sent unchanged
    boot_ms = 20_000
    start = time.monotonic()
    for i in range(100):  # 2 s at 50 Hz
        now_ms = boot_ms + 20 * i
        backend._dispatch(side.message(side.mav.attitude_quaternion_encode(now_ms, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)))
        backend._dispatch(side.message(side.mav.attitude_target_encode(frozen_ms, 128, [1, 0, 0, 0], 0, 0, 0, 0.5)))
        backend._dispatch(side.message(side.mav.scaled_pressure_encode(now_ms - 190, 1013.0, 0.0, 2000)))
        time.sleep(max(0.0, start + 0.02 * (i + 1) - time.monotonic()))
    expected = (boot_ms + 20 * 99) / 1000.0 + (time.monotonic() - start - 0.02 * 99)
    assert backend.time == pytest.approx(expected, abs=0.06)
    assert 0.8 < backend.time_scale < 1.25


def _stream(scale: float, n: int, period: float, delay: callable) -> list[tuple[float, float]]:  # type: ignore[valid-type]
    """(host arrival, vehicle stamp) of ``n`` samples ``period`` vehicle seconds apart."""
    return [(i * period / scale + delay(i), 100.0 + i * period) for i in range(n)]


@pytest.mark.parametrize("scale", [1.0, 0.97, 5.0])
def test_clock_rate_and_now_survive_jitter_and_late_samples(scale: float) -> None:
    rng = random.Random(7)

    def delay(i: int) -> float:
        late = 0.19 if i % 10 == 3 else 0.0  # every tenth sample 190 ms late (SCALED_PRESSURE-like)
        return rng.uniform(0.0, 0.012) + late

    clock = VehicleClock()
    samples = sorted(_stream(scale, 400, 0.02, delay))  # arrival order: late ones overtaken
    for host, vehicle in samples:
        clock.observe(host, vehicle)
    assert clock.scale == pytest.approx(scale, rel=0.02)
    last_host = samples[-1][0]
    truth = 100.0 + last_host * scale  # the stamp of a sample arriving with no delay at last_host
    assert clock.at(last_host) == pytest.approx(truth, abs=0.015 * scale + 0.005)
    assert clock.ignored >= 1  # the overtaken late samples


def _slowing_clock_lead_and_hold(max_lead_s: float | None) -> tuple[float, float]:
    """A vehicle clock at rate 1, then 0.5 for 3 s, then 1 (samples 20 ms of vehicle time apart),
    read every 5 ms of host time: how far the estimate ran ahead of the vehicle at most, and the
    longest host time ``now()`` stood still."""
    clock = VehicleClock(max_lead_s)
    host, vehicle, lead, held, hold_since, last = 0.0, 100.0, 0.0, 0.0, 0.0, -1.0
    while host < 12.0:
        rate = 0.5 if 6.0 <= host < 9.0 else 1.0
        for k in range(int(4 / rate)):
            h = host + k * 0.005
            now = clock.at(h) if host > 0.0 else vehicle
            lead = max(lead, now - (vehicle + k * 0.005 * rate))
            if now > last:
                held, hold_since, last = max(held, h - hold_since), h, now
        host += 0.02 / rate
        vehicle += 0.02
        clock.observe(host, vehicle)
    return lead, held


def test_a_bounded_clock_never_runs_ahead_of_a_vehicle_clock_that_slows_down() -> None:
    """PX4 in lockstep with the bridge, falling behind the wall clock on a loaded host and never
    making the time up. Unbounded, the least delayed mapping of the steady rate runs ahead of the
    vehicle (0.53 s here: ``now()`` then stands still while the vehicle catches up, and the loop
    sends nothing; over the bridge 0.55 s, the stall watchdog fired). Bounded by 50 ms (PX4's
    profile), the lead stays within it plus one sample interval's rate error, and the longest stand
    is what the vehicle takes to run that far at half rate."""
    lead, held = _slowing_clock_lead_and_hold(None)
    assert lead > 0.3 and held > 0.5
    lead, held = _slowing_clock_lead_and_hold(0.05)
    # between two samples the estimate runs on at the rate it fitted (1) while the vehicle runs at 0.5
    assert lead <= 0.05 + (0.02 / 0.5) * (1.0 - 0.5)
    assert held <= (0.05 + 0.02) / 0.5


def test_clock_keeps_running_through_frozen_stamps_and_restarts_after_a_reboot() -> None:
    clock = VehicleClock()
    for i in range(100):
        clock.observe(0.02 * i, 50.0 + 0.02 * i)
    before = clock.at(2.0)
    for i in range(100, 200):  # the stream repeats one stamp for 2 s
        clock.observe(0.02 * i, 50.0 + 0.02 * 99)
    assert clock.ignored == 100 and clock.scale > 0.0
    assert clock.at(4.0) == pytest.approx(before + 2.0, abs=0.03)  # extrapolated, not frozen
    clock.observe(4.02, 0.5)  # rebooted: its clock starts again
    assert clock.at(4.02) == pytest.approx(0.5, abs=1e-9)


# -- command protocol: the gripper -------------------------------------------------------------
def test_px4_gripper_in_progress_then_accepted_is_one_successful_release(px4) -> None:
    side, backend = px4
    op = GripperOperation(backend, grab=False)
    assert mavlink.MAV_CMD_DO_GRIPPER in side.sent_commands()
    ack = side.mav.command_ack_encode(mavlink.MAV_CMD_DO_GRIPPER, mavlink.MAV_RESULT_IN_PROGRESS, 255, 0, 255, 1)
    backend._dispatch(side.message(ack))
    assert op.poll() is None
    assert side.sent_commands(0.8) == []  # in progress: no retransmission (ack_timeout 0.75 s passed)
    final = side.mav.command_ack_encode(mavlink.MAV_CMD_DO_GRIPPER, mavlink.MAV_RESULT_ACCEPTED, 0, 0, 255, 1)
    backend._dispatch(side.message(final))
    done = op.poll()
    assert done is not None and done[0], done


def test_an_ack_for_another_ground_station_is_not_ours(px4) -> None:
    side, backend = px4
    op = GripperOperation(backend, grab=True)
    other = side.mav.command_ack_encode(mavlink.MAV_CMD_DO_GRIPPER, mavlink.MAV_RESULT_DENIED, 0, 0, 42, 1)
    backend._dispatch(side.message(other))
    assert op.poll() is None


# -- landing hand-over ---------------------------------------------------------------------------
def test_landing_is_done_only_when_the_vehicle_disarms(px4) -> None:
    side, backend = px4
    backend._streaming = True
    op = LandingOperation(backend)
    assert not backend.streaming  # handed over before the command goes out
    assert mavlink.MAV_CMD_NAV_LAND in side.sent_commands()
    ack = side.mav.command_ack_encode(mavlink.MAV_CMD_NAV_LAND, mavlink.MAV_RESULT_ACCEPTED, 0, 0, 255, 1)
    backend._dispatch(side.message(ack))
    for landed in (mavlink.MAV_LANDED_STATE_LANDING, mavlink.MAV_LANDED_STATE_ON_GROUND):
        backend._dispatch(side.message(side.mav.extended_sys_state_encode(0, landed)))
        backend._dispatch(side.heartbeat(*ARMED_OFFBOARD))
        assert op.poll() is None  # on the ground but armed: PX4 has not finished
    backend._dispatch(side.heartbeat(*DISARMED_LOITER))  # "Disarmed by landing", mode back to AUTO_LOITER
    assert op.poll() == (True, "landed and disarmed")
    assert backend.health().takeover is None  # the mode change after handing over is no take-over


def test_a_refused_landing_fails_at_once(px4) -> None:
    side, backend = px4
    op = LandingOperation(backend)
    side.sent_commands()
    nack = side.mav.command_ack_encode(mavlink.MAV_CMD_NAV_LAND, mavlink.MAV_RESULT_DENIED, 0, 0, 255, 1)
    backend._dispatch(side.message(nack))
    found = op.poll()
    while found is None:  # the fallback (the land mode) is tried next
        nack_mode = side.mav.command_ack_encode(mavlink.MAV_CMD_DO_SET_MODE, mavlink.MAV_RESULT_DENIED, 0, 0, 255, 1)
        backend._dispatch(side.message(nack_mode))
        found = op.poll()
    assert found[0] is False and "refused" in found[1]


# -- home and heading ----------------------------------------------------------------------------
def _snapshot(pos: tuple[float, float, float], heading: float) -> LinkSnapshot:
    return LinkSnapshot(heartbeat_age_s=0.1, position_age_s=0.01, attitude_age_s=0.01, position_rate_hz=50.0,
                        attitude_rate_hz=50.0, expected_rate_hz=50.0, position_enu=pos, battery_fraction=1.0,
                        armed=False, heading_enu=heading)  # fmt: skip


def test_px4_facing_north_is_heading_half_pi() -> None:
    assert heading_enu_from_quaternion(level_quaternion_ned(0.0)) == pytest.approx(math.pi / 2)


def test_a_px4_boot_below_home_facing_north_is_refused_with_the_values_to_paste() -> None:
    limits = PreflightLimits(home_enu=(0.0, 0.0, 0.45), home_heading=0.0, ground_z=0.0)
    north = heading_enu_from_quaternion(level_quaternion_ned(0.0))
    found = home_finding(_snapshot((0.02, -0.01, -0.40), north), limits)
    assert found is not None and found.code is PreflightCode.NOT_AT_HOME
    text = found.message
    assert "\n" not in text
    assert "-0.85 m from it vertically" in text and "+90 deg from world.home_heading" in text
    assert "home: [0.020, -0.010, -0.400], home_heading: 1.571, ground_z: -0.850" in text


def test_a_vehicle_within_the_tolerances_passes() -> None:
    limits = PreflightLimits(home_enu=(0.0, 0.0, 0.0), home_heading=1.693)
    assert home_finding(_snapshot((0.2, -0.2, 0.1), 1.693 + math.radians(9.0)), limits) is None
    found = home_finding(_snapshot((0.25, 0.2, 0.0), 1.693), limits)
    assert found is not None and "0.32 m from world.home horizontally (limit 0.3 m)" in found.message
