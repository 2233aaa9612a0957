"""What a sweep's runs add up to: the success rate with its Wilson 95 % interval, the failures
counted by reason, percentiles of the placement and peak position errors, the gate pauses and
the worst runs (:class:`SweepResult`)."""

from __future__ import annotations

import math
import re
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from aeromanip.mission.sweep_run import RunOutcome
from aeromanip.mission.sweep_spec import SweepSpec

Z95 = 1.959963984540054
"""The standard normal's 97.5 % quantile: the z of a two-sided 95 % interval."""

PERCENTILES = (50, 90, 99)
"""The percentiles a sweep reports."""


def wilson_interval(successes: int, runs: int, z: float = Z95) -> tuple[float, float]:
    """The Wilson score interval of a binomial proportion (``successes`` of ``runs``) at the
    normal quantile ``z`` (default: 95 %); (0, 1) with no runs."""
    if runs == 0:
        return 0.0, 1.0
    p = successes / runs
    z2 = z * z
    denom = 1.0 + z2 / runs
    centre = (p + z2 / (2.0 * runs)) / denom
    half = z * math.sqrt(p * (1.0 - p) / runs + z2 / (4.0 * runs * runs)) / denom
    # no success (failure) has the end at exactly 0 (1): centre - half cancels only to rounding
    low = 0.0 if successes == 0 else max(0.0, centre - half)
    high = 1.0 if successes == runs else min(1.0, centre + half)
    return low, high


def percentiles(values: Sequence[float], qs: Sequence[int] = PERCENTILES) -> dict[str, float | None]:
    """``{"p50": .., "p90": .., "p99": ..}`` of ``values`` (linear interpolation between order
    statistics, numpy's default); None for each with no values."""
    if not values:
        return {f"p{q}": None for q in qs}
    found = np.percentile(np.asarray(values, dtype=float), list(qs))
    return {f"p{q}": float(v) for q, v in zip(qs, found, strict=True)}


_NUMBER = re.compile(r"(?<![A-Za-z_])[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?")


def failure_reason(outcome: str, reason: str | None) -> str:
    """A failure's reason with every number replaced by ``#`` and its outcome in front, so that
    runs that failed the same way count together: ``aborted: position error # m exceeds
    safety.max_pos_err # m``."""
    text = _NUMBER.sub("#", reason) if reason else "no reason given"
    return f"{outcome}: {text}"


@dataclass(frozen=True)
class SweepResult:
    """A finished (or stopped) sweep.

    mission: the mission's name; spec: the sweep; requested: the runs asked for; outcomes: the
    runs counted, by index (runs 0 .. n-1: after a stop at the wall-time limit, the longest
    prefix of runs that all finished, so that the figures do not depend on which runs happened to
    be quick); stopped_early: the wall-time limit stopped it; workers: processes or cluster
    threads; cluster: the cluster's address (None: local); wall_time_s: the sweep's wall time.
    """

    mission: str
    spec: SweepSpec
    requested: int
    outcomes: tuple[RunOutcome, ...]
    stopped_early: bool
    workers: int
    cluster: str | None
    wall_time_s: float

    @property
    def runs(self) -> int:
        return len(self.outcomes)

    @property
    def successes(self) -> int:
        return sum(1 for o in self.outcomes if o.succeeded)

    @property
    def success_rate(self) -> float | None:
        return self.successes / self.runs if self.runs else None

    @property
    def success_ci95(self) -> tuple[float, float]:
        return wilson_interval(self.successes, self.runs)

    @property
    def failures(self) -> tuple[RunOutcome, ...]:
        return tuple(o for o in self.outcomes if not o.succeeded)

    @property
    def failures_by_reason(self) -> dict[str, int]:
        """{normalised reason: count}, the most frequent first (ties by reason)."""
        counts = Counter(failure_reason(o.outcome, o.reason) for o in self.failures)
        return dict(sorted(counts.items(), key=lambda kv: (-kv[1], kv[0])))

    @property
    def placement_errors_m(self) -> list[float]:
        """Every released object's placement error over the runs [m]."""
        return [e for o in self.outcomes for e in o.placement_errors_m]

    @property
    def peak_pos_errs_m(self) -> list[float]:
        """Each run's peak position error [m] (runs with a summary)."""
        return [e for e in (o.peak_pos_err_m for o in self.outcomes) if e is not None]

    @property
    def peak_true_pos_errs_m(self) -> list[float]:
        """Each run's peak error of the true position [m] (runs with a summary)."""
        return [e for e in (o.peak_true_pos_err_m for o in self.outcomes) if e is not None]

    @property
    def gate_pauses(self) -> dict[str, int]:
        """total pauses, runs with at least one, the most in one run."""
        counts = [o.gate_pauses for o in self.outcomes]
        return {"total": sum(counts), "runs_with_pauses": sum(1 for c in counts if c),
                "max_per_run": max(counts, default=0)}

    def worst(self, n: int = 5) -> tuple[RunOutcome, ...]:
        """The ``n`` worst runs: failures first, then by peak position error (largest first; a
        run without one, diverged, counts as the largest), then by index."""
        def badness(o: RunOutcome) -> tuple[bool, float, int]:
            peak = o.peak_pos_err_m
            return (o.succeeded, -(math.inf if peak is None else peak), o.index)

        return tuple(sorted(self.outcomes, key=badness)[:n])

    def passes(self, min_success: float) -> bool:
        """The CI gate: the lower end of the 95 % interval is at least ``min_success``."""
        return self.success_ci95[0] >= min_success


def counted_prefix(outcomes: Sequence[RunOutcome]) -> tuple[RunOutcome, ...]:
    """The completed runs 0, 1, .. up to the first index missing or cut, by index."""
    by_index = {o.index: o for o in outcomes if o.completed}
    out: list[RunOutcome] = []
    while len(out) in by_index:
        out.append(by_index[len(out)])
    return tuple(out)
