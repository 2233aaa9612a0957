"""``aeromanip sitl-bridge``: the mission's simulator as the physics of the real ArduPilot or PX4
firmware (``vehicles/bridge/``), so that ``aeromanip run MISSION --backend mavlink`` in a second
terminal flies the mission through the real autopilot's modes, rate loop and estimator.

One process, three threads: the lockstep server (ArduPilot's JSON frames, or PX4's HIL steps)
steps the physics and records the truth; the bridge's own MAVLink link reads the firmware's
estimate (and sets its origin, and carries ArduPilot's motion capture); the main thread writes
the log (the estimate on ``/vehicle/state`` with the truth of the same instant on
``/vehicle/truth``), prints a status line every 10 s of simulated time and the report at the
end. ``--launch`` starts the firmware too (in a temporary directory, on a free instance, with the
parameters that match the physics) and stops it by its PID when the bridge ends.
"""

from __future__ import annotations

import argparse
import math
import os
import queue
import signal
import socket
import tempfile
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
from aeromanip.controller.params import ParameterError
from aeromanip.mission.app.arguments import default_log_path, mission_argument, positive_float
from aeromanip.mission.app.console import write_json
from aeromanip.mission.errors import UserError
from aeromanip.mission.mission_model import Mission
from aeromanip.mission.run_log import RunLog
from aeromanip.mission.sim_setup import mission_simulator
from aeromanip.vehicles.bridge.ardupilot_json import ArduPilotJsonServer, PwmMap
from aeromanip.vehicles.bridge.firmware_link import Estimate, FirmwareLink
from aeromanip.vehicles.bridge.firmware_params import (
    ARDUPILOT_GRIP_GRAB_US,
    ARDUPILOT_GRIP_RELEASE_US,
    ARDUPILOT_GRIPPER_SERVO,
    ARDUPILOT_PWM_MAX,
    ARDUPILOT_PWM_MIN,
    POSITION_SOURCES,
    Param,
    PhysicsFacts,
    ardupilot_params,
    px4_params,
    values,
)
from aeromanip.vehicles.bridge.physics import BridgePhysics, GripperEvent, GripperOutput, Truth
from aeromanip.vehicles.bridge.px4_hil import Px4HilServer
from aeromanip.vehicles.bridge.sensors import (
    GNSS_PX4_SIH,
    IMU_GAZEBO_IRIS,
    MOCAP_LAB,
    ZURICH_FIELD,
    MocapParams,
    MocapSynth,
    density_ratio,
)
from aeromanip.vehicles.bridge.thrust_curve import ThrustCurve, hover_fraction
from aeromanip.vehicles.bridge.truth import ErrorStats, TruthHistory
from aeromanip.vehicles.dynamics import PRESETS, load_preset
from aeromanip.vehicles.mavlink.frames import GeoOrigin, attitude_from_quaternion_ned_frd, ned_to_enu
from aeromanip.vehicles.mavlink.telemetry import state_from_mavlink
from aeromanip.vehicles.motors import MOTOR_COUNT
from aeromanip.vehicles.sitl import (
    ARDUPILOT_HOME,
    FirmwareProcess,
    SitlError,
    free_ardupilot_instance,
    free_px4_instance,
    start_ardupilot,
    start_px4,
)

ARDUPILOT_ORIGIN = GeoOrigin(ARDUPILOT_HOME[0], ARDUPILOT_HOME[1], ARDUPILOT_HOME[2])
"""The world's origin on Earth with ArduPilot: its SITL test field (CMAC)."""
PX4_ORIGIN = GeoOrigin(47.397742, 8.545594, 488.0)
"""The world's origin on Earth with PX4: its default SITL site (Zurich). PX4 does not scale its
outputs by the air density, and its physics' rotors make their sea-level thrust (its barometer
alone reads the altitude); with ArduPilot, which does, the rotors lose the thrust the air takes."""
THRUST_EXPO = 0.65
"""The physics' thrust curve (ArduPilot's default MOT_THST_EXPO; PX4's THR_MDL_FAC set to it)."""
ARDUPILOT_SPIN = (0.15, 0.95)
"""ArduPilot's default MOT_SPIN_MIN / MOT_SPIN_MAX: where the physics' rotors start and saturate."""
TRUTH_ALONE_AFTER_S = 0.5
"""Without an estimate for this long the truth is logged alone (at the estimate's 50 Hz)."""
STATUS_EVERY_S = 10.0
ARDUPILOT_NOISE_PARAMS = ("SIM_ACC1_RND", "SIM_GYR1_RND", "SIM_DRIFT_SPEED", "SIM_DRIFT_TIME", "SIM_BARO_RND",
                          "SIM_MAG_RND", "SIM_GPS1_NOISE", "SIM_GPS_NOISE", "SIM_GPS1_LAG_MS", "SIM_GPS_LAG_MS")
"""ArduPilot's own SITL sensor-noise settings (read back and reported; the names a build lacks are left out)."""


@dataclass(frozen=True)
class BridgeConfig:
    """Everything the bridge was asked for."""

    autopilot: str
    position_source: str
    mocap: MocapParams
    speed: float
    duration: float | None
    launch: Path | None
    instance: int | None
    seed: int
    turbulence: bool
    dynamics: str
    quiet: bool


def _non_negative(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not value >= 0.0:
        raise argparse.ArgumentTypeError(f"expected a number >= 0, got {text!r}")
    return value


def add_sitl_bridge_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Register ``sitl-bridge`` on the main parser's sub-commands; returns its parser."""
    p = subparsers.add_parser(
        "sitl-bridge", help="serve the mission's simulator as the physics of the real ArduPilot / PX4 firmware",
        description="Serve the mission's simulator (rigid body with motors, locked link, load, objects with "
        "gripper capture, ground, turbulence) as the physics of ArduPilot SITL (JSON interface) or PX4 SITL "
        "(simulator_mavlink), in lockstep, with sensor synthesis. Fly the mission from a second terminal with "
        "the 'aeromanip run ... --backend mavlink' command it prints.")
    p.add_argument("mission", nargs="?", help="the mission YAML file")
    p.add_argument("--example", metavar="NAME", help="a mission shipped with the package (see 'example')")
    p.add_argument("--autopilot", required=True, choices=("ardupilot", "px4"), help="the firmware to serve")
    p.add_argument("--launch", metavar="PATH", help="start the firmware too: the arducopter binary, or the PX4 "
                   "folder (bin/px4, etc/); stopped when the bridge ends")
    p.add_argument("--instance", type=int, metavar="N", help="the firmware's instance (its ports) without "
                   "--launch (default 0)")
    p.add_argument("--position-source", choices=POSITION_SOURCES, default="mocap",
                   help="what the autopilot navigates on: mocap (motion capture, default) or gnss")
    p.add_argument("--mocap-noise", type=_non_negative, default=MOCAP_LAB.position_noise, metavar="M",
                   help=f"motion-capture position noise, 1 sigma per axis (default {MOCAP_LAB.position_noise} m)")
    p.add_argument("--mocap-delay", type=_non_negative, default=MOCAP_LAB.delay, metavar="S",
                   help=f"motion-capture latency to the autopilot (default {MOCAP_LAB.delay} s)")
    p.add_argument("--dynamics", default="iris", metavar="PRESET",
                   help="the vehicle's rigid-body dynamics preset (default iris, the airframe PX4's none_iris "
                        f"is; {', '.join(x for x in PRESETS if x != 'ideal')})")
    p.add_argument("--speed", type=positive_float, default=1.0, metavar="F",
                   help="times real time (ArduPilot's --speedup with --launch; PX4's pacing); default 1")
    p.add_argument("--seed", type=int, metavar="N", help="turbulence and sensor-noise seed (default: the mission's)")
    p.add_argument("--no-turbulence", action="store_true", help="switch the mission's ground-effect gusts off")
    p.add_argument("--duration", type=positive_float, metavar="S", help="stop after S seconds of simulated time")
    p.add_argument("--log", metavar="FILE.mcap",
                   help="the bridge's log (default: logs-out/<UTC time>-<mission>-bridge-<autopilot>.mcap)")
    p.add_argument("--no-log", action="store_true", help="write no log")
    p.add_argument("--json", metavar="PATH", help="write the bridge's report as JSON")
    p.add_argument("--quiet", action="store_true", help="no status lines")
    p.set_defaults(func=cmd_sitl_bridge)
    return p


def _config(args: argparse.Namespace, mission: Mission) -> BridgeConfig:
    if args.launch is not None and args.instance is not None:
        raise UserError("--instance: with --launch the bridge picks a free instance itself")
    if args.instance is not None and not 0 <= args.instance <= 60:
        raise UserError(f"--instance: expected 0..60, got {args.instance}")
    if args.dynamics == "ideal" or args.dynamics not in PRESETS:
        raise UserError(f"--dynamics: expected a rigid-body preset ({', '.join(x for x in PRESETS if x != 'ideal')}),"
                        f" got {args.dynamics!r}")
    if mission.vehicle.joint != "locked":
        raise UserError(f"{mission.source}: vehicle.joint is {mission.vehicle.joint}: over MAVLink the joint must be "
                        "locked")
    home = mission.world.home
    if args.autopilot == "ardupilot" and args.position_source == "gnss" and math.hypot(home[0], home[1]) > 1e-9:
        raise UserError(f"{mission.source}: world.home is ({home[0]:g}, {home[1]:g}) m off the origin horizontally: "
                        "ArduPilot on GNSS puts its local origin where it boots and takes no other; use "
                        "--position-source mocap or a home at x = y = 0")
    seed = args.seed if args.seed is not None else mission.simulator.seed
    if seed < 0:
        raise UserError(f"--seed: expected an integer >= 0, got {seed}")
    try:
        mocap = replace(MOCAP_LAB, position_noise=args.mocap_noise, delay=args.mocap_delay)
    except ParameterError as exc:
        raise UserError(f"--{exc.name.replace(' ', '-').replace('_', '-')}: {exc.message}") from None
    if args.launch is not None and not Path(args.launch).exists():
        raise UserError(f"--launch: {args.launch}: no such file or folder")
    return BridgeConfig(args.autopilot, args.position_source, mocap, args.speed, args.duration,
                        Path(args.launch) if args.launch is not None else None, args.instance, seed,
                        not args.no_turbulence, args.dynamics, args.quiet)


# -- the physics and the firmware's view of it ----------------------------------------------------
def _physics(mission: Mission, cfg: BridgeConfig, on_gripper: Callable[[GripperEvent], None]
             ) -> tuple[BridgePhysics, PhysicsFacts]:
    mission = replace(mission, dynamics=load_preset(cfg.dynamics))
    sim = mission_simulator(mission, cfg.seed, turbulence=cfg.turbulence)
    motors = sim.dynamics.motors
    assert motors is not None
    density = 1.0
    if cfg.autopilot == "ardupilot":
        # ArduPilot scales its outputs by 1 / the air density ratio of its barometric altitude
        # (AP_MotorsMulticopter's compensation gain): the rotors must lose that thrust for real
        density = density_ratio(ARDUPILOT_ORIGIN.altitude_m + mission.world.home[2])
        curve = ThrustCurve(THRUST_EXPO, *ARDUPILOT_SPIN)
        mid = (ARDUPILOT_GRIP_GRAB_US + ARDUPILOT_GRIP_RELEASE_US) / 2.0
        gripper = GripperOutput(closed_at=(ARDUPILOT_GRIP_GRAB_US + mid) / 2.0,
                                open_at=(ARDUPILOT_GRIP_RELEASE_US + mid) / 2.0)
    else:
        curve = ThrustCurve(THRUST_EXPO)
        gripper = GripperOutput(closed_at=0.5, open_at=-0.5)
    vehicle = mission.vehicle.to_params(0.0)
    # at sea level's full thrust: ArduPilot's compensation makes up for the thinner air itself
    hover = hover_fraction(vehicle.total_mass * vehicle.gravity, MOTOR_COUNT, motors.thrust_max)
    facts = PhysicsFacts(motors, curve, hover, sim.physics_step, mission.world.home[2])
    return BridgePhysics(sim, curve, gripper, on_gripper, density), facts


def _firmware_params(cfg: BridgeConfig, facts: PhysicsFacts) -> dict[str, Param]:
    if cfg.autopilot == "ardupilot":
        return ardupilot_params(facts, cfg.position_source, cfg.mocap)
    return px4_params(facts, cfg.position_source, cfg.mocap)


def _runner_command(mission_text: str, cfg: BridgeConfig, instance: int) -> str:
    url = f"tcp:127.0.0.1:{5760 + 10 * instance}" if cfg.autopilot == "ardupilot" else \
        f"udpin:127.0.0.1:{14540 + instance}"
    # the bridge's stand is level, so the firmware's level horizon can be calibrated on it (PX4 reads its
    # simulated accelerometer's turn-on bias as a standing tilt of up to ~2 deg)
    return (f"aeromanip run {mission_text} --backend mavlink --connect {url} --autopilot {cfg.autopilot} "
            "--arm --configure --calibrate-level")


def _manual_firmware_command(cfg: BridgeConfig, params: dict[str, Param], instance: int, workdir: Path) -> str:
    """How to start the firmware by hand for this bridge (without --launch)."""
    if cfg.autopilot == "ardupilot":
        parm = workdir / "bridge.parm"
        parm.write_text("".join(f"{k} {v:.10g}\n" for k, v in values(params).items()), encoding="ascii")
        o = ARDUPILOT_ORIGIN
        return (f"cd \"$(mktemp -d)\" && arducopter --model JSON:127.0.0.1 -I {instance} --serial0 tcp:0 "
                f"--home {o.latitude_deg:.10g},{o.longitude_deg:.10g},{o.altitude_m:.10g},0 --defaults {parm}")
    env = " ".join(f"PX4_PARAM_{k}={v:.10g}" for k, v in values(params).items())
    return (f"PX4_SYS_AUTOSTART=10016 PX4_SIMULATOR=none PX4_SIM_MODEL=none_iris {env} "
            f"PX4_ROOT/bin/px4 -d -i {instance} -w \"$(mktemp -d)\" -s etc/init.d-posix/rcS PX4_ROOT/etc")


# -- the run -------------------------------------------------------------------------------------
class BridgeSession:
    """One bridge run: the lockstep server, the firmware link, the log and the report."""

    def __init__(self, mission: Mission, path: Path, cfg: BridgeConfig, log_path: Path | None) -> None:
        self.mission = mission
        self.cfg = cfg
        self.gripper_events: list[GripperEvent] = []
        self.physics, self.facts = _physics(mission, cfg, self.gripper_events.append)
        self.params = _firmware_params(cfg, self.facts)
        self.history = TruthHistory(self.facts.physics_step)
        self.errors = ErrorStats()
        self.errors_airborne = ErrorStats()
        self.queue: queue.Queue[tuple[str, Any]] = queue.Queue()
        self.firmware: FirmwareProcess | None = None
        self.link: FirmwareLink | None = None
        self.server: ArduPilotJsonServer | Px4HilServer | None = None
        self.stop = threading.Event()
        """Set to end the lockstep (the firmware is stopped first, see :meth:`close`)."""
        self.done = threading.Event()
        """Set to end the run (--duration, Ctrl-C, the caller)."""
        self.failure: str | None = None
        self.log = RunLog.for_mission(log_path, mission, path, backend=f"sitl-bridge-{cfg.autopilot}", seed=cfg.seed,
                                      backend_settings=self.settings()) if log_path is not None else None
        self.log_path = log_path
        self.load_start = os.getloadavg()
        self.lag_min: float | None = None
        self.texts: list[tuple[float, str]] = []
        self.ready_at: float | None = None
        """When the firmware first reported its pre-arm checks passing [s, simulated]."""

    def settings(self) -> dict[str, Any]:
        m = self.facts.motors
        return {"autopilot": self.cfg.autopilot, "position_source": self.cfg.position_source,
                "dynamics": self.cfg.dynamics, "thrust_expo": self.facts.curve.expo,
                "rotor_thrust_max_N": m.thrust_max, "hover_fraction": self.facts.hover_fraction,
                "mocap": {"position_noise_m": self.cfg.mocap.position_noise, "attitude_noise_rad":
                          self.cfg.mocap.attitude_noise, "delay_s": self.cfg.mocap.delay,
                          "rate_hz": self.cfg.mocap.rate_hz} if self.cfg.position_source == "mocap" else None,
                "firmware_params": values(self.params), "speed": self.cfg.speed, "turbulence": self.cfg.turbulence}

    # -- callbacks from the server and link threads ------------------------------------------------
    def after_step(self, truth: Truth) -> None:
        self.history.record(truth)
        if self.cfg.duration is not None and truth.t >= self.cfg.duration:
            self.done.set()

    def on_estimate(self, est: Estimate) -> None:
        latest = self.history.latest
        if latest is not None:
            lag = latest.t - est.t
            self.lag_min = lag if self.lag_min is None else min(self.lag_min, lag)
        truth = self.history.at(est.t)
        if truth is None:
            self.errors.unmatched += 1
            return
        state = state_from_mavlink(est.position_ned, est.velocity_ned, est.quaternion_ned_frd, est.rates_frd,
                                   self.mission.vehicle.link_length)
        attitude = attitude_from_quaternion_ned_frd(est.quaternion_ned_frd)
        pos, vel = ned_to_enu(est.position_ned), ned_to_enu(est.velocity_ned)
        self.errors.add(pos, vel, attitude, truth)
        if not truth.resting:
            self.errors_airborne.add(pos, vel, attitude, truth)
        self.queue.put(("estimate", (est.t, truth, state)))

    def on_text(self, text: str) -> None:
        self.queue.put(("text", (self.physics.time, text)))

    def on_ready(self) -> None:
        self.queue.put(("ready", self.physics.time))

    # -- starting -------------------------------------------------------------------------------
    def start(self, print_line: Callable[[str], None]) -> int:
        """Binds the physics port, starts the firmware (--launch), the server and the link; returns
        the instance."""
        cfg = self.cfg
        if cfg.autopilot == "ardupilot":
            instance = free_ardupilot_instance() if cfg.launch is not None else (cfg.instance or 0)
            mocap = self._mocap()
            self.server = ArduPilotJsonServer(
                self.physics, 9002 + 10 * instance,
                PwmMap(ARDUPILOT_PWM_MIN, ARDUPILOT_PWM_MAX, ARDUPILOT_GRIPPER_SERVO - 1),
                after_step=self.after_step, mocap=mocap, send_pose=self._send_pose if mocap is not None else None)
            if cfg.launch is not None:
                parm_dir = Path(tempfile.mkdtemp(prefix="aeromanip-bridge-"))
                o = ARDUPILOT_ORIGIN
                self.firmware = start_ardupilot(cfg.launch, model="JSON:127.0.0.1", speedup=cfg.speed,
                                                params=values(self.params), instance=instance,
                                                home=(o.latitude_deg, o.longitude_deg, o.altitude_m, 0.0),
                                                wait_for_connection=False, workdir=parm_dir)
            threading.Thread(target=self._serve, name="json-lockstep", daemon=True).start()
            self.link = self._open_link(f"tcp:127.0.0.1:{5763 + 10 * instance}", 1,
                                        ARDUPILOT_ORIGIN if cfg.position_source == "mocap" else None)
            return instance
        instance = free_px4_instance() if cfg.launch is not None else (cfg.instance or 0)
        listener = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        listener.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            listener.bind(("127.0.0.1", 4560 + instance))
        except OSError as exc:
            raise UserError(f"TCP port {4560 + instance} (PX4 instance {instance}): {exc.strerror}") from None
        listener.listen(1)
        if cfg.launch is not None:
            self.firmware = start_px4(cfg.launch, autostart=10016, simulator="none", model="none_iris",
                                      speed_factor=cfg.speed, params=values(self.params), instance=instance)
        print_line(f"waiting for PX4 on TCP {4560 + instance} ...")
        listener.settimeout(1.0)
        deadline = time.monotonic() + 120.0
        while True:
            try:
                conn, _ = listener.accept()
                break
            except TimeoutError:
                if time.monotonic() > deadline or self._firmware_ended() or self.done.is_set():
                    listener.close()
                    raise UserError(f"PX4 did not connect to TCP {4560 + instance} within 120 s") from None
        listener.close()
        rng = np.random.default_rng([cfg.seed, 0xB41D])
        self.server = Px4HilServer(
            self.physics, conn, imu_noise=IMU_GAZEBO_IRIS, origin=PX4_ORIGIN, field=ZURICH_FIELD,
            gnss=GNSS_PX4_SIH if cfg.position_source == "gnss" else None,
            mocap=MocapSynth(cfg.mocap, rng) if cfg.position_source == "mocap" else None,
            speed=cfg.speed, after_step=self.after_step, seed=cfg.seed)
        threading.Thread(target=self._serve, name="hil-lockstep", daemon=True).start()
        # with motion capture PX4's local frame is the vision frame, the world's, by itself; an origin
        # set then shifts its local height by the origin's altitude (measured: z = 487.5 m)
        self.link = self._open_link(f"udpout:127.0.0.1:{18570 + instance}", instance + 1,
                                    PX4_ORIGIN if cfg.position_source == "gnss" else None)
        return instance

    def _mocap(self) -> MocapSynth | None:
        if self.cfg.position_source != "mocap":
            return None
        return MocapSynth(self.cfg.mocap, np.random.default_rng([self.cfg.seed, 0xB41D]))

    def _send_pose(self, pose: Any, usec: int) -> None:
        link = self.link
        if link is not None:
            link.send_vision(pose, usec)

    def _serve(self) -> None:
        server = self.server
        assert server is not None
        try:
            server.serve(self.stop.is_set)
        except Exception as exc:  # the lockstep died (the firmware went away): end the run
            if not self.stop.is_set():
                self.failure = f"lockstep ended: {exc}"
        finally:
            self.done.set()

    def _firmware_ended(self) -> bool:
        return self.firmware is not None and self.firmware.process.poll() is not None

    def _open_link(self, url: str, system: int, origin: GeoOrigin | None) -> FirmwareLink:
        deadline = time.monotonic() + 120.0
        while True:
            try:
                if url.startswith("tcp:"):  # wait until the port listens (pymavlink prints its own retries)
                    _, host, port = url.split(":")
                    socket.create_connection((host, int(port)), timeout=1.0).close()
                link = FirmwareLink(url, system, self.on_estimate, origin, self.on_text, self.on_ready)
                break
            except OSError:
                if time.monotonic() > deadline or self._firmware_ended() or self.done.is_set():
                    raise UserError(f"the firmware's MAVLink port {url} did not open within 120 s") from None
                time.sleep(0.5)
        link.start()
        return link

    # -- the main thread ----------------------------------------------------------------------------
    def run(self, print_line: Callable[[str], None]) -> None:
        """Write the log and print status lines until :attr:`done` (duration, the lockstep's end,
        the caller) or the firmware's exit."""
        next_status = STATUS_EVERY_S
        last_estimate_wall = time.monotonic()
        last_truth_t = -1.0
        while not self.done.is_set():
            if self.firmware is not None and self.firmware.process.poll() is not None:
                self.failure = f"the firmware exited (code {self.firmware.process.returncode})"
                break
            try:
                kind, item = self.queue.get(timeout=0.1)
            except queue.Empty:
                kind, item = "", None
            if kind == "text":
                t, text = item
                self.texts.append((t, text))
                if not self.cfg.quiet:
                    print_line(f"firmware [{t:8.2f} s]: {text}")
            elif kind == "ready":
                if self.ready_at is None:
                    self.ready_at = item
                    print_line(f"firmware: pre-arm checks pass at t = {item:.1f} s")
            elif kind == "estimate":
                t, truth, state = item
                last_estimate_wall = time.monotonic()
                if self.log is not None and t > last_truth_t:
                    self.log.on_truth(t, truth, state)
                    last_truth_t = t
            elif time.monotonic() - last_estimate_wall > TRUTH_ALONE_AFTER_S:
                truth = self.history.latest
                if truth is not None and truth.t >= last_truth_t + 0.02:
                    if self.log is not None:
                        self.log.on_truth(truth.t, truth)
                    last_truth_t = truth.t
            now_sim = self.physics.time
            if not self.cfg.quiet and now_sim >= next_status:
                next_status += STATUS_EVERY_S
                print_line(self.status_line())

    def status_line(self) -> str:
        truth = self.history.latest
        pos = "" if truth is None else " at ({:.2f}, {:.2f}, {:.2f}) m".format(*truth.state.quad_pos)
        held = "" if truth is None or truth.held is None else f" holding {truth.held}"
        err = self.errors.position_norm.summary()
        est = f", estimate error rms {100 * err['rms']:.1f} cm" if err else ", no estimate yet"
        timer = self.server.timer.summary() if self.server is not None else {}
        rtf = f", {timer['real_time_factor']:.2f}x real time" if "real_time_factor" in timer else ""
        return f"t = {self.physics.time:.0f} s{pos}{held}{est}{rtf}, load {os.getloadavg()[0]:.1f}"

    # -- the end ------------------------------------------------------------------------------------
    def close(self) -> dict[str, Any]:
        """Stops everything (the firmware by its PID, while the lockstep still answers it, so that
        it can exit at once), closes the log with the report; returns it."""
        noise: dict[str, float] = {}
        if self.link is not None and self.cfg.autopilot == "ardupilot" and self.failure is None:
            try:
                noise = self.link.read_params(ARDUPILOT_NOISE_PARAMS, timeout_s=2.0)
            except OSError:
                pass
        self.done.set()
        try:
            if self.firmware is not None:
                self.firmware.stop()
        finally:
            self.stop.set()
            if self.server is not None:
                self.server.stop()
            report = self.report(noise)
            try:
                if self.link is not None:
                    self.link.close()
                if isinstance(self.server, ArduPilotJsonServer):
                    self.server.close()
                elif isinstance(self.server, Px4HilServer):
                    self.server.conn.close()
            finally:
                if self.log is not None:
                    self.log.close(report)
        return report

    def report(self, firmware_noise: dict[str, float]) -> dict[str, Any]:
        server = self.server
        lockstep: dict[str, Any] = {}
        if isinstance(server, ArduPilotJsonServer):
            s = server.stats
            lockstep = {"kind": "ArduPilot JSON frames", "frames": s.frames, "repeated": s.repeats,
                        "skipped": s.skipped, "foreign": s.foreign}
        elif isinstance(server, Px4HilServer):
            h = server.stats
            waits = sorted(h.answer_wait_s)
            lockstep = {"kind": "PX4 HIL steps", "steps": h.steps, "answers": h.answers, "timeouts": h.timeouts,
                        "stale_answers": h.stale_answers,
                        "answer_wait_median_ms": 1e3 * waits[len(waits) // 2] if waits else None,
                        "answer_wait_p99_ms": 1e3 * waits[int(0.99 * (len(waits) - 1))] if waits else None}
        sim = self.physics.sim
        return {
            "outcome": "failed" if self.failure else "stopped", "failure": self.failure,
            "mission": self.mission.name, "autopilot": self.cfg.autopilot,
            "position_source": self.cfg.position_source, "sim_time_s": sim.time,
            "lockstep": lockstep, "timing": server.timer.summary() if server is not None else {},
            "load_average_1min": {"start": self.load_start[0], "end": os.getloadavg()[0]},
            "estimate_error": self.errors.summary(), "estimate_error_airborne": self.errors_airborne.summary(),
            "estimate_lag_min_s": self.lag_min, "ready_to_arm_at_s": self.ready_at,
            "gripper": [{"t": e.t, "kind": e.kind, "object": e.held} for e in self.gripper_events],
            "touchdowns": [{"t": t, "speed_m_s": v} for t, v in sim.touchdowns],
            "held_at_end": sim.held_object,
            "objects": {o.name: list(sim.object_position(o.name)) for o in sim.world.objects},
            "firmware_noise_params": firmware_noise,
            "firmware_messages": [f"{t:.2f} {text}" for t, text in self.texts],
            "vision_sent": self.link.vision_sent if self.link is not None else 0,
            "origin_confirmed": self.link.origin_confirmed if self.link is not None else None,
        }


def _print_params(params: dict[str, Param], print_line: Callable[[str], None]) -> None:
    for name, p in params.items():
        print_line(f"  {name} = {p.value:.10g}  ({p.why})")


def _print_report(report: dict[str, Any], print_line: Callable[[str], None]) -> None:
    t = report["timing"]
    if "real_time_factor" in t:
        print_line(f"lockstep: {report['lockstep']}")
        print_line(f"simulated {t['sim_s']:.1f} s in {t['wall_s']:.1f} s ({t['real_time_factor']:.3f}x real time); "
                   f"step interval median {t['interval_median_ms']:.3f} ms, p99 {t['interval_p99_ms']:.3f} ms, "
                   f"max {t['interval_max_ms']:.1f} ms, jitter (std) {t['interval_std_ms']:.3f} ms; load "
                   f"{report['load_average_1min']['start']:.1f} -> {report['load_average_1min']['end']:.1f}")
    for key, label in (("estimate_error", "all"), ("estimate_error_airborne", "airborne")):
        e = report[key]
        if e["samples"]:
            pos = e["position_norm_m"]
            vel = e["velocity_norm_m_s"]
            att = e["attitude_rad"]
            axes = ", ".join(f"{a} {100 * e['position_m'][a]['mean']:+.2f}/{100 * e['position_m'][a]['rms']:.2f}"
                             for a in "xyz")
            print_line(f"estimate - truth ({label}, {e['samples']} samples): position rms {100 * pos['rms']:.2f} cm, "
                       f"max {100 * pos['max_abs']:.2f} cm (mean/rms per axis [cm]: {axes}); velocity rms "
                       f"{100 * vel['rms']:.2f} cm/s; attitude rms {math.degrees(att['rms']):.2f} deg")
    if report["firmware_noise_params"]:
        print_line("the firmware's own sensor noise: " + ", ".join(f"{k} = {v:g}" for k, v in
                                                                 report["firmware_noise_params"].items()))
    for g in report["gripper"]:
        what = g["object"] if g["object"] else "nothing"
        print_line(f"gripper {g['kind']} at t = {g['t']:.2f} s: {what}")
    for name, pos in report["objects"].items():
        print_line(f"object {name} at ({pos[0]:.3f}, {pos[1]:.3f}, {pos[2]:.3f}) m")
    if report["failure"]:
        print_line(f"the bridge ended: {report['failure']}")


def cmd_sitl_bridge(args: argparse.Namespace) -> int:
    """``aeromanip sitl-bridge``: serve until Ctrl-C, SIGTERM, --duration or the firmware's exit."""
    mission, path = mission_argument(args)
    if args.no_log and args.log:
        raise UserError("give --log FILE or --no-log, not both")
    cfg = _config(args, mission)
    log_path = None if args.no_log else (Path(args.log) if args.log else
                                         default_log_path(mission.name, f"-bridge-{cfg.autopilot}"))

    def out(line: str) -> None:
        print(line, flush=True)

    session = BridgeSession(mission, path, cfg, log_path)
    f = session.facts
    out(f"sitl-bridge: mission {mission.name} on {cfg.autopilot}; physics: {cfg.dynamics} rigid body, "
        f"{f.motors.layout} frame, {MOTOR_COUNT} x {f.motors.thrust_max:.2f} N rotors, thrust curve expo "
        f"{f.curve.expo:g}, hover at {f.hover_fraction:.3f} of full thrust, locked {mission.vehicle.link_length:g} m "
        f"link, {len(mission.world.objects)} object(s), turbulence {'on' if cfg.turbulence else 'off'}, seed "
        f"{cfg.seed}; position source {cfg.position_source}"
        + (f" ({1000 * cfg.mocap.position_noise:g} mm, {1000 * cfg.mocap.delay:g} ms, {cfg.mocap.rate_hz:g} Hz)"
           if cfg.position_source == "mocap" else ""))
    out("firmware parameters (set by --launch; set them yourself otherwise):")
    _print_params(session.params, out)

    def on_term(_signum: int, _frame: Any) -> None:
        raise KeyboardInterrupt

    previous = signal.signal(signal.SIGTERM, on_term)
    report: dict[str, Any] | None = None
    try:
        try:
            if cfg.launch is None:
                out("start the firmware yourself (or use --launch):")
                out("  " + _manual_firmware_command(cfg, session.params, cfg.instance or 0,
                                                    Path(tempfile.mkdtemp(prefix="aeromanip-bridge-"))))
            instance = session.start(out)
            if session.firmware is not None:
                out(f"firmware: PID {session.firmware.pid}, instance {instance}, console {session.firmware.console}")
            mission_text = str(path) if args.example is None else f"--example {args.example}"
            out("second terminal, once the firmware is ready (ArduPilot: a status line at t = 30 s or later, its IMU "
                "consistency checks want about 25 s; PX4: 'Ready for takeoff' in its console, about 10 s):")
            out(f"  {_runner_command(mission_text, cfg, instance)}")
            session.run(out)
        except (SitlError, OSError) as exc:
            raise UserError(str(exc)) from None
        except KeyboardInterrupt:
            out("sitl-bridge: stopping")
    finally:
        signal.signal(signal.SIGTERM, previous)
        report = session.close()
    _print_report(report, out)
    if session.log_path is not None:
        out(f"log written to {session.log_path}")
    if args.json:
        write_json(args.json, report)
    return 1 if report["failure"] else 0


__all__ = ["BridgeSession", "add_sitl_bridge_parser", "cmd_sitl_bridge"]
