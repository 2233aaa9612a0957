"""The bridge's own MAVLink connection to the firmware (pymavlink), beside the physics interface:

- it reads the firmware's state estimate (``LOCAL_POSITION_NED`` with the latest
  ``ATTITUDE_QUATERNION``, requested at 50 Hz on this link), the same estimate a mission flies
  on, so that the bridge can put it next to the truth;
- it sets the estimator's origin (``SET_GPS_GLOBAL_ORIGIN``) at the world's origin, so that the
  firmware's local frame is the mission's world (NED for ENU), until ``GPS_GLOBAL_ORIGIN``
  reports it, and then the home at the vehicle's position (``MAV_CMD_DO_SET_HOME``, current
  location) until ``HOME_POSITION`` reports one: without GNSS the firmware sets neither itself
  (ArduPilot refuses to arm in its position modes, "AHRS: waiting for home"), as the
  motion-capture companion of a lab vehicle does;
- it sends motion-capture poses (``VISION_POSITION_ESTIMATE``) where the firmware takes them on
  a MAVLink port (ArduPilot; PX4 takes them on its simulator link);
- it reads parameters (to report the firmware's own sensor-noise settings).

It identifies as an onboard computer (``MAV_TYPE_ONBOARD_CONTROLLER``, component 197, visual
odometry), never as a ground station: its heartbeats must not hide a lost ground station.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

from aeromanip.controller.vec3 import Vec3
from aeromanip.vehicles.bridge.sensors import PoseSample
from aeromanip.vehicles.mavlink.frames import GeoOrigin, Quaternion, enu_to_ned, euler_ned_frd
from pymavlink import mavutil
from pymavlink.dialects.v20 import all as mavlink

COMPONENT = mavlink.MAV_COMP_ID_VISUAL_INERTIAL_ODOMETRY
STREAMS = (mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED, mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION)
STATUS_STREAM = (mavlink.MAVLINK_MSG_ID_SYS_STATUS, 2.0)
"""SYS_STATUS at 2 Hz on this link: its pre-arm bit says when the firmware would arm."""
STREAM_RATE_HZ = 50.0
ORIGIN_EVERY_S = 0.1
"""The origin is sent this often [s, host time] until the firmware reports it with its estimator
running. ArduPilot (measured, motion capture) needs it both before its EKF initialises (else its
local height is off by the vehicle's height at boot: 0.44 m) and after (else it sets no home and
refuses to arm); at --speedup 3 the EKF initialises 1.3 s of host time after boot, so a
once-a-second origin could miss the first."""


@dataclass(frozen=True)
class Estimate:
    """The firmware's estimate at its time ``t`` [s since boot]: local NED position [m] and
    velocity [m/s], attitude (body FRD -> NED) and body rates [rad/s, FRD]."""

    t: float
    position_ned: Vec3
    velocity_ned: Vec3
    quaternion_ned_frd: Quaternion
    rates_frd: Vec3


class FirmwareLink:
    """``url``: a pymavlink URL of one of the firmware's MAVLink ports; ``target_system``: the
    firmware's system id; ``origin``: where the world's origin is (None: leave the estimator's
    origin alone); ``on_estimate``: hears every estimate, ``on_text`` every STATUSTEXT,
    ``on_ready`` each time the firmware's pre-arm checks start passing (all from the link's reader
    thread)."""

    def __init__(self, url: str, target_system: int, on_estimate: Callable[[Estimate], None] | None = None,
                 origin: GeoOrigin | None = None, on_text: Callable[[str], None] | None = None,
                 on_ready: Callable[[], None] | None = None) -> None:
        self.url = url
        self.target_system = target_system
        self.origin = origin
        self.on_estimate = on_estimate
        self.on_text = on_text
        self.conn: Any = mavutil.mavlink_connection(url, source_system=target_system, source_component=COMPONENT,
                                                    autoreconnect=True)
        # MAVLink 2 on this connection whatever mavutil chose from the environment (the vision
        # message's covariance is a MAVLink 2 extension)
        self.conn.mav = mavlink.MAVLink(self.conn, srcSystem=target_system, srcComponent=COMPONENT)
        self.conn.WIRE_PROTOCOL_VERSION = mavlink.WIRE_PROTOCOL_VERSION
        self._send_lock = threading.Lock()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="firmware-link", daemon=True)
        self._attitude: Any = None
        self._params: dict[str, float] = {}
        self._params_cond = threading.Condition()
        self.origin_confirmed = False
        self.home_confirmed = False
        self.estimates = 0
        self.ready_to_arm = False
        """The firmware reports its pre-arm checks passing (SYS_STATUS, MAV_SYS_STATUS_PREARM_CHECK)."""
        self.on_ready = on_ready
        self.vision_sent = 0
        self.texts: list[str] = []

    def start(self) -> None:
        self._thread.start()

    def close(self) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(2.0)
        try:
            self.conn.close()
        except (OSError, AttributeError):  # pymavlink's port is None after a lost TCP peer
            pass

    def _send(self, msg: Any) -> None:
        with self._send_lock:
            self.conn.mav.send(msg)

    # -- what the bridge sends ------------------------------------------------------------------
    def send_vision(self, pose: PoseSample, usec: int) -> None:
        """A motion-capture pose (world frame) as VISION_POSITION_ESTIMATE in NED, stamped
        ``usec`` [us, the firmware's clock at the sample], covariance unknown (the firmware's
        noise parameters apply)."""
        n, e, d = enu_to_ned(pose.position)
        roll, pitch, yaw = euler_ned_frd(pose.attitude)
        cov = [math.nan] + [0.0] * 20
        self._send(self.conn.mav.vision_position_estimate_encode(usec, n, e, d, roll, pitch, yaw, cov, 0))
        self.vision_sent += 1

    def _send_origin(self) -> None:
        o = self.origin
        if o is None:
            return
        self._send(self.conn.mav.set_gps_global_origin_encode(
            self.target_system, round(o.latitude_deg * 1e7), round(o.longitude_deg * 1e7), round(o.altitude_m * 1000),
            int(time.time() * 1e6)))

    def _request(self, msg_id: int) -> None:
        """MAV_CMD_REQUEST_MESSAGE: one ``msg_id`` now."""
        self._send(self.conn.mav.command_long_encode(self.target_system, 1, mavlink.MAV_CMD_REQUEST_MESSAGE, 0,
                                                     msg_id, 0, 0, 0, 0, 0, 0))

    def _request_streams(self) -> None:
        for msg_id, rate_hz in (*((m, STREAM_RATE_HZ) for m in STREAMS), STATUS_STREAM):
            self._send(self.conn.mav.command_long_encode(self.target_system, 1, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL,
                                                         0, msg_id, 1e6 / rate_hz, 0, 0, 0, 0, 0))

    def read_params(self, names: Sequence[str], timeout_s: float = 5.0) -> dict[str, float]:
        """The values of ``names`` the firmware reports (missing ones are left out)."""
        for name in names:
            self._send(self.conn.mav.param_request_read_encode(self.target_system, 1, name.encode(), -1))
        end = time.monotonic() + timeout_s
        with self._params_cond:
            while not all(n in self._params for n in names) and time.monotonic() < end:
                self._params_cond.wait(0.1)
            return {n: self._params[n] for n in names if n in self._params}

    # -- the reader thread ----------------------------------------------------------------------
    def _run(self) -> None:
        next_beat = next_request = next_origin = 0.0
        while not self._stop.is_set():
            now = time.monotonic()
            try:
                if self.origin is not None and not self.origin_confirmed and now >= next_origin:
                    next_origin = now + ORIGIN_EVERY_S
                    self._send_origin()
                    self._request(mavlink.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN)
                if now >= next_beat:
                    next_beat = now + 1.0
                    self._send(self.conn.mav.heartbeat_encode(mavlink.MAV_TYPE_ONBOARD_CONTROLLER,
                                                              mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0))
                    if self.origin_confirmed and not self.home_confirmed:  # (confirmed: with estimates)
                        self._send(self.conn.mav.command_long_encode(
                            self.target_system, 1, mavlink.MAV_CMD_DO_SET_HOME, 0, 1, 0, 0, 0, 0, 0, 0))
                        self._request(mavlink.MAVLINK_MSG_ID_HOME_POSITION)
                if now >= next_request:
                    next_request = now + (2.0 if self.estimates < 50 else 30.0)
                    self._request_streams()
                msg = self.conn.recv_match(blocking=True, timeout=0.1)
            except (OSError, ConnectionError):
                time.sleep(0.2)
                continue
            if msg is not None:
                self._handle(msg)

    def _handle(self, msg: Any) -> None:
        kind = msg.get_type()
        if kind == "ATTITUDE_QUATERNION":
            self._attitude = msg
        elif kind == "LOCAL_POSITION_NED":
            att = self._attitude
            if att is None:
                return
            self.estimates += 1
            if self.on_estimate is not None:
                self.on_estimate(Estimate(msg.time_boot_ms * 1e-3, (msg.x, msg.y, msg.z), (msg.vx, msg.vy, msg.vz),
                                          (att.q1, att.q2, att.q3, att.q4),
                                          (att.rollspeed, att.pitchspeed, att.yawspeed)))
        elif kind == "GPS_GLOBAL_ORIGIN":
            o = self.origin
            if o is not None and abs(msg.latitude * 1e-7 - o.latitude_deg) < 1e-6 \
                    and abs(msg.longitude * 1e-7 - o.longitude_deg) < 1e-6 and self.estimates > 0:
                self.origin_confirmed = True
        elif kind == "HOME_POSITION":
            self.home_confirmed = True
        elif kind == "SYS_STATUS" and msg.get_srcComponent() == 1:
            bit = mavlink.MAV_SYS_STATUS_PREARM_CHECK
            ready = bool(msg.onboard_control_sensors_present & bit) and bool(msg.onboard_control_sensors_health & bit)
            if ready and not self.ready_to_arm and self.on_ready is not None:
                self.on_ready()
            self.ready_to_arm = ready
        elif kind == "PARAM_VALUE":
            with self._params_cond:
                self._params[str(msg.param_id)] = float(msg.param_value)
                self._params_cond.notify_all()
        elif kind == "STATUSTEXT":
            self.texts.append(str(msg.text))
            if self.on_text is not None:
                self.on_text(str(msg.text))
