"""A sweep's report: the JSON of ``aeromanip sweep --json``, the table it prints, and its
progress bar on stderr."""

from __future__ import annotations

import sys
import time
from collections.abc import Callable
from typing import Any, TextIO

from aeromanip.mission.sweep_run import RunOutcome
from aeromanip.mission.sweep_spec import Distribution, Fixed, TruncatedNormal, Uniform
from aeromanip.mission.sweep_stats import SweepResult, percentiles

CommandFor = Callable[[int], str]
"""The ``aeromanip run`` command that flies run k again."""

WORST_RUNS = 5
"""How many of the worst runs the report shows."""


def describe_distribution(d: Distribution) -> str:
    """``uniform [0.9, 1.1]``, ``normal(0, 0.01) in [-0.03, 0.03]``, ``fixed 1.5``."""
    if isinstance(d, Fixed):
        return f"fixed {d.value:g}"
    if isinstance(d, Uniform):
        return f"uniform [{d.low:g}, {d.high:g}]"
    assert isinstance(d, TruncatedNormal)
    return f"normal({d.mean:g}, {d.std:g}) in [{d.low:g}, {d.high:g}]"


def run_record(o: RunOutcome, command_for: CommandFor) -> dict[str, Any]:
    """One run in the JSON report."""
    return {
        "run": o.index,
        "seed": o.sim_seed,
        "outcome": o.outcome,
        "reason": o.reason,
        "parameters": dict(o.values),
        "placement_error_m": list(o.placement_errors_m),
        "peak_pos_err_m": o.peak_pos_err_m,
        "peak_true_pos_err_m": o.peak_true_pos_err_m,
        "gate_pauses": o.gate_pauses,
        "sim_time_s": None if o.summary is None else o.summary["sim_time_s"],
        "wall_time_s": o.wall_time_s,
        "command": command_for(o.index),
    }


def report_json(r: SweepResult, command_for: CommandFor) -> dict[str, Any]:
    """The JSON report (``--json``)."""
    low, high = r.success_ci95
    return {
        "mission": r.mission,
        "sweep_seed": r.spec.seed,
        "varied": {v.key: describe_distribution(v.dist) for v in r.spec.varied},
        "requested_runs": r.requested,
        "runs": r.runs,
        "stopped_early": r.stopped_early,
        "successes": r.successes,
        "success_rate": r.success_rate,
        "success_ci95": [low, high],
        "failures_by_reason": r.failures_by_reason,
        "placement_error_m": percentiles(r.placement_errors_m),
        "peak_pos_err_m": percentiles(r.peak_pos_errs_m),
        "peak_true_pos_err_m": percentiles(r.peak_true_pos_errs_m),
        "gate_pauses": r.gate_pauses,
        "workers": r.workers,
        "cluster": r.cluster,
        "wall_time_s": r.wall_time_s,
        "run_wall_time_s": percentiles([o.wall_time_s for o in r.outcomes]),
        "worst_runs": [run_record(o, command_for) for o in r.worst(WORST_RUNS)],
        "failures": [{"run": o.index, "seed": o.sim_seed, "outcome": o.outcome, "reason": o.reason,
                      "command": command_for(o.index)} for o in r.failures],
        "per_run": [run_record(o, command_for) for o in r.outcomes],
    }


def _cm(x: float | None) -> str:
    return "-" if x is None else f"{x * 100:.2f}"


def _pcts_cm(values: list[float]) -> str:
    p = percentiles(values)
    return "  ".join(f"{k} {_cm(v)}" for k, v in p.items()) if values else "none"


def _values(o: RunOutcome) -> str:
    return "  ".join(f"{k}={v:.4g}" for k, v in o.values) or "(seed only)"


def print_report(r: SweepResult, command_for: CommandFor, out: TextIO | None = None) -> None:
    """The report as a table for a human, on ``out`` (default: stdout)."""
    out = out if out is not None else sys.stdout
    low, high = r.success_ci95
    where = f"cluster {r.cluster} ({r.workers} threads)" if r.cluster else f"{r.workers} worker(s)"
    print(f"sweep of {r.mission}: {r.runs} run(s), seed {r.spec.seed}, {len(r.spec.varied)} parameter(s) varied, "
          f"{where}, {r.wall_time_s:.1f} s wall", file=out)
    if r.stopped_early:
        shown = f"runs 0-{r.runs - 1}" if r.runs else "no run"
        print(f"STOPPED EARLY at the wall-time limit: {r.runs} of {r.requested} runs counted ({shown}, "
              "every run before the first unfinished one)", file=out)
    for varied in r.spec.varied:
        print(f"  {varied.key:<28} {describe_distribution(varied.dist)}", file=out)
    rate = "-" if r.success_rate is None else f"{r.success_rate:.4f}"
    g = r.gate_pauses
    rows = [
        ("success rate", f"{rate} ({r.successes}/{r.runs}), 95 % CI (Wilson) [{low:.4f}, {high:.4f}]"),
        ("placement error [cm]", _pcts_cm(r.placement_errors_m)),
        ("peak position error [cm]", _pcts_cm(r.peak_pos_errs_m)),
        ("  of the true position", _pcts_cm(r.peak_true_pos_errs_m)),
        ("gate pauses", f"{g['total']} in {g['runs_with_pauses']} run(s), at most {g['max_per_run']} in one"),
    ]
    for label, text in rows:
        print(f"  {label:<26} {text}", file=out)
    reasons = r.failures_by_reason
    print(f"failures by reason: {'none' if not reasons else ''}".rstrip(), file=out)
    for reason, count in reasons.items():
        print(f"  {count:>5}  {reason}", file=out)
    print("worst runs", file=out)
    print(f"  {'run':>5}  {'seed':>10}  {'outcome':<8}  {'peak err [cm]':>13}  {'placement [cm]':>14}  parameters",
          file=out)
    for o in r.worst(WORST_RUNS):
        placement = ", ".join(_cm(e) for e in o.placement_errors_m) or "-"
        print(f"  {o.index:>5}  {o.sim_seed:>10}  {o.outcome:<8}  {_cm(o.peak_pos_err_m):>13}  {placement:>14}  "
              f"{_values(o)}", file=out)
    if r.failures:
        print("fly a failure again:", file=out)
        for o in r.failures:
            print(f"  {command_for(o.index)}    # {o.outcome}: {o.reason}", file=out)


class SweepProgress:
    """An outcome sink drawing a progress bar on ``out`` (stderr): redrawn in place on a
    terminal, a plain line every tenth of the runs otherwise."""

    WIDTH = 30

    def __init__(self, total: int, out: TextIO | None = None) -> None:
        self.total = total
        self.out = out if out is not None else sys.stderr
        self.tty = self.out.isatty()
        self.done = 0
        self.ok = 0
        self._start = time.perf_counter()
        self._next_line = 0
        self._shown = 0

    def _text(self) -> str:
        elapsed = time.perf_counter() - self._start
        eta = elapsed / self.done * (self.total - self.done) if self.done else 0.0
        return (f"{self.done}/{self.total} runs, {self.ok} ok, {self.done - self.ok} failed, "
                f"{elapsed:.0f} s, about {eta:.0f} s left")

    def _line(self) -> None:
        print(f"sweep: {self._text()}", file=self.out, flush=True)
        self._shown = self.done
        self._next_line = self.done + max(1, self.total // 10)

    def __call__(self, outcome: RunOutcome) -> None:
        if not outcome.completed:
            return
        self.done += 1
        self.ok += outcome.succeeded
        if self.tty:
            filled = round(self.WIDTH * self.done / max(self.total, 1))
            bar = "#" * filled + "-" * (self.WIDTH - filled)
            self.out.write(f"\rsweep [{bar}] {self._text()}\x1b[K")
            self.out.flush()
        elif self.done >= self._next_line or self.done == self.total:
            self._line()

    def finish(self) -> None:
        """End the bar's line (a terminal), or print the last count if not shown yet."""
        if self.tty and self.done:
            self.out.write("\n")
            self.out.flush()
        elif not self.tty and self._shown != self.done:
            self._line()
