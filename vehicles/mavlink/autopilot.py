"""What the backends and the sim vehicle must know about ArduPilot Copter and PX4 multicopters.

Pure data and functions, no I/O: flight-mode numbers, the parameters that decide how a
``SET_ATTITUDE_TARGET`` stream of body rates and normalised thrust is obeyed, their stock
values, the checks run before arming (each failing with a one-line reason) and the values
``--configure`` sets.

ArduPilot Copter flies the stream in GUIDED_NOGPS (or GUIDED). It reads the thrust field as a
climb-rate demand unless GUID_OPTIONS bit 3 (value 8) is set, multiplies raw thrust by
1/cos(tilt) unless ATC_ANGLE_BOOST = 0, and after GUID_TIMEOUT [s] without a setpoint levels,
zeroes the rates and holds altitude (staying armed, in mode). PX4 accepts OFFBOARD only after the
stream has run at >= 2 Hz for about a second, and after COM_OF_LOSS_T [s] without a setpoint
takes the COM_OBL_RC_ACT action.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Literal

AutopilotName = Literal["ardupilot", "px4"]
AUTOPILOTS: tuple[AutopilotName, ...] = ("ardupilot", "px4")

# MAVLink enum values used here (common.xml)
MAV_AUTOPILOT_ARDUPILOTMEGA = 3
MAV_AUTOPILOT_PX4 = 12
MAV_AUTOPILOT_INVALID = 8
MAV_TYPE_QUADROTOR = 2
MAV_TYPE_GCS = 6
MAV_MODE_FLAG_CUSTOM_MODE_ENABLED = 1
MAV_MODE_FLAG_SAFETY_ARMED = 128
MAV_PARAM_TYPE_UINT8 = 1
MAV_PARAM_TYPE_INT8 = 2
MAV_PARAM_TYPE_UINT16 = 3
MAV_PARAM_TYPE_INT16 = 4
MAV_PARAM_TYPE_UINT32 = 5
MAV_PARAM_TYPE_INT32 = 6
MAV_PARAM_TYPE_REAL32 = 9
FORCE_ARM_MAGIC = 21196
"""MAV_CMD_COMPONENT_ARM_DISARM param2 that forces arming or disarming (also in flight)."""

# SET_ATTITUDE_TARGET type_mask bits
TYPEMASK_ROLL_RATE_IGNORE = 1
TYPEMASK_PITCH_RATE_IGNORE = 2
TYPEMASK_YAW_RATE_IGNORE = 4
TYPEMASK_RATES_IGNORE = 7
TYPEMASK_THROTTLE_IGNORE = 64
TYPEMASK_ATTITUDE_IGNORE = 128
RATES_AND_THRUST_TYPE_MASK = TYPEMASK_ATTITUDE_IGNORE
"""type_mask 128: attitude ignored; body rates (FRD, rad/s) and normalised thrust used."""

INTEGER_PARAM_TYPES = frozenset({MAV_PARAM_TYPE_UINT8, MAV_PARAM_TYPE_INT8, MAV_PARAM_TYPE_UINT16,
                                  MAV_PARAM_TYPE_INT16, MAV_PARAM_TYPE_UINT32, MAV_PARAM_TYPE_INT32})
"""MAV_PARAM_TYPE values of integer parameters (the rest, REAL32/REAL64, are floats)."""

GUID_OPTIONS_THRUST_BIT = 8
"""GUID_OPTIONS bit 3: SET_ATTITUDE_TARGET thrust is thrust, not a climb rate."""
PX4_RCL_EXCEPT_OFFBOARD_BIT = 4
"""COM_RCL_EXCEPT bit 2: ignore RC loss in OFFBOARD."""


# -- flight modes ------------------------------------------------------------------------------
ARDUCOPTER_MODES: dict[str, int] = {
    "STABILIZE": 0, "ACRO": 1, "ALT_HOLD": 2, "AUTO": 3, "GUIDED": 4, "LOITER": 5, "RTL": 6,
    "CIRCLE": 7, "LAND": 9, "DRIFT": 11, "SPORT": 13, "POSHOLD": 16, "BRAKE": 17,
    "GUIDED_NOGPS": 20, "SMART_RTL": 21,
}  # fmt: skip

PX4_MODES: dict[str, tuple[int, int]] = {
    "MANUAL": (1, 0), "ALTCTL": (2, 0), "POSCTL": (3, 0), "AUTO_READY": (4, 1),
    "AUTO_TAKEOFF": (4, 2), "AUTO_LOITER": (4, 3), "AUTO_MISSION": (4, 4), "AUTO_RTL": (4, 5),
    "AUTO_LAND": (4, 6), "ACRO": (5, 0), "OFFBOARD": (6, 0), "STABILIZED": (7, 0),
}  # fmt: skip
"""PX4 (main mode, sub mode); ``custom_mode = main << 16 | sub << 24``."""

PX4_OFFBOARD_LOSS_ACTIONS: dict[int, str] = {
    0: "POSCTL", 1: "ALTCTL", 2: "MANUAL", 3: "AUTO_RTL", 4: "AUTO_LAND", 5: "AUTO_LOITER",
    6: "TERMINATE", 7: "DISARM",
}  # fmt: skip
"""COM_OBL_RC_ACT values and the mode PX4 switches to."""


class ModeError(ValueError):
    """An unknown flight-mode name or number."""


def custom_mode(autopilot: AutopilotName, mode: str) -> int:
    """The HEARTBEAT ``custom_mode`` of a named mode."""
    name = mode.upper()
    if autopilot == "ardupilot":
        if name not in ARDUCOPTER_MODES:
            raise ModeError(f"unknown ArduCopter mode {mode!r} (known: {', '.join(ARDUCOPTER_MODES)})")
        return ARDUCOPTER_MODES[name]
    if name not in PX4_MODES:
        raise ModeError(f"unknown PX4 mode {mode!r} (known: {', '.join(PX4_MODES)})")
    main, sub = PX4_MODES[name]
    return (main << 16) | (sub << 24)


def mode_name(autopilot: AutopilotName, custom: int) -> str:
    """The name of a HEARTBEAT ``custom_mode`` ("MODE(n)" when unknown)."""
    if autopilot == "ardupilot":
        for name, number in ARDUCOPTER_MODES.items():
            if number == custom:
                return name
        return f"MODE({custom})"
    main, sub = (custom >> 16) & 0xFF, (custom >> 24) & 0xFF
    for name, (m, s) in PX4_MODES.items():
        if m == main and (s == sub or (m != 4 and sub == 0)):
            return name
    return f"MODE({main},{sub})"


def set_mode_params(autopilot: AutopilotName, mode: str) -> tuple[float, float, float]:
    """(param1, param2, param3) of MAV_CMD_DO_SET_MODE for a named mode."""
    number = custom_mode(autopilot, mode)
    if autopilot == "ardupilot":
        return (float(MAV_MODE_FLAG_CUSTOM_MODE_ENABLED), float(number), 0.0)
    return (float(MAV_MODE_FLAG_CUSTOM_MODE_ENABLED), float((number >> 16) & 0xFF), float((number >> 24) & 0xFF))


def custom_mode_from_set_mode(autopilot: AutopilotName, param2: float, param3: float) -> int:
    """The ``custom_mode`` a MAV_CMD_DO_SET_MODE (or SET_MODE) asks for."""
    if autopilot == "ardupilot":
        return int(param2)
    return (int(param2) << 16) | (int(param3) << 24)


# -- parameter encoding ------------------------------------------------------------------------
def encode_param_value(autopilot: AutopilotName, value: float, param_type: int) -> float:
    """The float put in PARAM_VALUE/PARAM_SET's ``param_value``: PX4 copies integer bits into the
    float (byte-wise encoding); ArduPilot casts (C-style)."""
    if autopilot == "px4" and param_type in INTEGER_PARAM_TYPES:
        return struct.unpack("<f", struct.pack("<i", int(value)))[0]
    return float(value)


def decode_param_value(autopilot: AutopilotName, raw: float, param_type: int) -> float:
    """The parameter's value from ``param_value`` (inverse of :func:`encode_param_value`)."""
    if autopilot == "px4" and param_type in INTEGER_PARAM_TYPES:
        return float(struct.unpack("<i", struct.pack("<f", raw))[0])
    return float(raw)


# -- profiles ----------------------------------------------------------------------------------
@dataclass(frozen=True)
class ParamSpec:
    """A parameter the backends read or the sim vehicle serves: its MAVLink type (what the
    checked firmware reports in PARAM_VALUE; the backends read and set each parameter with the
    type the vehicle reports, this one is the sim vehicle's), the value it has on a stock
    autopilot and on one configured for this project, and whether a firmware may lack it
    (``optional``: a missing one is a warning, not a refusal)."""

    name: str
    param_type: int
    stock: float
    configured: float
    optional: bool = False


@dataclass(frozen=True)
class AutopilotProfile:
    """How one autopilot flies a body-rate + thrust stream.

    control_modes: modes in which SET_ATTITUDE_TARGET is obeyed; control_mode: the one the backend
    selects; hold_mode / land_mode: the failsafe actions; failsafe_modes: the modes the autopilot's
    own failsafes switch to that end on the ground (ArduCopter's FS_GCS_ENABLE / FS_OPTIONS actions
    land, RTL, SmartRTL; PX4's NAV_DLL_ACT / COM_OBL_RC_ACT land and return): a switch to one of them
    is the autopilot landing the vehicle, not a pilot taking it over; hover_param: the hover-thrust
    calibration; timeout_param: setpoint-loss timeout [s]; stream_before_mode_s: how long the
    stream must already run before the control mode is accepted; gripper_texts: the STATUSTEXT
    with which the autopilot reports that its gripper has grabbed / released (None: it reports
    nothing but the COMMAND_ACK); checked_versions: the firmware this profile was checked against;
    spool_up_s: from arming until the motors follow the thrust setpoint, which the take-off's
    ground phase waits out before it ramps (ArduCopter: its 2 s arming delay, then MOT_SPOOL_TIME
    0.5 s; PX4: COM_SPOOLUP_TIME 1 s). level_params: where the level-horizon calibration
    (MAV_CMD_PREFLIGHT_CALIBRATION, param5 = 2) puts its roll and pitch offsets, and their unit;
    level_texts: the STATUSTEXT prefixes with which the autopilot reports that calibration done /
    failed (None: its COMMAND_ACK comes at the end and is the outcome). clock_max_lead_s: the
    bound on how far the runner's estimate of the vehicle clock may run ahead of the newest
    sample's mapping (:class:`~aeromanip.vehicles.mavlink.telemetry.VehicleClock`; None: none).
    """

    name: AutopilotName
    mav_autopilot: int
    control_modes: tuple[str, ...]
    control_mode: str
    hold_mode: str
    land_mode: str
    failsafe_modes: tuple[str, ...]
    hover_param: str
    timeout_param: str
    stream_before_mode_s: float
    params: tuple[ParamSpec, ...]
    spool_up_s: float = 0.0
    gripper_texts: tuple[str, str] | None = None
    checked_versions: str = ""
    level_params: tuple[str, str, str] = ("", "", "")
    level_texts: tuple[str, str] | None = None
    clock_max_lead_s: float | None = None

    def param(self, name: str) -> ParamSpec:
        for spec in self.params:
            if spec.name == name:
                return spec
        raise KeyError(name)

    def boot_values(self, stock: bool) -> dict[str, float]:
        """The values a freshly booted autopilot has: stock or configured."""
        return {p.name: (p.stock if stock else p.configured) for p in self.params}

    @property
    def checked_params(self) -> tuple[str, ...]:
        """The parameters :func:`check_params` needs."""
        return tuple(p.name for p in self.params)


_I8, _I16, _I32, _F = MAV_PARAM_TYPE_INT8, MAV_PARAM_TYPE_INT16, MAV_PARAM_TYPE_INT32, MAV_PARAM_TYPE_REAL32

ARDUPILOT = AutopilotProfile(
    name="ardupilot",
    mav_autopilot=MAV_AUTOPILOT_ARDUPILOTMEGA,
    control_modes=("GUIDED", "GUIDED_NOGPS"),
    control_mode="GUIDED_NOGPS",
    hold_mode="LOITER",
    land_mode="LAND",
    failsafe_modes=("LAND", "RTL", "SMART_RTL"),
    hover_param="MOT_THST_HOVER",
    timeout_param="GUID_TIMEOUT",
    stream_before_mode_s=0.0,
    spool_up_s=2.5,
    params=(
        ParamSpec("GUID_OPTIONS", _I32, 0, GUID_OPTIONS_THRUST_BIT),
        ParamSpec("ATC_ANGLE_BOOST", _I8, 1, 0),
        ParamSpec("GUID_TIMEOUT", _F, 3.0, 3.0),
        ParamSpec("MOT_THST_HOVER", _F, 0.35, 0.35),
        ParamSpec("MOT_HOVER_LEARN", _I8, 2, 2, optional=True),
        ParamSpec("MOT_SPOOL_TIME", _F, 0.5, 0.5, optional=True),
        ParamSpec("WPNAV_SPEED_UP", _F, 250.0, 250.0, optional=True),
        ParamSpec("WPNAV_SPEED_DN", _F, 150.0, 150.0, optional=True),
        ParamSpec("LAND_SPEED", _I16, 50, 50, optional=True),
        ParamSpec("FS_GCS_ENABLE", _I8, 0, 5),
        ParamSpec("FS_GCS_TIMEOUT", _F, 5.0, 5.0, optional=True),
        ParamSpec("SYSID_MYGCS", _I16, 255, 255),
    ),
    gripper_texts=("Gripper load grabbed", "Gripper load released"),
    checked_versions="ArduCopter 4.7.0-dev (master b449d4b69f87, 2026-02-08), SITL",
    # the accelerometer trim: the gyros calibrated, then 0.5 s of samples, answered when done
    level_params=("AHRS_TRIM_X", "AHRS_TRIM_Y", "rad"),
)

PX4 = AutopilotProfile(
    name="px4",
    mav_autopilot=MAV_AUTOPILOT_PX4,
    control_modes=("OFFBOARD",),
    control_mode="OFFBOARD",
    hold_mode="AUTO_LOITER",
    land_mode="AUTO_LAND",
    failsafe_modes=("AUTO_LAND", "AUTO_RTL"),
    hover_param="MPC_THR_HOVER",
    timeout_param="COM_OF_LOSS_T",
    stream_before_mode_s=1.0,
    spool_up_s=1.0,
    # 50 ms: over our bridge PX4's lockstep never makes lost time up (its pacing restarts the
    # schedule), and the clock estimate ran ahead of it (stall-watchdog aborts, 1-3 in 7-12 flights;
    # none in 7 with the bound). Harmless on a vehicle with a steady clock: its newest sample is late
    # only by the transport.
    clock_max_lead_s=0.05,
    params=(
        ParamSpec("COM_OF_LOSS_T", _F, 1.0, 1.0),
        ParamSpec("COM_OBL_RC_ACT", _I32, 0, 4),
        ParamSpec("COM_RCL_EXCEPT", _I32, 0, PX4_RCL_EXCEPT_OFFBOARD_BIT, optional=True),
        ParamSpec("NAV_DLL_ACT", _I32, 0, 3, optional=True),
        ParamSpec("MPC_THR_HOVER", _F, 0.5, 0.5),
        ParamSpec("MPC_LAND_SPEED", _F, 0.7, 0.7, optional=True),
    ),
    checked_versions="PX4 main 02e73e3b6f48 (2026-03-02, ~v1.17 alpha), SITL with SIH; MPC_USE_HTE, which older "
                     "releases have, was removed upstream in 2025 (the hover-thrust estimator is then always used)",
    # commander's level calibration (a worker thread: ACCEPTED at once, the outcome in its texts):
    # 0.5 s of the attitude estimate, repeated while it moves, into the board's rotation offsets
    level_params=("SENS_BOARD_X_OFF", "SENS_BOARD_Y_OFF", "deg"),
    level_texts=("[cal] calibration done: level", "[cal] calibration failed: level"),
)

PROFILES: dict[AutopilotName, AutopilotProfile] = {"ardupilot": ARDUPILOT, "px4": PX4}


def profile(autopilot: str) -> AutopilotProfile:
    """The profile of ``autopilot`` ("ardupilot" or "px4")."""
    try:
        return PROFILES[autopilot]  # type: ignore[index]
    except KeyError:
        raise ModeError(f"unknown autopilot {autopilot!r} (expected ardupilot or px4)") from None


def autopilot_from_heartbeat(mav_autopilot: int) -> AutopilotName | None:
    """The autopilot a HEARTBEAT's ``autopilot`` field names, None for others."""
    if mav_autopilot == MAV_AUTOPILOT_ARDUPILOTMEGA:
        return "ardupilot"
    if mav_autopilot == MAV_AUTOPILOT_PX4:
        return "px4"
    return None


# -- pre-arm parameter checks ------------------------------------------------------------------
MAX_SETPOINT_TIMEOUT_S = 3.0
"""Longest setpoint-loss timeout accepted on ArduPilot (GUID_TIMEOUT): a dead link must not keep a
stale command longer. ArduPilot obeys the last setpoint for the whole timeout."""
MAX_OFFBOARD_LOSS_S = 1.0
"""Longest COM_OF_LOSS_T accepted on PX4 (its stock value): PX4 holds the last setpoint that long."""
PX4_SAFE_OFFBOARD_LOSS_ACTIONS = (4, 5)
"""COM_OBL_RC_ACT values that stay where the vehicle is (land, hold); the others fall back to a
return (RTL climbs to RTL_RETURN_ALT: stock 0, position mode, becomes RTL without a pilot)."""


@dataclass(frozen=True)
class ParamFinding:
    """One parameter check's result: ``fatal`` refuses arming; ``fix`` is what --configure sets
    (None: nothing to set); ``readable`` False when the parameter could not be read at all."""

    name: str
    message: str
    fatal: bool
    fix: float | None = None
    readable: bool = True


def check_params(autopilot: AutopilotName, values: Mapping[str, float], gcs_system_id: int) -> list[ParamFinding]:
    """The findings for the parameters read from the autopilot (empty: all good).

    ``gcs_system_id`` is the backend's MAVLink system id (its heartbeats keep ArduPilot's GCS
    failsafe quiet only when it equals SYSID_MYGCS).
    """
    prof = profile(autopilot)
    missing = [p for p in prof.params if p.name not in values or not math.isfinite(values[p.name])]
    findings = [ParamFinding(p.name, f"{p.name}: not on this firmware (optional: not checked)", False, readable=False)
                if p.optional else
                ParamFinding(p.name, f"{p.name}: could not be read from the autopilot", True, readable=False)
                for p in missing]  # fmt: skip
    missing_names = {p.name for p in missing}
    have = {k: v for k, v in values.items() if k not in missing_names}
    if autopilot == "ardupilot":
        findings += _check_ardupilot(have, gcs_system_id)
    else:
        findings += _check_px4(have)
    return findings


def _check_ardupilot(v: Mapping[str, float], gcs_system_id: int) -> list[ParamFinding]:
    out: list[ParamFinding] = []
    if "GUID_OPTIONS" in v:
        opts = int(v["GUID_OPTIONS"])
        if not opts & GUID_OPTIONS_THRUST_BIT:
            out.append(ParamFinding(
                "GUID_OPTIONS",
                f"GUID_OPTIONS = {opts}: bit 3 (value 8) is not set, so ArduPilot reads the thrust as a "
                f"climb rate; set GUID_OPTIONS = {opts | GUID_OPTIONS_THRUST_BIT}",
                True, float(opts | GUID_OPTIONS_THRUST_BIT)))  # fmt: skip
    if "ATC_ANGLE_BOOST" in v and int(v["ATC_ANGLE_BOOST"]) != 0:
        out.append(ParamFinding(
            "ATC_ANGLE_BOOST",
            f"ATC_ANGLE_BOOST = {int(v['ATC_ANGLE_BOOST'])}: ArduPilot would scale the thrust by 1/cos(tilt); "
            "set ATC_ANGLE_BOOST = 0",
            True, 0.0))  # fmt: skip
    if "GUID_TIMEOUT" in v and not 0.0 < v["GUID_TIMEOUT"] <= MAX_SETPOINT_TIMEOUT_S:
        out.append(ParamFinding(
            "GUID_TIMEOUT",
            f"GUID_TIMEOUT = {v['GUID_TIMEOUT']:g} s: a lost stream must stop being obeyed within "
            f"{MAX_SETPOINT_TIMEOUT_S:g} s; set GUID_TIMEOUT = 1",
            True, 1.0))  # fmt: skip
    if "MOT_THST_HOVER" in v and not 0.125 <= v["MOT_THST_HOVER"] <= 0.6875:
        out.append(ParamFinding(
            "MOT_THST_HOVER",
            f"MOT_THST_HOVER = {v['MOT_THST_HOVER']:g} is outside ArduPilot's range 0.125..0.6875: "
            "calibrate the hover thrust",
            True))  # fmt: skip
    if "FS_GCS_ENABLE" in v and int(v["FS_GCS_ENABLE"]) == 0:
        out.append(ParamFinding(
            "FS_GCS_ENABLE",
            "FS_GCS_ENABLE = 0: a dead link only levels and holds altitude; set FS_GCS_ENABLE = 5 (land)",
            False, 5.0))  # fmt: skip
    if "SYSID_MYGCS" in v and int(v["SYSID_MYGCS"]) != gcs_system_id:
        out.append(ParamFinding(
            "SYSID_MYGCS",
            f"SYSID_MYGCS = {int(v['SYSID_MYGCS'])} but this ground station is system {gcs_system_id}: "
            "its heartbeats do not count for the GCS failsafe",
            False, float(gcs_system_id)))  # fmt: skip
    return out


def _check_px4(v: Mapping[str, float]) -> list[ParamFinding]:
    out: list[ParamFinding] = []
    if "COM_OF_LOSS_T" in v and not 0.0 < v["COM_OF_LOSS_T"] <= MAX_OFFBOARD_LOSS_S:
        out.append(ParamFinding(
            "COM_OF_LOSS_T",
            f"COM_OF_LOSS_T = {v['COM_OF_LOSS_T']:g} s: a lost stream must end OFFBOARD within "
            f"{MAX_OFFBOARD_LOSS_S:g} s; set COM_OF_LOSS_T = 1",
            True, 1.0))  # fmt: skip
    if "COM_OBL_RC_ACT" in v:
        act = int(v["COM_OBL_RC_ACT"])
        action = PX4_OFFBOARD_LOSS_ACTIONS.get(act, f"unknown ({act})")
        if act not in PX4_SAFE_OFFBOARD_LOSS_ACTIONS:
            out.append(ParamFinding(
                "COM_OBL_RC_ACT",
                f"COM_OBL_RC_ACT = {act}: offboard loss would switch to {action}, which climbs to the return altitude "
                "without a pilot; set 4 (land) or 5 (hold)",
                True, 4.0))  # fmt: skip
    if "MPC_THR_HOVER" in v and not 0.1 <= v["MPC_THR_HOVER"] <= 0.8:
        out.append(ParamFinding(
            "MPC_THR_HOVER",
            f"MPC_THR_HOVER = {v['MPC_THR_HOVER']:g} is outside PX4's range 0.1..0.8: calibrate the hover thrust",
            True))  # fmt: skip
    if "COM_RCL_EXCEPT" in v and not int(v["COM_RCL_EXCEPT"]) & PX4_RCL_EXCEPT_OFFBOARD_BIT:
        rcl = int(v["COM_RCL_EXCEPT"])
        out.append(ParamFinding(
            "COM_RCL_EXCEPT",
            f"COM_RCL_EXCEPT = {rcl}: RC loss ends OFFBOARD; without RC set COM_RCL_EXCEPT = "
            f"{rcl | PX4_RCL_EXCEPT_OFFBOARD_BIT}",
            False, float(rcl | PX4_RCL_EXCEPT_OFFBOARD_BIT)))  # fmt: skip
    if "NAV_DLL_ACT" in v and int(v["NAV_DLL_ACT"]) == 0:
        out.append(ParamFinding(
            "NAV_DLL_ACT",
            "NAV_DLL_ACT = 0: losing the ground station's heartbeats does nothing; set NAV_DLL_ACT = 3 (land)",
            False, 3.0))  # fmt: skip
    return out


def ardupilot_climb_rate_m_s(thrust: float, speed_up_cm_s: float, speed_down_cm_s: float) -> float:
    """The climb rate [m/s, up] ArduPilot demands from SET_ATTITUDE_TARGET's thrust when GUID_OPTIONS
    bit 3 is clear: 0.5 holds, 1 climbs at WPNAV_SPEED_UP, 0 descends at WPNAV_SPEED_DN."""
    t = min(1.0, max(0.0, thrust))
    if t >= 0.5:
        return (t - 0.5) * 2.0 * speed_up_cm_s / 100.0
    return -(0.5 - t) * 2.0 * speed_down_cm_s / 100.0
