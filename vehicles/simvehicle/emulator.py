"""The flight logic of the MAVLink sim vehicle: what ArduPilot Copter or PX4 does with modes,
arming, a SET_ATTITUDE_TARGET stream of body rates and thrust, its loss, and the failsafes —
reduced to what the backends rely on. No I/O: the server (``vehicles/simvehicle/server.py``) feeds it
messages and asks it, every tick, for the plant command.

Emulated:
- ArduPilot: setpoints obeyed only in GUIDED/GUIDED_NOGPS; thrust is a climb-rate demand unless
  GUID_OPTIONS bit 3 is set, then raw throttle boosted by 1/cos(tilt) unless ATC_ANGLE_BOOST = 0;
  motors spool up over MOT_SPOOL_TIME; GUID_TIMEOUT without a setpoint: level, zero rates, hold
  altitude (armed, in mode); GCS heartbeats from SYSID_MYGCS lost for FS_GCS_TIMEOUT with
  FS_GCS_ENABLE set: LAND.
- PX4: setpoints tracked in any mode, OFFBOARD accepted only after >= 2 Hz for over a second; raw
  thrust; COM_OF_LOSS_T without a setpoint: switch to the COM_OBL_RC_ACT mode; no ground-station
  heartbeat for COM_DL_LOSS_T with NAV_DLL_ACT set: Hold (AUTO_LOITER) for COM_FAIL_ACT_T, then
  the NAV_DLL_ACT mode (PX4's failsafe framework: "Failsafe activated: entering Hold for 5 s";
  flown over the bridge, real PX4 once went to the action at once, which the runner also handles).
- Both: while one of these failsafes is in progress the HEARTBEAT's system_status is CRITICAL
  (``failsafe_active``; cleared by a commanded mode change or the disarm), as both firmwares send.
- Both: a setpoint with the throttle ignored, a non-unit quaternion (when used) or a partial
  rate mask is dropped. Hold/land modes run a simple level/altitude/position controller that
  knows the thrust only through the (possibly wrong) hover parameter, corrected by an integrator.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from aeromanip.controller.types import Command, VehicleState
from aeromanip.controller.vec3 import ZERO, Mat3, Vec3, add, cross, matmul, scale, transpose
from aeromanip.vehicles.mavlink import autopilot as ap
from aeromanip.vehicles.mavlink.commands import MavResult
from aeromanip.vehicles.mavlink.frames import (
    Quaternion,
    attitude_from_quaternion_ned_frd,
    body_frd_rate_to_world,
    quaternion_norm_error,
)

PX4_STREAM_GAP_S = 0.5  # a gap longer than this (< 2 Hz) restarts PX4's "stream running" clock
IDLE_THROTTLE = 0.05
FLARE_HEIGHT_M = 0.6
FLARE_SPEED_M_S = 0.2
ARM_MODES_ARDUPILOT = ("STABILIZE", "ACRO", "ALT_HOLD", "GUIDED", "GUIDED_NOGPS", "LOITER", "POSHOLD", "BRAKE")
PX4_DATALINK_LOSS_ACTIONS: dict[int, str] = {1: "AUTO_LOITER", 2: "AUTO_RTL", 3: "AUTO_LAND"}
"""PX4's NAV_DLL_ACT values the emulator flies (0: disabled; termination and lockdown are not emulated)."""


@dataclass(frozen=True)
class Setpoint:
    """A SET_ATTITUDE_TARGET that passed the ignore rules: body rates FRD [rad/s], thrust field,
    optional attitude (FRD -> NED quaternion), vehicle time of receipt [s]."""

    time: float
    rates_frd: Vec3
    thrust: float
    attitude_ned_frd: Quaternion | None


@dataclass(frozen=True)
class SimEvent:
    """Something the vehicle did: vehicle time [s], kind (mode, armed, disarmed,
    setpoint_timeout, gcs_failsafe, liftoff, touchdown, grasp, release, ...), one-line detail."""

    time: float
    kind: str
    detail: str


def parse_setpoint(t: float, type_mask: int, q: Quaternion, rates_frd: Vec3, thrust: float) -> Setpoint | None:
    """Apply the autopilots' ignore rules to a SET_ATTITUDE_TARGET; None when it is dropped."""
    if type_mask & ap.TYPEMASK_THROTTLE_IGNORE:
        return None
    if not all(math.isfinite(v) for v in (*rates_frd, thrust)):
        return None
    rate_bits = type_mask & ap.TYPEMASK_RATES_IGNORE
    if rate_bits not in (0, ap.TYPEMASK_RATES_IGNORE):
        return None  # the three rate-ignore bits disagree
    use_attitude = not type_mask & ap.TYPEMASK_ATTITUDE_IGNORE
    if use_attitude and not (all(math.isfinite(c) for c in q) and quaternion_norm_error(q) <= 1e-3):
        return None
    if not use_attitude and rate_bits == ap.TYPEMASK_RATES_IGNORE:
        return None  # nothing to fly
    rates = ZERO if rate_bits else rates_frd
    return Setpoint(t, rates, thrust, q if use_attitude else None)


class AutopilotEmulator:
    """Modes, arming, setpoint semantics, timeouts and failsafes of one autopilot.

    ``full_thrust_n``: the true thrust at full throttle [N] (the propulsion; the hover parameter
    may disagree with it). ``params`` is the live parameter table (changed by PARAM_SET).
    """

    def __init__(self, autopilot: ap.AutopilotName, params: dict[str, float], full_thrust_n: float, gravity: float):
        self.autopilot = autopilot
        self.profile = ap.profile(autopilot)
        self.params = params
        self.full_thrust_n = full_thrust_n
        self.gravity = gravity
        self.mode = "STABILIZE" if autopilot == "ardupilot" else "POSCTL"
        self.armed = False
        self.armed_at = 0.0
        self.setpoint: Setpoint | None = None
        self.timed_out = False
        self.last_gcs_heartbeat: float | None = None
        self.failsafe_active = False
        self._failsafe_action: tuple[float, str] | None = None
        """PX4's delayed failsafe action: (vehicle time, mode) after its Hold."""
        self._stream_start: float | None = None
        self._vz_integral = 0.0
        self._hold_xy: tuple[float, float] | None = None
        self.height_agl = 0.0
        """Height of the link tip above the surface under it [m] (the range finder), set by the server."""
        self.events: list[SimEvent] = []

    # -- bookkeeping ---------------------------------------------------------------------------
    def _event(self, t: float, kind: str, detail: str) -> None:
        self.events.append(SimEvent(t, kind, detail))

    def _switch(self, t: float, mode: str, why: str) -> None:
        if mode != self.mode:
            self._event(t, "mode", f"{self.mode} -> {mode} ({why})")
        self.mode = mode
        self._vz_integral = 0.0
        self._hold_xy = None

    @property
    def setpoint_timeout_s(self) -> float:
        return float(self.params[self.profile.timeout_param])

    @property
    def custom_mode(self) -> int:
        return ap.custom_mode(self.autopilot, self.mode)

    def in_control_mode(self) -> bool:
        return self.mode in self.profile.control_modes

    # -- inputs --------------------------------------------------------------------------------
    def gcs_heartbeat(self, t: float, system_id: int) -> None:
        if self.autopilot == "ardupilot" and system_id != int(self.params.get("SYSID_MYGCS", 255)):
            return  # ArduPilot counts only its own GCS
        self.last_gcs_heartbeat = t

    def accept_setpoint(self, sp: Setpoint) -> bool:
        """Store a setpoint if this mode obeys (ArduPilot) or tracks (PX4) it."""
        if self.autopilot == "ardupilot" and not self.in_control_mode():
            return False  # silently ignored outside GUIDED / GUIDED_NOGPS
        prev = self.setpoint
        if self._stream_start is None or prev is None or sp.time - prev.time > PX4_STREAM_GAP_S:
            self._stream_start = sp.time
        self.setpoint = sp
        if self.timed_out:
            self.timed_out = False
            self._event(sp.time, "setpoint_resumed", "setpoint stream resumed")
        return True

    def stream_running(self, t: float) -> bool:
        """PX4's condition for OFFBOARD: setpoints at >= 2 Hz for over a second, the last fresh."""
        sp = self.setpoint
        return (
            sp is not None
            and self._stream_start is not None
            and t - sp.time <= PX4_STREAM_GAP_S
            and sp.time - self._stream_start >= self.profile.stream_before_mode_s
        )

    def set_mode(self, t: float, mode: str) -> tuple[int, str]:
        """(MAV_RESULT, reason) for a mode change request."""
        if mode.startswith("MODE("):
            return MavResult.UNSUPPORTED, f"unknown mode {mode}"
        if self.autopilot == "px4" and mode == "OFFBOARD" and not self.stream_running(t):
            return MavResult.TEMPORARILY_REJECTED, "OFFBOARD rejected: no setpoint stream for 1 s at >= 2 Hz"
        self._switch(t, mode, "commanded")
        self.failsafe_active, self._failsafe_action = False, None
        if mode in self.profile.control_modes:
            self.timed_out = False
        return MavResult.ACCEPTED, ""

    def arm(self, t: float, force: bool) -> tuple[int, str]:
        if self.armed:
            return MavResult.ACCEPTED, ""
        if not force:
            if self.autopilot == "ardupilot" and self.mode not in ARM_MODES_ARDUPILOT:
                return MavResult.FAILED, f"Arm: mode {self.mode} not armable"
            if self.autopilot == "px4" and self.mode in ("AUTO_LAND", "AUTO_RTL"):
                return MavResult.DENIED, f"Arming denied in {self.mode}"
        self.armed = True
        self.armed_at = t
        self._vz_integral = 0.0
        self._event(t, "armed", f"armed in {self.mode}")
        return MavResult.ACCEPTED, ""

    def disarm(self, t: float, force: bool, airborne: bool, why: str = "commanded") -> tuple[int, str]:
        if not self.armed:
            return MavResult.ACCEPTED, ""
        if airborne and not force:
            return MavResult.DENIED, "Disarm refused: flying (use force)"
        self.armed = False
        self.failsafe_active, self._failsafe_action = False, None
        self._event(t, "disarmed", why)
        return MavResult.ACCEPTED, ""

    def land(self, t: float, why: str) -> None:
        self._switch(t, self.profile.land_mode, why)

    # -- one tick ------------------------------------------------------------------------------
    def supervise(self, t: float, airborne: bool) -> None:
        """Timeouts and failsafes (call once per tick before :meth:`command`)."""
        sp = self.setpoint
        if self.in_control_mode() and sp is not None and not self.timed_out and t - sp.time > self.setpoint_timeout_s:
            self.timed_out = True
            self._vz_integral = 0.0
            if self.autopilot == "ardupilot":
                self._event(t, "setpoint_timeout",
                            f"GUID_TIMEOUT: last setpoint at {sp.time:.3f} s; levelling, zero rates, holding altitude")
            else:
                act = int(self.params.get("COM_OBL_RC_ACT", 0))
                target = ap.PX4_OFFBOARD_LOSS_ACTIONS.get(act, "AUTO_LAND")
                self._event(t, "setpoint_timeout",
                            f"COM_OF_LOSS_T: last setpoint at {sp.time:.3f} s; offboard lost, action {target}")
                if target in ("TERMINATE", "DISARM"):
                    self.disarm(t, True, airborne, why=f"offboard loss action {target}")
                    target = "AUTO_LAND"
                self._switch(t, target, "offboard loss")
                self.failsafe_active = self.armed
        if (
            self.autopilot == "ardupilot"
            and self.armed
            and int(self.params.get("FS_GCS_ENABLE", 0)) != 0
            and self.last_gcs_heartbeat is not None
            and t - self.last_gcs_heartbeat > float(self.params.get("FS_GCS_TIMEOUT", 5.0))
            and self.mode != "LAND"
        ):
            if airborne:
                self._event(t, "gcs_failsafe", "GCS heartbeat lost: LAND")
                self._switch(t, "LAND", "GCS failsafe")
                self.failsafe_active = True
            else:
                self.disarm(t, True, False, why="GCS failsafe on the ground")
        if self.autopilot == "px4":
            self._px4_datalink(t)

    def _px4_datalink(self, t: float) -> None:
        """PX4's data-link-loss failsafe: Hold for COM_FAIL_ACT_T, then the NAV_DLL_ACT mode."""
        act = PX4_DATALINK_LOSS_ACTIONS.get(int(self.params.get("NAV_DLL_ACT", 0)))
        pending = self._failsafe_action
        if pending is not None and t >= pending[0]:
            self._failsafe_action = None
            self._switch(t, pending[1], "data link lost")
            return
        if (act is None or not self.armed or self.failsafe_active or self.last_gcs_heartbeat is None
                or t - self.last_gcs_heartbeat <= float(self.params.get("COM_DL_LOSS_T", 10.0))):
            return
        delay = float(self.params.get("COM_FAIL_ACT_T", 5.0))
        self._event(t, "datalink_lost", f"no GCS heartbeat for COM_DL_LOSS_T: Hold for {delay:g} s, then {act}")
        self._switch(t, "AUTO_LOITER", "failsafe hold")
        self.failsafe_active = True
        self._failsafe_action = (t + delay, act)

    def command(self, t: float, dt: float, state: VehicleState, airborne: bool) -> Command:
        """The plant command (true thrust [N], world rate [rad/s]) for the next tick."""
        if not self.armed:
            return Command(0.0, ZERO)
        sp = self.setpoint
        obey = self.in_control_mode() and sp is not None and not self.timed_out
        if obey and sp is not None:
            throttle, rate = self._from_setpoint(sp, state, dt)
        elif not airborne:
            throttle, rate = IDLE_THROTTLE, ZERO
        else:
            throttle, rate = self._fallback(state, dt)
        throttle *= self._spool(t)
        return Command(min(1.0, max(0.0, throttle)) * self.full_thrust_n, rate)

    def _spool(self, t: float) -> float:
        if self.autopilot != "ardupilot":
            return 1.0
        spool = float(self.params.get("MOT_SPOOL_TIME", 0.5))
        return 1.0 if spool <= 0.0 else min(1.0, (t - self.armed_at) / spool)

    def _from_setpoint(self, sp: Setpoint, state: VehicleState, dt: float) -> tuple[float, Vec3]:
        att = state.attitude
        rate = body_frd_rate_to_world(sp.rates_frd, att)
        if sp.attitude_ned_frd is not None:
            rate = add(rate, _attitude_rate(attitude_from_quaternion_ned_frd(sp.attitude_ned_frd), att))
        cos_tilt = att[2][2]
        if self.autopilot == "px4":
            return min(1.0, max(0.0, sp.thrust)), rate
        if int(self.params["GUID_OPTIONS"]) & ap.GUID_OPTIONS_THRUST_BIT:
            throttle = min(1.0, max(0.0, sp.thrust))
            if int(self.params["ATC_ANGLE_BOOST"]) != 0:
                throttle *= min(1.0, max(0.0, 10.0 * cos_tilt)) / min(1.0, max(0.1, cos_tilt))
            return throttle, rate
        vz_target = ap.ardupilot_climb_rate_m_s(sp.thrust, self.params["WPNAV_SPEED_UP"], self.params["WPNAV_SPEED_DN"])
        return self._vertical(state, vz_target, 0.0, 0.0, dt), rate

    def _fallback(self, state: VehicleState, dt: float) -> tuple[float, Vec3]:
        mode = self.mode
        land = mode in ("LAND", "AUTO_LAND", "RTL", "AUTO", "SMART_RTL")
        hold_position = land or mode in ("LOITER", "BRAKE", "POSHOLD", "GUIDED", "POSCTL", "AUTO_LOITER", "AUTO_RTL",
                                         "AUTO_MISSION", "AUTO_READY", "AUTO_TAKEOFF")  # fmt: skip
        if self.timed_out and self.autopilot == "ardupilot":
            hold_position = False  # GUID_TIMEOUT only levels and holds altitude
        if land:
            speed = self.params.get("LAND_SPEED", 50.0) / 100.0 if self.autopilot == "ardupilot" else self.params.get(
                "MPC_LAND_SPEED", 0.7
            )
            vz_target = -float(speed)
            if self.height_agl < FLARE_HEIGHT_M:
                vz_target = max(vz_target, -FLARE_SPEED_M_S)  # final approach: touch down gently
        else:
            vz_target = 0.0
        ax = ay = 0.0
        if hold_position:
            if self._hold_xy is None:
                self._hold_xy = (state.quad_pos[0], state.quad_pos[1])
            ax = 1.0 * (self._hold_xy[0] - state.quad_pos[0]) - 1.8 * state.quad_vel[0]
            ay = 1.0 * (self._hold_xy[1] - state.quad_pos[1]) - 1.8 * state.quad_vel[1]
        else:
            ax, ay = -0.3 * state.quad_vel[0], -0.3 * state.quad_vel[1]  # drag-like: "level"
        limit = 3.0
        h = math.hypot(ax, ay)
        if h > limit:
            ax, ay = ax * limit / h, ay * limit / h
        throttle = self._vertical(state, vz_target, ax, ay, dt)
        g = self.gravity
        n = math.sqrt(ax * ax + ay * ay + g * g)
        r_des = (ax / n, ay / n, g / n)
        r = (state.attitude[0][2], state.attitude[1][2], state.attitude[2][2])
        return throttle, scale(6.0, cross(r, r_des))

    def _vertical(self, state: VehicleState, vz_target: float, ax: float, ay: float, dt: float) -> float:
        """Throttle of the vertical-velocity loop: feed-forward through the hover parameter,
        P on the velocity error, an integrator for the parameter and mass error."""
        err = vz_target - state.quad_vel[2]
        self._vz_integral = max(-5.0, min(5.0, self._vz_integral + 2.0 * err * dt))
        az = 3.0 * err + self._vz_integral
        hover = float(self.params[self.profile.hover_param])
        g = self.gravity
        cos_tilt = max(0.5, state.attitude[2][2])
        return hover * math.sqrt(ax * ax + ay * ay + (g + az) ** 2) / g / cos_tilt * (1.0 if g + az > 0 else 0.0)


def _attitude_rate(target_enu_flu: Mat3, att: Mat3) -> Vec3:
    """World-frame rate that turns ``att`` towards ``target`` (proportional, 6 1/s)."""
    e = matmul(target_enu_flu, transpose(att))  # rotation from current to target, world frame
    return (3.0 * (e[2][1] - e[1][2]), 3.0 * (e[0][2] - e[2][0]), 3.0 * (e[1][0] - e[0][1]))
