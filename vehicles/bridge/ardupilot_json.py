"""ArduPilot's JSON physics interface (``arducopter --model JSON:127.0.0.1``; ArduPilot's
``libraries/SITL/SIM_JSON.cpp`` and ``examples/JSON/readme.md``), served in lockstep.

Firmware -> physics: one UDP datagram per frame to port ``9002 + 10 i``, little-endian
``uint16 magic (18458), uint16 frame_rate [Hz], uint32 frame_count, uint16 pwm[16] [us]`` (magic
29569 and ``pwm[32]`` with ``SERVO_32_ENABLE``). Physics -> firmware: a reply to the sender, one
JSON object per frame between newlines: ``timestamp`` [s, the physics clock], ``imu.gyro`` [rad/s,
body FRD], ``imu.accel_body`` [m/s^2, the specific force, body FRD: (0, 0, -g) at rest],
``position`` [m, NED from the ``--home`` location], ``velocity`` [m/s, NED] and ``quaternion``
[w, x, y, z] (body FRD -> NED). The parser wants no space after a key's colon (compact separators).

Lockstep: the firmware sends a frame, then waits for its reply and advances its clock by the
reply's timestamp step (adapting its frame rate to it); a frame sent again with the same count
(no reply within about a second) is answered again without stepping. So the physics steps by
exactly one physics step per frame and the firmware runs at its own ``--speedup`` whatever the
host load: a slow reply costs wall time, never simulated time.

The firmware adds each step to its microsecond clock truncated (``time_now_us += deltat *
1e6``), so a step of exactly 1 ms parsed from text often adds 999 us and its clock falls behind
by about 1 us per frame (8 ms in 48 s, measured). The timestamps sent therefore grow by the
physics step plus :data:`TIMESTAMP_MARGIN` per frame: the firmware's clock then advances by
exactly the physics step (a whole number of microseconds), frame after frame.
"""

from __future__ import annotations

import json
import socket
import struct
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass

from aeromanip.vehicles.bridge.physics import BridgePhysics, Truth
from aeromanip.vehicles.bridge.sensors import MocapSynth, PoseSample
from aeromanip.vehicles.bridge.truth import StepTimer
from aeromanip.vehicles.mavlink.frames import enu_to_ned, quaternion_ned_frd_from_attitude

MAGIC_16 = 18458
MAGIC_32 = 29569
_HEADER = struct.Struct("<HHI")
TIMESTAMP_MARGIN = 1e-9
"""Added to every timestamp step [s]: far above the rounding of a double timestamp (below 1e-11 s
for a day's flight), far below the firmware's microsecond."""


@dataclass(frozen=True)
class ServoFrame:
    """One frame from the firmware: its frame rate [Hz] and count, and the servo outputs [us]."""

    frame_rate: int
    frame_count: int
    pwm: tuple[int, ...]


def parse_servo_frame(data: bytes) -> ServoFrame | None:
    """The frame in one datagram, None when it is not one (wrong magic or length)."""
    if len(data) < _HEADER.size:
        return None
    magic, rate, count = _HEADER.unpack_from(data)
    channels = {MAGIC_16: 16, MAGIC_32: 32}.get(magic)
    if channels is None or len(data) < _HEADER.size + 2 * channels:
        return None
    return ServoFrame(rate, count, struct.unpack_from(f"<{channels}H", data, _HEADER.size))


def servo_frame_bytes(frame: ServoFrame) -> bytes:
    """The datagram of ``frame`` (what the firmware sends; for tests and tools)."""
    magic = MAGIC_16 if len(frame.pwm) == 16 else MAGIC_32
    return _HEADER.pack(magic, frame.frame_rate, frame.frame_count) + struct.pack(f"<{len(frame.pwm)}H", *frame.pwm)


def sensor_json(timestamp: float, truth: Truth) -> bytes:
    """The reply for the truth at ``timestamp`` [s]: compact JSON between newlines."""
    s = truth.state
    msg = {
        "timestamp": timestamp,
        "imu": {"gyro": list(truth.gyro_frd), "accel_body": list(truth.specific_force_frd)},
        "position": list(enu_to_ned(s.quad_pos)),
        "velocity": list(enu_to_ned(s.quad_vel)),
        "quaternion": list(quaternion_ned_frd_from_attitude(s.attitude)),
    }
    return ("\n" + json.dumps(msg, separators=(",", ":")) + "\n").encode("ascii")


@dataclass(frozen=True)
class PwmMap:
    """ArduPilot's outputs: motors on the first four channels (SERVO1..4_FUNCTION 33..36,
    ``MOT_PWM_MIN``/``MAX`` [us]) and the gripper's channel index (``SERVOn_FUNCTION`` 28)."""

    pwm_min: int = 1000
    pwm_max: int = 2000
    gripper_channel: int = 8

    def motor_outputs(self, pwm: Sequence[int]) -> list[float]:
        span = float(self.pwm_max - self.pwm_min)
        return [(pwm[i] - self.pwm_min) / span for i in range(4)]


@dataclass
class LockstepStats:
    """Frames answered, frames the firmware sent again (same count), frames skipped (a count
    jumped), and the datagrams that were not frames."""

    frames: int = 0
    repeats: int = 0
    skipped: int = 0
    foreign: int = 0


class ArduPilotJsonServer:
    """Answers the firmware's frames with the physics: each new frame holds its motor outputs
    over one physics step, sets the gripper, then replies with the truth. ``after_step(truth)``
    runs after every step (logging). With ``mocap``, the motion capture's poses go to
    ``send_pose(pose, usec)`` (a MAVLink port of the firmware: the JSON interface has no field
    for them), stamped with the firmware's clock at the sample [us]."""

    def __init__(self, physics: BridgePhysics, port: int, pwm: PwmMap | None = None,
                 after_step: Callable[[Truth], None] | None = None, host: str = "127.0.0.1",
                 mocap: MocapSynth | None = None, send_pose: Callable[[PoseSample, int], None] | None = None) -> None:
        step_us = physics.sim.physics_step * 1e6
        if abs(step_us - round(step_us)) > 1e-6:
            raise ValueError("physics_step: ArduPilot's clock counts whole microseconds, got "
                             f"{physics.sim.physics_step} s")
        self.physics = physics
        self.pwm = pwm or PwmMap()
        self.after_step = after_step
        self.mocap = mocap
        self.send_pose = send_pose
        self.port = port
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind((host, port))
        self.sock.settimeout(0.2)
        self.stats = LockstepStats()
        self.timer = StepTimer(physics.sim.physics_step)
        self.last_frame: ServoFrame | None = None
        self._reply = b""
        self._stop = False

    def stop(self) -> None:
        self._stop = True

    def close(self) -> None:
        self.sock.close()

    def handle(self, data: bytes, addr: tuple[str, int]) -> None:
        """One datagram from the firmware."""
        frame = parse_servo_frame(data)
        if frame is None:
            self.stats.foreign += 1
            return
        last = self.last_frame
        if last is not None and frame.frame_count == last.frame_count and self._reply:
            self.stats.repeats += 1
            self.sock.sendto(self._reply, addr)
            return
        if last is not None and frame.frame_count > last.frame_count + 1:
            self.stats.skipped += frame.frame_count - last.frame_count - 1
        self.last_frame = frame
        ph = self.physics
        ph.set_gripper_output(float(frame.pwm[self.pwm.gripper_channel]))
        ph.step(self.pwm.motor_outputs(frame.pwm), ph.sim.physics_step)
        truth = ph.truth()
        if self.mocap is not None:
            self.mocap.record(truth.t, truth.state.quad_pos, truth.state.attitude)
            pose = self.mocap.due(truth.t)
            if pose is not None and self.send_pose is not None:
                self.send_pose(pose, round(pose.t * 1e6))
        if self.after_step is not None:
            self.after_step(truth)
        self._reply = sensor_json(truth.t + TIMESTAMP_MARGIN * self.stats.frames, truth)
        self.sock.sendto(self._reply, addr)
        self.stats.frames += 1
        self.timer.tick(time.monotonic())

    def serve(self, until: Callable[[], bool] | None = None) -> None:
        """Answer frames until :meth:`stop` (or ``until()`` is true)."""
        while not self._stop and not (until is not None and until()):
            try:
                data, addr = self.sock.recvfrom(512)
            except TimeoutError:
                continue
            except OSError:
                if self._stop:
                    return
                raise
            self.handle(data, addr)
