"""The pictures of ``aeromanip sweep --plot DIR``: matplotlib (Agg) PNGs of a sweep — the
placement-error histogram and ECDF, and the success rate against each varied parameter (binned,
with Wilson 95 % intervals)."""

from __future__ import annotations

import re
from pathlib import Path

import matplotlib
import numpy as np

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
from aeromanip.mission.sweep_stats import SweepResult, wilson_interval  # noqa: E402

BINS = 10
"""Bins of a success-rate plot at most (equal counts of runs)."""


def file_stem(key: str) -> str:
    """A parameter's key as part of a file name: ``load_mass_factor[box]`` -> ``load_mass_factor-box``."""
    return re.sub(r"[^A-Za-z0-9_.-]+", "-", key).strip("-")


def plot_placement(r: SweepResult, path: Path) -> None:
    """Histogram and empirical CDF of the placement errors (every released object of every run),
    with the targets' tolerance as a line when the mission has one tolerance."""
    errors = np.sort(np.asarray(r.placement_errors_m, dtype=float)) * 100.0
    fig, (hist, ecdf) = plt.subplots(1, 2, figsize=(11, 4))
    fig.suptitle(f"{r.mission}: placement error over {r.runs} runs ({len(errors)} releases)")
    if len(errors):
        hist.hist(errors, bins=min(40, max(5, len(errors) // 5)), color="0.4")
        ecdf.step(errors, np.arange(1, len(errors) + 1) / len(errors), where="post", color="k")
    hist.set_xlabel("placement error [cm]")
    hist.set_ylabel("releases")
    ecdf.set_xlabel("placement error [cm]")
    ecdf.set_ylabel("share of releases at most")
    ecdf.set_ylim(0.0, 1.02)
    for ax in (hist, ecdf):
        ax.grid(True, alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_success_against(r: SweepResult, key: str, path: Path) -> None:
    """Success rate against the values of parameter ``key``: runs in up to :data:`BINS` bins of
    equal counts, the rate of each with its Wilson 95 % interval, and every run as a tick at 0
    (failed) or 1 (succeeded)."""
    values = np.asarray([dict(o.values)[key] for o in r.outcomes], dtype=float)
    ok = np.asarray([o.succeeded for o in r.outcomes], dtype=bool)
    order = np.argsort(values, kind="stable")
    groups = [g for g in np.array_split(order, min(BINS, len(order))) if len(g)]
    centres, rates, lows, highs = [], [], [], []
    for g in groups:
        n, k = len(g), int(ok[g].sum())
        lo, hi = wilson_interval(k, n)
        centres.append(float(values[g].mean()))
        rates.append(k / n)
        lows.append(k / n - lo)
        highs.append(hi - k / n)
    fig, ax = plt.subplots(figsize=(7, 4))
    ax.errorbar(centres, rates, yerr=[lows, highs], fmt="o-", color="k", capsize=3, label="binned rate, 95 % CI")
    ax.plot(values, ok.astype(float), "|", color="tab:blue", alpha=0.4, label="runs (1 ok, 0 failed)")
    ax.set_xlabel(key)
    ax.set_ylabel("success rate")
    ax.set_ylim(-0.05, 1.05)
    ax.set_title(f"{r.mission}: success against {key} ({r.runs} runs)")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8, loc="lower left")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_sweep(r: SweepResult, out_dir: str | Path) -> list[Path]:
    """Write the sweep's pictures into ``out_dir`` (created); returns the files written. A
    parameter with one value in every run (fixed) gets no plot."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    written = [out / "placement_error.png"]
    plot_placement(r, written[0])
    for v in r.spec.varied:
        if v.dist.low == v.dist.high or not r.outcomes:
            continue
        path = out / f"success_vs_{file_stem(v.key)}.png"
        plot_success_against(r, v.key, path)
        written.append(path)
    return written
