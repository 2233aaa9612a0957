"""The pymavlink backend: an ArduPilot Copter or PX4 vehicle over a :class:`MavlinkLink`.

Commands go out as SET_ATTITUDE_TARGET with type_mask 128 (attitude ignored; body rates FRD
[rad/s] and normalised thrust used), one message per :meth:`MavlinkVehicle.apply` — the backend
never repeats a setpoint on its own, so a stalled controller starves the stream and the
autopilot's own timeout (GUID_TIMEOUT / COM_OF_LOSS_T) takes over. The only exception is while
a blocking call (before or after the flight: mode, arming, parameters) waits with the stream
running: the last setpoint is repeated at 20 Hz for at most that wait.

State comes from LOCAL_POSITION_NED and ATTITUDE_QUATERNION at the requested rate
(SET_MESSAGE_INTERVAL), converted to the controller's frame (ENU, FLU, world rates). The joint
is locked: the link lies along the thrust axis, the load ``link_length`` below the quadrotor —
or, when ``link_message`` is set, along the direction the vehicle reports (DEBUG_VECT LINK_N /
LINK_W, as the sim vehicle does). Every sample carries its age. A reader thread receives
everything, including the COMMAND_ACKs that resolve the commands in flight.

The runner's sequence (``vehicles/mavlink/mission_vehicle.py`` flies it as a Vehicle)::

    v = MavlinkVehicle.connect(MavlinkConfig(url, mass_cal_kg=..., link_length_m=..., rate_hz=50))
    report = v.preflight(limits, wait_s=30)      # or v.configure() first with --configure
    v.enter_control_mode(hover)                  # GUIDED_NOGPS, or stream + OFFBOARD on PX4
    v.arm(limits)                                # only with --arm; refuses with the reason
    loop: s = v.sample(); check s.age_s and v.health(); v.apply(controller(s.state))
    v.failsafe(SafeAction.LAND)                  # stops the stream, then the safe action
    v.close()
"""

from __future__ import annotations

import threading
import time
from collections import deque
from collections.abc import Callable, Iterable
from typing import Any

from aeromanip.controller.types import Command
from aeromanip.controller.vec3 import Vec3
from aeromanip.vehicles.mavlink import autopilot as ap
from aeromanip.vehicles.mavlink.backend import MavlinkBackend, MavlinkConfig, VehicleError
from aeromanip.vehicles.mavlink.commands import CommandRequest
from aeromanip.vehicles.mavlink.link import LinkError, MavlinkLink, mavlink
from aeromanip.vehicles.mavlink.telemetry import Stamped

KEEPALIVE_PERIOD_S = 0.05


def _text(field: str | bytes) -> str:
    """A MAVLink char[] field as text (pymavlink gives str or bytes, NUL-padded)."""
    text = field if isinstance(field, str) else field.decode(errors="replace")
    return text.rstrip("\x00")


class MavlinkVehicle(MavlinkBackend):
    """A MAVLink vehicle driven through pymavlink. Create with :meth:`connect`."""

    def __init__(self, config: MavlinkConfig, link: MavlinkLink) -> None:
        super().__init__(config, "ardupilot")
        self.link = link
        self.target_system = 1
        self.target_component = 1
        self._heartbeat: Stamped[int] | None = None
        """The autopilot field of the last heartbeat, stamped."""
        self._params: dict[str, Stamped[float]] = {}
        self._statustext: deque[str] = deque(maxlen=20)
        self._last_setpoint: Any = None
        self._last_setpoint_host = 0.0
        self.sent_setpoints: deque[tuple[int, int, float]] = deque(maxlen=50000)
        """(MAVLink seq, time_boot_ms field, host monotonic send time) of every setpoint sent."""
        self._t0 = time.monotonic()
        self._stop = threading.Event()
        self._reader = threading.Thread(target=self._read_loop, name="mavlink-reader", daemon=True)

    # -- connection ----------------------------------------------------------------------------
    @classmethod
    def connect(cls, config: MavlinkConfig) -> MavlinkVehicle:
        """Open the link, wait for the autopilot's heartbeat, request the streams and read the
        hover calibration. Raises :class:`LinkError` / :class:`VehicleError` (one line)."""
        link = MavlinkLink(
            config.url, system_id=config.system_id, component_id=config.component_id, signing_key=config.signing_key
        )
        vehicle = cls(config, link)
        vehicle._start_or_close()
        return vehicle

    def _start(self) -> None:
        cfg = self.config
        self.link.start_heartbeat(self.link.gcs_heartbeat, 1.0)
        self._reader.start()
        if not self._wait(lambda: self._heartbeat is not None, cfg.connect_timeout_s):
            signed = " (signed link: check the key)" if cfg.signing_key else ""
            raise LinkError(f"no heartbeat from an autopilot on {cfg.url} within {cfg.connect_timeout_s:g} s{signed}")
        with self._cv:
            assert self._heartbeat is not None
            mav_autopilot = self._heartbeat.value
        self._identify(ap.autopilot_from_heartbeat(mav_autopilot), mav_autopilot)
        interval_us = 1e6 / cfg.rate_hz
        for msg_id in (mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED, mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION):
            self.request_interval(msg_id, interval_us, required=True)
        for msg_id in (mavlink.MAVLINK_MSG_ID_SYS_STATUS, mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE):
            self.request_interval(msg_id, 1e6, required=False)
        if cfg.link_message:
            self.request_interval(mavlink.MAVLINK_MSG_ID_DEBUG_VECT, interval_us, required=True)
        self._calibrate()

    def close(self) -> None:
        """Stop the reader and heartbeat threads and close the link (idempotent)."""
        self._stop.set()
        if self._reader.is_alive() and self._reader is not threading.current_thread():
            self._reader.join(timeout=2.0)
        self.link.close()


    # -- reader thread -------------------------------------------------------------------------
    def _read_loop(self) -> None:
        while not self._stop.is_set():
            msg = self.link.recv(0.1)
            if msg is None:
                continue
            try:
                self._dispatch(msg)
            except (AttributeError, ValueError, TypeError):
                continue  # a malformed message must not kill the reader

    def _dispatch(self, msg: Any) -> None:
        kind = msg.get_type()
        now = time.monotonic()
        src = msg.get_srcSystem()
        if kind == "HEARTBEAT":
            if msg.type == mavlink.MAV_TYPE_GCS or msg.autopilot == mavlink.MAV_AUTOPILOT_INVALID:
                return
            with self._cv:
                if self._heartbeat is None:
                    self.target_system, self.target_component = src, msg.get_srcComponent()
                if src != self.target_system:
                    return
                self._heartbeat = Stamped(int(msg.autopilot), now)
            found = ap.autopilot_from_heartbeat(msg.autopilot) or self.autopilot
            self._on_mode(ap.mode_name(found, msg.custom_mode), bool(msg.base_mode & ap.MAV_MODE_FLAG_SAFETY_ARMED))
            return
        if self._heartbeat is not None and src != self.target_system:
            return
        if kind == "LOCAL_POSITION_NED":
            self._on_position((msg.x, msg.y, msg.z), (msg.vx, msg.vy, msg.vz), now)
        elif kind == "ATTITUDE_QUATERNION":
            self._on_attitude((msg.q1, msg.q2, msg.q3, msg.q4), (msg.rollspeed, msg.pitchspeed, msg.yawspeed), now,
                              msg.time_boot_ms / 1000.0)  # fmt: skip
        elif kind == "DEBUG_VECT":
            self._on_debug_vect(_text(msg.name), (msg.x, msg.y, msg.z), now)
        elif kind == "NAMED_VALUE_INT":
            self._on_named_int(_text(msg.name), int(msg.value), now)
        elif kind == "SYS_STATUS":
            frac = msg.battery_remaining / 100.0 if msg.battery_remaining >= 0 else None
            volts = msg.voltage_battery / 1000.0 if msg.voltage_battery != 65535 else None
            self._on_battery(frac, volts)
        elif kind == "COMMAND_ACK":
            progress = getattr(msg, "progress", None)
            self._on_command_ack(int(msg.command), int(msg.result), None if progress is None else int(progress))
        elif kind == "PARAM_VALUE":
            value = ap.decode_param_value(self.autopilot, msg.param_value, msg.param_type)
            with self._cv:
                self._params[_text(msg.param_id)] = Stamped(value, now)
                self._cv.notify_all()
        elif kind == "STATUSTEXT":
            with self._cv:
                self._statustext.append(_text(msg.text))

    def _heartbeat_age_s(self, now: float) -> float | None:
        with self._cv:
            hb = self._heartbeat
        return None if hb is None else now - hb.host

    def _rejected_signatures(self) -> int:
        return self.link.stats.rejected_signature

    # -- commands ------------------------------------------------------------------------------
    def _send_setpoint(self, rates_frd: Vec3, thrust_norm: float) -> None:
        ms = int((time.monotonic() - self._t0) * 1000.0) & 0xFFFFFFFF
        msg = self.link.mav.set_attitude_target_encode(
            ms, self.target_system, self.target_component, ap.RATES_AND_THRUST_TYPE_MASK,
            [1.0, 0.0, 0.0, 0.0], rates_frd[0], rates_frd[1], rates_frd[2], thrust_norm,
        )  # fmt: skip
        self._send_tracked(msg)

    def _send_tracked(self, msg: Any) -> None:
        seq = self.link.mav.seq
        host = time.monotonic()
        self.link.send(msg)
        self.sent_setpoints.append((seq, msg.time_boot_ms, host))
        self._last_setpoint = msg
        self._last_setpoint_host = host

    def _send_command_long(self, request: CommandRequest) -> None:
        self.link.send(self.link.mav.command_long_encode(self.target_system, self.target_component, request.command,
                                                         request.confirmation, *request.params))  # fmt: skip

    def _stop_stream(self) -> None:
        pass  # nothing re-sends on its own

    def resume_stream(self) -> None:
        self._streaming = True

    def _stream_active(self) -> bool:
        return self._streaming and self._last_setpoint is not None and time.monotonic() - self._last_setpoint_host < 0.5

    def _wait(self, predicate: Callable[[], bool], timeout: float) -> bool:
        """Wait for ``predicate()`` (under the lock) up to ``timeout``, repeating the last setpoint
        at 20 Hz meanwhile if the stream is running."""
        keepalive = self._stream_active()
        deadline = time.monotonic() + timeout
        with self._cv:
            while not predicate():
                left = deadline - time.monotonic()
                if left <= 0.0 or self._stop.is_set():
                    return False
                if keepalive and time.monotonic() - self._last_setpoint_host >= KEEPALIVE_PERIOD_S:
                    self._cv.release()
                    try:
                        self._send_tracked(self._last_setpoint)
                    finally:
                        self._cv.acquire()
                self._cv.wait(min(left, KEEPALIVE_PERIOD_S / 2 if keepalive else 0.1))
        return True

    def _refusal_reason(self) -> str:
        with self._cv:
            text = self._statustext[-1] if self._statustext else ""
        return f": {text}" if text else ""

    def request_interval(self, msg_id: int, interval_us: float, required: bool) -> None:
        """MAV_CMD_SET_MESSAGE_INTERVAL; raises when ``required`` and refused."""
        try:
            result = self.run_command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, (msg_id, interval_us))
        except VehicleError:
            if required:
                raise
            return
        if required and result != 0:
            raise self.refusal(f"stream of message {msg_id}", result)

    # -- parameters ----------------------------------------------------------------------------
    def _fresh(self, name: str, since: float) -> bool:
        return name in self._params and self._params[name].host >= since

    def read_params(self, names: Iterable[str], timeout: float | None = None) -> dict[str, float]:
        """Read parameters (PARAM_REQUEST_READ, retried once); missing ones are left out."""
        wanted = list(names)
        start = time.monotonic()
        wait = timeout if timeout is not None else self.config.ack_timeout_s
        for _ in range(2):
            with self._cv:
                missing = [n for n in wanted if not self._fresh(n, start)]
            for name in missing:
                self.link.send(self.link.mav.param_request_read_encode(
                    self.target_system, self.target_component, name.encode(), -1))  # fmt: skip
            self._wait(lambda: all(self._fresh(n, start) for n in wanted), wait / 2)
        with self._cv:
            return {n: self._params[n].value for n in wanted if self._fresh(n, start)}

    def set_param(self, name: str, value: float) -> float:
        """PARAM_SET and wait for the echo; returns the value the vehicle reports."""
        ptype = _param_type(self.profile, name)
        raw = ap.encode_param_value(self.autopilot, value, ptype)
        start = time.monotonic()
        for _ in range(2):
            self.link.send(
                self.link.mav.param_set_encode(self.target_system, self.target_component, name.encode(), raw, ptype)
            )
            if self._wait(lambda: self._fresh(name, start), self.config.ack_timeout_s / 2):
                with self._cv:
                    got = self._params[name].value
                if abs(got - value) > 1e-6 * max(1.0, abs(value)):
                    raise VehicleError(f"parameter {name}: set to {value:g} but the vehicle reports {got:g}")
                return got
        raise VehicleError(f"parameter {name}: no PARAM_VALUE after PARAM_SET")

    # -- modes, arming -------------------------------------------------------------------------
    def enter_control_mode(self, initial: Command, attempts: int = 3) -> None:
        """Select the mode that obeys the stream: ArduPilot GUIDED_NOGPS; PX4 OFFBOARD after
        streaming ``initial`` for ``stream_before_mode_s`` + 0.3 s at the control rate (a
        temporary refusal — a gap in the stream — is retried after another 0.5 s, up to
        ``attempts`` times)."""
        self.resume_stream()
        lead = self.profile.stream_before_mode_s
        for attempt in range(attempts):
            if lead > 0.0:
                self._stream_for(initial, lead + 0.3 if attempt == 0 else 0.5)
            try:
                self.set_mode(self.profile.control_mode)
                break
            except VehicleError:
                if lead <= 0.0 or attempt == attempts - 1:
                    raise
        self.apply(initial)

    def _arm_command(self) -> None:
        result = self.run_command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, (1.0, 0.0))
        if result != 0:
            raise self.refusal("arming", result)

    def disarm(self, force: bool = False) -> None:
        result = self.run_command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, (0.0, ap.FORCE_ARM_MAGIC if force else 0.0))
        if result != 0:
            raise self.refusal("disarming", result)


def _param_type(profile: ap.AutopilotProfile, name: str) -> int:
    try:
        return profile.param(name).param_type
    except KeyError:
        return ap.MAV_PARAM_TYPE_REAL32
