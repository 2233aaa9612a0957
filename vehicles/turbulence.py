"""Ground-effect turbulence: a seeded random gust force on the quadrotor near the ground.

Each axis is a first-order Gauss-Markov process of unit variance with correlation time
``correlation_time``, scaled by ``force_std (1 - h/height)`` for a quadrotor ``h`` above the
surface under it (0 above ``height``): the propellers' airflow disturbs the vehicle close to the
picking and dropping places (the paper's Sec. VI-B). Deterministic for a given seed and call
sequence (one call per physics step).
"""

from __future__ import annotations

import math

import numpy as np
from aeromanip.controller.types import VehicleState
from aeromanip.controller.vec3 import Vec3
from aeromanip.vehicles.sim_world import SimWorld, surface_height

_BLOCK = 4096


class GroundTurbulence:
    """Callable ``force(t, state) -> Vec3`` [N], for :class:`vehicles.simulator.SimulatedVehicle`."""

    def __init__(
        self, height: float, force_std: float, correlation_time: float, physics_step: float, seed: int,
        world: SimWorld | None = None,
    ) -> None:
        self.height = height
        self.force_std = force_std
        self._decay = math.exp(-physics_step / correlation_time)
        self._drive = math.sqrt(1.0 - self._decay * self._decay)
        self._rng = np.random.default_rng(seed)
        self._noise: list[float] = []
        self._i = 0
        self._x: Vec3 = (0.0, 0.0, 0.0)
        self._world = world if world is not None else SimWorld()

    def _normal(self) -> float:
        if self._i >= len(self._noise):
            self._noise = self._rng.standard_normal(_BLOCK).tolist()
            self._i = 0
        v = self._noise[self._i]
        self._i += 1
        return v

    @property
    def decay(self) -> float:
        """The processes' decay per physics step, exp(-h/correlation_time)."""
        return self._decay

    @property
    def drive(self) -> float:
        """The normals' weight per physics step, sqrt(1 - decay^2) (unit variance)."""
        return self._drive

    @property
    def world(self) -> SimWorld:
        """The surfaces under the quadrotor that set its height (pads and ground)."""
        return self._world

    def gust_state(self) -> tuple[Vec3, list[float], int]:
        """The processes now, the drawn normals and the index of the next unused one (for a
        caller that steps the processes itself: :func:`gust_step` on three normals per step, then
        :meth:`set_gust_state`)."""
        return self._x, self._noise, self._i

    def set_gust_state(self, x: Vec3, index: int) -> None:
        """The processes and the next unused normal after a caller's steps."""
        self._x, self._i = x, index

    def draw_more(self) -> None:
        """Append the next block of normals to the unused ones (the stream is the same as
        :meth:`__call__` draws it: blocks of the seeded generator, in order)."""
        self._noise = self._noise[self._i:] + self._rng.standard_normal(_BLOCK).tolist()
        self._i = 0

    def __call__(self, t: float, state: VehicleState) -> Vec3:
        self._x = gust_step(self._x, self._normal(), self._normal(), self._normal(), self._decay, self._drive)
        P = state.quad_pos
        return gust_force(self._x, self.force_std, self.height, P[2] - surface_height(self._world, P[0], P[1]))


def gust_step(x: Vec3, n0: float, n1: float, n2: float, decay: float, drive: float) -> Vec3:
    """One physics step of the three unit-variance Gauss-Markov processes, driven by the normals
    (n0, n1, n2)."""
    return (decay * x[0] + drive * n0, decay * x[1] + drive * n1, decay * x[2] + drive * n2)


def gust_force(x: Vec3, force_std: float, height: float, quad_height: float) -> Vec3:
    """The gust force [N] of the processes ``x`` on a quadrotor ``quad_height`` [m] above the
    surface under it: ``force_std (1 - h/height) x``, 0 above ``height``."""
    scale = force_std * max(0.0, 1.0 - quad_height / height)
    return (scale * x[0], scale * x[1], scale * x[2])
