"""Actuator limits of a vehicle and the saturation a vehicle applies to a command."""

from __future__ import annotations

from dataclasses import dataclass

from aeromanip.controller.types import Command
from aeromanip.controller.vec3 import Vec3, norm, scale


@dataclass(frozen=True)
class CommandLimits:
    """thrust_min, thrust_max [N]; max_rate: bound on ||varpi|| [rad/s]; max_torque: bound on
    ||tau|| [N m] (None: unbounded)."""

    thrust_min: float = 0.0
    thrust_max: float = float("inf")
    max_rate: float = float("inf")
    max_torque: float | None = None


def saturate(command: Command, limits: CommandLimits) -> Command:
    """The command clamped to the limits: thrust to [min, max], rate and torque scaled down to
    their norm bounds (direction kept)."""
    bounded = limits.max_torque is not None
    thrust, rate, torque = saturated(command.thrust, command.quad_rate, command.link_torque, limits.thrust_min,
                                     limits.thrust_max, limits.max_rate, bounded,
                                     limits.max_torque if limits.max_torque is not None else 0.0)
    if thrust == command.thrust and rate == command.quad_rate and torque == command.link_torque:
        return command
    return Command(thrust, rate, torque)


def saturated(thrust: float, quad_rate: Vec3, link_torque: Vec3, thrust_min: float, thrust_max: float,
              max_rate: float, torque_bounded: bool, max_torque: float) -> tuple[float, Vec3, Vec3]:
    """:func:`saturate` on floats and tuples: (thrust, rate, torque) clamped (``max_torque`` only
    when ``torque_bounded``)."""
    thrust = min(max(thrust, thrust_min), thrust_max)
    rate = quad_rate
    r = norm(rate)
    if r > max_rate:
        rate = scale(max_rate / r, rate)
    torque = link_torque
    if torque_bounded:
        q = norm(torque)
        if q > max_torque:
            torque = scale(max_torque / q, torque)
    return thrust, rate, torque
