"""Smooth references for the mission: rest-to-rest segments, link-direction blends and the time
warp behind the tolerance gate.

Every segment is C^3 (position, velocity, acceleration and jerk continuous): the controller feeds
forward p*_cm'' and p*_cm''' (spec §6, §12). A rest-to-rest segment uses the septic
``s(u) = 35u^4 - 84u^5 + 70u^6 - 20u^7``, whose first three derivatives vanish at both ends, so
consecutive segments join with all derivatives up to order 3 equal (to zero).

The gate pauses a descent by slowing its *progress* ``sigma(t)`` rather than freezing the time:
``sigma' = lam`` and ``lam`` follows a target (1 run, 0 stop) through a critically damped
third-order filter, so ``sigma`` is C^3 and so is ``path(sigma(t))``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from aeromanip.controller.references import Derivs
from aeromanip.controller.vec3 import ZERO, Vec3, add, axpy, cross, dot, norm, scale, sub
from scipy.linalg import expm

# Peak speed of the septic profile relative to the mean speed (s'(1/2) = 35/16).
SEPTIC_PEAK_SPEED = 35.0 / 16.0
# Peak acceleration of the septic profile, max |s''(u)| (at u = 0.5 -+ 0.2764).
SEPTIC_PEAK_ACC = 7.5132
# Default acceleration limit of segments [m/s^2]: well inside the bounded law's 0.95 m/s^2 per axis.
DEFAULT_MAX_ACC = 0.4


def septic(u: float) -> tuple[float, float, float, float]:
    """s(u) and its first three derivatives, clamped to rest outside [0, 1]."""
    if u <= 0.0:
        return (0.0, 0.0, 0.0, 0.0)
    if u >= 1.0:
        return (1.0, 0.0, 0.0, 0.0)
    u2 = u * u
    u3 = u2 * u
    u4 = u3 * u
    s = u4 * (35.0 - 84.0 * u + 70.0 * u2 - 20.0 * u3)
    s1 = u3 * (140.0 - 420.0 * u + 420.0 * u2 - 140.0 * u3)
    s2 = u2 * (420.0 - 1680.0 * u + 2100.0 * u2 - 840.0 * u3)
    s3 = u * (840.0 - 5040.0 * u + 8400.0 * u2 - 4200.0 * u3)
    return (s, s1, s2, s3)


def segment_duration(distance: float, max_speed: float, max_acc: float = DEFAULT_MAX_ACC) -> float:
    """The shortest septic segment over ``distance`` [m] whose peak speed and acceleration stay
    within ``max_speed`` [m/s] and ``max_acc`` [m/s^2]."""
    if distance <= 0.0:
        return 0.0
    return max(SEPTIC_PEAK_SPEED * distance / max_speed, math.sqrt(SEPTIC_PEAK_ACC * distance / max_acc))


@dataclass(frozen=True)
class Segment:
    """Rest-to-rest straight line from ``start`` to ``end`` over ``duration`` [s] (a hold when
    ``duration`` is 0 or the points coincide)."""

    start: Vec3
    end: Vec3
    duration: float

    def derivatives(self, u: float) -> Derivs:
        return segment_derivatives(self.start, self.end, self.duration, u)


def segment_derivatives(start: Vec3, end: Vec3, duration: float, u: float) -> Derivs:
    """:class:`Segment`'s point and derivatives at progress ``u`` [s], on floats and tuples."""
    if duration <= 0.0:
        return (end, ZERO, ZERO, ZERO)
    T = duration
    s, s1, s2, s3 = septic(u / T)
    d = sub(end, start)
    return (axpy(s, d, start), scale(s1 / T, d), scale(s2 / (T * T), d), scale(s3 / (T * T * T), d))


# The degree-7 two-point Hermite basis on [0, 1] (coefficients of w^0 .. w^7) that carries a start
# velocity and acceleration: h1 = w (1 - w)^4 (1 + 4w + 10w^2) has h1'(0) = 1 and h2 = w^2/2 (1 - w)^4
# (1 + 4w) has h2''(0) = 1; every other value and derivative up to the third is 0 at both ends.
# With the septic s (position 0 -> 1) they span the degree-7 paths with a given position, velocity
# and acceleration (jerk 0) at the start and rest at the end.
SEPTIC_COEFFS = (0.0, 0.0, 0.0, 0.0, 35.0, -84.0, 70.0, -20.0)
HERMITE_VEL_COEFFS = (0.0, 1.0, 0.0, 0.0, -20.0, 45.0, -36.0, 10.0)
HERMITE_ACC_COEFFS = (0.0, 0.0, 0.5, 0.0, -5.0, 10.0, -7.5, 2.0)
# How far a launch may carry the vehicle beyond its end along the climb before turning back [m].
LAUNCH_OVERSHOOT = 0.01
# The largest peak acceleration [m/s^2] a launch brakes a lift-off at that is too fast to stop by its
# end within the rest-to-rest limit without turning back (about 0.3 g: the thrust stays >= 70 % of
# the weight, the attitude loop keeps its authority). Faster than that, the launch overshoots and comes
# back: ArduCopter SITL released at 1.2 m/s 0.1 m below a 0.7 m cruise, and a climb forced to stop
# there asked for -17 m/s^2 (thrust commands below zero, 27 deg of tilt, 0.6 m sideways, aborted).
LAUNCH_MAX_BRAKE_ACC = 3.0
# Over how long a launch carries the lift-off acceleration away [s] (its jerk peaks at 7.35 |a0| / this).
LAUNCH_ACC_TIME = 0.5
# Candidate launch durations scanned, as multiples of the rest-to-rest climb's (geometric grid),
# and the points of [0, 1] each candidate's peaks are sampled at.
_LAUNCH_SCAN = np.geomspace(0.05, 4.0, 48)
_LAUNCH_SAMPLES = np.linspace(0.0, 1.0, 129)


def launch_coefficients(start: Vec3, velocity: Vec3, end: Vec3, duration: float) -> tuple[tuple[float, ...], ...]:
    """Per axis, the coefficients (w^0 .. w^7, ``w = t / duration``) of the degree-7 path from
    ``start`` at ``velocity`` (acceleration and jerk 0) to rest at ``end`` over ``duration`` [s]:
    ``p = start (1 - s) + end s + T velocity h1``."""
    T = duration
    basis = tuple(zip(SEPTIC_COEFFS, HERMITE_VEL_COEFFS, strict=True))
    return tuple(
        tuple((p0 if k == 0 else 0.0) + (p1 - p0) * s + T * v0 * h1 for k, (s, h1) in enumerate(basis))
        for p0, v0, p1 in zip(start, velocity, end, strict=True))


def acceleration_transient(acceleration: Vec3, duration: float, u: float) -> Derivs:
    """The displacement ``a0 tau^2 h2(u / tau)`` (``tau = duration``) that starts at acceleration
    ``a0`` (position, velocity and jerk 0) and leaves at rest where it started, with all derivatives
    up to the jerk 0 from ``u = tau`` on; |acceleration| <= |a0| throughout."""
    if u >= duration or (acceleration[0] == 0.0 and acceleration[1] == 0.0 and acceleration[2] == 0.0):
        return (ZERO, ZERO, ZERO, ZERO)
    tau = duration
    h, h1, h2, h3 = _poly_derivs(HERMITE_ACC_COEFFS, max(u, 0.0) / tau)
    return (scale(tau * tau * h, acceleration), scale(tau * h1, acceleration), scale(h2, acceleration),
            scale(h3 / tau, acceleration))


def _poly_derivs(c: tuple[float, ...], w: float) -> tuple[float, float, float, float]:
    """A degree-7 polynomial (coefficients of w^0 .. w^7) and its first three derivatives at ``w``
    (Horner)."""
    p = d1 = d2 = d3 = 0.0
    for k in range(len(c) - 1, -1, -1):
        d3 = d3 * w + d2
        d2 = d2 * w + d1
        d1 = d1 * w + p
        p = p * w + c[k]
    return (p, d1, 2.0 * d2, 6.0 * d3)


@dataclass(frozen=True)
class Launch:
    """A take-off that starts in motion: from ``start`` at ``velocity`` [m/s] and ``acceleration``
    [m/s^2] (where the vehicle was, and how it moved, when it lifted off; jerk 0) to rest at
    ``end``. The climb is one degree-7 polynomial per axis over ``climb_time`` [s]
    (:func:`launch_coefficients`): the climb the vehicle is already in carries on into the climb to
    ``end``, not braked to rest first; the lift-off acceleration is carried away over
    ``acc_time`` [s] by :func:`acceleration_transient`. C^3; from rest it is the rest-to-rest
    :class:`Segment`."""

    start: Vec3
    velocity: Vec3
    end: Vec3
    climb_time: float
    acceleration: Vec3 = ZERO
    acc_time: float = LAUNCH_ACC_TIME
    coeffs: tuple[tuple[float, ...], ...] = field(default=(), compare=False, repr=False)

    def __post_init__(self) -> None:
        if not self.coeffs:
            object.__setattr__(self, "coeffs", launch_coefficients(self.start, self.velocity, self.end,
                                                                   self.climb_time))

    @property
    def duration(self) -> float:
        return max(self.climb_time, self.acc_time) if norm(self.acceleration) > 0.0 else self.climb_time

    def derivatives(self, u: float) -> Derivs:
        T = self.climb_time
        if u >= T:
            climb: Derivs = (self.end, ZERO, ZERO, ZERO)
        else:
            w = max(u, 0.0) / T
            x, y, z = (_poly_derivs(c, w) for c in self.coeffs)
            T2, T3 = T * T, T * T * T
            climb = ((x[0], y[0], z[0]), (x[1] / T, y[1] / T, z[1] / T), (x[2] / T2, y[2] / T2, z[2] / T2),
                     (x[3] / T3, y[3] / T3, z[3] / T3))
        tr = acceleration_transient(self.acceleration, self.acc_time, u)
        if tr[2] is ZERO:
            return climb
        return (add(climb[0], tr[0]), add(climb[1], tr[1]), add(climb[2], tr[2]), add(climb[3], tr[3]))


def _basis_at_samples(coeffs: tuple[float, ...]) -> np.ndarray:
    """A basis polynomial and its first two derivatives at :data:`_LAUNCH_SAMPLES`, shape (3, 129)."""
    poly = np.polynomial.Polynomial(coeffs)
    return np.stack([poly(_LAUNCH_SAMPLES), poly.deriv(1)(_LAUNCH_SAMPLES), poly.deriv(2)(_LAUNCH_SAMPLES)])


_SEPTIC_AT_SAMPLES = _basis_at_samples(SEPTIC_COEFFS)
_HERMITE_VEL_AT_SAMPLES = _basis_at_samples(HERMITE_VEL_COEFFS)


def climb_profile(start: Vec3, velocity: Vec3, end: Vec3,
                  durations: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """For each candidate climb time T [s] of a :class:`Launch`: its climb's peak speed [m/s], peak
    acceleration [m/s^2], how far it goes beyond ``end`` along the climb [m] (negative: it stays
    short of it) and its lowest velocity along the climb [m/s], sampled at 129 points (all
    candidates at once: the climb is ``start + d s(w) + T v0 h1(w)``, linear in T at fixed w)."""
    d = np.subtract(end, start)
    v0 = np.asarray(velocity, dtype=float)
    dist = float(np.linalg.norm(d))
    unit = d / dist if dist > 0.0 else np.zeros(3)
    T = np.asarray(durations, dtype=float)[:, None, None]
    s, s1, s2 = (x[None, :, None] for x in _SEPTIC_AT_SAMPLES)
    h, h1, h2 = (x[None, :, None] for x in _HERMITE_VEL_AT_SAMPLES)
    rise = d * s + T * v0 * h  # position - start, (n, 129, 3)
    vel = d * s1 / T + v0 * h1
    acc = d * s2 / (T * T) + v0 * h2 / T
    return (np.linalg.norm(vel, axis=2).max(axis=1), np.linalg.norm(acc, axis=2).max(axis=1),
            (rise @ unit).max(axis=1) - dist, (vel @ unit).min(axis=1))


def launch(start: Vec3, velocity: Vec3, end: Vec3, speed: float, max_start_acc: float,
           acceleration: Vec3 = ZERO, max_acc: float = DEFAULT_MAX_ACC,
           max_brake_acc: float = LAUNCH_MAX_BRAKE_ACC) -> Launch:
    """The :class:`Launch` from ``start`` at ``velocity`` and ``acceleration`` (its norm clipped to
    ``max_start_acc`` [m/s^2]) to rest at ``end``. Its climb time is the shortest (on a geometric
    grid of 0.05-4 times the rest-to-rest climb's, refined on a grid 64 times finer) whose climb never turns
    back (its velocity along the climb stays >= 0, or >= the lift-off's when that is negative),
    goes at most :data:`LAUNCH_OVERSHOOT` beyond ``end``, and keeps its peak speed within
    ``max(speed, |velocity|)`` [m/s] and its peak acceleration within ``max_acc`` [m/s^2]. When no
    candidate keeps all four (a fast lift-off close below the target: a degree-7 climb cannot both
    brake that gently and never turn back): the one of the lowest peak acceleration among those that
    keep the first two, if that is within ``max_brake_acc``; else the shortest within
    ``max_brake_acc`` and the speed bound, which overshoots ``end`` and comes back (a lift-off too
    fast to stop there at all); else the one of the lowest peak acceleration. From rest: the
    rest-to-rest :class:`Segment`'s duration."""
    size = norm(acceleration)
    acc = acceleration if size <= max_start_acc else scale(max_start_acc / size, acceleration)
    dist = norm(sub(end, start))
    rest = segment_duration(dist, speed, max_acc)
    if norm(velocity) == 0.0:
        return Launch(start, velocity, end, max(rest, 1e-3), acc)
    along = dot(velocity, sub(end, start)) / dist if dist > 0.0 else 0.0
    speed_cap = max(speed, norm(velocity)) * (1.0 + 1e-9)
    acc_cap = max_acc * (1.0 + 1e-9)
    brake_cap = max(max_brake_acc, max_acc) * (1.0 + 1e-9)
    grid = max(rest, 1.0) * _LAUNCH_SCAN

    def checks(durations: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Per candidate: within the speed bound, never turning back (and at most
        LAUNCH_OVERSHOOT beyond ``end``), and the peak acceleration."""
        peak_v, peak_a, over, slowest = climb_profile(start, velocity, end, durations)
        onward = (slowest >= min(0.0, along) - 1e-9) & (over <= LAUNCH_OVERSHOOT)
        return peak_v <= speed_cap, onward, peak_a

    def shortest(ok: np.ndarray, cap: float, need_onward: bool) -> Launch:
        first = int(np.argmax(ok))
        hi = float(grid[first])
        if first > 0:  # refine between the last candidate that breaks a limit and the first that keeps all
            fine = np.linspace(float(grid[first - 1]), hi, 65)[1:]
            speed_ok, onward, peak = checks(fine)
            keep = speed_ok & (peak <= cap) & (onward if need_onward else True)
            hi = float(fine[int(np.argmax(keep))])
        return Launch(start, velocity, end, hi, acc)

    speed_ok, onward, peak_a = checks(grid)
    gentle = speed_ok & onward & (peak_a <= acc_cap)
    if gentle.any():
        return shortest(gentle, acc_cap, True)
    if onward.any() and float(np.min(peak_a[onward])) <= brake_cap:
        return Launch(start, velocity, end, float(grid[int(np.argmin(np.where(onward, peak_a, np.inf)))]), acc)
    braking = speed_ok & (peak_a <= brake_cap)
    if braking.any():
        return shortest(braking, brake_cap, False)
    return Launch(start, velocity, end, float(grid[int(np.argmin(peak_a))]), acc)


@dataclass(frozen=True)
class DirectionBlend:
    """Rotation of a unit direction from ``start`` to ``end`` about their common normal, with the
    angle shaped by the septic over ``duration`` [s]; C^3, unit at every instant."""

    start: Vec3
    end: Vec3
    duration: float

    def derivatives(self, u: float) -> Derivs:
        return blend_derivatives(self.start, self.end, self.duration, u)


def blend_derivatives(start: Vec3, end: Vec3, duration: float, u: float) -> Derivs:
    """:class:`DirectionBlend`'s direction and derivatives at progress ``u`` [s], on floats and
    tuples (the cube by ``math.pow``, as ``**`` computes it in Python)."""
    a, b = start, end
    c = max(-1.0, min(1.0, dot(a, b)))
    total = math.acos(c)
    if total < 1e-12 or duration <= 0.0:
        return (b if duration <= 0.0 or u >= duration else a, ZERO, ZERO, ZERO)
    axis = cross(a, b)
    if norm(axis) < 1e-9:  # opposite directions: any perpendicular axis
        axis = cross(a, (1.0, 0.0, 0.0)) if abs(a[0]) < 0.9 else cross(a, (0.0, 1.0, 0.0))
    axis = scale(1.0 / norm(axis), axis)
    q = cross(axis, a)
    T = duration
    s, s1, s2, s3 = septic(u / T)
    th, th1, th2, th3 = total * s, total * s1 / T, total * s2 / (T * T), total * s3 / (T * T * T)
    ct, st = math.cos(th), math.sin(th)
    n = add(scale(ct, a), scale(st, q))
    m = add(scale(-st, a), scale(ct, q))
    return (
        n,
        scale(th1, m),
        sub(scale(th2, m), scale(th1 * th1, n)),
        sub(scale(th3 - math.pow(th1, 3.0), m), scale(3.0 * th1 * th2, n)),
    )


# -- the time warp ---------------------------------------------------------------------------

WarpState = tuple[float, float, float, float]
"""(sigma, its first, second and third time derivatives) of a time warp."""

WARP_BANDWIDTH = 6.0
"""Pole [rad/s] of the critically damped filter that slows and restarts a phase's progress:
from full speed a descent stops within about 3/omega = 0.5 s."""


def _warp_matrix(omega: float) -> np.ndarray:
    """Augmented LTI matrix of X = (sigma, lam, lam', lam'', target): sigma' = lam,
    lam''' = omega^3 (target - lam) - 3 omega^2 lam' - 3 omega lam''."""
    w = omega
    a = np.zeros((5, 5))
    a[0, 1] = 1.0
    a[1, 2] = 1.0
    a[2, 3] = 1.0
    a[3, 1] = -(w**3)
    a[3, 2] = -3.0 * w * w
    a[3, 3] = -3.0 * w
    a[3, 4] = w**3
    return a


@dataclass
class TimeWarp:
    """The progress ``sigma(t)`` of a phase [s of nominal time] with ``sigma' = lam``; ``lam``
    tracks ``target`` (1 run, 0 stop) through a critically damped third-order filter.

    ``sample(t)`` returns (sigma, sigma', sigma'', sigma''') at any ``t >= t0``, exactly (matrix
    exponential of the linear filter); ``set_target(t, target)`` changes the target from ``t``."""

    t0: float
    omega: float = WARP_BANDWIDTH
    state: WarpState = (0.0, 1.0, 0.0, 0.0)
    target: float = 1.0
    _cache: dict[int, np.ndarray] = field(default_factory=dict, repr=False)

    def _propagate(self, dt: float) -> WarpState:
        if dt <= 0.0:
            return self.state
        if warp_is_steady(self.state, self.target):  # steady: closed form, no rounding drift
            return warp_steady(self.state, self.target, dt)
        return warp_apply(self.matrix(dt), self.state, self.target)

    def matrix(self, dt: float) -> np.ndarray:
        """The filter's transition matrix over ``dt`` [s] (rounded to whole ns), cached."""
        key = warp_key(dt)
        m = self._cache.get(key)
        if m is None:
            m = warp_transition(self.omega, key)
            if len(self._cache) < 64:
                self._cache[key] = m
        return m

    def sample(self, t: float) -> WarpState:
        return self._propagate(t - self.t0)

    def commit(self, t: float) -> None:
        """Move the stored state to ``t`` (call once per control tick): later samples then
        propagate over short, repeated intervals whose matrix exponentials are cached. A state
        within 1e-12 of steady snaps to it."""
        self.state = warp_snapped(self._propagate(t - self.t0), self.target)
        self.t0 = t

    def set_target(self, t: float, target: float) -> None:
        """Commit the state at ``t`` and change the target from then on."""
        self.state = self._propagate(t - self.t0)
        self.t0 = t
        self.target = target

    @property
    def stopped(self) -> bool:
        """True when progress has (numerically) stopped."""
        return warp_stopped(self.state, self.target)


def warp_key(dt: float) -> int:
    """The cache key of a propagation over ``dt`` [s]: whole nanoseconds."""
    return round(dt * 1e9)


def warp_transition(omega: float, key: int) -> np.ndarray:
    """expm(A key 1e-9 s): the filter's transition matrix over ``key`` ns (scipy, computed once per
    step size; both paths use it)."""
    return np.asarray(expm(_warp_matrix(omega) * (key * 1e-9)), dtype=np.float64)


def warp_is_steady(state: WarpState, target: float) -> bool:
    """Whether the warp runs steadily at its target (lam = target, lam' = lam'' = 0)."""
    return state[1] == target and state[2] == 0.0 and state[3] == 0.0


def warp_steady(state: WarpState, target: float, dt: float) -> WarpState:
    """A steady warp ``dt`` [s] later (closed form)."""
    return (state[0] + target * dt, target, 0.0, 0.0)


def warp_apply(m: np.ndarray, state: WarpState, target: float) -> WarpState:
    """The first four rows of ``m`` applied to (sigma, lam, lam', lam'', target), each sum in
    column order (one definition for both paths)."""
    x = (state[0], state[1], state[2], state[3], target)
    out0 = 0.0
    out1 = 0.0
    out2 = 0.0
    out3 = 0.0
    for j in range(5):
        out0 += m[0, j] * x[j]
        out1 += m[1, j] * x[j]
        out2 += m[2, j] * x[j]
        out3 += m[3, j] * x[j]
    return (out0, out1, out2, out3)


def warp_snapped(x: WarpState, target: float) -> WarpState:
    """``x`` snapped to steady when within 1e-12 of it."""
    if abs(x[1] - target) < 1e-12 and abs(x[2]) < 1e-12 and abs(x[3]) < 1e-12:
        return (x[0], target, 0.0, 0.0)
    return x


def warp_stopped(state: WarpState, target: float) -> bool:
    """Whether progress has (numerically) stopped."""
    return target == 0.0 and abs(state[1]) < 1e-6 and abs(state[2]) < 1e-6 and abs(state[3]) < 1e-6


def warp_derivs(path: Derivs, warp: WarpState) -> Derivs:
    """Chain rule for ``path(sigma(t))``: given the path's derivatives in sigma at sigma(t) and
    (sigma, sigma', sigma'', sigma'''), the derivatives in t up to order 3."""
    _, w1, w2, w3 = warp
    p0, p1, p2, p3 = path
    return (
        p0,
        scale(w1, p1),
        add(scale(w1 * w1, p2), scale(w2, p1)),
        add(add(scale(math.pow(w1, 3.0), p3), scale(3.0 * w1 * w2, p2)), scale(w3, p1)),
    )
