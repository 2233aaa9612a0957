"""The MAVSDK backend: the same vehicle interface through the ``mavsdk`` 4.x package (the ctypes
binding over libcmavsdk, no server process).

Offboard attitude-rate setpoints (body FRD in deg/s, normalised thrust), telemetry
subscriptions (position/velocity NED, attitude quaternion, body rates, armed, flight mode,
battery) at the control rate, arming and offboard start/stop through MAVSDK's plugins. The
gripper and landing commands go out as our own COMMAND_LONG through MAVSDK's MavlinkDirect, and
their COMMAND_ACKs come back through it (``vehicles/mavlink/commands.py``): no call into
MAVSDK's gripper or action plugins, whose result path can fail in flight. MAVLink signing is
not available here: a signing key is refused with a one-line reason (use the pymavlink backend).

MAVSDK re-sends the last offboard setpoint at 20 Hz on its own, so the autopilot's loss
timeout (COM_OF_LOSS_T) would never fire while this process lives. A watchdog thread therefore
stops offboard (PX4 then holds) when :meth:`MavsdkVehicle.apply` has not been called for
``loop_stall_s`` or the state is older than ``MavlinkConfig.max_state_age_s``; the reason is in
``health().watchdog`` (and ``health().takeover``), and the stream stays stopped.

The runner's sequence is the pymavlink backend's: ``connect``, ``preflight``,
``enter_control_mode`` (setpoint, MAVSDK's own stream, ``Offboard.start()``), ``arm``, then
``sample``/``apply`` every tick, ``failsafe`` and ``close``.
"""

from __future__ import annotations

import json
import math
import threading
import time
from collections import deque
from collections.abc import Callable, Iterable, Iterator
from contextlib import contextmanager
from typing import Any

import mavsdk
from aeromanip.controller.types import Command
from aeromanip.controller.vec3 import Vec3
from aeromanip.vehicles.mavlink import autopilot as ap
from aeromanip.vehicles.mavlink.backend import MavlinkBackend, MavlinkConfig, VehicleError
from aeromanip.vehicles.mavlink.commands import CommandRequest
from aeromanip.vehicles.mavlink.link import LinkError, parse_url
from mavsdk.plugins.action.action import Action
from mavsdk.plugins.mavlink_direct.mavlink_direct import MavlinkDirect, MavlinkMessage
from mavsdk.plugins.offboard.offboard import AttitudeRate, Offboard
from mavsdk.plugins.param.param import Param
from mavsdk.plugins.telemetry.telemetry import Telemetry

# MAVSDK FlightMode values -> PX4 mode names (vehicles/mavlink/autopilot.py)
_FLIGHT_MODES = {
    1: "AUTO_READY", 2: "AUTO_TAKEOFF", 3: "AUTO_LOITER", 4: "AUTO_MISSION", 5: "AUTO_RTL", 6: "AUTO_LAND",
    7: "OFFBOARD", 9: "MANUAL", 10: "ALTCTL", 11: "POSCTL", 12: "ACRO", 13: "STABILIZED",
}  # fmt: skip
_AUTOPILOT_TYPES: dict[int, ap.AutopilotName] = {1: "px4", 2: "ardupilot"}
"""MAVSDK's Autopilot enum values -> our names."""
OFFBOARD = "OFFBOARD"
SIGNING_REFUSED = "--signing-key: the MAVSDK backend cannot sign MAVLink 2 messages; use --backend mavlink"
BLOCKING_CALL_S = 3.0
"""How long the watchdog tolerates a blocking MAVSDK call (arming, offboard start/stop)."""
PARAM_CALLS_S = 5.0
"""How long the watchdog tolerates a batch of parameter calls."""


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


class MavsdkVehicle(MavlinkBackend):
    """A MAVLink vehicle driven through MAVSDK. Create with :meth:`connect`."""

    def __init__(self, config: MavlinkConfig, loop_stall_s: float | None = None) -> None:
        super().__init__(config, "px4")
        self.loop_stall_s = loop_stall_s if loop_stall_s is not None else max(0.2, 5.0 / config.rate_hz)
        self._in_control = False
        self._last_apply = 0.0
        self._busy_until = 0.0
        self.sent_setpoints: deque[tuple[float, float]] = deque(maxlen=50000)
        """(normalised thrust, host monotonic time) of every setpoint set."""
        self._stop = threading.Event()
        self._watchdog = threading.Thread(target=self._watch, name="mavsdk-watchdog", daemon=True)
        self._mavsdk: mavsdk.Mavsdk | None = None
        self._system: Any = None
        self._target = (1, 1)

    # -- connection ----------------------------------------------------------------------------
    @classmethod
    def connect(cls, config: MavlinkConfig, loop_stall_s: float | None = None) -> MavsdkVehicle:
        """Connect, wait for the autopilot, set the telemetry rates, subscribe, read the hover
        calibration. Raises :class:`LinkError` / :class:`VehicleError` with one line."""
        if config.signing_key is not None:
            raise VehicleError(SIGNING_REFUSED)
        vehicle = cls(config, loop_stall_s)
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
        reported = int(system.autopilot_type())
        self._identify(_AUTOPILOT_TYPES.get(reported), f"MAVSDK autopilot type {reported}")
        self._target = (int(system.get_system_id()), 1)
        self._telemetry, self._offboard = Telemetry(system), Offboard(system)
        self._action, self._param, self._direct = Action(system), Param(system), MavlinkDirect(system)
        for setter in (self._telemetry.set_rate_position_velocity_ned, self._telemetry.set_rate_attitude_quaternion):
            try:
                setter(cfg.rate_hz)
            except mavsdk.MavsdkError as exc:
                raise VehicleError(f"telemetry rate {cfg.rate_hz:g} Hz refused: {exc}") from None
        try:
            self._telemetry.set_rate_battery(1.0)
        except mavsdk.MavsdkError:
            pass
        t = self._telemetry
        t.subscribe_position_velocity_ned(self._cb_position)
        t.subscribe_attitude_quaternion(self._cb_attitude)
        t.subscribe_attitude_angular_velocity_body(self._cb_rates)
        t.subscribe_armed(self._cb_armed)
        t.subscribe_flight_mode(self._cb_mode)
        t.subscribe_battery(self._cb_battery)
        self._direct.subscribe_message("NAMED_VALUE_INT", self._cb_named_int)
        self._direct.subscribe_message("COMMAND_ACK", self._cb_command_ack)
        if cfg.link_message:
            self._direct.subscribe_message("DEBUG_VECT", self._cb_debug_vect)
        try:
            self._on_mode(_FLIGHT_MODES.get(int(t.flight_mode()), "UNKNOWN"), None)
        except mavsdk.MavsdkError:
            pass
        self._watchdog.start()
        self._calibrate()

    def close(self) -> None:
        """Stop the watchdog and release MAVSDK (its threads and sockets); idempotent."""
        self._stop.set()
        if self._watchdog.is_alive() and self._watchdog is not threading.current_thread():
            self._watchdog.join(timeout=3.0)
        if self._mavsdk is not None:
            self._mavsdk.destroy()
            self._mavsdk = None


    # -- subscriptions (MAVSDK's threads) ------------------------------------------------------
    def _cb_position(self, data: Any, _ud: Any) -> None:
        p, v = data.position, data.velocity
        self._on_position((p.north_m, p.east_m, p.down_m), (v.north_m_s, v.east_m_s, v.down_m_s), time.monotonic())

    def _cb_attitude(self, data: Any, _ud: Any) -> None:
        stamp = data.timestamp_us * 1e-6 if data.timestamp_us else None
        self._on_attitude((data.w, data.x, data.y, data.z), None, time.monotonic(), stamp)

    def _cb_rates(self, data: Any, _ud: Any) -> None:
        self._on_rates((data.roll_rad_s, data.pitch_rad_s, data.yaw_rad_s), time.monotonic())

    def _cb_armed(self, armed: bool, _ud: Any) -> None:
        with self._cv:
            self.armed = bool(armed)

    def _cb_mode(self, mode: Any, _ud: Any) -> None:
        self._on_mode(_FLIGHT_MODES.get(int(mode), f"MODE({int(mode)})"), None)

    def _cb_battery(self, data: Any, _ud: Any) -> None:
        frac = data.remaining_percent / 100.0 if math.isfinite(data.remaining_percent) else None
        volts = data.voltage_v if math.isfinite(data.voltage_v) else None
        self._on_battery(frac, volts)

    def _cb_named_int(self, msg: MavlinkMessage, _ud: Any) -> None:
        fields = json.loads(msg.fields_json)
        self._on_named_int(str(fields.get("name", "")).rstrip("\x00"), int(fields["value"]), time.monotonic())

    def _cb_debug_vect(self, msg: MavlinkMessage, _ud: Any) -> None:
        fields = json.loads(msg.fields_json)
        vec = (float(fields["x"]), float(fields["y"]), float(fields["z"]))
        self._on_debug_vect(str(fields.get("name", "")).rstrip("\x00"), vec, time.monotonic())

    def _cb_command_ack(self, msg: MavlinkMessage, _ud: Any) -> None:
        fields = json.loads(msg.fields_json)
        if int(fields.get("target_system", 0)) not in (0, self.config.system_id):
            return  # an answer to another ground station
        progress = fields.get("progress")
        self._on_command_ack(int(fields["command"]), int(fields["result"]),
                             None if progress is None else int(progress))  # fmt: skip

    def _heartbeat_age_s(self, now: float) -> float | None:
        return 0.0 if self._system is not None and self._system.is_connected() else None

    # -- commands ------------------------------------------------------------------------------
    def _send_setpoint(self, rates_frd: Vec3, thrust_norm: float) -> None:
        """Set the offboard attitude-rate setpoint (MAVSDK sends it now and re-sends it at 20 Hz
        until the next one); also feeds the watchdog."""
        deg = 180.0 / math.pi
        now = time.monotonic()
        self._last_apply = now
        try:
            self._offboard.set_attitude_rate(
                AttitudeRate(rates_frd[0] * deg, rates_frd[1] * deg, rates_frd[2] * deg, thrust_norm)
            )
        except mavsdk.MavsdkError as exc:
            raise VehicleError(f"offboard setpoint refused: {exc}") from None
        self.sent_setpoints.append((thrust_norm, now))

    def _send_command_long(self, request: CommandRequest) -> None:
        sysid, compid = self._target
        p = request.params
        fields = {"target_system": sysid, "target_component": compid, "command": request.command,
                  "confirmation": request.confirmation, "param1": p[0], "param2": p[1], "param3": p[2],
                  "param4": p[3], "param5": p[4], "param6": p[5], "param7": p[6]}  # fmt: skip
        message = MavlinkMessage("COMMAND_LONG", self.config.system_id, self.config.component_id, sysid, compid,
                                 json.dumps(fields))  # fmt: skip
        try:
            self._direct.send_message(message)
        except mavsdk.MavsdkError:
            pass  # not sent: the tracker retransmits, then reports no ACK

    @contextmanager
    def _busy(self, seconds: float) -> Iterator[None]:
        """A bounded blocking call: the watchdog tolerates the missing apply() meanwhile (nests)."""
        previous = self._busy_until
        self._busy_until = max(previous, time.monotonic() + seconds)
        try:
            yield
        finally:
            self._busy_until = previous
            self._last_apply = max(self._last_apply, time.monotonic() - 0.5 * self.loop_stall_s)

    def _wait(self, predicate: Callable[[], bool], timeout: float) -> bool:
        deadline = time.monotonic() + timeout
        with self._busy(timeout + 0.1), self._cv:
            while not predicate():
                left = deadline - time.monotonic()
                if left <= 0.0 or self._stop.is_set():
                    return False
                self._cv.wait(min(left, 0.05))
        return True

    def _watch(self) -> None:
        while not self._stop.wait(0.02):
            if not (self._in_control and self._streaming):
                continue
            now = time.monotonic()
            with self._cv:
                pos, att = self._position, self._attitude
            state_age = math.inf if pos is None or att is None else now - min(pos.host, att.host)
            reason = None
            if now > self._busy_until and now - self._last_apply > self.loop_stall_s:
                reason = f"watchdog: control loop stalled for {now - self._last_apply:.2f} s"
            elif state_age > self.config.max_state_age_s:
                reason = f"watchdog: state stream stalled ({state_age:.2f} s old)"
            if reason is not None:
                with self._cv:
                    self.watchdog_reason = reason
                self._streaming = False
                try:
                    self._offboard.stop()  # MAVSDK stops re-sending; PX4 holds
                except mavsdk.MavsdkError:
                    pass  # the stream is stopped either way

    def _stop_stream(self) -> None:
        """Offboard.stop(): MAVSDK stops re-sending, PX4 then holds."""
        if self._in_control:
            try:
                with self._busy(BLOCKING_CALL_S):
                    self._offboard.stop()
            except mavsdk.MavsdkError:
                pass
        self._in_control = False

    # -- parameters ----------------------------------------------------------------------------
    def _is_int(self, name: str) -> bool:
        try:
            return self.profile.param(name).param_type != ap.MAV_PARAM_TYPE_REAL32
        except KeyError:
            return False

    def read_params(self, names: Iterable[str], timeout: float | None = None) -> dict[str, float]:
        """Read parameters through the param plugin; missing ones are left out."""
        out: dict[str, float] = {}
        with self._busy(PARAM_CALLS_S):
            for name in names:
                try:
                    getter = self._param.get_param_int if self._is_int(name) else self._param.get_param_float
                    out[name] = float(getter(name))
                except mavsdk.MavsdkError:
                    continue
        return out

    def set_param(self, name: str, value: float) -> float:
        try:
            with self._busy(PARAM_CALLS_S):
                if self._is_int(name):
                    self._param.set_param_int(name, int(value))
                else:
                    self._param.set_param_float(name, float(value))
        except mavsdk.MavsdkError as exc:
            raise VehicleError(f"parameter {name}: {exc}") from None
        return self.read_param(name)

    # -- modes, arming -------------------------------------------------------------------------
    def enter_control_mode(self, initial: Command, attempts: int = 3) -> None:
        """Stream ``initial`` at the control rate for ``stream_before_mode_s`` + 0.3 s, then
        ``Offboard.start()``; a refusal (the autopilot saw a gap in the stream) is retried after
        another 0.5 s of streaming, up to ``attempts`` times."""
        self._streaming = True
        with self._cv:
            self.watchdog_reason = None
        lead = self.profile.stream_before_mode_s + 0.3
        for attempt in range(attempts):
            with self._busy(lead + BLOCKING_CALL_S):
                self._stream_for(initial, lead if attempt == 0 else 0.5)
                try:
                    self._offboard.start()
                    break
                except mavsdk.MavsdkError as exc:
                    if attempt == attempts - 1:
                        raise VehicleError(f"offboard start refused: {exc}") from None
        self._expect_mode(OFFBOARD)
        self._last_apply = time.monotonic()
        self._in_control = True

    def _arm_command(self) -> None:
        try:
            with self._busy(BLOCKING_CALL_S):
                self._action.arm()
        except mavsdk.MavsdkError as exc:
            raise VehicleError(f"arming refused: {exc}") from None
