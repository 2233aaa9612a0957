"""Disturbance estimators (15) with the projections of spec §8.

Thrust model (the paper's): ``y = k_b1 r^T (dV_x1/dve)/(M+m) + k_b2 (S(n) r)^T (dV_x2/dw)/(L M)``
(= Phi^T dV_x/dx) and ``b_hat' = Proj(y, b_hat)``, which keeps ``|b_hat| <= b_max + eps``.

Force model (``force3``, controller/disturbance_force3.md): a vector estimate d_hat in R^3 with
``y = Phi_d^T dV_x/dx`` and the same projections on the Euclidean ball: they keep
``||d_hat|| <= b_max + eps``; on one axis they are the scalar ones.
"""

from __future__ import annotations

import math

from aeromanip.controller.vec3 import Vec3, axpy, dot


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
    return y - math.pow(level, order + 1) * 0.5 * (ys + math.sqrt(ys * ys + mu * mu)) * s


def ball_projection_level(dist_est: Vec3, dist_bound: float, margin: float) -> float:
    """P(d_hat) = (||d_hat||^2 - b_max^2)/(eps^2 + 2 eps b_max): <= 0 inside the ball of radius
    b_max, 1 on its sphere of radius b_max + eps (the scalar level with |b_hat| -> ||d_hat||)."""
    return (dot(dist_est, dist_est) - dist_bound * dist_bound) / (margin * margin + 2.0 * margin * dist_bound)


def project_kkk_ball(y: Vec3, dist_est: Vec3, dist_bound: float, margin: float) -> Vec3:
    """KKK projection onto the ball ||d_hat|| <= b_max + eps (Krstic, Kanellakopoulos, Kokotovic
    1995, App. E, with the convex function P above): ``y - P (d_hat^T y/||d_hat||^2) d_hat`` when
    P > 0 and ``d_hat^T y > 0`` (the outward part of y scaled by 1 - P), else ``y``.

    ``(d - d_hat)^T (Proj - y) >= 0`` for ||d|| <= b_max; ``d/dt ||d_hat||^2 = 2(1-P) d_hat^T y``
    when active, so the sphere P = 1 is never crossed outwards."""
    level = ball_projection_level(dist_est, dist_bound, margin)
    if level > 0.0:
        out = dot(dist_est, y)
        if out > 0.0:
            return axpy(-level * out / dot(dist_est, dist_est), dist_est, y)
    return y


def project_smooth_ball(
    y: Vec3, dist_est: Vec3, dist_bound: float, margin: float, order: int = 2, mu: float = 0.1
) -> Vec3:
    """Smooth (C^q) projection onto the ball: with ``s = d_hat/||d_hat||``,
    ``y - max(0, P)^(q+1) (y^T s + sqrt((y^T s)^2 + mu^2))/2 s`` (the scalar one with s = sign)."""
    level = ball_projection_level(dist_est, dist_bound, margin)
    if level <= 0.0:
        return y
    inv = 1.0 / math.sqrt(dot(dist_est, dist_est))
    ys = dot(y, dist_est) * inv
    return axpy(-math.pow(level, order + 1) * 0.5 * (ys + math.sqrt(ys * ys + mu * mu)) * inv, dist_est, y)


def euler_step(dist_est: float, rate: float, dt: float, radius: float) -> float:
    """``b_hat + dt rate`` clamped to ``|b_hat| <= radius`` (radius = b_max + eps): the sampled
    estimator's step. With a step short enough the clamp never acts (tests/test_estimator.py);
    when it does, it is the projection onto the interval, which never moves b_hat away from any
    ``|b| <= radius``."""
    out = dist_est + dt * rate
    if out > radius:
        return radius
    if out < -radius:
        return -radius
    return out


def euler_step_in_ball(dist_est: Vec3, rate: Vec3, dt: float, radius: float) -> Vec3:
    """``d_hat + dt rate`` scaled back onto the sphere ``||d_hat|| = radius`` if the step left the
    ball (radius = b_max + eps). The continuous projection keeps the ball invariant, but an Euler
    step along the sphere leaves it by ``~dt^2 ||rate||^2/(2 radius)``, and an input that stays
    tangential (``d_hat . y = 0``: the projection lets it pass) accumulates that. The radial
    scaling is the Euclidean projection onto the ball, so ``||d - d_hat||`` does not grow for any
    ``||d|| <= radius``."""
    out = axpy(dt, rate, dist_est)
    size2 = dot(out, out)
    if size2 > radius * radius:
        s = radius / math.sqrt(size2)
        return (s * out[0], s * out[1], s * out[2])
    return out
