"""Velocity-bias observer: a pure pre-stage that removes a constant bias from the measured velocity
using the (unbiased) measured position (controller/velocity_bias.md).

Neither disturbance model removes a velocity-measurement bias b_v: at rest the law sees
ve = b_v and settles where its own integrator input vanishes, sigma(e) = -rho(b_v) across r and
sigma(e) = -k Omega(b_v) along the estimated axes (velocity_bias.md §1). This stage estimates
b_v from position increments against the integrated measured velocity, per axis, and hands the
controller the corrected state ``quad_vel - b_hat_v``, ``load_vel - b_hat_v``.

Discrete observer at the control tick T (trapezoidal prediction, exact for a constant
acceleration), for each world axis::

    prediction   P^- = P_hat + T ((V_prev + V)/2 - b_hat_v)
    innovation   eps = P - P^-
    correction   P_hat = P^- + g1 eps,   b_hat_v = b_hat_v - (g2/T) eps
    g1 = 1 - zeta^2,  g2 = (1 - zeta)^2,  zeta = exp(-lambda T)

The estimation errors obey a linear recursion with a double pole at zeta, independent of the
control input (kinematics only): continuous limit ``l1 = 2 lambda, l2 = lambda^2``, poles -lambda.
``bandwidth = 0`` (the default) turns the stage off: the state passes through unchanged.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

from aeromanip.controller.params import require_non_negative, require_positive
from aeromanip.controller.types import VehicleState
from aeromanip.controller.vec3 import ZERO, Vec3, sub


@dataclass(frozen=True)
class VelocityBiasEstimate:
    """The observer's state: pos_est P_hat [m], bias_est b_hat_v [m/s] (measured minus true
    velocity, world frame), last_vel: the previous measured quadrotor velocity [m/s]."""

    pos_est: Vec3
    bias_est: Vec3
    last_vel: Vec3


@dataclass(frozen=True)
class VelocityBiasObserver:
    """The observer with both poles at ``-bandwidth`` [rad/s] (0: off, the identity stage).

    Assumes the bias is the same on the quadrotor's and the load's velocity (the load's state is
    derived from the vehicle's estimate and the link's relative motion), so the link rate
    w = S(n)(V - v)/L is unaffected and only the centre-of-mass velocity is corrected."""

    bandwidth: float = 0.0

    def __post_init__(self) -> None:
        require_non_negative("bandwidth", self.bandwidth)

    @property
    def enabled(self) -> bool:
        return self.bandwidth > 0.0

    def initial(self, state: VehicleState, bias_est: Vec3 = ZERO) -> VelocityBiasEstimate:
        """The observer's state at its first measurement (the position estimate starts exact)."""
        return VelocityBiasEstimate(state.quad_pos, bias_est, state.quad_vel)

    def gains(self, period: float) -> tuple[float, float]:
        """(g1, g2) for a double pole at zeta = exp(-bandwidth period) of the error recursion."""
        require_positive("period", period)
        return velocity_bias_gains(self.bandwidth, period)

    def update(self, est: VelocityBiasEstimate, state: VehicleState, period: float) -> VelocityBiasEstimate:
        """One tick: the measurement ``state`` arrived ``period`` [s] after the previous one."""
        if not self.enabled:
            return est
        g1, g2 = self.gains(period)
        pos, bias = velocity_bias_step(est.pos_est, est.bias_est, est.last_vel, state.quad_pos, state.quad_vel,
                                       period, g1, g2)
        return VelocityBiasEstimate(pos, bias, state.quad_vel)

    def corrected(self, state: VehicleState, est: VelocityBiasEstimate) -> VehicleState:
        """The state the controller should use: both velocities minus b_hat_v (``state`` itself
        when the stage is off)."""
        if not self.enabled:
            return state
        b = est.bias_est
        return replace(state, quad_vel=sub(state.quad_vel, b), load_vel=sub(state.load_vel, b))


def velocity_bias_gains(bandwidth: float, period: float) -> tuple[float, float]:
    """(g1, g2) = (1 - zeta^2, (1 - zeta)^2), zeta = exp(-bandwidth period)."""
    zeta = math.exp(-bandwidth * period)
    return 1.0 - zeta * zeta, (1.0 - zeta) * (1.0 - zeta)


def _velocity_bias_axis(pos_est: float, bias_est: float, last_vel: float, pos: float, vel: float, period: float,
                        g1: float, g2: float) -> tuple[float, float]:
    pred = pos_est + 0.5 * period * (last_vel + vel) - period * bias_est
    eps = pos - pred
    return pred + g1 * eps, bias_est - g2 / period * eps


def velocity_bias_step(pos_est: Vec3, bias_est: Vec3, last_vel: Vec3, quad_pos: Vec3, quad_vel: Vec3,
                       period: float, g1: float, g2: float) -> tuple[Vec3, Vec3]:
    """One tick of the observer on floats and tuples: (P_hat, b_hat_v) after the measurement
    (``quad_pos``, ``quad_vel``) with gains (g1, g2), ``period`` [s] after the previous one
    (measured velocity then ``last_vel``)."""
    x = _velocity_bias_axis(pos_est[0], bias_est[0], last_vel[0], quad_pos[0], quad_vel[0], period, g1, g2)
    y = _velocity_bias_axis(pos_est[1], bias_est[1], last_vel[1], quad_pos[1], quad_vel[1], period, g1, g2)
    z = _velocity_bias_axis(pos_est[2], bias_est[2], last_vel[2], quad_pos[2], quad_vel[2], period, g1, g2)
    return (x[0], y[0], z[0]), (x[1], y[1], z[1])
