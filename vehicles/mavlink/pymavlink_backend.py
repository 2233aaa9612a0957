"""The pymavlink backend: an ArduPilot Copter or PX4 vehicle over a :class:`MavlinkLink`.

The transport of :class:`vehicles.mavlink.backend.MavlinkBackend`: a reader thread receives
everything (the state streams, heartbeats, COMMAND_ACKs, PARAM_VALUEs, status texts), and each
:meth:`MavlinkVehicle.apply` sends one SET_ATTITUDE_TARGET. State comes from LOCAL_POSITION_NED
and ATTITUDE_QUATERNION at the requested rate (SET_MESSAGE_INTERVAL); the vehicle clock from
ATTITUDE_QUATERNION's ``time_boot_ms`` alone (PX4 re-sends ATTITUDE_TARGET with a frozen stamp in
OFFBOARD and stamps SCALED_PRESSURE ~190 ms late: taking every stamp as "now" once made the pacing
sleep seconds and PX4 left OFFBOARD). Parameters are read and set with the type the vehicle
reports for each one (PARAM_VALUE.param_type).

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
from collections.abc import Iterable
from typing import Any

from aeromanip.vehicles.mavlink import autopilot as ap
from aeromanip.vehicles.mavlink.backend import AttitudeTarget, MavlinkBackend, MavlinkConfig, VehicleError
from aeromanip.vehicles.mavlink.commands import CommandRequest
from aeromanip.vehicles.mavlink.link import MavlinkLink
from aeromanip.vehicles.mavlink.telemetry import Stamped


def _text(field: str | bytes) -> str:
    """A MAVLink char[] field as text (pymavlink gives str or bytes, NUL-padded)."""
    text = field if isinstance(field, str) else field.decode(errors="replace")
    return text.rstrip("\x00")


class MavlinkVehicle(MavlinkBackend):
    """A MAVLink vehicle driven through pymavlink. Create with :meth:`connect`."""

    def __init__(self, config: MavlinkConfig, link: MavlinkLink) -> None:
        super().__init__(config, "ardupilot")
        self.link = link
        self._params: dict[str, Stamped[float]] = {}
        self._param_types: dict[str, int] = {}
        """The MAV_PARAM_TYPE each parameter was last reported with (what PARAM_SET then uses)."""
        self.sent_setpoints: deque[tuple[int, int, float]] = deque(maxlen=50000)
        """(MAVLink seq, time_boot_ms field, host monotonic send time) of every setpoint sent."""
        self._t0 = time.monotonic()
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
        self.link.start_heartbeat(self.link.gcs_heartbeat, 1.0)
        self._reader.start()
        self._wait_for_heartbeat()
        self._request_streams()
        self._calibrate()

    def stop_heartbeats(self) -> None:
        self.link.stop_heartbeat()

    def _close_transport(self) -> None:
        """Stop the reader and heartbeat threads and close the link (idempotent)."""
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
            self._on_heartbeat(src, msg.get_srcComponent(), msg.type, msg.autopilot, msg.base_mode, msg.custom_mode,
                               msg.system_status, now)  # fmt: skip
            return
        if self._heartbeat is None or src != self.target_system:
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
        elif kind == "EXTENDED_SYS_STATE":
            self._on_landed_state(int(msg.landed_state), now)
        elif kind == "COMMAND_ACK":
            if getattr(msg, "target_system", 0) not in (0, self.config.system_id):
                return  # an answer to another ground station
            progress = getattr(msg, "progress", None)
            self._on_command_ack(int(msg.command), int(msg.result), None if progress is None else int(progress))
        elif kind == "PARAM_VALUE":
            value = ap.decode_param_value(self.autopilot, msg.param_value, msg.param_type)
            name = _text(msg.param_id)
            with self._cv:
                self._params[name] = Stamped(value, now)
                self._param_types[name] = int(msg.param_type)
                self._cv.notify_all()
        elif kind == "STATUSTEXT":
            self._on_statustext(_text(msg.text), now)

    def _rejected_signatures(self) -> int:
        return self.link.stats.rejected_signature

    # -- sending -------------------------------------------------------------------------------
    def _send_attitude_target(self, target: AttitudeTarget) -> None:
        type_mask, q, rates_frd, thrust = target
        ms = int((time.monotonic() - self._t0) * 1000.0) & 0xFFFFFFFF
        msg = self.link.mav.set_attitude_target_encode(
            ms, self.target_system, self.target_component, type_mask, list(q),
            rates_frd[0], rates_frd[1], rates_frd[2], thrust,
        )  # fmt: skip
        seq = self.link.mav.seq
        self.link.send(msg)
        self.sent_setpoints.append((seq, ms, time.monotonic()))

    def _send_command_long(self, request: CommandRequest) -> None:
        self.link.send(self.link.mav.command_long_encode(self.target_system, self.target_component, request.command,
                                                         request.confirmation, *request.params))  # fmt: skip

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
        """PARAM_SET with the type the vehicle reports for the parameter (read first when it has
        not been seen yet) and wait for the echo; returns the value the vehicle reports."""
        with self._cv:
            ptype = self._param_types.get(name)
        if ptype is None:
            self.read_param(name)
            with self._cv:
                ptype = self._param_types[name]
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
