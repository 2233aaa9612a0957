"""``aeromanip sweep``: a Monte Carlo sweep of a mission on the built-in simulator, its report
(table, JSON, JUnit XML, plots) and its CI gate; and ``aeromanip run ... --sweep-run K``, which
flies run K of a sweep alone.

Exit codes: 0 when the sweep ran (and passed ``--min-success``), 1 when the lower end of the
success rate's 95 % interval is below ``--min-success``, 2 for a user error.
"""

from __future__ import annotations

import argparse
import shlex
import sys
from pathlib import Path
from typing import Any

from aeromanip.mission.app.arguments import mission_path
from aeromanip.mission.app.console import write_json
from aeromanip.mission.app.sweep_junit import write_junit
from aeromanip.mission.app.sweep_report import CommandFor, SweepProgress, print_report, report_json
from aeromanip.mission.errors import UserError
from aeromanip.mission.mission_model import Mission
from aeromanip.mission.sweep_exec import default_workers, run_sweep
from aeromanip.mission.sweep_file import load_mission_and_sweep
from aeromanip.mission.sweep_run import case_simulator, sweep_case
from aeromanip.vehicles.simulator import SimulatedVehicle


def add_sweep_parser(sub: Any) -> None:
    """``aeromanip sweep`` in the command line's subcommands."""
    p = sub.add_parser("sweep", help="Monte Carlo sweep of a mission on the built-in simulator, with a CI gate")
    p.add_argument("mission", nargs="?", help="the mission YAML file (its sweep: section, if any, is the sweep)")
    p.add_argument("--example", metavar="NAME", help="sweep a mission shipped with the package")
    p.add_argument("--sweep", metavar="SWEEP.yaml",
                   help="the perturbations (a file with a sweep: section); default: the mission's own sweep: "
                        "section, else the seeds alone")
    p.add_argument("--runs", type=int, help="number of runs (default: the sweep's runs, else 100)")
    p.add_argument("--workers", type=int, help=f"local worker processes (default: all cores, {default_workers()} here)")
    p.add_argument("--cluster", metavar="ADDRESS",
                   help="run on an existing Dask distributed scheduler (e.g. tcp://host:8786) instead")
    p.add_argument("--max-wall", type=float, metavar="S", help="stop after S seconds of wall time with the runs done")
    p.add_argument("--min-success", type=float, metavar="P",
                   help="exit 1 unless the lower end of the success rate's 95 %% CI is at least P")
    p.add_argument("--json", metavar="FILE", help="write the report as JSON")
    p.add_argument("--junit", metavar="FILE", help="write JUnit XML: one test case per run")
    p.add_argument("--plot", metavar="DIR", help="write PNGs: placement error, success against each parameter")
    p.add_argument("--log-dir", metavar="DIR", help="keep every run's MCAP log in DIR (default: no logs)")
    p.add_argument("--plain", action="store_true",
                   help="fly the plain-Python path (the reference) instead of the compiled one (the same outcomes)")
    p.set_defaults(func=cmd_sweep)


def add_sweep_run_arguments(p: argparse.ArgumentParser) -> None:
    """``--sweep`` and ``--sweep-run`` of ``aeromanip run``."""
    p.add_argument("--sweep", metavar="SWEEP.yaml", help="with --sweep-run: the sweep file (default: the mission's "
                   "sweep: section, else the seeds alone)")
    p.add_argument("--sweep-run", type=int, metavar="K", help="fly run K of the sweep: its drawn parameters and seed")


def sweep_run_setup(args: argparse.Namespace, mission: Mission, path: Path) -> tuple[int, SimulatedVehicle] | None:
    """For ``aeromanip run --sweep-run K``: run K's simulator seed and its simulator (the true
    world it drew), after a line saying what it drew; None without ``--sweep-run``."""
    if args.sweep_run is None:
        if args.sweep is not None:
            raise UserError("--sweep: give --sweep-run K too (the run of the sweep to fly)")
        return None
    if args.sweep_run < 0:
        raise UserError(f"--sweep-run: expected a run number >= 0, got {args.sweep_run}")
    if args.seed is not None:
        raise UserError("--seed: not with --sweep-run (the run has its own seed)")
    if getattr(args, "dynamics", None) is not None:
        raise UserError("--dynamics: not with --sweep-run (the run flies the mission file's dynamics, "
                        "as the sweep did)")
    if args.backend != "sim":
        raise UserError(f"--sweep-run: the sweep's runs fly the built-in simulator, not --backend {args.backend}")
    _, spec = load_mission_and_sweep(path, args.sweep)
    case = sweep_case(mission, spec, args.sweep_run)
    drawn = ", ".join(f"{k} = {v:.6g}" for k, v in case.values) or "the seed alone"
    print(f"sweep run {case.index} (sweep seed {spec.seed}): {drawn}", flush=True)
    return case.sim_seed, case_simulator(mission, case)


def repro_command(args: argparse.Namespace) -> CommandFor:
    """The ``aeromanip run`` command that flies run k of this sweep again."""
    where = ["--example", args.example] if args.example is not None else [args.mission]
    sweep = ["--sweep", args.sweep] if args.sweep is not None else []

    def command(index: int) -> str:
        return shlex.join(["aeromanip", "run", *where, *sweep, "--sweep-run", str(index)])

    return command


def _writable_file(option: str, value: str | None) -> None:
    if value is None:
        return
    parent = Path(value).parent
    if not parent.is_dir():
        raise UserError(f"{option} {value}: no directory {parent}")


def _directory(option: str, value: str | None) -> None:
    if value is None:
        return
    try:
        Path(value).mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UserError(f"{option} {value}: cannot create the directory: {exc.strerror or exc}") from None


def _check_options(args: argparse.Namespace) -> None:
    if args.runs is not None and args.runs < 1:
        raise UserError(f"--runs: expected a positive integer, got {args.runs}")
    if args.workers is not None and args.workers < 1:
        raise UserError(f"--workers: expected a positive integer, got {args.workers}")
    if args.workers is not None and args.cluster is not None:
        raise UserError("--workers: not with --cluster (the cluster's workers run the sweep)")
    if args.max_wall is not None and not args.max_wall > 0:
        raise UserError(f"--max-wall: expected a positive number of seconds, got {args.max_wall:g}")
    if args.min_success is not None and not 0.0 <= args.min_success <= 1.0:
        raise UserError(f"--min-success: expected a fraction in [0, 1], got {args.min_success:g}")
    _writable_file("--json", args.json)
    _writable_file("--junit", args.junit)
    _directory("--log-dir", args.log_dir)
    _directory("--plot", args.plot)


def cmd_sweep(args: argparse.Namespace) -> int:
    """``aeromanip sweep``: fly the runs, report, gate."""
    path = mission_path(args)
    _check_options(args)
    mission, spec = load_mission_and_sweep(path, args.sweep)
    runs = args.runs if args.runs is not None else spec.runs
    where = f"cluster {args.cluster}" if args.cluster else f"{args.workers or default_workers()} worker(s)"
    print(f"sweep of {mission.name}: {runs} run(s), seed {spec.seed}, {len(spec.varied)} parameter(s) varied, "
          f"{where}" + (f", at most {args.max_wall:g} s" if args.max_wall else ""), file=sys.stderr, flush=True)
    progress = SweepProgress(runs)
    try:
        result = run_sweep(mission, spec, runs=runs, workers=args.workers, cluster=args.cluster,
                           max_wall=args.max_wall, log_dir=args.log_dir, source_file=str(path), on_outcome=progress,
                           fast=not args.plain)
    finally:
        progress.finish()
    command_for = repro_command(args)
    if args.json:
        write_json(args.json, report_json(result, command_for))
    if args.junit:
        write_junit(args.junit, result, command_for)
    print_report(result, command_for)
    if args.plot:
        from aeromanip.mission.app.sweep_plots import plot_sweep  # matplotlib: heavy, only for --plot

        for f in plot_sweep(result, args.plot):
            print(f"plot written to {f}")
    if args.log_dir:
        print(f"logs written to {args.log_dir}")
    if args.min_success is None:
        return 0
    low = result.success_ci95[0]
    verdict = "pass" if result.passes(args.min_success) else "FAIL"
    print(f"CI gate: lower end of the 95 % CI {low:.4f} {'>=' if verdict == 'pass' else '<'} "
          f"--min-success {args.min_success:g}: {verdict}")
    return 0 if verdict == "pass" else 1
