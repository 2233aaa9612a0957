"""The MAVSDK backend: the same vehicle through the ``mavsdk`` 4.x package (the ctypes binding over
libcmavsdk, no server process), used as a MAVLink transport.

Every message we need comes in through MAVSDK's MavlinkDirect subscriptions (HEARTBEAT,
LOCAL_POSITION_NED, ATTITUDE_QUATERNION, SYS_STATUS, EXTENDED_SYS_STATE, STATUSTEXT,
COMMAND_ACK, and NAMED_VALUE_INT / DEBUG_VECT where a vehicle sends them) and every command,
setpoint and mode change goes out as our own message through MavlinkDirect
(``vehicles/mavlink/backend.py``): no call into MAVSDK's offboard, action or gripper plugins.
Those paths are what failed on the real firmware: ``Offboard.start()`` selects ArduPilot's GUIDED
(not GUIDED_NOGPS) and ``Offboard.stop()`` its BRAKE; MAVSDK 4.1's gripper plugin throws
``std::future_error`` or segfaults the process when PX4 answers DO_GRIPPER with IN_PROGRESS and
then ACCEPTED. The clock, the mode, the ground phase, the stall watchdog and the command protocol
are the shared base's, exactly as over pymavlink. Parameters go through MAVSDK's param plugin,
read with the type the vehicle reports (an integer read answered WRONG_TYPE is read as a float,
and the other way round). MAVLink signing is not available here: a signing key is refused with a
one-line reason (use the pymavlink backend).
"""

from __future__ import annotations

import json
import math
import threading
import time
from collections import deque
from collections.abc import Callable, Iterable
from dataclasses import replace
from typing import Any

import mavsdk
from aeromanip.vehicles.mavlink.backend import AttitudeTarget, MavlinkBackend, MavlinkConfig, VehicleError
from aeromanip.vehicles.mavlink.commands import CommandRequest
from aeromanip.vehicles.mavlink.link import LinkError, parse_url
from mavsdk.plugins.mavlink_direct.mavlink_direct import MavlinkDirect, MavlinkMessage
from mavsdk.plugins.param.param import Param

PARAM_CALL_S = 3.0
"""Longest time one parameter read or write through the param plugin may take."""
SIGNING_REFUSED = "--signing-key: the MAVSDK backend cannot sign MAVLink 2 messages; use --backend mavlink"


def mavsdk_url(url: str) -> str:
    """The MAVSDK spelling of a connection URL (udpin://, udpout://, tcpout://, serial://)."""
    ep = parse_url(url)
    if ep.baud:
        return f"serial://{ep.device}:{ep.baud}"
    scheme, rest = ep.device.split(":", 1)
    scheme = {"tcp": "tcpout"}.get(scheme, scheme)
    return f"{scheme}://{rest}"


def _drop_chatter(level: Any, _message: str, _file: str | None, _line: int) -> bool:
    """MAVSDK log filter: drop debug/info lines (True suppresses), keep warnings and errors."""
    return int(level) < 2


def _fields(msg: MavlinkMessage) -> dict[str, Any]:
    return dict(json.loads(msg.fields_json))


class MavsdkVehicle(MavlinkBackend):
    """A MAVLink vehicle driven through MAVSDK. Create with :meth:`connect`."""

    def __init__(self, config: MavlinkConfig) -> None:
        super().__init__(config, "px4")
        self.sent_setpoints: deque[tuple[float, float]] = deque(maxlen=50000)
        """(normalised thrust, host monotonic time) of every setpoint sent."""
        self._mavsdk: mavsdk.Mavsdk | None = None
        self._system: Any = None
        self._t0 = time.monotonic()
        self._send_lock = threading.Lock()

    # -- connection ----------------------------------------------------------------------------
    @classmethod
    def connect(cls, config: MavlinkConfig, loop_stall_s: float | None = None) -> MavsdkVehicle:
        """Connect, wait for the autopilot, request the streams, read the hover calibration;
        ``loop_stall_s`` (host s) is the watchdog's stall limit (``MavlinkConfig.stall_s``).
        Raises :class:`LinkError` / :class:`VehicleError` with one line."""
        if config.signing_key is not None:
            raise VehicleError(SIGNING_REFUSED)
        if loop_stall_s is not None:
            config = replace(config, stall_s=loop_stall_s)
        vehicle = cls(config)
        vehicle._start_or_close()
        return vehicle

    def _start(self) -> None:
        cfg = self.config
        mavsdk.log_subscribe(_drop_chatter)  # MAVSDK's one process-wide log sink: set again, same filter
        conf = mavsdk.Configuration.create_manual(cfg.system_id, cfg.component_id, True)
        self._mavsdk = mavsdk.Mavsdk(conf)
        result = self._mavsdk.add_any_connection(mavsdk_url(cfg.url))
        if int(result) != 0:
            raise LinkError(f"connection {cfg.url!r}: MAVSDK says {mavsdk.ConnectionResult(result).name}")
        system = self._mavsdk.first_autopilot(cfg.connect_timeout_s)
        if system is None:
            raise LinkError(f"no heartbeat from an autopilot on {cfg.url} within {cfg.connect_timeout_s:g} s")
        self._system = system
        self._param, self._direct = Param(system), MavlinkDirect(system)
        handlers: dict[str, Callable[[dict[str, Any], MavlinkMessage], None]] = {
            "HEARTBEAT": self._cb_heartbeat, "LOCAL_POSITION_NED": self._cb_position,
            "ATTITUDE_QUATERNION": self._cb_attitude, "SYS_STATUS": self._cb_sys_status,
            "EXTENDED_SYS_STATE": self._cb_extended_sys_state, "STATUSTEXT": self._cb_statustext,
            "COMMAND_ACK": self._cb_command_ack, "NAMED_VALUE_INT": self._cb_named_int,
        }  # fmt: skip
        if cfg.link_message:
            handlers["DEBUG_VECT"] = self._cb_debug_vect
        for name, handler in handlers.items():
            self._direct.subscribe_message(name, self._guarded(handler))
        self._wait_for_heartbeat()
        self._request_streams()
        self._calibrate()

    def _guarded(self, handler: Callable[[dict[str, Any], MavlinkMessage], None]) -> Callable[[Any, Any], None]:
        """A MavlinkDirect callback that never raises into MAVSDK's thread (a malformed message
        is dropped)."""
        def callback(msg: MavlinkMessage, _ud: Any) -> None:
            if self._stop.is_set():
                return
            try:
                handler(_fields(msg), msg)
            except (KeyError, TypeError, ValueError):
                pass
        return callback

    def _close_transport(self) -> None:
        """Release MAVSDK (its threads and sockets); idempotent."""
        if self._mavsdk is not None:
            self._mavsdk.destroy()
            self._mavsdk = None

    # -- messages in (MAVSDK's threads) --------------------------------------------------------
    def _cb_heartbeat(self, f: dict[str, Any], msg: MavlinkMessage) -> None:
        self._on_heartbeat(int(msg.system_id), int(msg.component_id), int(f["type"]), int(f["autopilot"]),
                           int(f["base_mode"]), int(f["custom_mode"]), int(f["system_status"]),
                           time.monotonic())  # fmt: skip

    def _cb_position(self, f: dict[str, Any], _msg: MavlinkMessage) -> None:
        self._on_position((float(f["x"]), float(f["y"]), float(f["z"])),
                          (float(f["vx"]), float(f["vy"]), float(f["vz"])), time.monotonic())  # fmt: skip

    def _cb_attitude(self, f: dict[str, Any], _msg: MavlinkMessage) -> None:
        q = (float(f["q1"]), float(f["q2"]), float(f["q3"]), float(f["q4"]))
        rates = (float(f["rollspeed"]), float(f["pitchspeed"]), float(f["yawspeed"]))
        self._on_attitude(q, rates, time.monotonic(), int(f["time_boot_ms"]) / 1000.0)

    def _cb_sys_status(self, f: dict[str, Any], _msg: MavlinkMessage) -> None:
        remaining, mv = int(f["battery_remaining"]), int(f["voltage_battery"])
        self._on_battery(remaining / 100.0 if remaining >= 0 else None, mv / 1000.0 if mv != 65535 else None)

    def _cb_extended_sys_state(self, f: dict[str, Any], _msg: MavlinkMessage) -> None:
        self._on_landed_state(int(f["landed_state"]), time.monotonic())

    def _cb_statustext(self, f: dict[str, Any], _msg: MavlinkMessage) -> None:
        self._on_statustext(str(f.get("text", "")).rstrip("\x00"), time.monotonic())

    def _cb_named_int(self, f: dict[str, Any], _msg: MavlinkMessage) -> None:
        self._on_named_int(str(f.get("name", "")).rstrip("\x00"), int(f["value"]), time.monotonic())

    def _cb_debug_vect(self, f: dict[str, Any], _msg: MavlinkMessage) -> None:
        vec = (float(f["x"]), float(f["y"]), float(f["z"]))
        self._on_debug_vect(str(f.get("name", "")).rstrip("\x00"), vec, time.monotonic())

    def _cb_command_ack(self, f: dict[str, Any], _msg: MavlinkMessage) -> None:
        if int(f.get("target_system", 0)) not in (0, self.config.system_id):
            return  # an answer to another ground station
        progress = f.get("progress")
        self._on_command_ack(int(f["command"]), int(f["result"]), None if progress is None else int(progress))

    # -- messages out --------------------------------------------------------------------------
    def _send(self, name: str, fields: dict[str, Any]) -> None:
        cfg = self.config
        message = MavlinkMessage(name, cfg.system_id, cfg.component_id, self.target_system, self.target_component,
                                 json.dumps(fields))  # fmt: skip
        with self._send_lock:
            if self._mavsdk is None:
                return
            try:
                self._direct.send_message(message)
            except mavsdk.MavsdkError:
                pass  # not sent: a setpoint is superseded by the next one, a command retransmitted

    def _send_attitude_target(self, target: AttitudeTarget) -> None:
        type_mask, q, rates_frd, thrust = target
        ms = int((time.monotonic() - self._t0) * 1000.0) & 0xFFFFFFFF
        self._send("SET_ATTITUDE_TARGET", {
            "time_boot_ms": ms, "target_system": self.target_system, "target_component": self.target_component,
            "type_mask": type_mask, "q": list(q), "body_roll_rate": rates_frd[0], "body_pitch_rate": rates_frd[1],
            "body_yaw_rate": rates_frd[2], "thrust": thrust, "thrust_body": [0.0, 0.0, 0.0],
        })  # fmt: skip
        self.sent_setpoints.append((thrust, time.monotonic()))

    def _send_command_long(self, request: CommandRequest) -> None:
        p = request.params
        self._send("COMMAND_LONG", {
            "target_system": self.target_system, "target_component": self.target_component,
            "command": request.command, "confirmation": request.confirmation, "param1": p[0], "param2": p[1],
            "param3": p[2], "param4": p[3], "param5": p[4], "param6": p[5], "param7": p[6],
        })  # fmt: skip

    # -- parameters ----------------------------------------------------------------------------
    def _get(self, name: str) -> float | None:
        """A parameter with the type the vehicle reports: integer first (WRONG_TYPE: a float)."""
        for getter in (self._param.get_param_int, self._param.get_param_float):
            try:
                value = float(getter(name))
            except mavsdk.MavsdkError:
                continue
            return value if math.isfinite(value) else None
        return None

    def _blocking(self, call: Callable[[], Any], timeout_s: float) -> Any:
        """Run a blocking MAVSDK call on a helper thread while this one waits through
        :meth:`_wait`, which keeps a running setpoint stream alive (a parameter read before arming
        took 1.8 s on ArduPilot SITL: long enough for the watchdog to take it for a stalled loop)."""
        box: dict[str, Any] = {}

        def run() -> None:
            try:
                box["value"] = call()
            except Exception as exc:  # re-raised in the caller's thread
                box["error"] = exc
            finally:
                with self._cv:
                    box["done"] = True
                    self._cv.notify_all()

        threading.Thread(target=run, name="mavsdk-call", daemon=True).start()
        if not self._wait(lambda: "done" in box, timeout_s):
            raise VehicleError(f"MAVSDK call did not return within {timeout_s:g} s")
        if "error" in box:
            raise box["error"]
        return box.get("value")

    def read_params(self, names: Iterable[str], timeout: float | None = None) -> dict[str, float]:
        """Read parameters through the param plugin; missing ones are left out."""
        wanted = list(names)

        def read() -> dict[str, float]:
            out: dict[str, float] = {}
            for name in wanted:
                value = self._get(name)
                if value is not None:
                    out[name] = value
            return out

        found: dict[str, float] = self._blocking(read, PARAM_CALL_S * max(1, len(wanted)))
        return found

    def set_param(self, name: str, value: float) -> float:
        """Set with the type the vehicle reports for the parameter (an integer set answered
        WRONG_TYPE is sent as a float); returns the value read back."""
        def write() -> None:
            try:
                self._param.set_param_int(name, int(value))
            except mavsdk.MavsdkError:
                try:
                    self._param.set_param_float(name, float(value))
                except mavsdk.MavsdkError as exc:
                    raise VehicleError(f"parameter {name}: {exc}") from None

        self._blocking(write, 2 * PARAM_CALL_S)
        return self.read_param(name)
