"""The compiled fast path: the simulator's held plant steps and the control law compiled with
numba from the very functions the plain-Python path runs (nothing is written twice).

:func:`compile_functions` takes plain functions on floats, tuples and NamedTuples
(``vehicles/plant.py``, ``vehicles/simulator.py``'s :func:`~aeromanip.vehicles.simulator.held_steps`,
the controller's law functions) and returns them compiled, each seeing the compiled versions of
the others by their names, so that a compiled function calls compiled code all the way down while
the modules themselves stay plain Python (the controller imports nothing of numba).

Compiled code is cached on disk (numba's cache: next to the sources, or in the user's cache
directory where the package is read-only), so the compile cost is paid once per installation;
the cache of every compiled function is keyed on all the source files compiled together, so an
edit to a callee in another module recompiles its callers too (numba alone keys a function only on
its own file).

The compiled functions compute the same IEEE operations in the same order as Python (numba's
``fastmath`` is off, ``error_model="python"``), and the math functions (``sqrt``, ``exp``, ``pow``)
of the same C library, so the compiled path's results are bit-identical with the plain path's;
the tests check it on Fig. 2 and on the shipped missions.
"""

from __future__ import annotations

import hashlib
import os
import types
from collections.abc import Callable, Iterable
from functools import cache
from typing import Any, NamedTuple

import numpy as np
from aeromanip.controller import (
    bounded_di,
    cm_law,
    decoupled,
    estimator,
    heading,
    link_law,
    predictor,
    rk4,
    transforms,
    vec3,
)
from aeromanip.controller.compensation import PLAIN_PREDICTOR, CompensationParams, PredictorKernels
from aeromanip.controller.decoupled import LawKernels
from aeromanip.mission import phase_reference, trajectory
from aeromanip.mission.phase_reference import PhaseSampler
from aeromanip.vehicles import plant, sim_world, simulator, turbulence
from aeromanip.vehicles.simulator import HeldStepper


class FastPathUnavailableError(RuntimeError):
    """numba is not installed (a dependency of the package; absent only where no numba wheel exists)."""


def numba_available() -> bool:
    """Whether numba can be imported."""
    try:
        import numba  # noqa: F401
    except ImportError:
        return False
    return True


def _source_stamp(functions: Iterable[Callable[..., Any]]) -> str:
    """One stamp of every source file the functions come from (path, modification time, size)."""
    h = hashlib.sha256()
    for path in sorted({f.__code__.co_filename for f in functions}):
        st = os.stat(path)
        h.update(f"{path}\0{st.st_mtime_ns}\0{st.st_size}\0".encode())
    return h.hexdigest()


def _key_cache_on(dispatcher: Any, stamp: str) -> None:
    """Make ``dispatcher``'s on-disk cache valid only for the sources of ``stamp``: numba keeps
    the stamp of the function's own file in the cache's index and drops entries whose stamp
    differs (its cache internals, present in every numba >= 0.60; without them, numba's own
    per-file stamp stays)."""
    cache_file = getattr(getattr(dispatcher, "_cache", None), "_cache_file", None)
    if cache_file is not None and hasattr(cache_file, "_source_stamp"):
        cache_file._source_stamp = stamp


def compile_functions(functions: Iterable[Callable[..., Any]]) -> dict[str, Any]:
    """The functions compiled (numba ``njit``, cached on disk), by name. Each one's globals are a
    copy of its module's in which the names of the other given functions are their compiled
    versions; the originals are untouched. Compilation is lazy: on a function's first call."""
    try:
        import numba
    except ImportError as exc:
        raise FastPathUnavailableError("the compiled fast path needs numba: install numba (pip install numba)") from exc
    funcs = list(functions)
    stamp = _source_stamp(funcs)
    namespaces: dict[int, dict[str, Any]] = {}
    compiled: dict[str, Any] = {}
    for fn in funcs:
        if fn.__name__ in compiled:
            raise ValueError(f"compile_functions: two functions named {fn.__name__!r}")
        ns = namespaces.setdefault(id(fn.__globals__), dict(fn.__globals__))
        copy = types.FunctionType(fn.__code__, ns, fn.__name__, fn.__defaults__, fn.__closure__)
        copy.__qualname__, copy.__module__, copy.__doc__ = fn.__qualname__, fn.__module__, fn.__doc__
        dispatcher = numba.njit(cache=True, error_model="python")(copy)
        _key_cache_on(dispatcher, stamp)
        compiled[fn.__name__] = dispatcher
    for ns in namespaces.values():
        for name, dispatcher in compiled.items():
            if name in ns:
                ns[name] = dispatcher
    return compiled


PLANT_FUNCTIONS = (
    vec3.add, vec3.sub, vec3.scale, vec3.axpy, vec3.dot, vec3.cross, vec3.norm, vec3.normalized, vec3.perp,
    vec3.column, vec3.orthonormalized,
    plant.plant_rhs, plant.plant_step, plant.locked_rhs, plant.locked_step, rk4.stage21, rk4.rk4_sum21,
    rk4.stage15, rk4.rk4_sum15, plant.full_to_locked, plant.locked_to_full, plant.constraint_drift,
    plant.projected_onto_constraints,
    sim_world.highest_surface, turbulence.gust_step, turbulence.gust_force,
    simulator.tip_support_force, simulator.state_is_finite, simulator.drift_breaks_down, simulator.needs_projection,
    simulator.lifts_off,
    simulator.checked_step, simulator.held_steps,
)
"""What the held plant steps run: the simulator's inner loop and everything it calls."""

LAW_FUNCTIONS = (
    vec3.matvec, vec3.matTvec,
    transforms.cm_reference_of, transforms.cm_pos_vel_of, transforms.plant_to_decoupled_of,
    transforms.link_torque_from_acc_of,
    bounded_di.shaping, bounded_di.shaping_integral, bounded_di._saturated_di_axis, bounded_di.saturated_di,
    cm_law.cm_law_from_di, cm_law.quad_rate_for_acc_rate, link_law.link_law,
    estimator.projection_level, estimator.project_kkk, estimator.project_smooth, estimator.ball_projection_level,
    estimator.project_kkk_ball, estimator.project_smooth_ball, heading.wrap_angle, heading.heading_of,
    heading.with_heading_rate,
    decoupled.law_coords, decoupled._laws, decoupled._law_output, decoupled.law_thrust, decoupled.law_force3,
    decoupled.law_link_torque, decoupled.evaluate_thrust, decoupled.evaluate_force3,
)
"""The control law of spec §9 (both disturbance models) and everything it calls."""

REFERENCE_FUNCTIONS = (
    trajectory.septic, trajectory.segment_derivatives, trajectory.blend_derivatives, trajectory.warp_derivs,
    phase_reference.phase_sample,
)
"""A mission phase's reference at a time warp's state (the warp itself stays in Python)."""

PREDICTOR_FUNCTIONS = (
    predictor.advance_modes, predictor.modes_output, predictor.last_acting, predictor.walk_to, predictor.walk_channel,
    predictor.walk_responses, predictor.walk_states, predictor.copy_modes, predictor.model_field, predictor.model_step,
    predictor.mean_torque, predictor.felt_thrust, predictor.felt_rate, predictor.step_queries, predictor.write_row,
    predictor.predicted_states, predictor.predicted,
)
"""The compensation stage's inner loops (controller/compensation.md §2, §3): the responses' walk
over the applied commands and the plant model's RK4 over the grid (the RK4 stages are the plant's)."""


def float_buffer(values: Any, width: int | None = None) -> np.ndarray:
    """The compiled predictor's buffer of floats: a list, or a list of rows of ``width``."""
    out = np.array(values, dtype=np.float64)
    return out if width is None else out.reshape(len(values), width)


def int_buffer(values: Any) -> np.ndarray:
    return np.array(values, dtype=np.int64)


def complex_buffer(values: Any, width: int) -> np.ndarray:
    """The compiled predictor's buffer of complex numbers: a list of rows of ``width``."""
    return np.array(values, dtype=np.complex128).reshape(len(values), width)


def zero_buffer(rows: int, width: int, complex_: bool) -> np.ndarray:
    """The compiled predictor's buffer of ``rows`` rows of ``width`` zeros (complex with ``complex_``)."""
    return np.zeros((rows, width), dtype=np.complex128 if complex_ else np.float64)


def listed(buffer: np.ndarray) -> Any:
    """The nested lists of Python numbers of a buffer."""
    return buffer.tolist()


class FastPath(NamedTuple):
    """The compiled kernels: the simulator's ``step_kernel``, the controller's ``kernels``, the
    mission executor's ``phase_sampler`` and the compensation stage's ``kernels`` (see
    :func:`warmed_predictor`)."""

    held_steps: HeldStepper
    law: LawKernels
    phase_sample: PhaseSampler
    predictor: PredictorKernels


@cache
def fast_path() -> FastPath:
    """The compiled kernels (compiled once per process, loaded from the disk cache when there)."""
    compiled = compile_functions(PLANT_FUNCTIONS + LAW_FUNCTIONS + REFERENCE_FUNCTIONS + PREDICTOR_FUNCTIONS)
    return FastPath(compiled["held_steps"],
                    LawKernels(compiled["evaluate_thrust"], compiled["evaluate_force3"], compiled["law_link_torque"]),
                    compiled["phase_sample"],
                    PredictorKernels(compiled["predicted"], float_buffer, int_buffer, complex_buffer, zero_buffer,
                                     listed))


@cache
def warmed_predictor() -> PredictorKernels:
    """The compensation stage's compiled kernels, each called once (compiled, or loaded from the
    disk cache, here rather than at a control loop's first tick)."""
    k = fast_path().predictor
    table = predictor.ResponseTable(complex_buffer([[-1.0 + 0j]], 1), complex_buffer([[1.0 + 0j]], 1),
                                    float_buffer([0.0]))
    state = [0.0] * 6 + [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0] + [0.0, 0.0, -1.0, 0.0, 0.0, 0.0]
    k.predict(table, int_buffer([1]), float_buffer([[0.0] * predictor.ROW_SIZE], predictor.ROW_SIZE), 0, 0.0,
              0.001, 0.0, float_buffer([0.0, 0.001]), float_buffer(state),
              predictor.ModelConstants(True, False, 0.0, 0.0, 0.0, 0.0, 1.0, 1.0, 1.0, 9.81), complex_buffer([[0j]], 1),
              zero_buffer(1, 1, True), zero_buffer(1, 1, True), zero_buffer(1, 3, False), zero_buffer(1, 3, False),
              zero_buffer(2, predictor.OUT_SIZE, False))
    return k


def predictor_kernels(fast: bool, params: CompensationParams) -> PredictorKernels:
    """The compensation stage's kernels for a loop: compiled and warmed (:func:`warmed_predictor`)
    with ``fast`` when the stage does something, else the plain ones (the same results)."""
    return warmed_predictor() if fast and params.active else PLAIN_PREDICTOR
