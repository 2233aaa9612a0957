"""Pre-flight checks of a MAVLink vehicle, each failing with a one-line reason.

Pure: the backend gathers a :class:`LinkSnapshot` (what it has observed on the link) and this
module judges it against :class:`PreflightLimits` (from the mission file) and the autopilot's
parameter rules (``vehicles/mavlink/autopilot.py``). Every finding carries a
:class:`PreflightCode`, so that a caller decides by code (e.g. wait while only the streams are
not ready: :attr:`PreflightReport.waiting_for_streams`), never by the message's words.
"""

from __future__ import annotations

import enum
import math
from collections.abc import Mapping
from dataclasses import dataclass, field

from aeromanip.controller.vec3 import Vec3
from aeromanip.vehicles.mavlink import autopilot as ap
from aeromanip.vehicles.mavlink.frames import HoverCalibration, angle_difference

HOME_HORIZONTAL_TOLERANCE_M = 0.3
HOME_VERTICAL_TOLERANCE_M = 0.15
HEADING_TOLERANCE_RAD = math.radians(10.0)


@dataclass(frozen=True)
class PreflightLimits:
    """Limits the vehicle must satisfy before arming.

    heaviest_total_mass_kg: vehicle + gripper + heaviest object [kg] (None: skip the margin
    check); max_hover_fraction: largest hover thrust / max thrust with that mass;
    geofence_min_enu / geofence_max_enu: box corners in the mission (local ENU) frame [m];
    min_battery_fraction: 0..1 (None: skip); max_heartbeat_age_s, max_state_age_s: freshness;
    min_rate_fraction: the state streams must arrive at this fraction of the requested rate;
    home_enu / home_heading: where the mission says the vehicle stands and faces (``world.home``,
    ``world.home_heading``; None: not checked), within ``home_horizontal_m`` / ``home_vertical_m``
    and ``heading_tolerance_rad``; ground_z: the mission's ground (``world.ground_z``), for the
    suggestion when the vehicle stands elsewhere.
    """

    heaviest_total_mass_kg: float | None = None
    max_hover_fraction: float = 0.7
    geofence_min_enu: Vec3 | None = None
    geofence_max_enu: Vec3 | None = None
    min_battery_fraction: float | None = None
    max_heartbeat_age_s: float = 2.0
    max_state_age_s: float = 0.25
    min_rate_fraction: float = 0.7
    home_enu: Vec3 | None = None
    home_heading: float | None = None
    ground_z: float = 0.0
    home_horizontal_m: float = HOME_HORIZONTAL_TOLERANCE_M
    home_vertical_m: float = HOME_VERTICAL_TOLERANCE_M
    heading_tolerance_rad: float = HEADING_TOLERANCE_RAD


@dataclass(frozen=True)
class LinkSnapshot:
    """What a backend has observed: ages [s] (None: never received), measured stream rates [Hz],
    the position and heading [rad] in the mission frame, the battery, the parameters read."""

    heartbeat_age_s: float | None
    position_age_s: float | None
    attitude_age_s: float | None
    position_rate_hz: float
    attitude_rate_hz: float
    expected_rate_hz: float
    position_enu: Vec3 | None
    battery_fraction: float | None
    armed: bool
    params: Mapping[str, float] = field(default_factory=dict)
    heading_enu: float | None = None


class PreflightCode(enum.Enum):
    """What a pre-flight finding is about (the message says it in words)."""

    HEARTBEAT_STALE = "heartbeat_stale"
    """No heartbeat from the autopilot, or none recently."""
    STREAM_MISSING = "stream_missing"
    """A state stream (LOCAL_POSITION_NED, ATTITUDE_QUATERNION) has never arrived."""
    STREAM_STALE = "stream_stale"
    """A state stream stopped arriving."""
    STREAM_SLOW = "stream_slow"
    """A state stream arrives below the requested rate."""
    BATTERY_MISSING = "battery_missing"
    """No battery state received (SYS_STATUS)."""
    BATTERY_LOW = "battery_low"
    PARAM_UNREADABLE = "param_unreadable"
    """A parameter the checks need could not be read (a warning for an optional one, which a
    firmware version may lack)."""
    PARAM_VALUE = "param_value"
    """A parameter has a value the backend cannot fly with (``--configure`` may fix it)."""
    PARAM_ADVICE = "param_advice"
    """A parameter value that works but is not recommended (a warning)."""
    THRUST_MARGIN = "thrust_margin"
    GEOFENCE = "geofence"
    """The vehicle stands outside the geofence."""
    NOT_AT_HOME = "not_at_home"
    """The vehicle does not stand at ``world.home`` or does not face ``world.home_heading``."""
    ALREADY_ARMED = "already_armed"
    """The vehicle is armed before the runner arms it (a warning)."""


WAITING_CODES = frozenset({PreflightCode.HEARTBEAT_STALE, PreflightCode.STREAM_MISSING, PreflightCode.STREAM_STALE,
                           PreflightCode.STREAM_SLOW, PreflightCode.BATTERY_MISSING})  # fmt: skip
"""Findings that time cures: the streams are not ready yet (the estimator can take ~30 s after boot)."""


@dataclass(frozen=True)
class PreflightFinding:
    """One check's finding: its code, a one-line message, and the parameter it is about (if any)."""

    code: PreflightCode
    message: str
    param: str | None = None


@dataclass(frozen=True)
class PreflightReport:
    """errors refuse arming; warnings are printed; fixes are what ``--configure`` would set."""

    errors: tuple[PreflightFinding, ...]
    warnings: tuple[PreflightFinding, ...]
    fixes: Mapping[str, float]

    @property
    def ok(self) -> bool:
        return not self.errors

    @property
    def waiting_for_streams(self) -> bool:
        """Refused only for streams that are not ready yet (worth checking again a little later)."""
        return bool(self.errors) and all(e.code in WAITING_CODES for e in self.errors)

    def summary(self) -> str:
        """One line: the first error and how many more."""
        if not self.errors:
            return "pre-flight checks passed"
        more = f" (+{len(self.errors) - 1} more)" if len(self.errors) > 1 else ""
        return f"{self.errors[0].message}{more}"


class PreflightError(RuntimeError):
    """Arming refused; ``report`` holds every reason, ``str()`` is one line."""

    def __init__(self, report: PreflightReport) -> None:
        super().__init__(f"arming refused: {report.summary()}")
        self.report = report


def _stream_problem(what: str, age: float | None, rate: float, expected: float,
                    limits: PreflightLimits) -> PreflightFinding | None:  # fmt: skip
    if age is None:
        return PreflightFinding(PreflightCode.STREAM_MISSING,
                                f"no {what} received: is the estimator's position valid and the stream requested?")
    if age > limits.max_state_age_s:
        return PreflightFinding(PreflightCode.STREAM_STALE,
                                f"{what} is stale ({age:.2f} s old, limit {limits.max_state_age_s:g} s)")
    if rate < limits.min_rate_fraction * expected:
        return PreflightFinding(PreflightCode.STREAM_SLOW,
                                f"{what} arrives at {rate:.1f} Hz, below {limits.min_rate_fraction * expected:.1f} Hz")
    return None


def preflight_report(
    autopilot: ap.AutopilotName,
    snap: LinkSnapshot,
    limits: PreflightLimits,
    calibration: HoverCalibration | None,
    gcs_system_id: int,
) -> PreflightReport:
    """Judge ``snap``; see :class:`PreflightReport`."""
    errors: list[PreflightFinding] = []
    warnings: list[PreflightFinding] = []
    if snap.heartbeat_age_s is None or snap.heartbeat_age_s > limits.max_heartbeat_age_s:
        seen = "none" if snap.heartbeat_age_s is None else f"{snap.heartbeat_age_s:.1f} s old"
        errors.append(PreflightFinding(PreflightCode.HEARTBEAT_STALE,
                                       f"heartbeat not fresh ({seen}, limit {limits.max_heartbeat_age_s:g} s)"))
    for what, age, rate in (
        ("LOCAL_POSITION_NED", snap.position_age_s, snap.position_rate_hz),
        ("ATTITUDE_QUATERNION", snap.attitude_age_s, snap.attitude_rate_hz),
    ):
        problem = _stream_problem(what, age, rate, snap.expected_rate_hz, limits)
        if problem:
            errors.append(problem)
    if snap.armed:
        warnings.append(PreflightFinding(PreflightCode.ALREADY_ARMED, "the vehicle is already armed"))
    findings = ap.check_params(autopilot, snap.params, gcs_system_id)
    fixes = {f.name: f.fix for f in findings if f.fix is not None}
    for f in findings:
        if not f.readable:
            found = PreflightFinding(PreflightCode.PARAM_UNREADABLE, f.message, f.name)
            (errors if f.fatal else warnings).append(found)
        elif f.fatal:
            errors.append(PreflightFinding(PreflightCode.PARAM_VALUE, f.message, f.name))
        else:
            warnings.append(PreflightFinding(PreflightCode.PARAM_ADVICE, f.message, f.name))
    if calibration is not None and limits.heaviest_total_mass_kg is not None:
        frac = calibration.hover_fraction(limits.heaviest_total_mass_kg)
        if frac > limits.max_hover_fraction:
            errors.append(PreflightFinding(PreflightCode.THRUST_MARGIN,
                f"thrust margin: hovering {limits.heaviest_total_mass_kg:g} kg needs {frac:.2f} of full thrust, "
                f"above the limit {limits.max_hover_fraction:g}"))  # fmt: skip
    if snap.position_enu is not None and limits.geofence_min_enu is not None and limits.geofence_max_enu is not None:
        lo, hi, p = limits.geofence_min_enu, limits.geofence_max_enu, snap.position_enu
        if not all(lo[i] <= p[i] <= hi[i] for i in range(3)):
            errors.append(PreflightFinding(PreflightCode.GEOFENCE,
                f"outside the geofence: at ({p[0]:.2f}, {p[1]:.2f}, {p[2]:.2f}) m, fence "
                f"({lo[0]:g}, {lo[1]:g}, {lo[2]:g})..({hi[0]:g}, {hi[1]:g}, {hi[2]:g}) m"))  # fmt: skip
    home = home_finding(snap, limits)
    if home is not None:
        errors.append(home)
    if limits.min_battery_fraction is not None:
        if snap.battery_fraction is None:
            errors.append(PreflightFinding(PreflightCode.BATTERY_MISSING, "no battery state received (SYS_STATUS)"))
        elif snap.battery_fraction < limits.min_battery_fraction:
            errors.append(PreflightFinding(PreflightCode.BATTERY_LOW,
                f"battery at {100 * snap.battery_fraction:.0f} %, below {100 * limits.min_battery_fraction:.0f} %"))
    return PreflightReport(tuple(errors), tuple(warnings), fixes)


def home_finding(snap: LinkSnapshot, limits: PreflightLimits) -> PreflightFinding | None:
    """The vehicle must stand at the mission's home and face its heading (the mission frame is the
    autopilot's local frame: a vehicle elsewhere would fly the whole mission shifted, a heading off
    by 90 degrees turns at take-off). One line with the measured values to paste; where the
    vehicle stands higher or lower than home, a ``ground_z`` that keeps the mission's stand height
    (home z - ground_z) under the measured home."""
    if limits.home_enu is None or snap.position_enu is None:
        return None
    p, home = snap.position_enu, limits.home_enu
    off_h = math.hypot(p[0] - home[0], p[1] - home[1])
    off_v = p[2] - home[2]
    problems = []
    if off_h > limits.home_horizontal_m:
        problems.append(f"{off_h:.2f} m from world.home horizontally (limit {limits.home_horizontal_m:g} m)")
    if abs(off_v) > limits.home_vertical_m:
        problems.append(f"{off_v:+.2f} m from it vertically (limit {limits.home_vertical_m:g} m)")
    heading = snap.heading_enu
    if limits.home_heading is not None and heading is not None:
        off_psi = angle_difference(heading, limits.home_heading)
        if abs(off_psi) > limits.heading_tolerance_rad:
            problems.append(f"heading {heading:.3f} rad, {math.degrees(off_psi):+.0f} deg from world.home_heading "
                            f"{limits.home_heading:g} (limit {math.degrees(limits.heading_tolerance_rad):.0f} deg)")
    if not problems:
        return None
    paste = f"home: [{p[0]:.3f}, {p[1]:.3f}, {p[2]:.3f}]"
    if heading is not None:
        paste += f", home_heading: {heading:.3f}"
    ground = p[2] - (home[2] - limits.ground_z)
    if abs(off_v) > limits.home_vertical_m and abs(ground) > 0.005:
        paste += f", ground_z: {ground:.3f}"
    return PreflightFinding(PreflightCode.NOT_AT_HOME,
                            f"not at home: the vehicle stands at ({p[0]:.2f}, {p[1]:.2f}, {p[2]:.2f}) m, "
                            f"{'; '.join(problems)}: put it there, or set in world: {paste}")
