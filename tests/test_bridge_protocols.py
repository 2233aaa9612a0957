"""The bridge's side of the firmware interfaces, against stand-ins that do what the firmware's
source does: ArduPilot's JSON frames and its truncating clock, PX4's HIL lockstep; the firmware
parameters against the physics; the command line's refusals."""

from __future__ import annotations

import dataclasses
import json
import math
import socket
import threading
from pathlib import Path

import numpy as np
import pytest
from aeromanip.mission.app.cli import main
from aeromanip.mission.mission_file import example_path, load_mission
from aeromanip.mission.sim_setup import mission_simulator
from aeromanip.vehicles.bridge.ardupilot_json import (
    TIMESTAMP_MARGIN,
    ArduPilotJsonServer,
    ServoFrame,
    parse_servo_frame,
    sensor_json,
    servo_frame_bytes,
)
from aeromanip.vehicles.bridge.firmware_params import PhysicsFacts, ardupilot_params, px4_params, values
from aeromanip.vehicles.bridge.physics import BridgePhysics, GripperOutput
from aeromanip.vehicles.bridge.px4_hil import CATCH_UP_LIMIT_S, Px4HilServer, pacing
from aeromanip.vehicles.bridge.sensors import IMU_PERFECT, MOCAP_LAB, ZURICH_FIELD, MocapSynth
from aeromanip.vehicles.bridge.thrust_curve import ThrustCurve, hover_fraction
from aeromanip.vehicles.dynamics import load_preset
from aeromanip.vehicles.mavlink.frames import GeoOrigin
from aeromanip.vehicles.motors import rotor_layout, torque_arms
from pymavlink.dialects.v20 import all as mavlink

IRIS = load_preset("iris")


def physics(curve: ThrustCurve, gripper: GripperOutput) -> BridgePhysics:
    mission = dataclasses.replace(load_mission(example_path("pick-and-place")), dynamics=IRIS)
    return BridgePhysics(mission_simulator(mission, turbulence=False), curve, gripper)


def test_servo_frames_round_trip_and_foreign_datagrams_are_refused() -> None:
    for n in (16, 32):
        frame = ServoFrame(1000, 123456, tuple(range(1000, 1000 + n)))
        assert parse_servo_frame(servo_frame_bytes(frame)) == frame
    assert parse_servo_frame(b"\x00" * 40) is None
    assert parse_servo_frame(servo_frame_bytes(ServoFrame(1000, 1, (1500,) * 16))[:30]) is None


def test_sensor_json_is_compact_ned_frd_and_heads_east_at_yaw_90() -> None:
    ph = physics(ThrustCurve(0.65, 0.15, 0.95), GripperOutput(1700.0, 1300.0))
    text = sensor_json(1.25, ph.truth())
    assert text.startswith(b"\n") and text.endswith(b"\n") and b": " not in text and b", " not in text
    msg = json.loads(text)
    assert msg["timestamp"] == 1.25
    assert msg["imu"] == {"gyro": [0.0, 0.0, 0.0], "accel_body": [0.0, 0.0, -9.81]}
    assert msg["position"] == pytest.approx([0.0, 0.0, -0.45])  # the stand, 0.45 m up: NED z -0.45
    w, x, y, z = msg["quaternion"]  # home heading 0 = east = NED yaw +90 deg
    assert (w, x, y, z) == pytest.approx((math.cos(math.pi / 4), 0.0, 0.0, math.sin(math.pi / 4)))


def ardupilot_clock(timestamps: list[float]) -> list[int]:
    """ArduPilot's SIM_JSON clock: ``time_now_us += deltat * 1e6`` into an integer (truncated)."""
    now, last, out = 0, 0.0, []
    for ts in timestamps:
        now += int((ts - last) * 1e6)
        last = ts
        out.append(now)
    return out


def test_json_lockstep_keeps_ardupilot_clock_on_the_physics_clock() -> None:
    """Frames sent over UDP to the server as the firmware does; the replies' timestamps, summed as
    ArduPilot sums them, give exactly the physics' time (the bare physics times would not)."""
    ph = physics(ThrustCurve(0.65, 0.15, 0.95), GripperOutput(1700.0, 1300.0))
    firmware = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    firmware.bind(("127.0.0.1", 0))
    firmware.settimeout(5.0)
    server = ArduPilotJsonServer(ph, 0)
    server.sock.close()
    server.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    server.sock.bind(("127.0.0.1", 0))
    server.sock.settimeout(0.2)
    port = server.sock.getsockname()[1]
    thread = threading.Thread(target=server.serve, daemon=True)
    thread.start()
    stamps = []
    try:
        n = 20000
        for k in range(n):
            firmware.sendto(servo_frame_bytes(ServoFrame(1000, k, (1000,) * 16)), ("127.0.0.1", port))
            stamps.append(json.loads(firmware.recv(4096))["timestamp"])
        firmware.sendto(servo_frame_bytes(ServoFrame(1000, n - 1, (1000,) * 16)), ("127.0.0.1", port))  # again
        assert json.loads(firmware.recv(4096))["timestamp"] == stamps[-1]
    finally:
        server.stop()
        thread.join(2.0)
        server.close()
        firmware.close()
    assert server.stats.frames == n and server.stats.repeats == 1 and ph.time == pytest.approx(n * 0.001)
    assert ardupilot_clock(stamps) == [1000 * (k + 1) for k in range(n)]
    bare = ardupilot_clock([(k + 1) * 0.001 for k in range(n)])
    assert bare[-1] < 1000 * n - 1000  # without the margin it falls more than a frame behind
    assert stamps[-1] - n * 0.001 == pytest.approx(TIMESTAMP_MARGIN * (n - 1), rel=1e-3)


class FakePx4(threading.Thread):
    """PX4's side of simulator_mavlink: every HIL_SENSOR id 0 moves its clock and is answered with
    HIL_ACTUATOR_CONTROLS stamped with that time (motors at ``output``, armed)."""

    def __init__(self, sock: socket.socket, output: float) -> None:
        super().__init__(daemon=True)
        self.sock = sock
        self.output = output
        self.mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
        self.sensors: list[tuple[int, int, int]] = []  # (time_usec, id, fields)
        self.vision = 0

    def run(self) -> None:
        parser = mavlink.MAVLink(None)
        while True:
            try:
                data = self.sock.recv(65536)
            except OSError:
                return
            if not data:
                return
            for msg in parser.parse_buffer(data) or []:
                if msg.get_type() == "HIL_SENSOR":
                    self.sensors.append((msg.time_usec, msg.id, msg.fields_updated))
                    if msg.id == 0:
                        answer = mavlink.MAVLink_hil_actuator_controls_message(
                            msg.time_usec, [self.output] * 4 + [0.0] * 12, 129, 1)
                        self.sock.sendall(answer.pack(self.mav))
                elif msg.get_type() == "VISION_POSITION_ESTIMATE":
                    self.vision += 1


def test_hil_lockstep_steps_once_per_answer_with_imu_0_last() -> None:
    curve = ThrustCurve(0.65)
    ph = physics(curve, GripperOutput(0.5, -0.5))
    vehicle = ph.sim.plant.vehicle
    hover = curve.output_for(hover_fraction(vehicle.total_mass * vehicle.gravity, 4, ph.thrust_max))
    ours, theirs = socket.socketpair()
    px4 = FakePx4(theirs, hover)
    px4.start()
    steps = 250
    server = Px4HilServer(ph, ours, imu_noise=IMU_PERFECT, origin=GeoOrigin(47.4, 8.5, 488.0), field=ZURICH_FIELD,
                          gnss=None, mocap=MocapSynth(MOCAP_LAB, np.random.default_rng(0)), speed=1e6)
    server.serve(lambda: server.stats.steps >= steps)
    ours.close()
    px4.join(2.0)
    assert server.stats.timeouts == 0 and server.stats.stale_answers == 0
    # the first step does not wait (PX4 answers only once it has booted); every later one waited for
    # the answer stamped with its own time
    first = server.stats.first_answer_step
    assert first is not None and len(server.stats.answer_wait_s) == steps - first
    assert server.stats.answers == steps
    ids = [i for _, i, _ in px4.sensors]
    assert ids == [2, 1, 0] * steps
    times = sorted({t for t, _, _ in px4.sensors})
    assert times == [4000 * k for k in range(steps)]
    assert ph.time == pytest.approx(steps * 0.004)
    slow = [f for t, i, f in px4.sensors if i == 0 and t % 20000 == 0]
    assert all(f & 0x1A00 == 0x1A00 and f & 0x1C0 == 0x1C0 for f in slow)  # baro and mag every 20 ms
    assert 48 <= px4.vision <= 50  # 50 Hz over the 1 s, after its 10 ms delay
    assert not ph.truth().resting  # the hover output lifted it (the mission's b adds 0.1 N)


def facts(layout: str = "x") -> PhysicsFacts:
    motors = dataclasses.replace(IRIS.motors, layout=layout) if IRIS.motors is not None else None
    assert motors is not None
    return PhysicsFacts(motors, ThrustCurve(0.65, 0.15, 0.95), 0.52, 0.001, 0.45)


def test_the_lockstep_paces_to_the_wall_clock_and_never_sprints_to_make_up_a_stall() -> None:
    """A 4 ms lockstep at 1x on a simulated wall clock, each step costing 1 ms of host time and one
    step stalling 0.5 s: before the stall it runs on schedule; after it, no window of host time
    sees more simulated time than the window plus CATCH_UP_LIMIT_S (it used to make up the 0.5 s
    at full speed); a small lag (20 ms) is still made up."""
    step, cost = 0.004, 0.001
    for stall, lag_made_up in ((0.5, False), (0.02, True)):
        wall0 = now = 0.0
        trace = []  # (host time, simulated time) after each step
        for k in range(1, 1001):
            now += cost + (stall if k == 500 else 0.0)
            pause, wall0 = pacing(wall0, k * step, 1.0, now)
            now += pause
            trace.append((now, k * step))
        before = trace[:499]
        assert all(abs(h - v) < 1e-9 for h, v in before)  # on schedule
        after = trace[499:]
        sprint = max(v2 - v1 - (h2 - h1) for (h1, v1) in after[:50] for (h2, v2) in after if h2 > h1)
        assert sprint <= CATCH_UP_LIMIT_S + cost + 1e-9
        behind = trace[-1][0] - trace[-1][1]
        assert (behind < 1e-9) == lag_made_up  # 20 ms is made up; 0.5 s is given up, not sprinted


def test_px4_rotor_geometry_makes_the_physics_torques() -> None:
    """PX4's effectiveness from CA_ROTORn_PX/PY/KM (thrust along -z FRD at (PX, PY)): roll -PY,
    pitch PX, yaw KM per newton, equals the physics' rotor torques turned into FRD."""
    p = values(px4_params(facts(), "mocap", MOCAP_LAB))
    m = facts().motors
    for i, (ax, ay, az) in enumerate(torque_arms(rotor_layout(m), m.yaw_moment_coeff)):
        frd = (ax, -ay, -az)
        assert (-p[f"CA_ROTOR{i}_PY"], p[f"CA_ROTOR{i}_PX"], p[f"CA_ROTOR{i}_KM"]) == pytest.approx(frd, abs=1e-5)
    assert p["THR_MDL_FAC"] == 0.65 and p["MPC_THR_HOVER"] == 0.52 and p["PWM_MAIN_FUNC5"] == 430
    assert p["EKF2_EV_DELAY"] == pytest.approx(1000 * MOCAP_LAB.delay)
    with pytest.raises(ValueError, match="quad X"):
        px4_params(facts("+"), "mocap", MOCAP_LAB)


def test_ardupilot_parameters_follow_the_physics_and_the_source() -> None:
    mocap = values(ardupilot_params(facts(), "mocap", MOCAP_LAB))
    assert (mocap["FRAME_TYPE"], mocap["MOT_THST_EXPO"], mocap["MOT_SPIN_MIN"], mocap["MOT_SPIN_MAX"]) == \
        (1, 0.65, 0.15, 0.95)
    assert mocap["MOT_THST_HOVER"] == 0.52 and mocap["SIM_RATE_HZ"] == 1000 and mocap["SERVO9_FUNCTION"] == 28
    assert mocap["EK3_SRC1_POSXY"] == 6 and mocap["GPS1_TYPE"] == 0 and mocap["VISO_DELAY_MS"] == 10
    gnss = values(ardupilot_params(facts("+"), "gnss", MOCAP_LAB))
    assert gnss["FRAME_TYPE"] == 0 and gnss["BARO_ALT_OFFSET"] == 0.45 and "VISO_TYPE" not in gnss


def bridge_error(argv: list[str], capsys: pytest.CaptureFixture[str]) -> str:
    assert main(["sitl-bridge", *argv]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err
    return err


def test_refusals_are_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert "joint must be locked" in bridge_error(["--example", "two-objects", "--autopilot", "px4"], capsys)
    assert "rigid-body preset" in bridge_error(["--example", "pick-and-place", "--autopilot", "px4", "--dynamics",
                                                "ideal"], capsys)
    assert "no such file" in bridge_error(["--example", "pick-and-place", "--autopilot", "px4", "--launch",
                                           str(tmp_path / "nothing")], capsys)
    text = example_path("pick-and-place").read_text().replace("home: [0.0, 0.0, 0.45]", "home: [0.5, 0.0, 0.45]")
    off = tmp_path / "off.yaml"
    off.write_text(text)
    assert "use --position-source mocap" in bridge_error([str(off), "--autopilot", "ardupilot", "--position-source",
                                                           "gnss"], capsys)
