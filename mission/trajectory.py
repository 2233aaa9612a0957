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


def septic_integral(u: float) -> float:
    """The integral of the septic from 0 to ``u`` (clamped to [0, 1]): 1/2 at u = 1."""
    u = min(max(u, 0.0), 1.0)
    return u**5 * (7.0 - 14.0 * u + 10.0 * u * u - 2.5 * u**3)


def launch_blend(w: float) -> tuple[float, float, float, float]:
    """(G, g, g', g'') at ``w`` in [0, 1] of ``g(w) = w (1 + 3w) (1 - w)^3 = w - 6w^3 + 8w^4 - 3w^5``
    and its integral ``G`` from 0: the shape that carries a launch's initial acceleration away
    (``g(0) = 0``, ``g'(0) = 1``, ``g''(0) = 0``; ``g``, ``g'``, ``g''`` all 0 at 1; ``G(1) = 1/10``)."""
    w2 = w * w
    w3 = w2 * w
    return (0.5 * w2 - 1.5 * w2 * w2 + 1.6 * w2 * w3 - 0.5 * w3 * w3, w - 6.0 * w3 + 8.0 * w2 * w2 - 3.0 * w2 * w3,
            1.0 - 18.0 * w2 + 32.0 * w3 - 15.0 * w2 * w2, -36.0 * w + 96.0 * w2 - 60.0 * w3)


@dataclass(frozen=True)
class Launch:
    """A take-off that starts in motion: from ``start`` at ``velocity`` [m/s] and ``acceleration``
    [m/s^2] (where the vehicle was, and how it moved, when it lifted off), the velocity falls to
    rest over ``brake_time`` as ``v(t) = velocity (1 - s(w)) + acceleration brake_time g(w)``,
    ``w = t / brake_time`` (:func:`launch_blend`: acceleration at the start the vehicle's, jerk 0;
    acceleration and jerk 0 at the end; with zero acceleration the peak deceleration is
    ``SEPTIC_PEAK_SPEED |velocity| / brake_time``), then ``climb``, a rest-to-rest segment from
    there. C^3 after the start."""

    start: Vec3
    velocity: Vec3
    brake_time: float
    climb: Segment
    acceleration: Vec3 = ZERO

    @property
    def end(self) -> Vec3:
        return self.climb.end

    @property
    def duration(self) -> float:
        return self.brake_time + self.climb.duration

    def derivatives(self, u: float) -> Derivs:
        T = self.brake_time
        if u >= T:
            return self.climb.derivatives(u - T)
        w = max(u, 0.0) / T
        s, s1, s2, _ = septic(w)
        big_g, g, g1, g2 = launch_blend(w)
        v, a = self.velocity, self.acceleration
        pos = axpy(T * T * big_g, a, axpy(T * (w - septic_integral(w)), v, self.start))
        return (pos, axpy(T * g, a, scale(1.0 - s, v)), axpy(g1, a, scale(-s1 / T, v)),
                axpy(g2 / T, a, scale(-s2 / (T * T), v)))


def launch(start: Vec3, velocity: Vec3, end: Vec3, speed: float, brake_acc: float,
           acceleration: Vec3 = ZERO) -> Launch:
    """The :class:`Launch` from ``start`` at ``velocity`` (and ``acceleration``, its norm clipped to
    ``brake_acc``) to rest at ``end``: braking at a peak deceleration of ``brake_acc`` [m/s^2]
    (which may carry it past ``end``), then a segment at up to ``speed`` [m/s]."""
    v = norm(velocity)
    brake = SEPTIC_PEAK_SPEED * v / brake_acc if v > 0.0 else 0.0
    acc = ZERO
    if brake > 0.0:
        size = norm(acceleration)
        acc = acceleration if size <= brake_acc else scale(brake_acc / size, acceleration)
    stop = axpy(0.1 * brake * brake, acc, axpy(brake / 2.0, velocity, start)) if brake > 0.0 else start
    climb = Segment(stop, end, segment_duration(norm(sub(end, stop)), speed))
    return Launch(start, velocity, brake, climb, acc)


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
