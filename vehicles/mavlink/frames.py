"""Frame and unit conversions between the controller and MAVLink — the one place they live.

Controller (``controller/types.py``): world frame ENU (x east, y north, z up) — the autopilot's
local frame seen z up — and body frame FLU (x forward, y left, z up along the thrust);
``attitude`` R maps body FLU to world ENU; angular velocity in the WORLD frame; thrust in N.

MAVLink: local frame NED (x north, y east, z down), body frame FRD (x forward, y right, z down);
quaternions (w, x, y, z) rotate body FRD to local NED (Hamilton convention); body rates in FRD
[rad/s]; collective thrust normalised 0..1.

The two frame changes are reflections that are their own inverse:
``v_ned = T v_enu`` with ``T = [[0,1,0],[1,0,0],[0,0,-1]]`` and ``v_frd = F v_flu`` with
``F = diag(1,-1,-1)``, so ``R_ned_frd = T R_enu_flu F`` and back with the same formula.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from aeromanip.controller.vec3 import Mat3, Vec3, matTvec, matvec

Quaternion = tuple[float, float, float, float]
"""(w, x, y, z), unit."""


# -- vectors -----------------------------------------------------------------------------------
def enu_to_ned(v_enu: Vec3) -> Vec3:
    """A world vector from ENU (z up) to NED (z down)."""
    return (v_enu[1], v_enu[0], -v_enu[2])


def ned_to_enu(v_ned: Vec3) -> Vec3:
    """A world vector from NED (z down) to ENU (z up)."""
    return (v_ned[1], v_ned[0], -v_ned[2])


def flu_to_frd(v_flu: Vec3) -> Vec3:
    """A body vector from FLU (z up) to FRD (z down)."""
    return (v_flu[0], -v_flu[1], -v_flu[2])


def frd_to_flu(v_frd: Vec3) -> Vec3:
    """A body vector from FRD (z down) to FLU (z up)."""
    return (v_frd[0], -v_frd[1], -v_frd[2])


# -- attitude ----------------------------------------------------------------------------------
def attitude_enu_flu_to_ned_frd(attitude_enu_flu: Mat3) -> Mat3:
    """``R_ned_frd = T R_enu_flu F`` (body FRD -> local NED) from the controller's attitude."""
    r = attitude_enu_flu
    # T swaps rows 0/1 and negates row 2; F negates columns 1 and 2.
    rows = (r[1], r[0], (-r[2][0], -r[2][1], -r[2][2]))
    return tuple((row[0], -row[1], -row[2]) for row in rows)  # type: ignore[return-value]


def attitude_ned_frd_to_enu_flu(attitude_ned_frd: Mat3) -> Mat3:
    """``R_enu_flu = T R_ned_frd F`` (body FLU -> world ENU) from a MAVLink attitude."""
    return attitude_enu_flu_to_ned_frd(attitude_ned_frd)


def quaternion_to_matrix(q: Quaternion) -> Mat3:
    """The rotation matrix of the quaternion (w, x, y, z) (normalised first)."""
    w, x, y, z = q
    n = math.sqrt(w * w + x * x + y * y + z * z)
    if not (n > 0.0 and math.isfinite(n)):
        raise ValueError(f"quaternion: not a rotation: {q!r}")
    w, x, y, z = w / n, x / n, y / n, z / n
    return (
        (1.0 - 2.0 * (y * y + z * z), 2.0 * (x * y - w * z), 2.0 * (x * z + w * y)),
        (2.0 * (x * y + w * z), 1.0 - 2.0 * (x * x + z * z), 2.0 * (y * z - w * x)),
        (2.0 * (x * z - w * y), 2.0 * (y * z + w * x), 1.0 - 2.0 * (x * x + y * y)),
    )


def matrix_to_quaternion(m: Mat3) -> Quaternion:
    """The unit quaternion (w, x, y, z), w >= 0, of the rotation matrix ``m`` (Shepperd's method)."""
    (m00, m01, m02), (m10, m11, m12), (m20, m21, m22) = m
    trace = m00 + m11 + m22
    if trace > 0.0:
        s = 2.0 * math.sqrt(1.0 + trace)
        q = (0.25 * s, (m21 - m12) / s, (m02 - m20) / s, (m10 - m01) / s)
    elif m00 > m11 and m00 > m22:
        s = 2.0 * math.sqrt(1.0 + m00 - m11 - m22)
        q = ((m21 - m12) / s, 0.25 * s, (m01 + m10) / s, (m02 + m20) / s)
    elif m11 > m22:
        s = 2.0 * math.sqrt(1.0 + m11 - m00 - m22)
        q = ((m02 - m20) / s, (m01 + m10) / s, 0.25 * s, (m12 + m21) / s)
    else:
        s = 2.0 * math.sqrt(1.0 + m22 - m00 - m11)
        q = ((m10 - m01) / s, (m02 + m20) / s, (m12 + m21) / s, 0.25 * s)
    n = math.sqrt(sum(c * c for c in q))
    sign = -1.0 if q[0] < 0.0 else 1.0
    return (sign * q[0] / n, sign * q[1] / n, sign * q[2] / n, sign * q[3] / n)


def attitude_from_quaternion_ned_frd(q_ned_frd: Quaternion) -> Mat3:
    """The controller's attitude R (FLU -> ENU) from a MAVLink quaternion (FRD -> NED)."""
    return attitude_ned_frd_to_enu_flu(quaternion_to_matrix(q_ned_frd))


def quaternion_ned_frd_from_attitude(attitude_enu_flu: Mat3) -> Quaternion:
    """A MAVLink quaternion (FRD -> NED, w >= 0) from the controller's attitude R."""
    return matrix_to_quaternion(attitude_enu_flu_to_ned_frd(attitude_enu_flu))


def quaternion_norm_error(q: Quaternion) -> float:
    """| ||q|| - 1 |, what an autopilot checks before accepting an attitude quaternion."""
    return abs(math.sqrt(sum(c * c for c in q)) - 1.0)


# -- angular velocity --------------------------------------------------------------------------
def world_rate_to_body_frd(rate_enu: Vec3, attitude_enu_flu: Mat3) -> Vec3:
    """Body FRD rates [rad/s] (MAVLink's roll/pitch/yaw rate) from the world-frame angular
    velocity varpi (ENU) of ``R' = S(varpi) R``: ``omega_flu = R^T varpi``, then FLU -> FRD."""
    return flu_to_frd(matTvec(attitude_enu_flu, rate_enu))


def body_frd_rate_to_world(rate_frd: Vec3, attitude_enu_flu: Mat3) -> Vec3:
    """The world-frame (ENU) angular velocity from body FRD rates: ``varpi = R F omega_frd``."""
    return matvec(attitude_enu_flu, frd_to_flu(rate_frd))


# -- heading -----------------------------------------------------------------------------------
def heading_enu_to_yaw_ned(heading_enu: float) -> float:
    """NED yaw (from north, clockwise) [rad] from the ENU heading (from east, anticlockwise),
    wrapped to (-pi, pi]."""
    return _wrap(0.5 * math.pi - heading_enu)


def yaw_ned_to_heading_enu(yaw_ned: float) -> float:
    """ENU heading [rad] from NED yaw, wrapped to (-pi, pi]."""
    return _wrap(0.5 * math.pi - yaw_ned)


def yaw_ned_from_quaternion(q_ned_frd: Quaternion) -> float:
    """The yaw [rad] (NED: from north, clockwise) of a MAVLink attitude quaternion (FRD -> NED),
    in (-pi, pi]: the heading of the body's forward axis projected on the horizontal."""
    w, x, y, z = q_ned_frd
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def heading_enu_from_quaternion(q_ned_frd: Quaternion) -> float:
    """The controller's heading [rad] (ENU: from east, anticlockwise) of a MAVLink attitude
    quaternion: PX4's yaw 0 (facing north) is pi/2 here."""
    return yaw_ned_to_heading_enu(yaw_ned_from_quaternion(q_ned_frd))


def tilt_from_quaternion(q_ned_frd: Quaternion) -> float:
    """The tilt [rad] of a MAVLink attitude quaternion (FRD -> NED): the angle between the body's
    z axis (down) and NED's down, ``acos(1 - 2 (x^2 + y^2))`` of the unit quaternion."""
    w, x, y, z = q_ned_frd
    n = w * w + x * x + y * y + z * z
    return math.acos(max(-1.0, min(1.0, 1.0 - 2.0 * (x * x + y * y) / n)))


def level_quaternion_ned(yaw_ned: float) -> Quaternion:
    """The MAVLink attitude quaternion (FRD -> NED) of a level vehicle facing ``yaw_ned`` [rad]."""
    return (math.cos(0.5 * yaw_ned), 0.0, 0.0, math.sin(0.5 * yaw_ned))


def angle_difference(a: float, b: float) -> float:
    """``a - b`` wrapped to (-pi, pi] [rad]."""
    return _wrap(a - b)


def _wrap(angle: float) -> float:
    a = math.fmod(angle + math.pi, 2.0 * math.pi)
    if a <= 0.0:
        a += 2.0 * math.pi
    return a - math.pi


# -- thrust ------------------------------------------------------------------------------------
@dataclass(frozen=True)
class HoverCalibration:
    """Newtons <-> normalised thrust through the hover point: ``hover_norm`` holds the mass
    ``mass_cal_kg`` in the air, thrust being linear in the normalised command (the autopilot's
    thrust linearisation, MOT_THST_EXPO / THR_MDL_FAC, makes it so):
    ``thrust_norm = hover_norm * U / (mass_cal_kg * g)``, clamped to [min_norm, max_norm].

    The calibration belongs to the propulsion: it does not change when an object is grasped.
    """

    hover_norm: float
    mass_cal_kg: float
    gravity: float = 9.81
    min_norm: float = 0.0
    max_norm: float = 1.0

    def __post_init__(self) -> None:
        for name in ("hover_norm", "mass_cal_kg", "gravity"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0.0):
                raise ValueError(f"{name}: expected a positive number, got {value!r}")
        if not 0.0 < self.hover_norm < 1.0:
            raise ValueError(f"hover_norm: expected a value in (0, 1), got {self.hover_norm!r}")
        if not 0.0 <= self.min_norm < self.max_norm <= 1.0:
            raise ValueError(
                f"thrust limits: expected 0 <= min_norm < max_norm <= 1, got {self.min_norm}, {self.max_norm}"
            )

    @property
    def newtons_per_unit(self) -> float:
        """Thrust at full normalised command [N] (the linear model's slope)."""
        return self.mass_cal_kg * self.gravity / self.hover_norm

    @property
    def max_thrust_n(self) -> float:
        """Largest thrust the clamp lets through [N]."""
        return self.max_norm * self.newtons_per_unit

    def to_normalised(self, thrust_n: float) -> float:
        """The clamped normalised command for a thrust [N]."""
        u = self.hover_norm * thrust_n / (self.mass_cal_kg * self.gravity)
        return min(self.max_norm, max(self.min_norm, u))

    def to_newtons(self, thrust_norm: float) -> float:
        """The thrust [N] a normalised command produces."""
        return thrust_norm * self.newtons_per_unit

    def hover_fraction(self, total_mass_kg: float) -> float:
        """Normalised thrust needed to hover ``total_mass_kg``: the thrust-margin figure."""
        return self.hover_norm * total_mass_kg / self.mass_cal_kg


# -- Euler angles ------------------------------------------------------------------------------
def euler_ned_frd(attitude_enu_flu: Mat3) -> Vec3:
    """(roll, pitch, yaw) [rad] of the body FRD in local NED, the Z-Y-X (yaw, pitch, roll)
    angles MAVLink's VISION_POSITION_ESTIMATE and ATTITUDE carry, from the controller's
    attitude R."""
    m = attitude_enu_flu_to_ned_frd(attitude_enu_flu)
    return (math.atan2(m[2][1], m[2][2]), -math.asin(max(-1.0, min(1.0, m[2][0]))), math.atan2(m[1][0], m[0][0]))


# -- geodetic (MAVLink's global frame) -----------------------------------------------------------
EARTH_RADIUS_M = 6371000.0
"""Mean Earth radius [m] of the local flat-Earth map (PX4's CONSTANTS_RADIUS_OF_EARTH)."""


@dataclass(frozen=True)
class GeoOrigin:
    """Where a local frame's origin is on Earth: latitude and longitude [deg], altitude above
    mean sea level [m]."""

    latitude_deg: float
    longitude_deg: float
    altitude_m: float


def ned_to_geodetic(origin: GeoOrigin, pos_ned: Vec3) -> tuple[float, float, float]:
    """(latitude [deg], longitude [deg], altitude [m]) of a point ``pos_ned`` [m] from ``origin``
    in its local NED frame (equirectangular map: within 1 mm of the autopilots' own projections
    over a few hundred metres)."""
    east_radius = EARTH_RADIUS_M * math.cos(math.radians(origin.latitude_deg))
    lat = origin.latitude_deg + math.degrees(pos_ned[0] / EARTH_RADIUS_M)
    lon = origin.longitude_deg + math.degrees(pos_ned[1] / east_radius)
    return lat, lon, origin.altitude_m - pos_ned[2]


def geodetic_to_ned(origin: GeoOrigin, latitude_deg: float, longitude_deg: float, altitude_m: float) -> Vec3:
    """The inverse of :func:`ned_to_geodetic`: the local NED position [m] of a geodetic point."""
    east_radius = EARTH_RADIUS_M * math.cos(math.radians(origin.latitude_deg))
    n = math.radians(latitude_deg - origin.latitude_deg) * EARTH_RADIUS_M
    e = math.radians(longitude_deg - origin.longitude_deg) * east_radius
    return (n, e, origin.altitude_m - altitude_m)
