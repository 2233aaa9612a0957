"""A small pymavlink pilot for the autopilot-in-the-loop tests: it flies the real firmware with the
firmware's own position modes (ArduPilot GUIDED, PX4 OFFBOARD position setpoints), so that a test
of the bridge's physics does not depend on our controller or our MAVLink backends."""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from typing import Any

from pymavlink import mavutil
from pymavlink.dialects.v20 import all as mavlink

ARDUPILOT_GUIDED = 4
PX4_OFFBOARD = (1, 6)  # base mode: custom mode enabled; PX4 main mode 6: OFFBOARD


class Pilot:
    """A ground-station link to one firmware (``url``), system ``target``."""

    def __init__(self, url: str, target: int, autopilot: str) -> None:
        self.autopilot = autopilot
        self.target = target
        self.conn: Any = mavutil.mavlink_connection(url, source_system=255, source_component=190)
        self.conn.mav = mavlink.MAVLink(self.conn, srcSystem=255, srcComponent=190)
        self.conn.WIRE_PROTOCOL_VERSION = mavlink.WIRE_PROTOCOL_VERSION
        self.last: dict[str, Any] = {}
        self.acks: dict[int, int] = {}
        self.texts: list[str] = []
        self._beat = 0.0

    def close(self) -> None:
        self.conn.close()

    def pump(self, seconds: float = 0.0) -> None:
        """Read what arrives for ``seconds`` (host time), keeping the latest of each message; one
        heartbeat a second."""
        end = time.monotonic() + seconds
        while True:
            now = time.monotonic()
            if now >= self._beat:
                self._beat = now + 1.0
                self.conn.mav.heartbeat_send(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
            msg = self.conn.recv_match(blocking=True, timeout=min(0.05, max(0.0, end - now)) or 0.001)
            if msg is not None:
                kind = msg.get_type()
                if kind == "HEARTBEAT" and (msg.get_srcSystem() != self.target or msg.get_srcComponent() != 1):
                    continue  # the autopilot's own heartbeat only (PX4's other components send theirs)
                self.last[kind] = msg
                if kind == "COMMAND_ACK":
                    self.acks[int(msg.command)] = int(msg.result)
                elif kind == "STATUSTEXT":
                    self.texts.append(str(msg.text))
            if time.monotonic() >= end:
                return

    def wait(self, what: Callable[[], bool], timeout_s: float, step: Callable[[], None] | None = None) -> bool:
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            if step is not None:
                step()
            self.pump(0.05)
            if what():
                return True
        return False

    def command(self, command: int, *params: float, timeout_s: float = 3.0) -> int | None:
        """COMMAND_LONG; the final ACK's result (IN_PROGRESS skipped), None without one."""
        p = list(params) + [0.0] * (7 - len(params))
        self.acks.pop(command, None)
        self.conn.mav.command_long_send(self.target, 1, command, 0, *p)
        ok = self.wait(lambda: self.acks.get(command, mavlink.MAV_RESULT_IN_PROGRESS) != mavlink.MAV_RESULT_IN_PROGRESS,
                       timeout_s)
        return self.acks.get(command) if ok else None

    def stream(self, msg_id: int, rate_hz: float) -> None:
        self.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, 1e6 / rate_hz)

    @property
    def armed(self) -> bool:
        hb = self.last.get("HEARTBEAT")
        return hb is not None and bool(hb.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)

    def local_ned(self) -> tuple[float, float, float] | None:
        m = self.last.get("LOCAL_POSITION_NED")
        return None if m is None else (m.x, m.y, m.z)

    # -- flying -------------------------------------------------------------------------------------
    def position_target(self, ned: tuple[float, float, float], yaw_ned: float) -> None:
        """A local NED position setpoint (position and yaw only)."""
        mask = 0b0000_1001_1111_1000  # ignore velocity, acceleration, yaw rate
        self.conn.mav.set_position_target_local_ned_send(0, self.target, 1, mavlink.MAV_FRAME_LOCAL_NED, mask,
                                                         *ned, 0, 0, 0, 0, 0, 0, yaw_ned, 0)

    def arm(self, timeout_s: float, keep_alive: Callable[[], None] | None = None) -> bool:
        """Arm (retried until the pre-arm checks pass, or ``timeout_s``)."""
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            if keep_alive is not None:
                keep_alive()
            if self.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1) == mavlink.MAV_RESULT_ACCEPTED:
                return self.wait(lambda: self.armed, 5.0, keep_alive)
            self.pump(1.0)
        return False

    def take_off(self, ned: tuple[float, float, float], yaw_ned: float, timeout_s: float = 90.0) -> bool:
        """Arm and climb to ``ned`` (local NED): ArduPilot GUIDED with NAV_TAKEOFF then the position
        setpoint; PX4 OFFBOARD with position setpoints streamed at 20 Hz; returns once the estimate
        is within 10 cm of the height (PX4: False if it never gets there)."""
        if self.autopilot == "ardupilot":
            self.command(mavlink.MAV_CMD_DO_SET_MODE, 1, ARDUPILOT_GUIDED)
            if not self.arm(timeout_s):
                return False
            here = self.local_ned() or (0.0, 0.0, 0.0)
            if self.command(mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, 0, 0, here[2] - ned[2]) != 0:
                return False
            self.wait(lambda: (p := self.local_ned()) is not None and abs(p[2] - ned[2]) < 0.1, 20.0)
            self.position_target(ned, yaw_ned)
            return True

        def keep() -> None:
            self.position_target(ned, yaw_ned)

        self.wait(lambda: False, 1.0, keep)
        self.command(mavlink.MAV_CMD_DO_SET_MODE, *PX4_OFFBOARD)
        if not self.arm(timeout_s, keep):
            return False
        return self.wait(lambda: (p := self.local_ned()) is not None and abs(p[2] - ned[2]) < 0.1, 30.0, keep)

    def hold(self, ned: tuple[float, float, float], yaw_ned: float, seconds: float,
             each: Callable[[], None] | None = None) -> None:
        """Keep the position setpoint for ``seconds`` (host time), calling ``each`` every 50 ms."""

        def keep() -> None:
            self.position_target(ned, yaw_ned)
            if each is not None:
                each()

        self.wait(lambda: False, seconds, keep)

    def gripper(self, grab: bool) -> int | None:
        return self.command(mavlink.MAV_CMD_DO_GRIPPER, 1, 1 if grab else 0, timeout_s=3.0)

    def land(self, timeout_s: float = 60.0) -> bool:
        """NAV_LAND, then wait for the disarm."""
        self.command(mavlink.MAV_CMD_NAV_LAND, 0, 0, 0, math.nan, math.nan, math.nan, math.nan)
        return self.wait(lambda: not self.armed, timeout_s)
