"""Bounded double-integrator law ``u_xi`` and its strict Lyapunov function ``V_xi`` (spec §5).

The law of the paper's reference [23] could not be retrieved; spec §5 reconstructs it from the
ingredients the paper lists (sigma, rho, k, Omega) and proves the properties the paper uses.
Per axis, with ``p`` the position error and ``v`` the velocity error::

    sigma(s) = a_s s / sqrt(1 + s^2)          rho(s) = a_r s / sqrt(1 + s^2)
    u   = -sigma(p) - rho(v)                                   (|u| < a_s + a_r)
    V   = k (Sigma(p) + I_Omega(v)) + sigma(p) v
    W   = -dV/dt = k [Omega(v) rho(v) + sigma(p) (Omega(v) - v)] - sigma'(p) v^2
                   + sigma(p)^2 + sigma(p) rho(v)

Any other bounded law with a strict C^2 Lyapunov function (Assumption IV.1) can be used by the
controller: it only needs an object with the :class:`BoundedLaw` interface.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache
from typing import NamedTuple, Protocol

from aeromanip.controller.vec3 import Mat3, Vec3


class DIEval(NamedTuple):
    """One evaluation of a bounded double-integrator law at (e, ve).

    u: the control (acceleration) [m/s^2]; du_de, du_dve: its Jacobians (3x3);
    lyap: V_xi; dlyap_de, dlyap_dve: gradients of V_xi; lyap_rate_bound: W_xi = -dV_xi/dt along
    ``e' = ve, ve' = u``.
    """

    u: Vec3
    du_de: Mat3
    du_dve: Mat3
    lyap: float
    dlyap_de: Vec3
    dlyap_dve: Vec3
    lyap_rate_bound: float


class BoundedLaw(Protocol):
    """Interface of a bounded double-integrator law (spec §5)."""

    @property
    def bound(self) -> float:
        """Upper bound of each component of ``u`` [m/s^2]."""
        ...

    def evaluate(self, e: Vec3, ve: Vec3) -> DIEval: ...


def di_stability_violations(
    pos_sat_amp: float, vel_sat_amp: float, lyap_weight: float
) -> list[tuple[str, str]]:
    """The conditions of spec §5 under which V_xi and W_xi are positive definite, as a list of
    ``(parameter, message)`` for each one violated (empty when the proof holds)."""
    a_s, a_r, k = pos_sat_amp, vel_sat_amp, lyap_weight
    out: list[tuple[str, str]] = []
    if not k * k > a_s:
        out.append(("di_lyap_weight", f"k^2 > pos_sat_amp needed (k={k}, a_s={a_s}), spec §5"))
    if not a_r * a_r < 4.0 * (k * a_r / math.sqrt(2.0) - a_s):
        out.append(
            ("vel_sat_amp", f"a_r^2 < 4(k a_r/sqrt2 - a_s) needed (a_r={a_r}, a_s={a_s}, k={k}), spec §5")
        )
    if not a_s < a_r / math.sqrt(2.0):
        out.append(("pos_sat_amp", f"a_s < a_r/sqrt2 needed (a_s={a_s}, a_r={a_r}), spec §5"))
    elif not out:
        # The bound W >= f(v) on |v| > 1 needs min_{v>1} f > 0; f(1) > 0 is the condition above,
        # but f can dip below zero further out (k < 0.933 with a_s = 0.25, a_r = 0.70), and W does.
        f_min, v_min = _scalar_bound_min(a_s, a_r, k)
        if not f_min > 0.0:
            out.append(
                ("di_lyap_weight", f"f(v) > 0 for v > 1 needed, min f = {f_min:.3g} at v = {v_min:.3g} "
                 f"(k={k}, a_s={a_s}, a_r={a_r}), spec §5")
            )
    return out


def _scalar_bound(v: float, a_s: float, a_r: float, k: float) -> float:
    """f(v) = k Omega(v)(rho(v) - a_s) + k a_s v - a_s v^2 - a_r^2/4, the lower bound of W on v > 1."""
    return k * shaping(v) * (a_r * v / math.sqrt(1.0 + v * v) - a_s) + k * a_s * v - a_s * v * v - 0.25 * a_r * a_r


@lru_cache(maxsize=64)
def _scalar_bound_min(a_s: float, a_r: float, k: float) -> tuple[float, float]:
    """(min f, argmin) over v >= 1, assuming a_s < a_r/sqrt2. With c0 = rho(1) - a_s > 0 and
    d = v - 1 >= 1, f >= k c0 d^3/6 - (4 a_s + a_r^2/4) d^2, so f > 0 beyond
    d_max = 6 (4 a_s + a_r^2/4)/(k c0): a grid on [1, 1 + d_max] refined by golden section."""
    c0 = a_r / math.sqrt(2.0) - a_s
    d_max = max(1.0, 6.0 * (4.0 * a_s + 0.25 * a_r * a_r) / (k * c0))
    n = 2000
    grid = [1.0 + d_max * (i / n) ** 2 for i in range(n + 1)]
    values = [_scalar_bound(v, a_s, a_r, k) for v in grid]
    i = min(range(n + 1), key=values.__getitem__)
    lo, hi = grid[max(i - 1, 0)], grid[min(i + 1, n)]
    g = (math.sqrt(5.0) - 1.0) / 2.0
    for _ in range(60):
        a, b = hi - g * (hi - lo), lo + g * (hi - lo)
        if _scalar_bound(a, a_s, a_r, k) < _scalar_bound(b, a_s, a_r, k):
            hi = b
        else:
            lo = a
    v = 0.5 * (lo + hi)
    f = min(values[i], _scalar_bound(v, a_s, a_r, k))
    return f, v if f < values[i] else grid[i]


def shaping(s: float) -> float:
    """Omega(s): odd, Omega = s on |s| <= 1, s + (|s|-1)^3/6 beyond (spec §5)."""
    a = abs(s)
    if a <= 1.0:
        return s
    d = a - 1.0
    return s + math.copysign(d * d * d / 6.0, s)


def shaping_integral(v: float) -> float:
    """I_Omega(v) = integral of Omega from 0 to v."""
    a = abs(v)
    if a <= 1.0:
        return 0.5 * v * v
    d = a - 1.0
    return 0.5 * v * v + d * d * d * d / 24.0


@dataclass(frozen=True)
class SaturatedDoubleIntegrator:
    """The component-wise law of spec §5 with amplitudes a_s (``pos_sat_amp``), a_r
    (``vel_sat_amp``) and Lyapunov weight k (``lyap_weight``)."""

    pos_sat_amp: float = 0.25
    vel_sat_amp: float = 0.70
    lyap_weight: float = 1.0

    @property
    def bound(self) -> float:
        return self.pos_sat_amp + self.vel_sat_amp

    def evaluate(self, e: Vec3, ve: Vec3) -> DIEval:
        return saturated_di(self.pos_sat_amp, self.vel_sat_amp, self.lyap_weight, e, ve)


def _saturated_di_axis(
    a_s: float, a_r: float, k: float, p: float, v: float
) -> tuple[float, float, float, float, float, float, float]:
    """One axis of the law of spec §5 at position error ``p`` and velocity error ``v``:
    (u, du/dp, du/dv, dV/dp, dV/dv, V's share, W's share)."""
    qp = 1.0 + p * p
    sp = math.sqrt(qp)
    qv = 1.0 + v * v
    sv = math.sqrt(qv)
    sig = a_s * p / sp
    dsig = a_s / (qp * sp)
    rho = a_r * v / sv
    om = shaping(v)
    return (
        -sig - rho,
        -dsig,
        -a_r / (qv * sv),
        k * sig + dsig * v,
        k * om + sig,
        k * (a_s * (sp - 1.0) + shaping_integral(v)) + sig * v,
        k * (om * rho + sig * (om - v)) - dsig * v * v + sig * sig + sig * rho,
    )


def saturated_di(a_s: float, a_r: float, k: float, e: Vec3, ve: Vec3) -> DIEval:
    """The component-wise law of spec §5 with amplitudes ``a_s``, ``a_r`` and Lyapunov weight
    ``k`` at (e, ve) (:class:`SaturatedDoubleIntegrator`'s evaluation, on floats and tuples)."""
    x = _saturated_di_axis(a_s, a_r, k, e[0], ve[0])
    y = _saturated_di_axis(a_s, a_r, k, e[1], ve[1])
    z = _saturated_di_axis(a_s, a_r, k, e[2], ve[2])
    return DIEval(
        u=(x[0], y[0], z[0]),
        du_de=((x[1], 0.0, 0.0), (0.0, y[1], 0.0), (0.0, 0.0, z[1])),
        du_dve=((x[2], 0.0, 0.0), (0.0, y[2], 0.0), (0.0, 0.0, z[2])),
        lyap=0.0 + x[5] + y[5] + z[5],
        dlyap_de=(x[3], y[3], z[3]),
        dlyap_dve=(x[4], y[4], z[4]),
        lyap_rate_bound=0.0 + x[6] + y[6] + z[6],
    )
