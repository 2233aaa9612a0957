"""The built-in simulator: the original plant of spec §2 with a constant thrust disturbance b,
integrated with fixed-step RK4, with the full attitude (R' = S(varpi) R).

Two ways to run it:
- ``apply(command)`` then ``advance(duration)``: the command is held (zero-order hold) while the
  plant is integrated at ``physics_step`` — the sampled-data loop of a real vehicle;
- ``advance_closed_loop(duration, feedback, aux)``: the feedback law is evaluated inside every
  Runge-Kutta stage and an auxiliary state (the estimate b_hat) is integrated along — the
  continuous-time closed loop of the paper.

After every step the state is re-projected onto the constraint set; the drift that projection
corrects is recorded first (``max_constraint_drift``, ``max_velocity_constraint_drift``).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

from controller.params import ParameterError, VehicleParams, require_positive
from controller.types import Command, VehicleState
from controller.vec3 import ZERO, Vec3
from vehicles.plant import (
    constraint_drift,
    list_to_state,
    plant_rhs,
    project_to_constraints,
    rk4_step,
    state_to_list,
)

Feedback = Callable[[float, VehicleState, float], tuple[Command, float]]
"""``feedback(t, state, aux) -> (command, aux_rate)`` for the continuous closed loop."""

ExternalForce = Callable[[float, VehicleState], Vec3]
"""``force(t, state) -> F`` [N] on the quadrotor, world frame; held over each physics step."""


class SimulationDivergedError(RuntimeError):
    """The integration broke down (non-finite state, or the state left the constraint set by more
    than the integrator can correct): the closed loop is unstable at this physics step."""

    def __init__(self, t: float, reason: str) -> None:
        super().__init__(f"simulation diverged at t = {t:.3f} s: {reason}")
        self.t = t
        self.reason = reason


# Drift from the constraint set, relative to the link length, past which a step is a breakdown.
_MAX_RELATIVE_DRIFT = 1e-3


def steps_in(duration: float, step: float, what: str) -> int:
    """The whole number of ``step`` in ``duration``; raises naming ``what`` when it is not one."""
    n = round(duration / step)
    if n < 0 or abs(n * step - duration) > 1e-9 * max(1.0, abs(duration)):
        raise ParameterError(
            "physics_step", f"{step} s does not divide the {what} ({duration} s) into whole steps"
        )
    return n


@dataclass(frozen=True)
class PlantParams:
    """The true plant: vehicle parameters and the constant thrust disturbance b [N]."""

    vehicle: VehicleParams
    thrust_disturbance: float = 0.0


def rest_state(quad_pos: Vec3, link_dir: Vec3, link_length: float) -> VehicleState:
    """The vehicle at rest at ``quad_pos`` with identity attitude and the load at
    ``quad_pos - L link_dir``."""
    p = tuple(quad_pos[i] - link_length * link_dir[i] for i in range(3))
    return VehicleState(quad_pos, ZERO, (p[0], p[1], p[2]), ZERO, ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0)))


class SimulatedVehicle:
    """The simulator as a :class:`vehicles.base.Vehicle`."""

    def __init__(
        self,
        plant: PlantParams,
        initial: VehicleState,
        physics_step: float = 0.001,
        external_force: ExternalForce | None = None,
        start_time: float = 0.0,
    ) -> None:
        self.physics_step = require_positive("physics_step", physics_step)
        self._plant = plant
        self._s = state_to_list(initial)
        length = plant.vehicle.link_length
        d0, _ = constraint_drift(self._s, length)
        if d0 > 1e-6 * length:
            raise ParameterError(
                "initial", f"load and quadrotor are {d0:.3g} m off the link length {length} m"
            )
        project_to_constraints(self._s, plant.vehicle.quad_mass, plant.vehicle.load_mass, length)
        self._t = float(start_time)
        self._cmd = Command(0.0, ZERO, ZERO)
        self._force = external_force
        self.max_constraint_drift = 0.0
        self.max_velocity_constraint_drift = 0.0

    # -- Vehicle interface -------------------------------------------------------------------
    @property
    def time(self) -> float:
        return self._t

    @property
    def plant(self) -> PlantParams:
        return self._plant

    @property
    def command(self) -> Command:
        """The command being held."""
        return self._cmd

    def state(self) -> VehicleState:
        return list_to_state(self._s)

    def apply(self, command: Command) -> None:
        if not (math.isfinite(command.thrust) and all(math.isfinite(c) for c in command.quad_rate)):
            raise ValueError(f"command: not finite: {command}")
        self._cmd = command

    def grasp(self) -> bool:
        return False

    def release(self) -> bool:
        return False

    def close(self) -> None:
        pass

    # -- simulation ----------------------------------------------------------------------------
    def set_load_mass(self, load_mass: float) -> None:
        """Change the true mass at the link tip (an object grasped or released)."""
        self._plant = PlantParams(self._plant.vehicle.with_load_mass(load_mass), self._plant.thrust_disturbance)

    def _finish_step(self) -> None:
        veh = self._plant.vehicle
        if not all(math.isfinite(x) for x in self._s):
            raise SimulationDivergedError(self._t, "the state is no longer finite")
        d, dv = constraint_drift(self._s, veh.link_length)
        if d > _MAX_RELATIVE_DRIFT * veh.link_length:
            raise SimulationDivergedError(self._t, f"link length off by {d:.3g} m in one step")
        if d > self.max_constraint_drift:
            self.max_constraint_drift = d
        if dv > self.max_velocity_constraint_drift:
            self.max_velocity_constraint_drift = dv
        project_to_constraints(self._s, veh.quad_mass, veh.load_mass, veh.link_length)

    def _rk4(self, f: Callable[[float, list[float]], list[float]], t: float, s: list[float], h: float) -> list[float]:
        try:
            return rk4_step(f, t, s, h)
        except (ZeroDivisionError, OverflowError):
            self._t = t
            raise SimulationDivergedError(t, "the link collapsed (zero length) or a value overflowed") from None

    def advance(self, duration: float) -> None:
        """Integrate the plant for ``duration`` [s] (a whole number of physics steps) holding the
        current command."""
        n = steps_in(duration, self.physics_step, "duration")
        veh = self._plant.vehicle
        big, small, g = veh.quad_mass, veh.load_mass, veh.gravity
        cmd = self._cmd
        total = cmd.thrust + self._plant.thrust_disturbance
        rate, torque = cmd.quad_rate, cmd.link_torque
        h = self.physics_step
        start = self._t
        for k in range(n):
            t = start + k * h
            force = self._force(t, list_to_state(self._s)) if self._force is not None else None

            def f(_t: float, s: list[float], force: Vec3 | None = force) -> list[float]:
                return plant_rhs(s, total, rate, torque, big, small, g, force)

            self._s = self._rk4(f, t, self._s, h)
            self._t = start + (k + 1) * h
            self._finish_step()

    def advance_closed_loop(self, duration: float, feedback: Feedback, aux: float) -> float:
        """Integrate the plant with ``feedback`` evaluated at every Runge-Kutta stage and the
        auxiliary scalar ``aux`` integrated along (``aux' = aux_rate``); returns the new ``aux``."""
        n = steps_in(duration, self.physics_step, "duration")
        veh = self._plant.vehicle
        big, small, g = veh.quad_mass, veh.load_mass, veh.gravity
        b = self._plant.thrust_disturbance
        h = self.physics_step
        start = self._t
        force_fn = self._force

        def f(t: float, s: list[float]) -> list[float]:
            st = list_to_state(s)
            cmd, aux_rate = feedback(t, st, s[21])
            self._cmd = cmd
            force = force_fn(t, st) if force_fn is not None else None
            out = plant_rhs(s, cmd.thrust + b, cmd.quad_rate, cmd.link_torque, big, small, g, force)
            out.append(aux_rate)
            return out

        for k in range(n):
            ext = self._rk4(f, start + k * h, [*self._s, aux], h)
            aux = ext[21]
            self._s = ext[:21]
            self._t = start + (k + 1) * h
            self._finish_step()
        return aux
