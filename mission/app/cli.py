"""The ``aeromanip`` command line: ``run``, ``sim``, ``check``, ``example``, ``sim-vehicle``,
``sitl-bridge``, ``replay``, ``sweep`` and ``bench``.

Every user error (a bad file or option, a refusal by the vehicle) is one line on stderr and exit
code 2; a mission that fails or aborts exits with 1; a simulation that blows up the integrator
exits with 1.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path

from aeromanip.controller.compensation import DEFAULT_LEAD_TIME_CONSTANT, CompensationParams
from aeromanip.controller.params import ParameterError
from aeromanip.logs.errors import LogError
from aeromanip.logs.live import DEFAULT_HOST, DEFAULT_PORT, LiveView, LiveViewError
from aeromanip.mission.app.arguments import default_log_path, mission_argument
from aeromanip.mission.app.bench import run_bench
from aeromanip.mission.app.compensate import identified_compensation
from aeromanip.mission.app.console import (
    ProgressPrinter,
    print_mission_summary,
    print_table,
    shown,
    silence_stdout,
    write_json,
)
from aeromanip.mission.app.fast_bench import cold_sweep_bench, fast_path_bench
from aeromanip.mission.app.mavlink_cli import add_mavlink_arguments, add_sim_vehicle_parser, mavlink_run_from_args
from aeromanip.mission.app.replay import add_replay_parser
from aeromanip.mission.app.sitl_bridge import add_sitl_bridge_parser
from aeromanip.mission.app.sweep_cli import add_sweep_parser, add_sweep_run_arguments, sweep_run_setup
from aeromanip.mission.errors import UserError
from aeromanip.mission.events import EventSink, MissionEvent
from aeromanip.mission.loop import LoopHooks, RealTimePacer
from aeromanip.mission.mavlink_run import fly_mission
from aeromanip.mission.mission_file import example_names, example_text
from aeromanip.mission.mission_model import Mission
from aeromanip.mission.rates import physics_step_problem, torque_rate_problem
from aeromanip.mission.run_log import RunLog, open_mission_live_view
from aeromanip.mission.runner import mission_compensation, run_mission
from aeromanip.mission.scenario import continuous_problem, load_scenario, resolve_scenario_path
from aeromanip.mission.scenario_runner import run_scenario
from aeromanip.mission.sweep_file import load_mission_and_sweep
from aeromanip.vehicles.dynamics import PRESETS, VehicleDynamics, load_preset
from aeromanip.vehicles.simulator import SimulationDivergedError


def cmd_sim(args: argparse.Namespace) -> int:
    """``aeromanip sim SCENARIO``: a closed-loop simulation, its summary, log and Fig. 2 plot."""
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
    if args.dynamics is not None:
        sc = replace(sc, dynamics=_preset(args.dynamics))
    if sc.control_rate is not None:
        _check_rates(sc.control_rate, sc.torque_rate, sc.physics_step)
    problem = continuous_problem(sc.control_rate, sc.gains, sc.dynamics)
    if problem is not None:
        raise UserError(f"{sc.name}: control continuous: {problem}")
    if not args.compensate_time_scale > 0.0:
        raise UserError(f"--compensate-time-scale: expected a positive factor, got {args.compensate_time_scale}")
    if args.lead_time_constant is not None and not args.lead_time_constant >= 0.0:
        raise UserError(f"--lead-time-constant: expected a time >= 0 s, got {args.lead_time_constant}")
    if args.compensate:
        if sc.control_rate is None:
            raise UserError("--compensate: needs a sampled control rate (--control HZ): the continuous closed loop "
                            "has no hold interval and no vehicle response to compensate")
        response = identified_compensation(sc.dynamics)
        if args.compensate_time_scale != 1.0:
            print(f"compensation: every time constant, dead time and the delay {args.compensate_time_scale:g} times "
                  "the identified (a model that is wrong by that factor)")
            response = response.with_time_scale(args.compensate_time_scale)
        lead = DEFAULT_LEAD_TIME_CONSTANT if args.lead_time_constant is None else args.lead_time_constant
        sc = replace(sc, compensation=CompensationParams(response, predict_hold=True, lead_time_constant=lead))
    elif args.compensate_time_scale != 1.0:
        raise UserError("--compensate-time-scale: only with --compensate")
    elif args.lead_time_constant is not None:
        raise UserError("--lead-time-constant: only with --compensate")
    mode = "continuous" if sc.control_rate is None else f"sampled at {sc.control_rate:g} Hz"
    if sc.torque_rate is not None:
        mode += f", torque at {sc.torque_rate:g} Hz"
    print(f"scenario {sc.name}: {sc.duration:g} s, {mode}, b = {sc.disturbance:g} N, "
          f"estimator {'on' if sc.estimator else 'off'}")
    log = None
    if args.log:
        log = RunLog.open(args.log, backend="sim", seed=None, name=sc.name, parameters=sc,
                          source_file=resolve_scenario_path(args.scenario))
    try:
        result = run_scenario(sc, log, log.on_event if log is not None else _ignore)
    except BaseException:
        if log is not None:
            log.close(None)
        raise
    if log is not None:
        log.close(result.summary)
        print(f"log written to {args.log}")
    print_table(result.summary)
    if args.json:
        write_json(args.json, result.summary)
    if args.plot:
        from aeromanip.mission.app.fig2_plot import plot_fig2  # matplotlib: heavy, only for --plot

        plot_fig2(result.trace, f"{sc.name} ({mode})", args.plot)
        print(f"figure written to {args.plot}")
    return 0


def _preset(name: str) -> VehicleDynamics:
    try:
        return load_preset(name)
    except ParameterError as exc:
        raise UserError(f"--dynamics: {exc.message}") from None


def _ignore(_event: MissionEvent) -> None:
    pass


def _check_rates(control_rate: float, torque_rate: float | None, physics_step: float) -> None:
    problem = torque_rate_problem(control_rate, torque_rate)
    if problem is not None:
        raise UserError(f"--torque-rate: {problem}")
    problem = physics_step_problem(control_rate, torque_rate, physics_step)
    if problem is not None:
        raise UserError(f"physics_step: {problem}")


def cmd_bench(args: argparse.Namespace) -> int:
    """``aeromanip bench``: the benchmark figures (medians)."""
    if args.repeats < 1:
        raise UserError(f"--repeats: expected a positive integer, got {args.repeats}")
    if args.sweep_runs is not None and args.sweep_runs < 1:
        raise UserError(f"--sweep-runs: expected a positive integer, got {args.sweep_runs}")
    result: dict[str, float] = {}
    if not args.fast_only:
        print(f"benchmark: medians over {args.repeats} runs (baseline: {args.baseline_repeats})", flush=True)
        result.update(run_bench(args.repeats, args.baseline_repeats))
    print(f"fast path: medians over {max(5, args.repeats)} runs", flush=True)
    result.update(fast_path_bench(args.repeats))
    if args.sweep_runs is not None:
        print(f"sweep: {args.sweep_runs} runs of {args.sweep_example}, seeds only, cold compile cache", flush=True)
        result.update(cold_sweep_bench(args.sweep_example, args.sweep_runs))
    print_table(result)
    if args.json:
        write_json(args.json, result)
    return 0


def _live_error(message: str) -> None:
    print(f"aeromanip: live view: {message}", file=sys.stderr, flush=True)


def _live_view(args: argparse.Namespace, mission: Mission) -> LiveView | None:
    if args.live is None:
        return None
    try:
        live = open_mission_live_view(args.live, mission, _live_error)
    except LiveViewError as exc:
        raise UserError(str(exc)) from None
    print(f"live view: {live.url} (Foxglove: Open connection -> Foxglove WebSocket)", flush=True)
    return live


def _run_log(log_path: Path | None, live: LiveView | None, mission: Mission, path: Path, *, backend: str,
             seed: int | None, settings: dict[str, object]) -> RunLog | None:
    """The run's records: its MCAP log (unless --no-log) and/or the live view (--live)."""
    if log_path is None:
        return RunLog.live_only(live) if live is not None else None
    log = RunLog.for_mission(log_path, mission, path, backend=backend, seed=seed, backend_settings=settings)
    return log.with_live_view(live) if live is not None else log


def cmd_run(args: argparse.Namespace) -> int:
    """``aeromanip run``: fly a mission on the built-in simulator or over MAVLink."""
    mission, path = mission_argument(args)
    if args.dynamics is not None:
        mission = replace(mission, dynamics=_preset(args.dynamics))
    if args.compensate and args.backend != "sim":
        raise UserError("--compensate: identifies the built-in simulator's dynamics; for a MAVLink vehicle put the "
                        "values of `aeromanip replay identify LOG` in the mission's control section")
    sweep_run = sweep_run_setup(args, mission, path)
    log_path = None if args.no_log else (Path(args.log) if args.log else default_log_path(mission.name))
    live = _live_view(args, mission)
    if args.inject_fault is not None and args.backend == "sim":
        raise UserError("--inject-fault: injects a fault into the MAVLink link; the built-in simulator has none (fly "
                        "against 'aeromanip sim-vehicle' or SITL with --backend mavlink)")
    if args.backend != "sim":
        return _run_mavlink(args, mission, path, log_path, live)
    seed = args.seed if args.seed is not None else mission.simulator.seed
    if seed < 0:
        raise UserError(f"--seed: expected an integer >= 0, got {seed}")
    vehicle = None
    if sweep_run is not None:
        seed, vehicle = sweep_run
    printer = ProgressPrinter(len(mission.tasks))
    print(f"mission {mission.name}: {len(mission.tasks)} task(s), joint {mission.vehicle.joint}, "
          f"backend {args.backend}, seed {seed}, speed {args.speed}", flush=True)
    compensation = None
    if args.compensate:
        compensation = mission_compensation(mission, identified_compensation(mission.dynamics))
    settings: dict[str, object] = {"speed": args.speed}
    if compensation is not None:
        settings["compensate"] = "identified from the dynamics"
    log = _run_log(log_path, live, mission, path, backend=args.backend, seed=seed, settings=settings)
    sink: EventSink = printer if log is None else _tee(printer, log.on_event)
    hooks = LoopHooks(pace=RealTimePacer()) if args.speed == "realtime" else None
    try:
        result = run_mission(mission, vehicle, seed=seed, recorder=log, events=sink, hooks=hooks, backend=args.backend,
                             compensation=compensation)
    except BaseException:
        if log is not None:
            log.close(None)
        raise
    if log is not None:
        log.close(result.summary)
    if args.json:
        write_json(args.json, result.summary)
    shown(lambda: _print_summary(result.summary, log_path))
    return result.exit_code


def _print_summary(summary: dict[str, object], log_path: Path | None) -> None:
    print_mission_summary(summary)
    if log_path is not None:
        print(f"log written to {log_path}")


def _tee(*sinks: EventSink) -> EventSink:
    def emit(event: MissionEvent) -> None:
        for s in sinks:
            s(event)

    return emit


def _run_mavlink(args: argparse.Namespace, mission: Mission, path: Path, log_path: Path | None,
                 live: LiveView | None) -> int:
    """``run --backend mavlink|mavsdk``: the MAVLink flight (mission/mavlink_run.py)."""
    run = mavlink_run_from_args(args)
    print(f"mission {mission.name}: {len(mission.tasks)} task(s), joint {mission.vehicle.joint}, "
          f"backend {args.backend}, {args.connect}", flush=True)

    def open_log(settings: dict[str, object]) -> RunLog | None:
        return _run_log(log_path, live, mission, path, backend=args.backend, seed=None, settings=settings)

    code, summary = fly_mission(mission, run, ProgressPrinter(len(mission.tasks)), open_log)
    if summary is not None:
        if args.json:
            write_json(args.json, summary)
        shown(lambda: _print_summary(summary, log_path))
    return code


def cmd_check(args: argparse.Namespace) -> int:
    """``aeromanip check MISSION``: validate without flying (its sweep: section too)."""
    m, _ = load_mission_and_sweep(args.mission, None)
    print(f"{args.mission}: ok (mission {m.name}: {len(m.tasks)} task(s), joint {m.vehicle.joint}, "
          f"control {m.control.rate_hz:g} Hz)")
    return 0


def cmd_example(args: argparse.Namespace) -> int:
    """``aeromanip example [NAME]``: list the shipped missions, or print one verbatim."""
    if args.name is None:
        for name in example_names():
            print(name)
        return 0
    sys.stdout.write(example_text(args.name))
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
    p.add_argument("--dynamics", metavar="PRESET", help=f"the simulated vehicle's dynamics ({', '.join(PRESETS)}; "
                   "overrides the file's dynamics section)")
    p.add_argument("--compensate", action="store_true", help="compensate the vehicle's response as identified from "
                   "the dynamics (rate loop, motors, joint-torque reaction, state delay) and the zero-order hold")
    p.add_argument("--compensate-time-scale", type=float, default=1.0, metavar="FACTOR",
                   help="with --compensate: scale every identified time constant, dead time and the delay by FACTOR "
                        "(e.g. 0.7 or 1.3: how the compensation degrades when its model is wrong)")
    p.add_argument("--lead-time-constant", type=float, metavar="S",
                   help="with --compensate: the first-order response the lead shapes thrust and rate into "
                        f"(default {DEFAULT_LEAD_TIME_CONSTANT:g} s; 0: the exact one-period inverse)")
    p.set_defaults(func=cmd_sim)

    p = sub.add_parser("run", help="fly a pick-and-place mission (built-in simulator by default)")
    p.add_argument("mission", nargs="?", help="the mission YAML file")
    p.add_argument("--example", metavar="NAME", help="run a mission shipped with the package (see 'example')")
    p.add_argument("--backend", default="sim", choices=("sim", "mavlink", "mavsdk"),
                   help="vehicle backend: sim (default), mavlink (pymavlink: ArduPilot/PX4), mavsdk (MAVSDK 4: PX4)")
    p.add_argument("--seed", type=int, help="simulator seed (default: the mission file's)")
    p.add_argument("--speed", choices=("max", "realtime"), default="max",
                   help="max: as fast as possible (default with the simulator); realtime: paced by the wall clock")
    p.add_argument("--json", metavar="PATH", help="write the summary as JSON")
    p.add_argument("--log", metavar="FILE.mcap", help="MCAP log path (default: logs-out/<UTC time>-<mission>.mcap)")
    p.add_argument("--no-log", action="store_true", help="do not write a log")
    p.add_argument("--dynamics", metavar="PRESET", help=f"the built-in simulator's vehicle dynamics "
                   f"({', '.join(PRESETS)}; overrides the mission's dynamics section)")
    p.add_argument("--compensate", action="store_true", help="compensate the simulated vehicle's response as "
                   "identified from its dynamics, and the zero-order hold (overrides the control section's lags)")
    p.add_argument("--live", nargs="?", const=f"{DEFAULT_HOST}:{DEFAULT_PORT}", metavar="[HOST:]PORT",
                   help=f"serve the run's channels live to Foxglove over its WebSocket protocol (default "
                        f"{DEFAULT_HOST}:{DEFAULT_PORT}); use with --speed realtime or a MAVLink backend")
    add_sweep_run_arguments(p)
    add_mavlink_arguments(p)
    p.set_defaults(func=cmd_run)

    p = sub.add_parser("check", help="validate a mission file without flying")
    p.add_argument("mission", help="the mission YAML file")
    p.set_defaults(func=cmd_check)

    p = sub.add_parser("example", help="list the shipped missions, or print one (to copy and edit)")
    p.add_argument("name", nargs="?", help="the example's name")
    p.set_defaults(func=cmd_example)

    add_sim_vehicle_parser(sub)
    add_sitl_bridge_parser(sub)
    add_replay_parser(sub)
    add_sweep_parser(sub)

    p = sub.add_parser("bench", help="benchmark the controller, the simulator and the Fig. 2 run")
    p.add_argument("--json", metavar="PATH", help="write the figures as JSON")
    p.add_argument("--repeats", type=int, default=3, help="runs of the Fig. 2 benchmark (default 3)")
    p.add_argument("--baseline-repeats", type=int, default=1, help="runs of the solve_ivp baselines (default 1)")
    p.add_argument("--fast-only", action="store_true",
                   help="only the compiled fast path's figures beside the plain path's (no baselines, no logs)")
    p.add_argument("--sweep-runs", type=int, metavar="N",
                   help="also time `aeromanip sweep --example EXAMPLE --runs N` from a cold compile cache "
                        "(wall time, runs/min, vehicle-steps/s)")
    p.add_argument("--sweep-example", default="pick-and-place", metavar="NAME",
                   help="the shipped mission of --sweep-runs (default pick-and-place)")
    p.set_defaults(func=cmd_bench)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line; returns the exit code."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args))
    except (UserError, ParameterError, LogError) as exc:
        print(f"aeromanip: error: {exc}", file=sys.stderr)
        return 2
    except SimulationDivergedError as exc:
        print(f"aeromanip: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("aeromanip: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # the standard output's reader went away before the command printed
        silence_stdout()
        print("aeromanip: standard output closed", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
