"""One run of a Monte Carlo sweep: :func:`run_one` is the single function a sweep calls per run,
in a local process or on a cluster's worker.

Its input (:class:`RunTask`) and output (:class:`RunOutcome`) are plain, picklable data, and the
run depends on nothing else: run ``k`` flown by :func:`run_one` in a sweep, alone, or by
``aeromanip run ... --sweep-run k`` (:func:`sweep_case` + :func:`case_simulator`) gives the same
summary. A faster implementation of a run (a compiled path) replaces :func:`run_one` with one of
the same signature; the sweep does not change.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from aeromanip.controller.types import VehicleState
from aeromanip.mission.loop import LoopHooks
from aeromanip.mission.mission_model import Mission
from aeromanip.mission.perturbations import PERTURBATIONS, Truth, nominal_truth, truth_simulator
from aeromanip.mission.run_log import RunLog
from aeromanip.mission.runner import run_mission
from aeromanip.mission.sweep_spec import SweepSpec, draw_values, simulator_seed
from aeromanip.vehicles.simulator import SimulatedVehicle, SimulationDivergedError

OUTCOMES = ("success", "failed", "aborted", "diverged", "cut")
"""What became of a run: a mission's own outcomes (success, failed, aborted), ``diverged`` (the
simulation blew up) and ``cut`` (stopped unfinished at the sweep's wall-time limit: not counted)."""


@dataclass(frozen=True)
class RunCase:
    """Run ``index`` of a sweep: its simulator seed, its drawn values ((key, value) in the spec's
    order) and the true world they make."""

    index: int
    sim_seed: int
    values: tuple[tuple[str, float], ...]
    truth: Truth


def sweep_case(mission: Mission, spec: SweepSpec, index: int) -> RunCase:
    """Run ``index`` of ``spec`` for ``mission``: the values drawn from its per-run seed, applied
    to the declared world in the order of the perturbation table."""
    values = draw_values(spec, index)
    truth = nominal_truth(mission)
    for varied, (_, value) in zip(spec.varied, values, strict=True):
        truth = PERTURBATIONS[varied.parameter].apply(truth, value, varied.obj)
    return RunCase(index, simulator_seed(spec.seed, index), values, truth)


def case_simulator(mission: Mission, case: RunCase, fast: bool = False) -> SimulatedVehicle:
    """The built-in simulator of ``mission`` flying ``case``'s true world with its seed (``fast``:
    its held steps compiled)."""
    return truth_simulator(mission, case.truth, case.sim_seed, fast)


def log_name(index: int) -> str:
    """The file name of run ``index``'s MCAP log in a sweep's log directory."""
    return f"run-{index:05d}.mcap"


@dataclass(frozen=True)
class RunTask:
    """What :func:`run_one` needs: the mission, the sweep, the run's index; log_dir: keep the run's
    MCAP log there (None: no log), with ``source_file`` (the mission file) attached; deadline:
    the wall-clock time (``time.time()``) at which a run still under way is cut (None: none);
    fast: fly the compiled fast path (``mission/fast_compile.py``; the same outcome as the plain
    path, which is the reference)."""

    mission: Mission
    spec: SweepSpec
    index: int
    log_dir: str | None = None
    source_file: str | None = None
    deadline: float | None = None
    fast: bool = True


@dataclass(frozen=True)
class RunOutcome:
    """What one run gave: its index, simulator seed and drawn values; its outcome (one of
    :data:`OUTCOMES`) and reason (None on success); the mission summary (None when the
    simulation diverged or the run was cut); its wall time [s]."""

    index: int
    sim_seed: int
    values: tuple[tuple[str, float], ...]
    outcome: str
    reason: str | None
    summary: dict[str, Any] | None
    wall_time_s: float

    @property
    def completed(self) -> bool:
        """Flown to its end (not cut by the wall-time limit)."""
        return self.outcome != "cut"

    @property
    def succeeded(self) -> bool:
        return self.outcome == "success"

    @property
    def placement_errors_m(self) -> tuple[float, ...]:
        """The horizontal placement error of every object released [m]."""
        if self.summary is None:
            return ()
        return tuple(o["placement_error_m"] for o in self.summary["objects"] if o["placement_error_m"] is not None)

    @property
    def peak_pos_err_m(self) -> float | None:
        """The largest position error of the run [m] (None without a summary)."""
        return None if self.summary is None else float(self.summary["peak_pos_err_m"])

    @property
    def peak_true_pos_err_m(self) -> float | None:
        """The largest error of the simulator's true position [m] (None without a summary): the
        reported state's (:attr:`peak_pos_err_m`) is late and noisy by the dynamics' sensing."""
        if self.summary is None or self.summary.get("peak_true_pos_err_m") is None:
            return None
        return float(self.summary["peak_true_pos_err_m"])

    @property
    def gate_pauses(self) -> int:
        return 0 if self.summary is None else int(self.summary["gate_pauses"])


class _Deadline:
    """The loop's stop check at a sweep's wall-time limit."""

    def __init__(self, deadline: float) -> None:
        self.deadline = deadline
        self.hit = False

    def __call__(self, _t: float, _state: VehicleState) -> str | None:
        if time.time() < self.deadline:
            return None
        self.hit = True
        return "the sweep's wall-time limit"


def run_one(task: RunTask) -> RunOutcome:
    """Fly run ``task.index`` of the sweep and return its outcome."""
    wall0 = time.perf_counter()
    mission, case = task.mission, sweep_case(task.mission, task.spec, task.index)
    vehicle = case_simulator(mission, case, task.fast)
    deadline = _Deadline(task.deadline) if task.deadline is not None else None
    hooks = LoopHooks(stop_check=deadline) if deadline is not None else None
    log = None
    if task.log_dir is not None:
        assert task.source_file is not None, "a kept log attaches the mission file"
        log = RunLog.for_mission(
            Path(task.log_dir) / log_name(task.index), mission, task.source_file, backend="sim",
            seed=case.sim_seed,
            backend_settings={"sweep_seed": task.spec.seed, "sweep_run": task.index, "drawn": dict(case.values)},
        )
    try:
        result = run_mission(mission, vehicle, seed=case.sim_seed, recorder=log,
                             events=log.on_event if log is not None else None, hooks=hooks, fast=task.fast)
    except SimulationDivergedError as exc:
        if log is not None:
            log.close(None)
        return RunOutcome(task.index, case.sim_seed, case.values, "diverged", str(exc), None,
                          time.perf_counter() - wall0)
    except BaseException:
        if log is not None:
            log.close(None)
        raise
    if log is not None:
        log.close(result.summary)
    wall = time.perf_counter() - wall0
    if deadline is not None and deadline.hit:
        return RunOutcome(task.index, case.sim_seed, case.values, "cut", None, None, wall)
    s = result.summary
    return RunOutcome(task.index, case.sim_seed, case.values, s["outcome"], s["reason"], s, wall)
