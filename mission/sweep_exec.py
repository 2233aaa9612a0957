"""Running a sweep's runs: in this process, in local worker processes
(:class:`concurrent.futures.ProcessPoolExecutor`, spawned), or on an existing Dask distributed
cluster through its futures API (``Client(address).submit`` / ``as_completed``). Each run is one
call of :func:`aeromanip.mission.sweep_run.run_one`; which worker flies it changes nothing.

A wall-time limit is a deadline in every run's task: runs under way when it passes stop at their
next control tick (``cut``, not counted), runs not started are cancelled, and the result counts
the runs 0 .. n-1 that all finished (:func:`aeromanip.mission.sweep_stats.counted_prefix`).
"""

from __future__ import annotations

import multiprocessing
import os
import time
import uuid
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import Future, ProcessPoolExecutor, as_completed
from typing import Any, Protocol

from aeromanip.mission.errors import UserError
from aeromanip.mission.mission_model import Mission
from aeromanip.mission.sweep_run import RunOutcome, RunTask, run_one
from aeromanip.mission.sweep_spec import SweepSpec
from aeromanip.mission.sweep_stats import SweepResult, counted_prefix

OutcomeSink = Callable[[RunOutcome], None]
"""Called with every run's outcome as it arrives (in the order they finish)."""

RunFunction = Callable[[RunTask], RunOutcome]
"""What flies one run (:func:`aeromanip.mission.sweep_run.run_one`): a module-level function,
so that it pickles by name to a worker."""


def default_workers() -> int:
    """All the cores this process may use."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


def run_sweep(
    mission: Mission,
    spec: SweepSpec,
    *,
    runs: int | None = None,
    workers: int | None = None,
    cluster: str | None = None,
    max_wall: float | None = None,
    log_dir: str | None = None,
    source_file: str | None = None,
    on_outcome: OutcomeSink | None = None,
    run: RunFunction = run_one,
    fast: bool = True,
) -> SweepResult:
    """Fly runs 0 .. ``runs``-1 (default: the spec's) of ``spec`` for ``mission``.

    workers: local processes (default: all cores; 1: in this process); cluster: the address of
    a Dask distributed scheduler to run on instead; max_wall: stop after this many seconds with
    the runs finished by then; log_dir: keep each run's MCAP log there, with ``source_file``
    (the mission file) attached; on_outcome: gets each outcome as it arrives; run: the function
    that flies one run; fast: the compiled fast path (else the plain one; the outcomes are the
    same).
    """
    n = spec.runs if runs is None else runs
    wall0 = time.perf_counter()
    deadline = time.time() + max_wall if max_wall is not None else None
    tasks = [RunTask(mission, spec, k, log_dir, source_file, deadline, fast) for k in range(n)]
    sink = on_outcome if on_outcome is not None else _ignore
    if cluster is not None:
        outcomes, used = _on_cluster(cluster, tasks, deadline, sink, run)
    else:
        used = default_workers() if workers is None else workers
        if used == 1:
            outcomes = list(_in_process(tasks, deadline, sink, run))
        else:
            outcomes = _in_processes(used, tasks, deadline, sink, run)
    counted = counted_prefix(outcomes)
    return SweepResult(mission.name, spec, n, counted, len(counted) < n, used, cluster,
                       time.perf_counter() - wall0)


def _ignore(_outcome: RunOutcome) -> None:
    pass


def _past(deadline: float | None) -> bool:
    return deadline is not None and time.time() >= deadline


def _in_process(tasks: Iterable[RunTask], deadline: float | None, sink: OutcomeSink,
                run: RunFunction) -> Iterator[RunOutcome]:
    for task in tasks:
        if _past(deadline):
            return
        outcome = run(task)
        sink(outcome)
        yield outcome


class _Finished(Protocol):
    """A finished future of either executor (concurrent.futures or distributed)."""

    def cancelled(self) -> bool: ...

    def result(self) -> RunOutcome: ...


def _collect(finished: Iterable[_Finished], deadline: float | None, sink: OutcomeSink,
             cancel_rest: Callable[[], None]) -> list[RunOutcome]:
    """The outcomes of the futures as they finish; past the deadline the runs not started are
    cancelled (those under way stop themselves: their tasks carry the deadline)."""
    outcomes: list[RunOutcome] = []
    try:
        for fut in finished:
            if fut.cancelled():
                continue
            outcome = fut.result()
            outcomes.append(outcome)
            sink(outcome)
            if _past(deadline):
                cancel_rest()
    except BaseException:
        cancel_rest()
        raise
    return outcomes


def _in_processes(workers: int, tasks: list[RunTask], deadline: float | None, sink: OutcomeSink,
                  run: RunFunction) -> list[RunOutcome]:
    context = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(max_workers=workers, mp_context=context) as pool:
        futures: list[Future[RunOutcome]] = [pool.submit(run, t) for t in tasks]

        def cancel_rest() -> None:
            for f in futures:
                f.cancel()

        return _collect(as_completed(futures), deadline, sink, cancel_rest)


def _on_cluster(address: str, tasks: list[RunTask], deadline: float | None, sink: OutcomeSink,
                run: RunFunction) -> tuple[list[RunOutcome], int]:
    try:
        # dask.distributed: an optional dependency (the 'cluster' extra), and heavy to import
        import distributed
    except ImportError:
        raise UserError("--cluster needs dask's distributed scheduler: pip install 'aeromanip[cluster]'") from None
    try:
        client = distributed.Client(address, set_as_default=False, timeout=30)
    except (OSError, TimeoutError, ValueError) as exc:
        raise UserError(f"--cluster {address}: cannot connect to the Dask scheduler: {exc}") from None
    with client:
        threads: dict[Any, int] = client.nthreads()
        token = uuid.uuid4().hex
        futures = [client.submit(run, t, pure=False, key=f"aeromanip-run-{t.index}-{token}") for t in tasks]

        def cancel_rest() -> None:
            client.cancel([f for f in futures if not f.done()])

        outcomes = _collect(distributed.as_completed(futures, loop=client.loop), deadline, sink, cancel_rest)
    return outcomes, sum(threads.values())
