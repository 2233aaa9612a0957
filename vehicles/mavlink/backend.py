"""What the pymavlink and the MAVSDK backends share: the configuration, the telemetry they keep
(``vehicles/mavlink/telemetry.py``: stamped on arrival with the host clock), the state sample
and health, the pre-flight snapshot and checks, the setpoint stream (with its ground phase),
the flight-mode bookkeeping (take-over detection), our side of the command protocol
(``vehicles/mavlink/commands.py``: modes, arming, streams, the gripper and the landing all go out
as our own COMMAND_LONG), the stall watchdog, the failsafe actions and the landing command.

A backend is a transport: it connects, feeds the telemetry from its own threads (the pymavlink
reader, the MAVSDK process's messages) through the ``_on_*`` methods, with values already in
MAVLink's units and frames (NED, FRD, the quaternion FRD -> NED), reads and sets parameters,
and sends a SET_ATTITUDE_TARGET or a COMMAND_LONG. Neither transport repeats a setpoint on its
own: a stalled controller starves the stream, the watchdog here commands the safe action, and
the autopilot's own timeout (GUID_TIMEOUT / COM_OF_LOSS_T) is the last resort. The only repeat
is while a blocking call (mode, arming, parameters) waits with the stream running: the last
setpoint is sent again at 20 Hz for at most that wait.

The ground phase (``vehicles/mavlink/ground_phase.py``; ArduPilot integrates body-rate setpoints
into its attitude target while the frame still stands on the ground, then jumps at lift-off):
from entering the control mode until lift-off is detected, the stream carries an attitude
quaternion (type_mask 7: rates ignored, attitude and thrust used), the attitude the estimate says
the vehicle stands at (``standing_attitude``: no error for the rate loop to wind up against a frame
the ground holds; level beyond 5 deg), with the ground phase's own thrust ramp (not the
controller's thrust: on the ground the controller cannot move the vehicle and winds up); from
lift-off on, the controller's body rates and thrust (type_mask 128).
"""

from __future__ import annotations

import abc
import enum
import math
import threading
import time
from collections import deque
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass

from aeromanip.controller.types import Command, VehicleState
from aeromanip.controller.vec3 import IDENTITY, Mat3, Vec3
from aeromanip.vehicles.mavlink import autopilot as ap
from aeromanip.vehicles.mavlink.commands import CommandHandle, CommandRequest, CommandState, CommandTracker, result_text
from aeromanip.vehicles.mavlink.frames import (
    HoverCalibration,
    Quaternion,
    attitude_from_quaternion_ned_frd,
    heading_enu_from_quaternion,
    level_quaternion_ned,
    ned_to_enu,
    tilt_from_quaternion,
    world_rate_to_body_frd,
)
from aeromanip.vehicles.mavlink.ground_phase import GroundPhase, GroundPhaseParams, ground_thrust, standing_attitude
from aeromanip.vehicles.mavlink.link import GCS_COMPONENT_ID, GCS_SYSTEM_ID, LinkError, mavlink
from aeromanip.vehicles.mavlink.preflight import (
    LinkSnapshot,
    PreflightError,
    PreflightLimits,
    PreflightReport,
    preflight_report,
)
from aeromanip.vehicles.mavlink.telemetry import (
    GripperState,
    Health,
    RateMeter,
    Stamped,
    StateSample,
    VehicleClock,
    state_from_mavlink,
)

RATE_SETTLE_S = 0.6
"""How long the state streams must have run (host seconds) before the pre-flight snapshot
measures their rates."""
PREFLIGHT_RETRY_S = 0.5
"""Pause between two pre-flight checks while the streams are not ready yet."""
GRIPPER_SETTLE_S = 2.0
"""Longest wait (host seconds) after an accepted DO_GRIPPER for the vehicle's confirmation: its
reported gripper state to settle (closing -> holding / closed empty, or open), or ArduPilot's
STATUSTEXT "Gripper load grabbed" / "released" (0.5-0.6 s after the command in SITL)."""
FIRST_STATE_WAIT_S = 1.0
"""How long connecting waits for the first position and attitude (the pre-flight checks wait longer)."""
COMMAND_POLL_S = 0.05
"""Longest pause of a blocking command between two looks at its retransmission timer."""
# The level-horizon calibration: its ACK wait per attempt (ArduPilot answers once it is done: a gyro
# calibration and 0.5 s of samples), how long PX4's worker may take to report its outcome, and how
# long the estimate then has to come back within LEVEL_TILT_OK_DEG of level [s].
LEVEL_ACK_TIMEOUT_S = 15.0
LEVEL_RESULT_TIMEOUT_S = 60.0
LEVEL_SETTLE_TIMEOUT_S = 30.0
LEVEL_TILT_OK_DEG = 0.3
MODE_CONFIRM_S = 2.5
"""Longest wait for the vehicle to report a mode it accepted (HEARTBEAT: 1 Hz on PX4 and ArduPilot)."""
KEEPALIVE_PERIOD_S = 0.05
"""While a blocking call waits with the stream running, the last setpoint goes out this often."""
STREAM_ACTIVE_S = 0.5
"""A stream whose last setpoint went out longer ago than this is not kept alive by a wait."""
LAND_HANDOVER_M = 0.3
"""Height above its landing point at which the mission hands the vehicle to the autopilot's land
(MAV_CMD_NAV_LAND): ArduPilot disarms 3.5 s after a command at 0.2-0.5 m, PX4 5.5 s after one at
0.3 m, neither climbs; from our own touchdown ArduPilot's land detector rarely fires in
GUIDED_NOGPS (7 of 23 landings in SITL) and a plain disarm is refused."""
STATUSTEXT_KEEP = 50


class VehicleError(RuntimeError):
    """A command the vehicle refused or did not answer; the message is one line."""


class SafeAction(enum.Enum):
    """What a failsafe commands: land where the vehicle is, or hold position."""

    LAND = "land"
    HOLD = "hold"


class LandedState(enum.IntEnum):
    """MAV_LANDED_STATE (EXTENDED_SYS_STATE.landed_state)."""

    UNDEFINED = 0
    ON_GROUND = 1
    IN_AIR = 2
    TAKEOFF = 3
    LANDING = 4


@dataclass(frozen=True)
class MavlinkConfig:
    """How to reach and fly the vehicle.

    url: MAVLink URL (``vehicles.mavlink.link``); autopilot: expected autopilot (None: from the
    heartbeat); rate_hz: control and state-stream rate; mass_cal_kg: the mass the hover thrust
    was calibrated with (vehicle + empty gripper); hover_norm: the hover thrust (None: read the
    autopilot's MOT_THST_HOVER / MPC_THR_HOVER); link_length_m: L; link_message: "LINK_N" to use
    the vehicle's DEBUG_VECT link direction (None: locked joint, link along the thrust);
    signing_key: 32-byte MAVLink 2 key (None: unsigned); max_state_age_s: older samples are
    stale; ack_timeout_s: wait for COMMAND_ACK / PARAM_VALUE (two attempts share it);
    stall_s: the watchdog's limit [host s] on the time without a setpoint while the stream runs
    (None: 25 control periods, at least 0.5 s); safe_action: what the watchdog commands.
    """

    url: str
    mass_cal_kg: float
    link_length_m: float
    autopilot: ap.AutopilotName | None = None
    rate_hz: float = 50.0
    hover_norm: float | None = None
    link_message: str | None = None
    gravity: float = 9.81
    signing_key: bytes | None = None
    system_id: int = GCS_SYSTEM_ID
    component_id: int = GCS_COMPONENT_ID
    connect_timeout_s: float = 10.0
    ack_timeout_s: float = 1.5
    max_state_age_s: float = 0.25
    stall_s: float | None = None
    safe_action: SafeAction = SafeAction.LAND

    def __post_init__(self) -> None:
        if not (math.isfinite(self.rate_hz) and 1.0 <= self.rate_hz <= 500.0):
            raise ValueError(f"rate: expected 1..500 Hz, got {self.rate_hz!r}")
        if not self.mass_cal_kg > 0.0:
            raise ValueError(f"mass_cal_kg: expected a positive mass, got {self.mass_cal_kg!r}")
        if not self.link_length_m > 0.0:
            raise ValueError(f"link_length_m: expected a positive length, got {self.link_length_m!r}")
        if self.stall_s is not None and not self.stall_s > 0.0:
            raise ValueError(f"stall_s: expected a positive time, got {self.stall_s!r}")

    @property
    def watchdog_stall_s(self) -> float:
        """The watchdog's stall limit [host s]."""
        return self.stall_s if self.stall_s is not None else max(0.5, 25.0 / self.rate_hz)


AttitudeTarget = tuple[int, Quaternion, Vec3, float]
"""A SET_ATTITUDE_TARGET's content: type_mask, quaternion FRD -> NED, body rates FRD [rad/s], thrust 0..1."""


class MavlinkBackend(abc.ABC):
    """The shared part of a MAVLink backend (see the module docstring). Thread-safe: telemetry
    arrives on the backend's threads, the runner calls from its loop."""

    def __init__(self, config: MavlinkConfig, default_autopilot: ap.AutopilotName) -> None:
        self.config = config
        self.autopilot: ap.AutopilotName = config.autopilot or default_autopilot
        self.profile = ap.profile(self.autopilot)
        self._calibration: HoverCalibration | None = None
        self._cv = threading.Condition()
        self._position: Stamped[tuple[Vec3, Vec3]] | None = None
        self._attitude: Stamped[Quaternion] | None = None
        self._rates: Stamped[Vec3] | None = None
        self._link_n: Stamped[Vec3] | None = None
        self._link_w: Stamped[Vec3] | None = None
        self._gripper: Stamped[GripperState] | None = None
        self._texts: deque[Stamped[str]] = deque(maxlen=STATUSTEXT_KEEP)
        self._landed: Stamped[LandedState] | None = None
        self._heartbeat: Stamped[int] | None = None
        """The autopilot field of the target's last heartbeat, stamped."""
        self._battery: tuple[float | None, float | None] = (None, None)
        self._first_state_host: float | None = None
        self._pos_rate, self._att_rate = RateMeter(), RateMeter()
        self._clock = VehicleClock(self.profile.clock_max_lead_s)
        self._commands = CommandTracker(config.ack_timeout_s / 2.0, attempts=2)
        self.target_system = 1
        self.target_component = 1
        self.mode = "UNKNOWN"
        self.armed = False
        self.takeover: str | None = None
        self.autopilot_failsafe = False
        """The autopilot's last HEARTBEAT said one of its own failsafes is in progress."""
        self.watchdog_reason: str | None = None
        """Why the backend's own watchdog stopped the stream (None: it did not)."""
        self._commanded_mode: str | None = None
        self._mode_confirmed = False
        self._streaming = True
        self._in_control = False
        self._ground_phase = False
        self.ground_params: GroundPhaseParams | None = None
        """The ground phase's parameters (default: the profile's spool-up time, the rest stock)."""
        self._ground: GroundPhase | None = None
        self._rest_z: float | None = None
        self._standing_att_ned: Quaternion | None = None
        """The ground phase's attitude target: the estimate's while the vehicle stands below the
        ground floor (:func:`standing_attitude`), then held to the lift-off."""
        self.liftoff_time: float | None = None
        """Vehicle time at which the ground phase ended (lift-off detected), None before."""
        self.measured_hover_norm: float | None = None
        """The hover thrust (normalised) the ground phase measured at the rise onset, None before."""
        self.sent_thrust_norm: float | None = None
        """The thrust (normalised) of the last setpoint sent."""
        self.sent_command_rates = False
        """Whether the last setpoint carried the command's body rates (False: the ground phase's
        attitude target, or nothing sent yet)."""
        self._last_target: AttitudeTarget | None = None
        self._last_send_host = 0.0
        self._waits = 0
        self._failsafe_result: str | None = None
        self._failsafe_lock = threading.Lock()
        self._stop = threading.Event()
        self._watchdog: threading.Thread | None = None
        self.torque_ignored = False
        """Set when a command carried a joint torque (it cannot be sent over MAVLink and was dropped)."""

    # -- the transport (each backend) ----------------------------------------------------------
    @abc.abstractmethod
    def _start(self) -> None:
        """Connect: wait for the autopilot (then :meth:`_identify`), then :meth:`_request_streams`
        and :meth:`_calibrate`."""

    @abc.abstractmethod
    def _close_transport(self) -> None:
        """Stop the transport's threads and release the connection."""

    @abc.abstractmethod
    def read_params(self, names: Iterable[str], timeout: float | None = None) -> dict[str, float]:
        """Read parameters; missing ones are left out."""

    @abc.abstractmethod
    def set_param(self, name: str, value: float) -> float:
        """Set a parameter (with the type the vehicle reports for it); returns the value it reports."""

    @abc.abstractmethod
    def _send_attitude_target(self, target: AttitudeTarget) -> None:
        """Send one SET_ATTITUDE_TARGET to the vehicle."""

    @abc.abstractmethod
    def _send_command_long(self, request: CommandRequest) -> None: ...

    def _rejected_signatures(self) -> int:
        return 0

    def stop_heartbeats(self) -> None:
        """Fault injection: stop our ground-station heartbeats while setpoints, commands and the
        telemetry keep flowing (the autopilot's GCS failsafe then fires on its own timeout).
        Raises :class:`VehicleError` where the transport sends its own heartbeats."""
        raise VehicleError(f"{type(self).__name__}: this transport cannot stop its heartbeats")

    def close(self) -> None:
        """Stop the watchdog and the transport (idempotent)."""
        self._stop.set()
        with self._cv:
            self._cv.notify_all()
        wd = self._watchdog
        if wd is not None and wd.is_alive() and wd is not threading.current_thread():
            wd.join(timeout=3.0)
        self._close_transport()

    def _start_or_close(self) -> None:
        """:meth:`_start`, closing whatever it opened when it fails (the error goes on)."""
        try:
            self._start()
        except BaseException:
            self.close()
            raise

    def __enter__(self) -> MavlinkBackend:
        return self

    def __exit__(self, *_exc: object) -> None:
        self.close()

    # -- telemetry in (the backend's threads) --------------------------------------------------
    def _on_heartbeat(self, src_system: int, src_component: int, mav_type: int, mav_autopilot: int,
                      base_mode: int, custom: int, system_status: int, host: float) -> None:  # fmt: skip
        """A HEARTBEAT: the first autopilot's (not a ground station's) becomes the target; its
        mode and arming state are the vehicle's (the mode from HEARTBEAT on both backends); its
        ``system_status`` CRITICAL or EMERGENCY is a failsafe of the autopilot's own in progress
        (ArduCopter's and PX4's HEARTBEAT streams set it while one is)."""
        if mav_type == mavlink.MAV_TYPE_GCS or mav_autopilot == mavlink.MAV_AUTOPILOT_INVALID:
            return
        with self._cv:
            if self._heartbeat is None:
                self.target_system, self.target_component = src_system, src_component
            if src_system != self.target_system or src_component != self.target_component:
                return
            self._heartbeat = Stamped(int(mav_autopilot), host)
            self.autopilot_failsafe = system_status in (mavlink.MAV_STATE_CRITICAL, mavlink.MAV_STATE_EMERGENCY)
            self._cv.notify_all()
        found = ap.autopilot_from_heartbeat(mav_autopilot) or self.autopilot
        self._on_mode(ap.mode_name(found, custom), bool(base_mode & ap.MAV_MODE_FLAG_SAFETY_ARMED))

    def _on_position(self, pos_ned: Vec3, vel_ned: Vec3, host: float) -> None:
        with self._cv:
            if self._position is None:
                self._first_state_host = host
            self._position = Stamped((pos_ned, vel_ned), host)
            self._pos_rate.tick(host)
            self._cv.notify_all()

    def _on_attitude(self, q_ned_frd: Quaternion, rates_frd: Vec3 | None, host: float,
                     vehicle_s: float | None) -> None:  # fmt: skip
        """The attitude (and, where the message has them, the body rates); ``vehicle_s``, its
        vehicle timestamp, is the one stream that drives the vehicle clock."""
        with self._cv:
            self._attitude = Stamped(q_ned_frd, host)
            if rates_frd is not None:
                self._rates = Stamped(rates_frd, host)
            self._att_rate.tick(host)
            if vehicle_s is not None:
                self._clock.observe(host, vehicle_s)
            self._cv.notify_all()

    def _on_rates(self, rates_frd: Vec3, host: float) -> None:
        with self._cv:
            self._rates = Stamped(rates_frd, host)

    def _on_debug_vect(self, name: str, vec_ned: Vec3, host: float) -> None:
        """DEBUG_VECT: the link direction (``config.link_message``, default LINK_N) and its
        angular velocity (LINK_W), NED."""
        with self._cv:
            if name == (self.config.link_message or "LINK_N"):
                self._link_n = Stamped(vec_ned, host)
            elif name == "LINK_W":
                self._link_w = Stamped(vec_ned, host)

    def _on_named_int(self, name: str, value: int, host: float) -> None:
        if name != "GRIPPER":
            return
        try:
            state = GripperState(value)
        except ValueError:
            return  # not a gripper state: ignored
        with self._cv:
            self._gripper = Stamped(state, host)
            self._cv.notify_all()

    def _on_statustext(self, text: str, host: float) -> None:
        with self._cv:
            self._texts.append(Stamped(text, host))
            self._cv.notify_all()

    def _on_landed_state(self, state: int, host: float) -> None:
        try:
            landed = LandedState(state)
        except ValueError:
            return
        with self._cv:
            self._landed = Stamped(landed, host)
            self._cv.notify_all()

    def _on_battery(self, fraction: float | None, volts: float | None) -> None:
        with self._cv:
            self._battery = (fraction, volts)

    def _on_mode(self, mode: str, armed: bool | None) -> None:
        """A flight mode (and arming state) the vehicle reports. From the first report of the mode
        we commanded on, any other mode is a take-over."""
        with self._cv:
            if armed is not None:
                self.armed = armed
            commanded = self._commanded_mode
            if commanded is not None and mode == commanded:
                self._mode_confirmed = True
            elif commanded is not None and self._mode_confirmed and self.takeover is None:
                self.takeover = f"mode changed to {mode} (commanded {commanded})"
            self.mode = mode
            self._cv.notify_all()

    def _on_command_ack(self, command: int, result: int, progress: int | None) -> None:
        with self._cv:
            if self._commands.on_ack(command, result, progress, time.monotonic()):
                self._cv.notify_all()

    def _expect_mode(self, mode: str) -> None:
        """We commanded ``mode``: a later change from it is a take-over."""
        with self._cv:
            self._commanded_mode = mode.upper()
            self._mode_confirmed = self.mode == self._commanded_mode
            self.takeover = None

    def _release_mode(self) -> None:
        """We gave the vehicle up (failsafe, landing): no mode change is a take-over any more."""
        with self._cv:
            self._commanded_mode = None

    # -- clock and state -----------------------------------------------------------------------
    @property
    def time(self) -> float:
        """The vehicle's clock [s] (the attitude stream's stamps, extrapolated at the observed rate,
        so a sim vehicle running faster than real time paces the runner), non-decreasing."""
        with self._cv:
            return self._clock.now()

    @property
    def time_scale(self) -> float:
        """Vehicle seconds per host second, as observed (1 on a real vehicle)."""
        with self._cv:
            return self._clock.scale

    def sample(self) -> StateSample:
        """The latest state with its age; raises :class:`VehicleError` before the first one."""
        now = time.monotonic()
        with self._cv:
            pos, att, rates = self._position, self._attitude, self._rates
            link_n, link_w = self._link_n, self._link_w
            if pos is None or att is None:
                raise VehicleError("no state received yet (LOCAL_POSITION_NED and ATTITUDE_QUATERNION)")
            time_s = self._clock.at(min(pos.host, att.host))
        n_ned = w_ned = None
        if self.config.link_message and link_n is not None:
            n_ned = link_n.value
            w_ned = link_w.value if link_w is not None else None
        state = state_from_mavlink(pos.value[0], pos.value[1], att.value,
                                   rates.value if rates is not None else (0.0, 0.0, 0.0),
                                   self.config.link_length_m, n_ned, w_ned)  # fmt: skip
        pos_age, att_age = now - pos.host, now - att.host
        age = max(pos_age, att_age)
        return StateSample(state, time_s, age, pos_age, att_age, age > self.config.max_state_age_s)

    def state(self) -> VehicleState:
        """The latest state (see :meth:`sample` for its age)."""
        return self.sample().state

    def _latest_attitude(self) -> Mat3:
        with self._cv:
            att = self._attitude
        return IDENTITY if att is None else attitude_from_quaternion_ned_frd(att.value)

    def heading(self) -> float | None:
        """The vehicle's heading [rad] in the mission frame (ENU: PX4's yaw 0, north, is pi/2)."""
        with self._cv:
            att = self._attitude
        return None if att is None else heading_enu_from_quaternion(att.value)

    def health(self) -> Health:
        now = time.monotonic()
        with self._cv:
            pos, att = self._position, self._attitude
            frac, volts = self._battery
            mode, armed, watchdog = self.mode, self.armed, self.watchdog_reason
            takeover = self.takeover or watchdog
            in_failsafe = self.autopilot_failsafe
        state_age = None if pos is None or att is None else now - min(pos.host, att.host)
        return Health(self._heartbeat_age_s(now), state_age, mode, armed, takeover, frac, volts,
                      self._rejected_signatures(), watchdog, in_failsafe)  # fmt: skip

    def _heartbeat_age_s(self, now: float) -> float | None:
        with self._cv:
            hb = self._heartbeat
        return None if hb is None else now - hb.host

    @property
    def landed_state(self) -> LandedState | None:
        """The autopilot's landed state (EXTENDED_SYS_STATE), None before the first report."""
        with self._cv:
            return None if self._landed is None else self._landed.value

    @property
    def gripper_state(self) -> GripperState | None:
        """The gripper state the vehicle reports, None when it reports none."""
        with self._cv:
            return None if self._gripper is None else self._gripper.value

    def gripper_state_since(self, host: float) -> GripperState | None:
        """The gripper state if reported at or after host time ``host`` (else None)."""
        with self._cv:
            reading = self._gripper
        return reading.value if reading is not None and reading.host >= host else None

    def statustext_since(self, host: float, text: str) -> bool:
        """Whether the vehicle sent a STATUSTEXT starting with ``text`` at or after host time ``host``."""
        with self._cv:
            return any(t.host >= host and t.value.startswith(text) for t in self._texts)

    def last_statustext(self) -> str:
        with self._cv:
            return self._texts[-1].value if self._texts else ""

    def statustexts_since(self, host: float) -> list[str]:
        """The STATUSTEXTs the vehicle sent at or after host time ``host``, oldest first."""
        with self._cv:
            return [t.value for t in self._texts if t.host >= host]

    # -- setpoints -----------------------------------------------------------------------------
    def apply(self, command: Command) -> None:
        """Send ``command`` (newtons -> normalised through the hover calibration) as body rates
        (world rate -> body FRD with the latest attitude) and thrust; during the ground phase the
        command's rates are not sent: the attitude it stands at goes out (:func:`standing_attitude`), with the
        command's thrust until armed (PX4 wants a stream before arming), then with the ground
        phase's own thrust (:func:`ground_thrust`). No-op once the stream is stopped. A joint
        torque cannot be sent and is dropped (``torque_ignored``)."""
        if not (math.isfinite(command.thrust) and all(math.isfinite(c) for c in command.quad_rate)):
            raise ValueError(f"command: not finite: {command}")
        if any(c != 0.0 for c in command.link_torque):
            self.torque_ignored = True
        if not self._streaming:
            return
        thrust = self.calibration.to_normalised(command.thrust)
        with self._cv:
            pos, att = self._position, self._attitude
        # the tick that detects the lift-off still goes out as the ground phase's: its command
        # comes from a law that wound up on the ground (the loop restarts it at the next tick)
        ground = self._ground_phase
        if ground and pos is not None and att is not None and self.armed:
            thrust = self._ground_step(-pos.value[0][2], -pos.value[1][2])
        if ground:
            if att is not None and (self._ground is None or not self._ground.above_floor):
                self._standing_att_ned = standing_attitude(att.value)  # as it stands, until the thrust bears it
            held = self._standing_att_ned if self._standing_att_ned is not None else level_quaternion_ned(0.0)
            target: AttitudeTarget = (ap.TYPEMASK_RATES_IGNORE, held, (0.0, 0.0, 0.0), thrust)
        else:
            rates_frd = world_rate_to_body_frd(command.quad_rate, self._latest_attitude())
            target = (ap.RATES_AND_THRUST_TYPE_MASK, (1.0, 0.0, 0.0, 0.0), rates_frd, thrust)
        self._send_target(target)

    def _ground_step(self, z: float, climb_rate: float) -> float:
        """One step of the ground phase with the vehicle at height ``z`` climbing at ``climb_rate``
        (z up): the thrust to send (normalised); ends the phase at lift-off."""
        now = self.time
        if self._ground is None or self._rest_z is None:
            self._ground = GroundPhase(now)
            self._rest_z = z
        params = self.ground_params or GroundPhaseParams(spool_s=self.profile.spool_up_s)
        self._ground = ground_thrust(params, self._ground, now, z - self._rest_z, climb_rate,
                                     self.calibration.hover_norm)
        self.measured_hover_norm = self._ground.hover_norm
        if self._ground.lifted_off:
            self._ground_phase = False
            self.liftoff_time = now
        return self._ground.thrust_norm

    def measured_hover_n(self) -> float | None:
        """The hover thrust the ground phase measured, in newtons through the calibration (None:
        not measured): what the calibration's thrust-scale error is, seen at lift-off."""
        h = self.measured_hover_norm
        return None if h is None else self.calibration.to_newtons(h)

    def _send_target(self, target: AttitudeTarget) -> None:
        self._last_target = target
        self.sent_thrust_norm = target[3]
        self.sent_command_rates = target[0] == ap.RATES_AND_THRUST_TYPE_MASK
        self._last_send_host = time.monotonic()
        self._send_attitude_target(target)

    @property
    def streaming(self) -> bool:
        return self._streaming

    @property
    def ground_phase_state(self) -> GroundPhase | None:
        """The ground phase as it last stood (None before arming): the thrust it sent, the hover
        thrust it measured and the estimate's wander it saw while the vehicle stood."""
        return self._ground

    @property
    def in_ground_phase(self) -> bool:
        """Whether setpoints still go out as the ground phase's attitude and thrust (before lift-off)."""
        return self._ground_phase

    @property
    def calibration(self) -> HoverCalibration:
        """Newtons <-> normalised thrust (read when connecting)."""
        cal = self._calibration
        if cal is None:
            raise VehicleError("no hover calibration: connect() first")
        return cal

    def stop_stream(self) -> None:
        """Stop sending setpoints (latched until the control mode is entered again); from now on
        the vehicle is no longer ours (no take-over)."""
        self.hand_over()

    def hand_over(self) -> None:
        """Stop sending setpoints at once, for a command that hands the vehicle to the autopilot
        (a landing, a failsafe): no setpoint goes out any more and no mode change is a take-over."""
        self._streaming = False
        self._in_control = False
        self._release_mode()

    def _stream_for(self, command: Command, seconds: float) -> None:
        """Send ``command`` at the control rate for ``seconds`` (before a mode that needs a stream)."""
        period = 1.0 / self.config.rate_hz
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.apply(command)
            time.sleep(period)

    def _stream_active(self) -> bool:
        return (self._streaming and self._last_target is not None
                and time.monotonic() - self._last_send_host < STREAM_ACTIVE_S)  # fmt: skip

    def _wait(self, predicate: Callable[[], bool], timeout: float) -> bool:
        """Wait up to ``timeout`` for ``predicate()`` (evaluated under the lock), repeating the last
        setpoint at 20 Hz meanwhile if the stream is running; True when it held."""
        keepalive = self._stream_active()
        deadline = time.monotonic() + timeout
        with self._cv:
            self._waits += 1
            try:
                while not predicate():
                    left = deadline - time.monotonic()
                    if left <= 0.0 or self._stop.is_set():
                        return False
                    target = self._last_target
                    if keepalive and self._streaming and target is not None and \
                            time.monotonic() - self._last_send_host >= KEEPALIVE_PERIOD_S:
                        self._cv.release()
                        try:
                            self._send_target(target)
                        finally:
                            self._cv.acquire()
                    self._cv.wait(min(left, KEEPALIVE_PERIOD_S / 2 if keepalive else 0.1))
                return True
            finally:
                self._waits -= 1

    # -- the watchdog --------------------------------------------------------------------------
    def _start_watchdog(self) -> None:
        if self._watchdog is None:
            self._watchdog = threading.Thread(target=self._watch, name="mavlink-watchdog", daemon=True)
            self._watchdog.start()

    def _watch(self) -> None:
        """While the stream is ours: no setpoint for ``stall_s`` (the loop stalled and no blocking
        call keeps the stream alive), or no state for as long (the loop flies blind), stops the
        stream and commands the safe action, at once,
        well inside the autopilot's own timeout (ArduPilot obeys a stale setpoint for the whole
        GUID_TIMEOUT, PX4 for COM_OF_LOSS_T)."""
        limit, max_age = self.config.watchdog_stall_s, self.config.max_state_age_s
        while not self._stop.wait(0.02):
            if not (self._in_control and self._streaming) or self._last_target is None:
                continue
            now = time.monotonic()
            gap = now - self._last_send_host
            with self._cv:
                pos, att = self._position, self._attitude
            state_age = math.inf if pos is None or att is None else now - min(pos.host, att.host)
            if gap > limit:
                self._trip(f"watchdog: control loop stalled, no setpoint for {gap:.2f} s (limit {limit:g} s)")
            elif state_age > max(max_age, limit):
                self._trip(f"watchdog: state stream stalled ({state_age:.2f} s old, limit {max(max_age, limit):g} s)")

    def _trip(self, reason: str) -> None:
        """The watchdog fired: record why, stop the stream and command the safe action."""
        with self._cv:
            if self.watchdog_reason is not None:
                return
            self.watchdog_reason = reason
        self.failsafe(self.config.safe_action)

    # -- commands ------------------------------------------------------------------------------
    def send_command(self, command: int, params: Sequence[float] = (),
                     ack_timeout_s: float | None = None) -> CommandHandle:
        """Send a COMMAND_LONG and return at once; its ACK (from the backend's thread) resolves it,
        :meth:`poll_command` retransmits it when due (after ``ack_timeout_s``, default half the
        configuration's)."""
        with self._cv:
            handle, request = self._commands.start(command, params, time.monotonic(), ack_timeout_s)
        self._send_command_long(request)
        return handle

    def poll_command(self, handle: CommandHandle) -> CommandState:
        """Where a command stands, after sending any retransmission that is due (call it
        regularly: the control loop's tick does)."""
        with self._cv:
            due = self._commands.due(time.monotonic())
        for request in due:
            self._send_command_long(request)
        with self._cv:
            return handle.state

    def run_command(self, command: int, params: Sequence[float] = (), ack_timeout_s: float | None = None) -> int:
        """Send a COMMAND_LONG and wait for its final MAV_RESULT; raises :class:`VehicleError`
        without one (retransmitted once, ``config.ack_timeout_s`` in all, or ``ack_timeout_s``
        per attempt)."""
        handle = self.send_command(command, params, ack_timeout_s)
        while not (st := self.poll_command(handle)).final:
            self._wait(lambda: handle.state.final, COMMAND_POLL_S)
        if st.result is None:
            waited = self.config.ack_timeout_s if ack_timeout_s is None else 2.0 * ack_timeout_s
            raise VehicleError(f"no COMMAND_ACK for command {command} within {waited:g} s")
        return st.result

    def refusal(self, what: str, result: int) -> VehicleError:
        """The one-line error for a refused command: ``what``, the result in words and the
        vehicle's last status text."""
        text = self.last_statustext()
        return VehicleError(f"{what} {result_text(result)}{': ' + text if text else ''}")

    def set_mode(self, mode: str) -> None:
        """MAV_CMD_DO_SET_MODE; returns once the ACK is accepted and the vehicle reports the mode
        (PX4 can accept a switch to OFFBOARD and stay where it is; its HEARTBEAT comes at 1 Hz),
        within ``MODE_CONFIRM_S``. From the first report of the mode on, any other mode is a
        take-over (``health().takeover``)."""
        result = self.run_command(mavlink.MAV_CMD_DO_SET_MODE, ap.set_mode_params(self.autopilot, mode))
        if result != 0:
            raise self.refusal(f"mode {mode}", result)
        self._expect_mode(mode)
        wanted = mode.upper()
        if not self._wait(lambda: self.mode == wanted, MODE_CONFIRM_S):
            raise VehicleError(f"mode {mode} accepted but the vehicle still reports {self.mode} after "
                               f"{MODE_CONFIRM_S:g} s")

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

    def _request_streams(self) -> None:
        """The state streams at the control rate (required), the battery, the landed state and
        the link direction."""
        cfg = self.config
        interval_us = 1e6 / cfg.rate_hz
        for msg_id in (mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED, mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION):
            self.request_interval(msg_id, interval_us, required=True)
        self.request_interval(mavlink.MAVLINK_MSG_ID_SYS_STATUS, 1e6, required=False)
        self.request_interval(mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE, 2.5e5, required=False)
        if cfg.link_message:
            self.request_interval(mavlink.MAVLINK_MSG_ID_DEBUG_VECT, interval_us, required=True)

    # -- modes, arming -------------------------------------------------------------------------
    def enter_control_mode(self, initial: Command, attempts: int = 3) -> None:
        """Select the mode that obeys the stream (ArduPilot GUIDED_NOGPS; PX4 OFFBOARD after
        streaming ``initial`` for ``stream_before_mode_s`` + 0.3 s at the control rate; a refusal
        there — a gap in the stream — is retried after another 0.5 s, up to ``attempts`` times),
        and start the ground phase and the watchdog."""
        with self._cv:
            self.watchdog_reason = None
            self._failsafe_result = None
        self._streaming = True
        self._ground_phase = True
        self._ground = None
        self._rest_z = None
        self._standing_att_ned = None
        self.measured_hover_norm = None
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
        self._in_control = True
        self._start_watchdog()

    def _arm_command(self) -> None:
        result = self.run_command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, (1.0, 0.0))
        if result != 0:
            raise self.refusal("arming", result)

    def disarm(self, force: bool = False) -> None:
        result = self.run_command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, (0.0, ap.FORCE_ARM_MAGIC if force else 0.0))
        if result != 0:
            raise self.refusal("disarming", result)

    # -- pre-flight, arming --------------------------------------------------------------------
    def snapshot(self) -> LinkSnapshot:
        """What the link has shown so far, for :func:`preflight_report` (waits until the state
        streams have run for ``RATE_SETTLE_S`` so that their rates can be measured)."""
        with self._cv:
            first = self._first_state_host
        if first is not None:
            settle = first + RATE_SETTLE_S - time.monotonic()
            if settle > 0.0:
                self._wait(lambda: False, settle)
        params = self.read_params(self.profile.checked_params)
        h = self.health()
        now = time.monotonic()
        with self._cv:
            pos, att = self._position, self._attitude
        return LinkSnapshot(
            heartbeat_age_s=h.heartbeat_age_s,
            position_age_s=None if pos is None else now - pos.host,
            attitude_age_s=None if att is None else now - att.host,
            position_rate_hz=self._pos_rate.rate(now),
            attitude_rate_hz=self._att_rate.rate(now),
            expected_rate_hz=self.config.rate_hz * self.time_scale,  # intervals are in vehicle time
            position_enu=None if pos is None else ned_to_enu(pos.value[0]),
            battery_fraction=h.battery_fraction,
            armed=h.armed,
            params=params,
            heading_enu=None if att is None else heading_enu_from_quaternion(att.value),
        )

    def preflight(self, limits: PreflightLimits | None = None, wait_s: float = 0.0) -> PreflightReport:
        """Run the pre-flight checks, checking again for up to ``wait_s`` while only the streams
        are not ready yet (:attr:`PreflightReport.waiting_for_streams`)."""
        limits = limits or PreflightLimits()
        deadline = time.monotonic() + wait_s
        while True:
            report = preflight_report(self.autopilot, self.snapshot(), limits, self._calibration, self.config.system_id)
            if not report.waiting_for_streams or time.monotonic() >= deadline:
                return report
            self._wait(lambda: False, PREFLIGHT_RETRY_S)

    def configure(self, limits: PreflightLimits | None = None) -> list[str]:
        """Set every parameter a check wants changed (``--configure``); returns what was set."""
        report = preflight_report(
            self.autopilot, self.snapshot(), limits or PreflightLimits(), self._calibration, self.config.system_id
        )
        done = []
        for name, value in report.fixes.items():
            self.set_param(name, value)
            done.append(f"{name} = {value:g}")
        return done

    def reported_tilt_deg(self) -> float:
        """The tilt [deg] of the body's up axis from the vertical in the autopilot's attitude
        estimate (0 before the first attitude)."""
        with self._cv:
            att = self._attitude
        return 0.0 if att is None else math.degrees(tilt_from_quaternion(att.value))

    def calibrate_level(self) -> str:
        """Calibrate the autopilot's level horizon (``--calibrate-level``): with the vehicle
        disarmed, standing still on a level surface, MAV_CMD_PREFLIGHT_CALIBRATION param5 = 2 makes
        the autopilot take the attitude it estimates as level (ArduPilot: the accelerometer trim
        ``AHRS_TRIM_X/Y``; PX4: the board offsets ``SENS_BOARD_X/Y_OFF``), as a ground station's
        "level horizon" does. It is how an accelerometer bias that reads as a tilt on the ground
        (PX4 over the bridge: 1.8 deg) stops being flown as a thrust tilt. Then waits for the
        estimate to settle within LEVEL_TILT_OK_DEG of level; returns a one-line account."""
        if self.armed:
            raise VehicleError("level calibration: the vehicle is armed (it calibrates on the ground, disarmed)")
        prof = self.profile
        before = self.reported_tilt_deg()
        since = time.monotonic()
        result = self.run_command(mavlink.MAV_CMD_PREFLIGHT_CALIBRATION, (0, 0, 0, 0, 2, 0, 0), LEVEL_ACK_TIMEOUT_S)
        if result != mavlink.MAV_RESULT_ACCEPTED:
            raise self.refusal("level calibration", result)
        if prof.level_texts is not None:
            done, failed = prof.level_texts
            if not self._wait(lambda: self.statustext_since(since, done) or self.statustext_since(since, failed),
                              LEVEL_RESULT_TIMEOUT_S):
                raise VehicleError(
                    f"level calibration: no outcome from the autopilot within {LEVEL_RESULT_TIMEOUT_S:g} s")
            if self.statustext_since(since, failed):
                texts = [t for t in self.statustexts_since(since) if t.startswith("[cal]")]
                raise VehicleError(f"level calibration failed: {'; '.join(texts[-3:])}")
        roll_name, pitch_name, unit = prof.level_params
        values = self.read_params([roll_name, pitch_name])
        settled = self._wait(lambda: self.reported_tilt_deg() <= LEVEL_TILT_OK_DEG, LEVEL_SETTLE_TIMEOUT_S)
        after = self.reported_tilt_deg()
        offsets = ", ".join(f"{n} = {values[n]:.4g} {unit}" for n in (roll_name, pitch_name) if n in values)
        account = (f"level horizon calibrated ({offsets or 'offsets not read back'}): the estimate's tilt "
                   f"{before:.2f} deg before, {after:.2f} deg after {time.monotonic() - since:.1f} s")
        if not settled:
            account += (f" (not within {LEVEL_TILT_OK_DEG:g} deg after {LEVEL_SETTLE_TIMEOUT_S:g} s: "
                        "is the vehicle level?)")
        return account

    def arm(self, limits: PreflightLimits | None = None, wait_s: float = 0.0) -> PreflightReport:
        """Arm after the pre-flight checks pass; raises :class:`PreflightError` with the reasons."""
        report = self.preflight(limits, wait_s)
        if not report.ok:
            raise PreflightError(report)
        self._arm_command()
        with self._cv:
            self.armed = True  # the next report confirms
        return report

    def _identify(self, found: ap.AutopilotName | None, reported: object) -> None:
        """Take the autopilot the vehicle reports (``reported``: its raw value, for the message);
        refuses one that is neither ArduPilot nor PX4, or not the one the configuration expects."""
        cfg = self.config
        if found is None:
            raise VehicleError(f"{cfg.url}: the vehicle's autopilot ({reported}) is neither ArduPilot nor PX4")
        if cfg.autopilot is not None and found != cfg.autopilot:
            raise VehicleError(f"{cfg.url}: expected {cfg.autopilot} but the vehicle is {found}")
        self.autopilot = found
        self.profile = ap.profile(found)
        with self._cv:
            self._clock.max_lead_s = self.profile.clock_max_lead_s

    def _wait_for_heartbeat(self) -> None:
        cfg = self.config
        if not self._wait(lambda: self._heartbeat is not None, cfg.connect_timeout_s):
            signed = " (signed link: check the key)" if cfg.signing_key else ""
            raise LinkError(f"no heartbeat from an autopilot on {cfg.url} within {cfg.connect_timeout_s:g} s{signed}")
        with self._cv:
            assert self._heartbeat is not None
            mav_autopilot = self._heartbeat.value
        self._identify(ap.autopilot_from_heartbeat(mav_autopilot), mav_autopilot)

    def _calibrate(self) -> None:
        """The last step of connecting, once the streams are requested: wait up to
        ``FIRST_STATE_WAIT_S`` for the first state, then the hover calibration from the
        configuration, else from the autopilot's parameter."""
        self._wait(lambda: self._position is not None and self._attitude is not None, FIRST_STATE_WAIT_S)
        cfg = self.config
        hover = cfg.hover_norm
        if hover is None:
            values = self.read_params([self.profile.hover_param])
            if self.profile.hover_param not in values:
                raise VehicleError(f"parameter {self.profile.hover_param} could not be read")
            hover = values[self.profile.hover_param]
        try:
            self._calibration = HoverCalibration(hover, cfg.mass_cal_kg, cfg.gravity)
        except ValueError as exc:
            raise VehicleError(f"hover calibration ({self.profile.hover_param}): {exc}") from None

    @property
    def hover_source(self) -> str:
        """Where the hover calibration came from (for the messages)."""
        return "given" if self.config.hover_norm is not None else self.profile.hover_param

    def read_param(self, name: str) -> float:
        values = self.read_params([name])
        if name not in values:
            raise VehicleError(f"parameter {name} could not be read")
        return values[name]

    # -- failsafes -----------------------------------------------------------------------------
    def failsafe(self, action: SafeAction) -> str:
        """Stop the stream and command ``action``; returns a one-line account. Never raises: if
        the vehicle does not answer, the stream stays stopped and its own timeout takes over.
        Idempotent: once commanded (by the watchdog or the runner) it returns the same account."""
        with self._failsafe_lock:
            if self._failsafe_result is not None:
                return self._failsafe_result
            self.stop_stream()
            try:
                if action is SafeAction.HOLD:
                    self.set_mode(self.profile.hold_mode)
                    self._release_mode()
                else:
                    landing = LandingCommand(self)
                    while (accepted := landing.poll()) is None:
                        self._wait(lambda: False, COMMAND_POLL_S)
                    if not accepted:
                        raise VehicleError(f"land refused: {landing.detail}")
                result = f"stream stopped, {action.value} commanded ({self.mode})"
            except (VehicleError, LinkError) as exc:
                result = f"stream stopped; {action.value} not confirmed ({exc}); the autopilot's timeout takes over"
            self._failsafe_result = result
            return result


class LandingCommand:
    """Command the autopilot's landing without blocking: stops the stream, sends MAV_CMD_NAV_LAND
    and, when that is refused or unanswered, selects the land mode (DO_SET_MODE). :meth:`poll`
    is None while pending, then True (accepted) or False (both refused; :attr:`detail` says why).
    """

    def __init__(self, backend: MavlinkBackend) -> None:
        self.backend = backend
        self.detail = ""
        backend.hand_over()
        self.sent_at = time.monotonic()
        self._handle = backend.send_command(mavlink.MAV_CMD_NAV_LAND)
        self._fallback = False
        self._result: bool | None = None

    def poll(self) -> bool | None:
        if self._result is not None:
            return self._result
        b = self.backend
        st = b.poll_command(self._handle)
        if not st.final:
            return None
        if st.accepted:
            self._result = True
            return True
        why = "no COMMAND_ACK" if st.result is None else result_text(st.result)
        if self._fallback:
            self.detail = f"{self.detail}; mode {b.profile.land_mode}: {why}"
            self._result = False
            return False
        self.detail = f"NAV_LAND: {why}"
        self._fallback = True
        params = ap.set_mode_params(b.autopilot, b.profile.land_mode)
        self._handle = b.send_command(mavlink.MAV_CMD_DO_SET_MODE, params)
        return None
