"""The sweep's benchmark: the wall time of one run of a mission (``run_one``, no log) and of a
sweep of it with 1 and with 2 local workers — medians over repeats, the runs per second and the
ratios. Run it as ``python -m aeromanip.mission.app.sweep_bench [--example NAME] [--runs N]
[--repeats R] [--sweep SWEEP]``; it prints a table and, with ``--json FILE``, writes the figures.

The sweeps are seeds only unless ``--sweep`` says otherwise; the figures include the workers'
start (spawned processes import the package)."""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from collections.abc import Sequence

from aeromanip.mission.app.console import print_table, write_json
from aeromanip.mission.errors import UserError
from aeromanip.mission.mission_file import example_path
from aeromanip.mission.sweep_exec import run_sweep
from aeromanip.mission.sweep_file import load_mission_and_sweep
from aeromanip.mission.sweep_run import RunTask, run_one


def run_sweep_bench(example: str = "pick-and-place", runs: int = 20, repeats: int = 3,
                    workers: Sequence[int] = (1, 2), sweep: str | None = None) -> dict[str, float]:
    """The figures: medians over ``repeats`` [s], for the shipped ``example``."""
    mission, spec = load_mission_and_sweep(example_path(example), sweep)
    single = []
    for k in range(repeats):
        t0 = time.perf_counter()
        run_one(RunTask(mission, spec, k))
        single.append(time.perf_counter() - t0)
    out: dict[str, float] = {"single_run_wall_s_median": statistics.median(single), "runs": float(runs),
                             "repeats": float(repeats)}
    walls: dict[int, list[float]] = {w: [] for w in workers}
    for _ in range(repeats):  # interleaved, so that a change in the machine's load hits every figure alike
        for w in workers:
            walls[w].append(run_sweep(mission, spec, runs=runs, workers=w).wall_time_s)
    for w in workers:
        wall = statistics.median(walls[w])
        out[f"sweep_wall_s_median_{w}_workers"] = wall
        out[f"runs_per_s_{w}_workers"] = runs / wall
    if len(workers) > 1:
        first, last = workers[0], workers[-1]
        out[f"speedup_{last}_vs_{first}_workers"] = (out[f"sweep_wall_s_median_{first}_workers"]
                                                    / out[f"sweep_wall_s_median_{last}_workers"])
    out["sweep_overhead_1_worker"] = (out.get("sweep_wall_s_median_1_workers", float("nan"))
                                      / (runs * out["single_run_wall_s_median"]))
    return out


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m aeromanip.mission.app.sweep_bench", description=__doc__)
    p.add_argument("--example", default="pick-and-place", help="the shipped mission (default pick-and-place)")
    p.add_argument("--sweep", help="a sweep file or a shipped sweep's name (default: the seeds only)")
    p.add_argument("--runs", type=int, default=20, help="runs per sweep (default 20)")
    p.add_argument("--repeats", type=int, default=3, help="repeats of each figure (default 3)")
    p.add_argument("--json", metavar="PATH", help="write the figures as JSON")
    args = p.parse_args(argv)
    try:
        if args.runs < 1 or args.repeats < 1:
            raise UserError("--runs and --repeats: expected positive integers")
        print(f"sweep benchmark: {args.example}, {args.runs} runs, medians over {args.repeats}", flush=True)
        result = run_sweep_bench(args.example, args.runs, args.repeats, sweep=args.sweep)
        print_table(result)
        if args.json:
            write_json(args.json, result)
    except UserError as exc:
        print(f"sweep_bench: error: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
