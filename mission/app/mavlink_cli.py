"""Command-line pieces for flying over MAVLink: the ``aeromanip sim-vehicle`` command (its plant the
mission's simulator, :func:`mission_plant_factory`), and the
options and config builder the ``run`` command uses for ``--backend mavlink|mavsdk``.

``mission/app/cli.py`` registers the command with ``add_sim_vehicle_parser(subparsers)`` and adds
the connection options to ``run`` with ``add_mavlink_arguments(parser)``.
"""

from __future__ import annotations

import argparse
import signal
import sys
from collections.abc import Callable, Sequence
from typing import Any

from aeromanip.mission.app.arguments import positive_float
from aeromanip.mission.errors import UserError
from aeromanip.mission.mavlink_run import InjectedFault, MavlinkRun
from aeromanip.mission.mission_model import Mission
from aeromanip.mission.sim_setup import mission_simulator
from aeromanip.vehicles.simulator import SimulatedVehicle


def _error(message: str) -> int:
    print(f"aeromanip: error: {message}", file=sys.stderr)
    return 2


def _stall(text: str) -> tuple[float, float]:
    try:
        start, length = (float(x) for x in text.split(":"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected START:DURATION in seconds, got {text!r}") from None
    if start < 0.0 or length <= 0.0:
        raise argparse.ArgumentTypeError(f"expected START >= 0 and DURATION > 0, got {text!r}")
    return start, length


def add_sim_vehicle_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Register ``sim-vehicle`` on an ``add_subparsers()`` object; returns its parser."""
    p = subparsers.add_parser(
        "sim-vehicle",
        help="serve the simulator as an ArduPilot or PX4 vehicle over MAVLink (for dry runs and CI)",
        description="Serve the built-in simulator (locked joint) as a MAVLink vehicle. Pair it with "
        "'aeromanip run MISSION --backend mavlink --connect udpout:127.0.0.1:PORT --arm' after "
        "'--listen udpin:127.0.0.1:PORT'.",
    )
    p.add_argument("--listen", required=True, metavar="URL", help="MAVLink URL, e.g. udpin:127.0.0.1:14550")
    p.add_argument("--mission", metavar="FILE", help="serve this mission's world (home, stand, objects, turbulence)")
    p.add_argument("--example", metavar="NAME", help="serve a shipped mission's world (default: pick-and-place)")
    p.add_argument("--autopilot", required=True, choices=("ardupilot", "px4"), help="autopilot to emulate")
    p.add_argument("--stock-params", action="store_true",
                   help="boot with the autopilot's stock parameters (the backend then refuses to arm)")
    p.add_argument("--signing-key", metavar="KEY", help="MAVLink 2 signing: 64 hex characters or a passphrase")
    p.add_argument("--speed", type=positive_float, default=1.0, metavar="F",
                   help="run at F times real time (default 1)")
    p.add_argument("--tick", type=positive_float, default=0.002, metavar="S",
                   help="physics/autopilot step in seconds (default 0.002)")
    p.add_argument("--hover-thrust", type=float, default=0.36, metavar="N",
                   help="normalised thrust that truly hovers the vehicle (default 0.36)")
    p.add_argument("--joint", choices=("locked", "actuated"), default="locked", help="default locked")
    p.add_argument("--stall-telemetry", type=_stall, metavar="START:DURATION",
                   help="stop the telemetry (not heartbeats) START s after arming for DURATION s")
    p.add_argument("--duration", type=positive_float, metavar="S", help="exit after S s of vehicle time")
    p.add_argument("--no-gripper-state", action="store_true",
                   help="do not report the gripper's state (the runner then confirms grasps by lifting)")
    p.add_argument("--seed", type=int, metavar="N", help="turbulence seed (default: the mission file's)")
    p.add_argument("--no-turbulence", action="store_true",
                   help="switch the mission's ground-effect gusts off (a calm dry run of the MAVLink path)")
    p.add_argument("--quiet", action="store_true", help="do not print the vehicle's events")
    p.set_defaults(func=cmd_sim_vehicle)
    return p


def mission_plant_factory(mission: Mission, tick_s: float, joint: str = "locked", seed: int | None = None,
                          turbulence: bool = True) -> Callable[[], SimulatedVehicle]:
    """The built-in simulator as the mission configures it (stand at home, objects, pads,
    turbulence unless ``turbulence`` is False, thrust disturbance, actuator limits), stepped at
    ``tick_s``, for the sim vehicle."""
    def make() -> SimulatedVehicle:
        sim = mission_simulator(mission, seed, physics_step=tick_s, turbulence=turbulence)
        sim.joint = joint
        return sim

    return make


def cmd_sim_vehicle(args: argparse.Namespace) -> int:
    """Run the sim vehicle until Ctrl-C / SIGTERM / --duration; 0 on a clean stop, 2 on errors."""
    from aeromanip.controller.params import ParameterError
    from aeromanip.mission.mission_file import example_path, load_mission
    from aeromanip.mission.yaml_source import FileError
    from aeromanip.vehicles.mavlink.link import LinkError, parse_signing_key
    from aeromanip.vehicles.simvehicle.server import SimVehicleConfig, SimVehicleServer

    try:
        if args.mission is not None and args.example is not None:
            raise ValueError("give --mission FILE or --example NAME, not both")
        path = args.mission if args.mission is not None else example_path(args.example or "pick-and-place")
        mission = load_mission(path)
        key = parse_signing_key(args.signing_key) if args.signing_key is not None else None
        config = SimVehicleConfig(
            autopilot=args.autopilot,
            stock_params=args.stock_params,
            speed=args.speed,
            tick_s=args.tick,
            vehicle=mission.vehicle.to_params(0.0),
            hover_norm_true=args.hover_thrust,
            joint=args.joint,
            stall_telemetry=args.stall_telemetry,
            report_gripper=not args.no_gripper_state,
        )
        factory = mission_plant_factory(mission, args.tick, args.joint, args.seed, not args.no_turbulence)
        log = None if args.quiet else (lambda line: print(line, file=sys.stderr, flush=True))
        server = SimVehicleServer(args.listen, config, plant_factory=factory, signing_key=key, log=log)
    except (ValueError, LinkError, OSError, FileError, ParameterError) as exc:
        return _error(str(exc))
    params = "stock" if args.stock_params else "configured"
    signed = ", signed" if key is not None else ""
    home = mission.world.home
    print(f"sim vehicle: {args.autopilot} on {args.listen} ({params} parameters, {args.speed:g}x real time"
          f"{signed}); world of mission {mission.name}: home ({home[0]:g}, {home[1]:g}, {home[2]:g}) m, "
          f"{len(mission.world.objects)} object(s); Ctrl-C to stop", flush=True)  # fmt: skip

    def on_term(_signum: int, _frame: Any) -> None:
        raise KeyboardInterrupt

    previous = signal.signal(signal.SIGTERM, on_term)
    try:
        server.serve(args.duration)
    except KeyboardInterrupt:
        pass
    finally:
        signal.signal(signal.SIGTERM, previous)
        server.stop()
    return 0


# -- run --backend mavlink|mavsdk --------------------------------------------------------------
def add_mavlink_arguments(parser: argparse.ArgumentParser) -> None:
    """The connection and safety options of ``run`` for the MAVLink backends."""
    g = parser.add_argument_group("MAVLink backends (--backend mavlink | mavsdk)")
    g.add_argument("--connect", metavar="URL",
                   help="udpin:HOST:PORT, udpout:HOST:PORT, udpout://HOST:PORT, tcp:HOST:PORT or /dev/ttyX:BAUD")
    g.add_argument("--autopilot", choices=("ardupilot", "px4"), help="expected autopilot (default: from the heartbeat)")
    g.add_argument("--rate", type=positive_float, default=50.0, metavar="HZ", help="control rate (default 50)")
    g.add_argument("--signing-key", metavar="KEY", help="MAVLink 2 signing key (pymavlink backend only)")
    g.add_argument("--arm", action="store_true", help="arm the vehicle (never done without this flag)")
    g.add_argument("--configure", action="store_true", help="set the autopilot parameters the checks ask for")
    g.add_argument("--calibrate-level", action="store_true",
                   help="with the vehicle standing level: calibrate the autopilot's level horizon before arming "
                   "(ArduPilot AHRS_TRIM_X/Y, PX4 SENS_BOARD_X/Y_OFF)")
    g.add_argument("--inject-fault", metavar="KIND@PHASE",
                   help="failsafe dry run: inject a fault at the start of a phase; gcs-heartbeat-loss stops our "
                   "ground-station heartbeats while the setpoints go on (pymavlink only), e.g. "
                   "gcs-heartbeat-loss@transport")


def mavlink_run_from_args(args: argparse.Namespace) -> MavlinkRun:
    """The :class:`aeromanip.mission.mavlink_run.MavlinkRun` of the ``run`` options; raises
    :class:`aeromanip.mission.errors.UserError` with a one-line reason."""
    from aeromanip.vehicles.mavlink.link import LinkError, parse_signing_key

    if not args.connect:
        raise UserError("--connect: required with a MAVLink backend")
    try:
        key = parse_signing_key(args.signing_key) if args.signing_key is not None else None
        fault = InjectedFault.parse(args.inject_fault) if args.inject_fault is not None else None
        return MavlinkRun(backend=args.backend, url=args.connect, rate_hz=float(args.rate), autopilot=args.autopilot,
                          signing_key=key, arm=bool(args.arm), configure=bool(args.configure),
                          inject_fault=fault, calibrate_level=bool(args.calibrate_level))  # fmt: skip
    except (LinkError, ValueError) as exc:
        raise UserError(str(exc)) from None


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m aeromanip.mission.app.mavlink_cli sim-vehicle ...`` (the same as ``aeromanip sim-vehicle``)."""
    parser = argparse.ArgumentParser(prog="aeromanip")
    sub = parser.add_subparsers(dest="command", required=True)
    add_sim_vehicle_parser(sub)
    args = parser.parse_args(argv)
    return int(args.func(args))


if __name__ == "__main__":
    sys.exit(main())
