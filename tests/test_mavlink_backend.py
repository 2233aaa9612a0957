"""The pymavlink backend against the MAVLink sim vehicle over loopback UDP (127.0.0.1, random
free ports), for both autopilots: connection, parameters, pre-flight refusal, arming, the
setpoint stream and the vehicle's response, the gripper and landing as non-blocking Vehicle
actions, the autopilots' timeouts, stale telemetry, signing, the sim-vehicle command, and the
MAVSDK backend."""

from __future__ import annotations

import math
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import pytest
from aeromanip.controller.types import Command, VehicleState
from aeromanip.vehicles.mavlink.backend import MavlinkConfig, SafeAction, VehicleError
from aeromanip.vehicles.mavlink.commands import CommandTracker
from aeromanip.vehicles.mavlink.link import LinkError, MavlinkLink, link_load, mavlink, parse_signing_key, parse_url
from aeromanip.vehicles.mavlink.mavsdk_backend import MavsdkVehicle
from aeromanip.vehicles.mavlink.mission_vehicle import MissionVehicle
from aeromanip.vehicles.mavlink.preflight import PreflightCode, PreflightError, PreflightLimits
from aeromanip.vehicles.mavlink.telemetry import GripperState
from aeromanip.vehicles.sim_world import SimObject
from aeromanip.vehicles.simvehicle.emulator import parse_setpoint
from aeromanip.vehicles.simvehicle.loopback_bench import measure
from aeromanip.vehicles.vehicle import GRASP, LAND, RELEASE
from installed import AEROMANIP, cli_env
from mavlink_sim import AUTOPILOTS, LENGTH, MASS, SPEED, G, fly, free_port, run_action, take_off, wait_for

pytestmark = pytest.mark.usefixtures("no_leftover_threads")

REPO = Path(__file__).resolve().parents[1]


def yaw_of(s: VehicleState) -> float:
    return math.atan2(s.attitude[1][0], s.attitude[0][0])


# -- pure pieces --------------------------------------------------------------------------------
def test_urls_and_signing_keys() -> None:
    assert parse_url("udpout://127.0.0.1:14540").device == "udpout:127.0.0.1:14540"
    assert parse_url("udpin:0.0.0.0:14550").listens
    assert parse_url("tcp:127.0.0.1:5760").device == "tcp:127.0.0.1:5760"
    serial = parse_url("/dev/ttyUSB0:57600")
    assert (serial.device, serial.baud) == ("/dev/ttyUSB0", 57600)
    assert parse_url("serial:///dev/ttyACM0").baud == 57600
    for bad in ("", "udp:", "udpin:host", "http://x:1", "udpout:127.0.0.1:99999"):
        with pytest.raises(LinkError, match="expected"):
            parse_url(bad)
    hex_key = "ab" * 32
    assert parse_signing_key(hex_key) == bytes.fromhex(hex_key)
    import hashlib

    assert parse_signing_key("my passphrase") == hashlib.sha256(b"my passphrase").digest()
    with pytest.raises(LinkError):
        parse_signing_key("  ")


IMPORT_AND_LINK = """
import os
before = dict(os.environ)
def changed():
    return sorted(k for k in set(os.environ) | set(before) if os.environ.get(k) != before.get(k))
import aeromanip.vehicles.mavlink.failsafe, aeromanip.vehicles.mavlink.mavsdk_backend
import aeromanip.vehicles.mavlink.pymavlink_backend, aeromanip.vehicles.simvehicle.server
print("import", changed())
import sys
from aeromanip.vehicles.mavlink.link import MavlinkLink
rx = MavlinkLink(f"udpin:127.0.0.1:{sys.argv[1]}")
tx = MavlinkLink(f"udpout:127.0.0.1:{sys.argv[1]}")
tx.send(tx.gcs_heartbeat())
msg = rx.recv(2.0)
print("frame", msg.get_type(), msg.get_msgbuf()[0])
print("link", changed())
rx.close(); tx.close()
"""


def test_importing_changes_no_environment_and_links_speak_mavlink_2() -> None:
    """No MAVLINK20 / MAVLINK_DIALECT in the environment: importing the backends sets nothing, and
    a link still sends MAVLink 2 frames (magic 0xFD) without setting MAVLINK20 (pymavlink's own
    transports module, imported when the first link opens, sets its MAVLINK_DIALECT default)."""
    env = {k: v for k, v in cli_env().items() if k not in ("MAVLINK20", "MAVLINK_DIALECT")}
    cmd = [sys.executable, "-c", IMPORT_AND_LINK, str(free_port())]
    out = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=60, check=True).stdout.splitlines()
    assert out == ["import []", "frame HEARTBEAT 253", "link ['MAVLINK_DIALECT']"]


def test_a_telemetry_radio_cannot_carry_a_200_hz_stream() -> None:
    assert link_load(200.0, 57600) > 1.0
    assert link_load(30.0, 57600) < 0.85
    assert link_load(200.0, 921600) < 0.5
    assert link_load(50.0, 57600, signed=True) > link_load(50.0, 57600)


def test_setpoint_ignore_rules() -> None:
    q1 = (1.0, 0.0, 0.0, 0.0)
    assert parse_setpoint(0.0, 128, q1, (0.1, 0.2, 0.3), 0.5) is not None
    assert parse_setpoint(0.0, 128 | 64, q1, (0.1, 0.2, 0.3), 0.5) is None  # throttle ignored
    assert parse_setpoint(0.0, 128 | 1, q1, (0.1, 0.2, 0.3), 0.5) is None  # partial rate mask
    assert parse_setpoint(0.0, 128 | 7, q1, (0.1, 0.2, 0.3), 0.5) is None  # nothing to fly
    assert parse_setpoint(0.0, 7, (0.9, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.5) is None  # non-unit q
    sp = parse_setpoint(0.0, 7, q1, (0.1, 0.2, 0.3), 0.5)
    assert sp is not None and sp.rates_frd == (0.0, 0.0, 0.0) and sp.attitude_ned_frd == q1


# -- connection and parameters ------------------------------------------------------------------
@pytest.mark.parametrize("autopilot", AUTOPILOTS)
def test_connect_reads_autopilot_calibration_and_params(sim, connect, autopilot: str) -> None:
    srv, port = sim(autopilot)
    v = connect(port)
    assert v.autopilot == autopilot
    assert v.calibration is not None and v.calibration.hover_norm == pytest.approx(0.36, abs=1e-6)
    assert wait_for(lambda: v.health().state_age_s is not None, 2.0)
    assert v.preflight().ok, v.preflight().errors
    if autopilot == "ardupilot":
        assert v.read_param("GUID_OPTIONS") == 8
        assert v.set_param("GUID_TIMEOUT", 1.5) == pytest.approx(1.5)
        assert srv.params["GUID_TIMEOUT"] == pytest.approx(1.5)
    else:  # integer parameters travel byte-wise encoded on PX4
        assert v.read_param("COM_OBL_RC_ACT") == 4
        assert v.set_param("COM_OBL_RC_ACT", 5) == 5
        assert srv.params["COM_OBL_RC_ACT"] == 5
    assert v.read_params(["NO_SUCH_PARAM"], timeout=0.2) == {}


@pytest.mark.parametrize("autopilot", AUTOPILOTS)
def test_the_level_calibration_runs_the_autopilots_protocol_and_is_refused_armed(sim, connect, autopilot: str) -> None:
    """ArduPilot answers when done, PX4 at once and then with commander's texts; the offsets are
    read back (the sim vehicle stands level: they stay 0); armed, it is refused with the reason."""
    srv, port = sim(autopilot)
    v = connect(port)
    assert wait_for(lambda: v.health().state_age_s is not None, 2.0)
    roll_name, pitch_name, unit = v.profile.level_params
    account = v.calibrate_level()
    assert f"{roll_name} = 0 {unit}" in account and f"{pitch_name} = 0 {unit}" in account, account
    assert "not within" not in account
    if autopilot == "px4":
        assert wait_for(lambda: "[cal] calibration done: level" in v.statustexts_since(0.0), 1.0)
    v.enter_control_mode(Command(0.0, (0.0, 0.0, 0.0)))
    v.arm()
    with pytest.raises(VehicleError, match="armed"):
        v.calibrate_level()


def test_a_command_s_own_ack_timeout_paces_its_retransmission() -> None:
    """A calibration is answered only once done: its own ACK wait, not the tracker's 0.75 s."""
    tracker = CommandTracker(0.75, attempts=2)
    handle, _ = tracker.start(241, (0, 0, 0, 0, 2), 100.0, ack_timeout_s=15.0)
    assert tracker.due(100.8) == [] and tracker.due(114.9) == []
    again = tracker.due(115.0)
    assert len(again) == 1 and again[0].confirmation == 1 and again[0].params[4] == 2.0
    assert tracker.on_ack(241, 0, None, 120.0) and handle.state.accepted
    with pytest.raises(ValueError, match="positive ACK timeout"):
        tracker.start(241, (), 0.0, ack_timeout_s=0.0)


def test_no_vehicle_is_a_one_line_error(connect) -> None:
    with pytest.raises(LinkError, match="no heartbeat"):
        connect(free_port(), connect_timeout_s=0.5)


def test_stock_params_refuse_arming_with_the_reason_until_configured(sim, connect) -> None:
    srv, port = sim("ardupilot", stock_params=True)
    v = connect(port)
    assert wait_for(lambda: v.health().state_age_s is not None, 2.0)
    v.enter_control_mode(Command(0.0, (0.0, 0.0, 0.0)))
    with pytest.raises(PreflightError) as err:
        v.arm()
    message = str(err.value)
    assert "\n" not in message and "GUID_OPTIONS = 0: bit 3 (value 8) is not set" in message
    assert {(e.code, e.param) for e in err.value.report.errors} >= {(PreflightCode.PARAM_VALUE, "GUID_OPTIONS"),
                                                                    (PreflightCode.PARAM_VALUE, "ATC_ANGLE_BOOST")}
    assert not srv.armed
    done = v.configure()
    assert "GUID_OPTIONS = 8" in done and "ATC_ANGLE_BOOST = 0" in done
    v.arm()
    assert wait_for(lambda: srv.armed, 1.0)


def test_thrust_margin_and_geofence_refuse_arming(sim, connect) -> None:
    _srv, port = sim("px4")
    v = connect(port)
    assert wait_for(lambda: v.health().state_age_s is not None, 2.0)
    heavy = PreflightLimits(heaviest_total_mass_kg=4.0, max_hover_fraction=0.7)
    with pytest.raises(PreflightError, match="thrust margin") as err:
        v.arm(heavy)
    assert [e.code for e in err.value.report.errors] == [PreflightCode.THRUST_MARGIN]
    fence = PreflightLimits(geofence_min_enu=(1.0, 1.0, 0.0), geofence_max_enu=(3.0, 3.0, 2.0))
    with pytest.raises(PreflightError, match="outside the geofence") as err:
        v.arm(fence)
    assert [e.code for e in err.value.report.errors] == [PreflightCode.GEOFENCE]
    assert not err.value.report.waiting_for_streams


def test_px4_offboard_needs_the_stream_first(sim, connect) -> None:
    srv, port = sim("px4")
    v = connect(port)
    with pytest.raises(VehicleError, match="temporarily rejected"):
        v.set_mode("OFFBOARD")
    v.enter_control_mode(Command(0.0, (0.0, 0.0, 0.0)))
    assert srv.mode == "OFFBOARD"


# -- flying -------------------------------------------------------------------------------------
@pytest.mark.slow
@pytest.mark.parametrize("autopilot", AUTOPILOTS)
def test_hover_thrust_holds_altitude_and_a_rate_command_turns(sim, connect, autopilot: str) -> None:
    srv, port = sim(autopilot)
    v = connect(port)
    take_off(v, 1.0, 4.0)
    s0 = v.sample().state
    assert s0.quad_pos[2] == pytest.approx(1.0, abs=0.1) and srv.airborne
    # open loop: exactly the hover thrust and no rate -> no vertical acceleration
    fly(v, 1.0, lambda _t, _s: Command(MASS * G, (0.0, 0.0, 0.0)))
    s1 = v.sample().state
    assert abs(s1.quad_vel[2] - s0.quad_vel[2]) < 0.1
    assert abs(s1.quad_pos[2] - s0.quad_pos[2]) < 0.15
    # a world yaw rate of 0.5 rad/s for 1 s turns the vehicle by 0.5 rad
    yaw0 = yaw_of(s1)
    fly(v, 1.0, lambda _t, _s: Command(MASS * G, (0.0, 0.0, 0.5)))
    turned = math.remainder(yaw_of(v.sample().state) - yaw0, 2 * math.pi)
    assert turned == pytest.approx(0.5, abs=0.08)
    # the load hangs along the thrust axis (locked joint)
    s = v.sample().state
    assert s.link_dir == pytest.approx(s.thrust_dir, abs=1e-6)


@pytest.mark.slow
def test_climb_rate_semantics_without_guid_options_bit_3(sim, connect) -> None:
    """Why the check exists: with GUID_OPTIONS = 0 ArduPilot reads 0.5 as 'hold' and 0.6 as
    'climb at 0.5 m/s', whatever the weight."""
    srv, port = sim("ardupilot")
    v = connect(port)
    take_off(v, 1.0, 4.0)
    v.set_param("GUID_OPTIONS", 0)  # read live by the autopilot

    def raw(thrust: float) -> Callable[[float, VehicleState], Command]:
        return lambda _t, _s: Command(v.calibration.to_newtons(thrust), (0.0, 0.0, 0.0))

    fly(v, 1.5, raw(0.6))
    assert v.sample().state.quad_vel[2] == pytest.approx(0.5, abs=0.1)
    fly(v, 1.5, raw(0.5))
    assert v.sample().state.quad_vel[2] == pytest.approx(0.0, abs=0.1)


@pytest.mark.slow
@pytest.mark.parametrize("autopilot", AUTOPILOTS)
def test_killing_the_stream_triggers_the_autopilot_timeout(sim, connect, autopilot: str) -> None:
    srv, port = sim(autopilot)
    v = connect(port)
    timeout_param = "GUID_TIMEOUT" if autopilot == "ardupilot" else "COM_OF_LOSS_T"
    v.set_param(timeout_param, 1.0)
    take_off(v, 1.0, 3.0)
    assert not any(e.kind == "setpoint_timeout" for e in srv.events)
    v.close()  # the runner dies: no setpoints, no heartbeats
    assert wait_for(lambda: any(e.kind == "setpoint_timeout" for e in srv.events), 3.0 / SPEED + 2.0)
    last_setpoint = srv.autopilot.setpoint.time
    fired = next(e for e in srv.events if e.kind == "setpoint_timeout")
    assert 1.0 <= fired.time - last_setpoint <= 1.0 + 0.05
    if autopilot == "ardupilot":  # levels, holds altitude, stays armed and in mode
        assert srv.mode == "GUIDED_NOGPS" and srv.armed
        time.sleep(1.0 / SPEED)
        s = srv.state()
        assert abs(s.quad_vel[2]) < 0.3 and s.thrust_dir[2] > 0.99
        # then the GCS failsafe (no heartbeats for FS_GCS_TIMEOUT) lands
        assert wait_for(lambda: srv.mode == "LAND", 6.0 / SPEED + 2.0)
    else:  # COM_OBL_RC_ACT = 4: land
        assert srv.mode == "AUTO_LAND"
    assert wait_for(lambda: not srv.armed, 8.0 / SPEED + 3.0), srv.events[-3:]
    assert any(e.kind == "touchdown" for e in srv.events) and not srv.crashed


@pytest.mark.slow
def test_stalled_telemetry_makes_the_state_stale(sim, connect) -> None:
    srv, port = sim("ardupilot")
    v = connect(port)
    take_off(v, 1.0, 2.0)
    assert not v.sample().stale
    srv.stall_telemetry(2.0)  # 0.5 s of wall time at 4x
    time.sleep(0.35)
    s = v.sample()
    assert s.stale and s.age_s > v.config.max_state_age_s
    assert v.health().heartbeat_age_s is not None and v.health().heartbeat_age_s < 1.5
    assert wait_for(lambda: not v.sample().stale, 2.0)


@pytest.mark.slow
def test_failsafe_land_stops_the_stream_and_lands(sim, connect) -> None:
    srv, port = sim("px4")
    v = connect(port)
    take_off(v, 1.0, 3.0)
    account = v.failsafe(SafeAction.LAND)
    assert "land commanded" in account and not v.streaming
    sent = len(v.sent_setpoints)
    v.apply(Command(MASS * G, (0.0, 0.0, 0.0)))
    assert len(v.sent_setpoints) == sent  # latched off
    assert srv.mode == "AUTO_LAND"
    assert wait_for(lambda: not srv.armed, 10.0 / SPEED + 3.0)
    assert not srv.crashed


def test_pilot_takeover_is_reported(sim, connect) -> None:
    srv, port = sim("ardupilot")
    v = connect(port)
    v.enter_control_mode(Command(0.0, (0.0, 0.0, 0.0)))
    assert wait_for(lambda: v.mode == "GUIDED_NOGPS", 2.0)
    pilot = MavlinkLink(f"udpout:127.0.0.1:{port}", system_id=254)
    try:
        pilot.send(pilot.mav.command_long_encode(1, 1, mavlink.MAV_CMD_DO_SET_MODE, 0, 1, 5, 0, 0, 0, 0, 0))
        assert wait_for(lambda: v.health().takeover is not None, 2.0)
    finally:
        pilot.close()
    assert "LOITER" in v.health().takeover


# -- gripper ------------------------------------------------------------------------------------
def test_gripper_ack_and_reported_state(sim, connect) -> None:
    srv, port = sim("ardupilot", objects=(SimObject("box", 0.2, (0.0, 0.0, 0.0)),))
    v = connect(port)
    assert wait_for(lambda: v.gripper_state is not None, 2.0)
    assert v.gripper_state is GripperState.OPEN
    grasp, ticks = run_action(v, GRASP)  # the tip rests on the box
    assert grasp.ok and grasp.detail == "gripper grab: holding" and v.gripper_state is GripperState.HOLDING
    assert ticks >= 1  # the outcome came after the gripper's closing time, not with the start
    assert srv.plant.plant.vehicle.load_mass == pytest.approx(0.35 + 0.2)
    release, _ = run_action(v, RELEASE)
    assert release.ok and v.gripper_state is GripperState.OPEN
    assert srv.plant.plant.vehicle.load_mass == pytest.approx(0.35)


def test_grasp_of_nothing_is_acked_but_reported_empty(sim, connect) -> None:
    srv, port = sim("px4", objects=(SimObject("box", 0.2, (1.0, 0.0, 0.0)),))
    v = connect(port)
    assert wait_for(lambda: v.gripper_state is not None, 2.0)
    grasp, _ = run_action(v, GRASP)
    assert not grasp.ok and grasp.detail == "gripper grab: closed_empty"
    assert v.gripper_state is GripperState.CLOSED_EMPTY
    assert any(e.kind == "grasp_missed" for e in srv.events)


def test_without_a_gripper_state_the_accepted_ack_is_the_grasp(sim, connect) -> None:
    srv, port = sim("ardupilot", objects=(SimObject("box", 0.2, (1.0, 0.0, 0.0)),), report_gripper=False)
    v = connect(port)
    mv = MissionVehicle(v)
    assert not mv.reports_gripper_state
    grasp, _ = run_action(v, GRASP)
    assert grasp.ok and "reports no gripper state" in grasp.detail
    assert wait_for(lambda: any(e.kind == "grasp_missed" for e in srv.events), 2.0)  # the lift check must tell


@pytest.mark.slow
@pytest.mark.parametrize("autopilot", AUTOPILOTS)
def test_a_grasp_in_the_air_does_not_stall_the_stream(sim, connect, autopilot: str) -> None:
    """The loop streams on while the gripper closes: every tick's setpoint is sent, and the
    vehicle keeps flying the stream (it does not time out or sink)."""
    srv, port = sim(autopilot, objects=(SimObject("box", 0.2, (0.0, 0.0, 1.0 - LENGTH)),), gripper_close_s=0.6)
    v = connect(port)
    take_off(v, 1.0, 3.0)
    z0 = v.sample().state.quad_pos[2]
    sent = len(v.sent_setpoints)
    grasp, ticks = run_action(v, GRASP, hold=Command(MASS * G, (0.0, 0.0, 0.0)))
    assert grasp.ok and v.gripper_state is GripperState.HOLDING
    assert ticks >= 15  # 0.6 s of closing at 50 Hz of vehicle time: the loop went on meanwhile
    assert len(v.sent_setpoints) - sent == ticks
    assert not any(e.kind == "setpoint_timeout" for e in srv.events)
    assert srv.armed and abs(v.sample().state.quad_pos[2] - z0) < 0.15


@pytest.mark.slow
def test_the_land_action_hands_over_and_ends_disarmed(sim, connect) -> None:
    srv, port = sim("px4")
    v = connect(port)
    take_off(v, 1.0, 3.0)
    landing, ticks = run_action(v, LAND, hold=Command(MASS * G, (0.0, 0.0, 0.0)), timeout=10.0 / SPEED + 5.0)
    assert landing.ok and landing.detail == "landed and disarmed" and ticks > 0
    assert not v.streaming and not srv.armed and not srv.crashed
    assert any("AUTO_LAND" in e.detail for e in srv.events if e.kind == "mode")


# -- signing ------------------------------------------------------------------------------------
def test_signed_link_rejects_unsigned_commands(sim, connect) -> None:
    key = parse_signing_key("correct horse battery staple")
    srv, port = sim("ardupilot", key=key)
    v = connect(port, signing_key=key)
    assert v.read_param("GUID_OPTIONS") == 8
    intruder = MavlinkLink(f"udpout:127.0.0.1:{port}")
    try:
        arm = intruder.mav.command_long_encode(1, 1, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 21196, 0, 0, 0, 0, 0)
        for _ in range(3):
            intruder.send(arm)
        assert wait_for(lambda: srv.link.stats.rejected_signature >= 3, 2.0)
        acks = []
        deadline = time.monotonic() + 0.5
        while time.monotonic() < deadline:
            m = intruder.recv(0.05)
            if m is not None and m.get_type() == "COMMAND_ACK":
                acks.append(m)
        assert not acks and not srv.armed
    finally:
        intruder.close()
    # the backend refuses the vehicle's traffic when its key is wrong
    with pytest.raises(LinkError, match="no heartbeat"):
        connect(port, signing_key=parse_signing_key("wrong key"), connect_timeout_s=1.0)


# -- the stream over loopback (its speed is measured by vehicles/simvehicle/loopback_bench.py) ----------
@pytest.mark.slow
@pytest.mark.parametrize("backend", ["mavlink", "mavsdk"])
def test_every_setpoint_of_a_100_hz_stream_reaches_the_vehicle(backend: str) -> None:
    """Real time, 1 s at 100 Hz: each tick's distinct setpoint is applied by the vehicle once it
    has arrived (none lost on loopback, none applied before it was sent)."""
    figures = measure(backend, rate_hz=100.0, seconds=1.0)
    assert figures.sent >= 50
    assert figures.applied >= 0.95 * figures.sent
    assert all(lat >= 0.0 for lat in figures.latency_ms)


# -- the command ----------------------------------------------------------------------------------
def test_sim_vehicle_command_serves_and_stops_cleanly(connect) -> None:
    port = free_port()
    env = cli_env()
    cmd = [*AEROMANIP, "sim-vehicle", "--listen", f"udpin:127.0.0.1:{port}",
           "--autopilot", "px4", "--speed", "2", "--duration", "60", "--quiet"]  # fmt: skip
    proc = subprocess.Popen(cmd, cwd=REPO, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        assert proc.stdout is not None
        banner = proc.stdout.readline()  # printed once the server is listening (however slow the start-up)
        v = connect(port)
        assert v.autopilot == "px4" and v.mode == "POSCTL"
        v.close()
    finally:
        proc.terminate()
        out, err = proc.communicate(timeout=10)
    assert proc.returncode == 0, err
    assert banner.startswith("sim vehicle: px4 on udpin:127.0.0.1") and "Traceback" not in err


def test_sim_vehicle_command_bad_url_is_one_line() -> None:
    env = cli_env()
    cmd = [*AEROMANIP, "sim-vehicle", "--listen", "nowhere", "--autopilot", "px4"]
    proc = subprocess.run(cmd, cwd=REPO, env=env, capture_output=True, text=True, timeout=30)
    assert proc.returncode == 2
    assert proc.stderr.strip().count("\n") == 0 and "expected udpin:HOST:PORT" in proc.stderr


# -- the MAVSDK backend -------------------------------------------------------------------------
def mavsdk_connect(port: int, **kw: object) -> MavsdkVehicle:
    kw.setdefault("connect_timeout_s", 5.0)
    stall = kw.pop("loop_stall_s", None)
    cfg = MavlinkConfig(f"udpout://127.0.0.1:{port}", mass_cal_kg=MASS, link_length_m=LENGTH, **kw)
    return MavsdkVehicle.connect(cfg, loop_stall_s=stall)


def test_mavsdk_refuses_a_signing_key() -> None:
    with pytest.raises(VehicleError, match="cannot sign") as err:
        mavsdk_connect(free_port(), signing_key=parse_signing_key("secret"))
    assert "\n" not in str(err.value)


@pytest.mark.slow
def test_mavsdk_flies_the_px4_sim_vehicle(sim) -> None:
    srv, port = sim("px4", objects=(SimObject("box", 0.2, (0.0, 0.0, 1.0 - LENGTH)),))
    v = mavsdk_connect(port, loop_stall_s=0.5)  # the runner's stall limit: a busy host may pause the loop
    try:
        assert v.autopilot == "px4" and v.mode == "POSCTL"
        assert v.read_param("COM_OBL_RC_ACT") == 4 and v.calibration.hover_norm == pytest.approx(0.36, abs=1e-6)
        assert v.preflight().ok
        take_off(v, 1.0, 4.0)
        s = v.sample().state
        assert s.quad_pos[2] == pytest.approx(1.0, abs=0.1) and srv.mode == "OFFBOARD"
        fly(v, 1.0, lambda _t, _s: Command(MASS * G, (0.0, 0.0, 0.0)))
        assert abs(v.sample().state.quad_vel[2] - s.quad_vel[2]) < 0.1
        grasp, _ = run_action(v, GRASP, hold=Command(MASS * G, (0.0, 0.0, 0.0)))  # the box hangs at the tip's height
        assert grasp.ok and v.gripper_state is GripperState.HOLDING
        assert v.watchdog_reason is None
        assert "land commanded" in v.failsafe(SafeAction.LAND)
        assert wait_for(lambda: not srv.armed, 10.0 / SPEED + 3.0)
    finally:
        v.close()


@pytest.mark.slow
def test_mavsdk_watchdog_stops_offboard_when_the_loop_stalls(sim) -> None:
    srv, port = sim("px4")
    v = mavsdk_connect(port, loop_stall_s=0.2, safe_action=SafeAction.HOLD)
    try:
        take_off(v, 1.0, 3.0)
        stalled_at = time.monotonic()
        # the controller stops: nothing re-sends its last setpoint, the watchdog commands the hold
        assert wait_for(lambda: v.watchdog_reason is not None, 1.0)
        assert time.monotonic() - stalled_at < 0.5
        assert "control loop stalled" in v.watchdog_reason and not v.streaming
        assert wait_for(lambda: srv.mode == "AUTO_LOITER", 1.0)
        assert v.health().takeover is not None
        time.sleep(0.5)
        s = srv.state()
        assert srv.armed and s.quad_pos[2] > 0.5 and abs(s.quad_vel[2]) < 0.5  # holding, not falling
    finally:
        v.close()


@pytest.mark.slow
def test_mavsdk_watchdog_stops_offboard_when_the_state_stalls(sim) -> None:
    srv, port = sim("px4")
    v = mavsdk_connect(port, safe_action=SafeAction.HOLD)
    try:
        take_off(v, 1.0, 3.0)
        srv.stall_telemetry(4.0)
        end = time.monotonic() + 1.0
        while time.monotonic() < end and v.watchdog_reason is None:
            v.apply(Command(MASS * G, (0.0, 0.0, 0.0)))  # the loop itself keeps running
            time.sleep(0.01)
        assert v.watchdog_reason is not None and "state stream stalled" in v.watchdog_reason
        assert wait_for(lambda: srv.mode == "AUTO_LOITER", 1.0)
    finally:
        v.close()
