"""The `aeromanip` command line."""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

from controller.params import ParameterError
from mission.yaml_source import FileError
from vehicles.simulator import SimulationDivergedError


class UserError(Exception):
    """An error the user can act on: printed as one line, exit code 2."""


def _fmt(v: Any) -> str:
    if v is None:
        return "never"
    if isinstance(v, float):
        return f"{v:.6g}"
    return str(v)


def print_table(rows: dict[str, Any], out: Any = sys.stdout) -> None:
    width = max(len(k) for k in rows)
    for k, v in rows.items():
        print(f"  {k:<{width}}  {_fmt(v)}", file=out)


def write_json(path: str, data: dict[str, Any]) -> None:
    try:
        Path(path).write_text(json.dumps(data, indent=2) + "\n", encoding="utf-8")
    except OSError as exc:
        raise UserError(f"{path}: cannot write: {exc.strerror or exc}") from None


def cmd_sim(args: argparse.Namespace) -> int:
    from mission.scenario import load_scenario
    from mission.scenario_runner import run_scenario

    sc = load_scenario(args.scenario)
    if args.control is not None:
        if args.control == "continuous":
            sc = replace(sc, control_rate=None, torque_rate=None)
        else:
            try:
                rate = float(args.control)
            except ValueError:
                raise UserError(f"--control: expected 'continuous' or a rate in Hz, got {args.control!r}") from None
            if not rate > 0:
                raise UserError(f"--control: expected a positive rate in Hz, got {args.control!r}")
            sc = replace(sc, control_rate=rate)
    if args.torque_rate is not None:
        sc = replace(sc, torque_rate=args.torque_rate)
    if args.duration is not None:
        if not args.duration > 0:
            raise UserError(f"--duration: expected a positive number of seconds, got {args.duration}")
        sc = replace(sc, duration=args.duration)
    if args.no_estimator:
        sc = replace(sc, estimator=False)
    if sc.control_rate is not None:
        _check_rates(sc.control_rate, sc.torque_rate, sc.physics_step)
    mode = "continuous" if sc.control_rate is None else f"sampled at {sc.control_rate:g} Hz"
    if sc.torque_rate is not None:
        mode += f", torque at {sc.torque_rate:g} Hz"
    print(f"scenario {sc.name}: {sc.duration:g} s, {mode}, b = {sc.disturbance:g} N, "
          f"estimator {'on' if sc.estimator else 'off'}")
    recorder = None
    if args.log:
        from mission.scenario_log import ScenarioLogRecorder

        recorder = ScenarioLogRecorder.open(args.log, sc, args.scenario)
    try:
        result = run_scenario(sc, recorder)
    finally:
        if recorder is not None:
            recorder.close(None)
    if recorder is not None:
        recorder.close(result.summary)
    print_table(result.summary)
    if args.json:
        write_json(args.json, result.summary)
    if args.plot:
        from mission.scenario_plot import plot_fig2

        plot_fig2(result.trace, f"{sc.name} ({mode})", args.plot)
        print(f"figure written to {args.plot}")
    return 0


def _check_rates(control_rate: float, torque_rate: float | None, physics_step: float) -> None:
    from mission.scenario import rate_problem

    problem = rate_problem(control_rate, torque_rate, physics_step)
    if problem is not None:
        raise UserError(f"{problem[0]}: {problem[1]}")


def cmd_bench(args: argparse.Namespace) -> int:
    from mission.bench import run_bench

    if args.repeats < 1:
        raise UserError(f"--repeats: expected a positive integer, got {args.repeats}")
    print(f"benchmark: medians over {args.repeats} runs (baseline: {args.baseline_repeats})", flush=True)
    result = run_bench(args.repeats, args.baseline_repeats)
    print_table(result)
    if args.json:
        write_json(args.json, result)
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="aeromanip", description="Aerial pick-and-place with a quadrotor and a rigid-link manipulator."
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    p = sub.add_parser("sim", help="run a closed-loop simulation scenario (e.g. fig2)")
    p.add_argument("scenario", help="a scenario YAML file, or the name of a shipped one (fig2)")
    p.add_argument("--control", help="'continuous' or a control rate in Hz (overrides the file)")
    p.add_argument("--torque-rate", type=float, help="joint-torque rate in Hz (a multiple of the control rate)")
    p.add_argument("--duration", type=float, help="seconds (overrides the file)")
    p.add_argument("--no-estimator", action="store_true", help="switch the disturbance estimator off")
    p.add_argument("--json", metavar="PATH", help="write the summary as JSON")
    p.add_argument("--plot", metavar="PATH", help="write a PNG in the layout of the paper's Fig. 2")
    p.add_argument("--log", metavar="FILE.mcap", help="write an MCAP log of the run")
    p.set_defaults(func=cmd_sim)

    p = sub.add_parser("bench", help="benchmark the controller, the simulator and the Fig. 2 run")
    p.add_argument("--json", metavar="PATH", help="write the figures as JSON")
    p.add_argument("--repeats", type=int, default=3, help="runs of the Fig. 2 benchmark (default 3)")
    p.add_argument("--baseline-repeats", type=int, default=1, help="runs of the solve_ivp baselines (default 1)")
    p.set_defaults(func=cmd_bench)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args))
    except (FileError, UserError) as exc:
        print(f"aeromanip: error: {exc}", file=sys.stderr)
        return 2
    except ParameterError as exc:
        print(f"aeromanip: error: {exc}", file=sys.stderr)
        return 2
    except SimulationDivergedError as exc:
        print(f"aeromanip: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("aeromanip: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
