"""Reference trajectories: the quadrotor position P*(t), the link direction n_d(t) and the
heading, each with closed-form time derivatives up to order 3 (spec §12).

A reference is anything with ``sample(t) -> RefSample``. Position and direction parts are
separate small classes so scenarios and missions can combine them.
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass
from typing import Protocol

from aeromanip.controller.types import RefSample
from aeromanip.controller.vec3 import ZERO, Vec3, add, as_vec3, norm

Derivs = tuple[Vec3, Vec3, Vec3, Vec3]


class Reference(Protocol):
    def sample(self, t: float) -> RefSample: ...


class PositionRef(Protocol):
    def derivatives(self, t: float) -> Derivs: ...


class DirectionRef(Protocol):
    def derivatives(self, t: float) -> Derivs: ...


def _finite(name: str, value: float) -> float:
    if isinstance(value, bool) or not isinstance(value, numbers.Real) or not math.isfinite(value):
        raise ValueError(f"{name}: expected a finite number, got {value!r}")
    return float(value)


def _unit(name: str, v: Vec3, tol: float = 1e-9) -> Vec3:
    if abs(norm(v) - 1.0) > tol:
        raise ValueError(f"{name}: expected a unit vector, got {list(v)} (norm {norm(v):.6g})")
    return v


@dataclass(frozen=True)
class PointRef:
    """A fixed point."""

    point: Vec3

    def __post_init__(self) -> None:
        as_vec3(self.point, "point")

    def derivatives(self, t: float) -> Derivs:
        return (self.point, ZERO, ZERO, ZERO)


@dataclass(frozen=True)
class CircleRef:
    """Horizontal circle, counter-clockwise seen from above (z up):
    ``P*(t) = center + radius (cos(w t + phase), sin(w t + phase), 0)``, ``w = 2 pi rev_per_s``;
    ``P*^(k) = radius w^k (cos(w t + phase + k pi/2), sin(...), 0)``."""

    center: Vec3 = ZERO
    radius: float = 1.0
    rev_per_s: float = 0.2
    phase: float = 0.0

    def __post_init__(self) -> None:
        as_vec3(self.center, "center")
        if not _finite("radius", self.radius) > 0.0:
            raise ValueError(f"radius: expected a positive number, got {self.radius!r}")
        _finite("rev_per_s", self.rev_per_s)
        _finite("phase", self.phase)

    def derivatives(self, t: float) -> Derivs:
        return circle_derivatives(self.center, self.radius, self.rev_per_s, self.phase, t)


def circle_derivatives(center: Vec3, radius: float, rev_per_s: float, phase: float, t: float) -> Derivs:
    """:class:`CircleRef`'s P*(t) and its derivatives up to order 3, on floats and tuples."""
    w = 2.0 * math.pi * rev_per_s
    a = w * t + phase
    c, s = math.cos(a), math.sin(a)
    r = radius
    r1, r2, r3 = r * w, r * w * w, r * w * w * w
    return (
        add(center, (r * c, r * s, 0.0)),
        (-r1 * s, r1 * c, 0.0),
        (-r2 * c, -r2 * s, 0.0),
        (r3 * s, -r3 * c, 0.0),
    )


@dataclass(frozen=True)
class FixedDirRef:
    """A constant unit direction."""

    direction: Vec3

    def __post_init__(self) -> None:
        _unit("direction", as_vec3(self.direction, "direction"))

    def derivatives(self, t: float) -> Derivs:
        return (self.direction, ZERO, ZERO, ZERO)


@dataclass(frozen=True)
class SwingDirRef:
    """The Fig. 2 link reference ``n_d = (0, sin g, cos g)``, ``g(t) = amplitude cos(frequency t)``
    [rad, rad/s]; derivatives by the chain rule of spec §12."""

    amplitude: float = math.pi / 4.0
    frequency: float = math.pi / 5.0

    def __post_init__(self) -> None:
        _finite("amplitude", self.amplitude)
        _finite("frequency", self.frequency)

    def derivatives(self, t: float) -> Derivs:
        return swing_derivatives(self.amplitude, self.frequency, t)


def swing_derivatives(amplitude: float, frequency: float, t: float) -> Derivs:
    """:class:`SwingDirRef`'s n_d(t) and its derivatives up to order 3, on floats and tuples
    (the cube by ``math.pow``, as ``**`` computes it in Python: a compiled ``**`` multiplies)."""
    a, f = amplitude, frequency
    c, s = math.cos(f * t), math.sin(f * t)
    g = a * c
    g1 = -a * f * s
    g2 = -a * f * f * c
    g3 = a * f * f * f * s
    sg, cg = math.sin(g), math.cos(g)
    g1_cubed = math.pow(g1, 3.0)
    # F = sin: F' = cos, F'' = -sin, F''' = -cos;  F = cos: F' = -sin, F'' = -cos, F''' = sin
    y1 = cg * g1
    y2 = -sg * g1 * g1 + cg * g2
    y3 = -cg * g1_cubed - 3.0 * sg * g1 * g2 + cg * g3
    z1 = -sg * g1
    z2 = -cg * g1 * g1 - sg * g2
    z3 = sg * g1_cubed - 3.0 * cg * g1 * g2 - sg * g3
    return ((0.0, sg, cg), (0.0, y1, z1), (0.0, y2, z2), (0.0, y3, z3))


@dataclass(frozen=True)
class CompositeRef:
    """A position part, a direction part and a constant heading [rad]."""

    quad_pos: PositionRef
    link_dir: DirectionRef
    heading: float = 0.0

    def __post_init__(self) -> None:
        _finite("heading", self.heading)

    def sample(self, t: float) -> RefSample:
        return RefSample(self.quad_pos.derivatives(t), self.link_dir.derivatives(t), self.heading)


def fig2_reference() -> CompositeRef:
    """The references of the paper's Fig. 2 (spec §12): a 1 m circle at 0.2 rev/s about the
    origin starting on +x, and ``n_d = (0, sin g, cos g)``, ``g = (pi/4) cos(pi t/5)``."""
    return CompositeRef(CircleRef(), SwingDirRef())
