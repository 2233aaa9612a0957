"""Convergence metrics of a closed-loop run (spec §13)."""

from __future__ import annotations

from collections.abc import Sequence


def settling_time(times: Sequence[float], errors: Sequence[float], threshold: float) -> float | None:
    """The first sample time from which ``error < threshold`` holds for the rest of the run;
    None when the last sample is not below it."""
    last_bad = -1
    for i, e in enumerate(errors):
        if not e < threshold:
            last_bad = i
    if last_bad + 1 >= len(times):
        return None
    return float(times[last_bad + 1])
