"""Thrust-disturbance estimator (15) with the projection of spec §8.

``y = k_b1 r^T (dV_x1/dve)/(M+m) + k_b2 (S(n) r)^T (dV_x2/dw)/(L M)`` (= Phi^T dV_x/dx) and
``b_hat' = Proj(y, b_hat)``, which keeps ``|b_hat| <= b_max + eps``.
"""

from __future__ import annotations

import math


def projection_level(dist_est: float, dist_bound: float, margin: float) -> float:
    """P(b_hat) = (b_hat^2 - b_max^2)/(eps^2 + 2 eps b_max): <= 0 inside the bound,
    1 at |b_hat| = b_max + eps."""
    return (dist_est * dist_est - dist_bound * dist_bound) / (margin * margin + 2.0 * margin * dist_bound)


def project_kkk(y: float, dist_est: float, dist_bound: float, margin: float) -> float:
    """Krstic-Kanellakopoulos-Kokotovic projection: ``(1 - P) y`` when P > 0 and y b_hat > 0,
    else ``y``."""
    level = projection_level(dist_est, dist_bound, margin)
    if level > 0.0 and y * dist_est > 0.0:
        return (1.0 - level) * y
    return y


def project_smooth(
    y: float, dist_est: float, dist_bound: float, margin: float, order: int = 2, mu: float = 0.1
) -> float:
    """Smooth (C^q) projection: ``y - max(0, P)^(q+1) (y s + sqrt((y s)^2 + mu^2))/2 s``,
    ``s = sign(b_hat)``."""
    level = projection_level(dist_est, dist_bound, margin)
    if level <= 0.0:
        return y
    s = 1.0 if dist_est >= 0.0 else -1.0
    ys = y * s
    return y - level ** (order + 1) * 0.5 * (ys + math.sqrt(ys * ys + mu * mu)) * s
