"""The MAVLink simulated vehicle: the built-in simulator served as an ArduPilot Copter or PX4
vehicle over a MAVLink 2 connection (loopback in tests), paced in real time or at a fixed
multiple of it.

It emulates what the backends rely on (see ``vehicles/simvehicle/emulator.py`` for the flight logic):
HEARTBEAT with the autopilot/type/mode fields, PARAM_REQUEST_READ / PARAM_REQUEST_LIST /
PARAM_SET -> PARAM_VALUE (PX4 integers byte-wise encoded), COMMAND_LONG / COMMAND_INT (arm/disarm,
DO_SET_MODE, NAV_LAND, DO_GRIPPER, SET_MESSAGE_INTERVAL, REQUEST_MESSAGE) with COMMAND_ACK,
SET_MODE, SET_ATTITUDE_TARGET, and telemetry at the requested intervals: LOCAL_POSITION_NED,
ATTITUDE_QUATERNION, ATTITUDE, SYS_STATUS, BATTERY_STATUS, EXTENDED_SYS_STATE, the link direction
(DEBUG_VECT "LINK_N": unit vector load -> quadrotor, NED; "LINK_W": its angular velocity, NED)
and the gripper state (NAMED_VALUE_INT "GRIPPER": 0 open, 1 closing, 2 closed empty, 3 holding).

The plant is the built-in simulator (:class:`vehicles.simulator.SimulatedVehicle`, locked joint
by default: quadrotor, link and load one rigid body, the link along the thrust axis) built by a
plain factory ``Callable[[], SimulatedVehicle]``, so a mission's world (stand, objects, pads,
turbulence) plugs in through the mission's own simulator builder. It starts resting,
lifts off when the thrust exceeds the weight, and touches down through the simulator's
``land()`` when the link tip (or the quadrotor, on the stand) reaches a surface slowly enough; a
faster arrival is a crash (disarmed, frozen). The gripper is the simulator's, with a closing
time: DO_GRIPPER is acknowledged at once, the reported state says later whether an object is held.
"""

from __future__ import annotations

import math
import select
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from aeromanip.controller.params import VehicleParams
from aeromanip.controller.types import Command, VehicleState
from aeromanip.controller.vec3 import ZERO
from aeromanip.vehicles.mavlink import autopilot as ap
from aeromanip.vehicles.mavlink.commands import MavResult
from aeromanip.vehicles.mavlink.frames import (
    attitude_enu_flu_to_ned_frd,
    enu_to_ned,
    quaternion_ned_frd_from_attitude,
    world_rate_to_body_frd,
)
from aeromanip.vehicles.mavlink.link import MavlinkLink, mavlink
from aeromanip.vehicles.mavlink.telemetry import GripperState
from aeromanip.vehicles.sim_world import SimObject, SimWorld, surface_height
from aeromanip.vehicles.simulator import JOINTS, PlantParams, SimulatedVehicle, rest_state
from aeromanip.vehicles.simvehicle.emulator import (
    AutopilotEmulator,
    SimEvent,
    parse_setpoint,
)

CRASH_DEPTH_M = 0.05
"""A link tip this far below the surface under it, still descending faster than CRASH_SPEED_M_S,
has hit it too fast to land: a crash."""
CRASH_SPEED_M_S = 0.3
"""Descent speed of the link tip above which touching a surface is a crash, not a touch (a gripper
closing on the object it rests on dips into the pad slowly: the simulator has no contact force)."""
MAX_PENETRATION_M = 0.15
"""A link tip this far below the surface under it is a crash at any speed."""
CLEARANCE_M = 0.1
"""Height above its lift-off point the vehicle must reach before a touchdown can be detected."""
DESCENT_CLEAR_M_S = 0.1
"""A descent this fast also counts as having left the surface (touchdown detection armed)."""
LANDED_DISARM_S = 1.0
"""Time on the ground in the land mode after which the autopilot disarms (its land detector)."""


PlantFactory = Callable[[], SimulatedVehicle]
"""``factory() -> simulator``, resting where the vehicle boots (the mission layer passes its one
simulator builder)."""


@dataclass(frozen=True)
class SimVehicleConfig:
    """The sim vehicle's settings.

    speed: vehicle seconds per wall second (1 = real time); tick_s: physics and autopilot step
    [s] of vehicle time; hover_norm_true: the normalised thrust that really hovers the boot mass
    (the propulsion; the hover parameter boots at this value unless ``stock_params``);
    start_xy: where the default plant rests (link tip on the ground); objects: what the default
    plant's gripper can pick; joint: "locked" (MAVLink flies the rigid body) or "actuated" (a free
    pendulum: no torque goes over MAVLink); stall_telemetry: (start, duration) [s of vehicle time
    after arming] during which every message but HEARTBEAT and COMMAND_ACK stops;
    report_gripper: send the gripper's state (NAMED_VALUE_INT GRIPPER); False emulates a gripper
    that only acknowledges, so the runner must confirm a grasp by lifting.
    """

    autopilot: ap.AutopilotName = "ardupilot"
    stock_params: bool = False
    speed: float = 1.0
    tick_s: float = 0.002
    vehicle: VehicleParams = field(default_factory=VehicleParams)
    hover_norm_true: float = 0.36
    start_xy: tuple[float, float] = (0.0, 0.0)
    objects: tuple[SimObject, ...] = ()
    capture_radius: float = 0.05
    gripper_close_s: float = 0.3
    joint: str = "locked"
    system_id: int = 1
    component_id: int = 1
    stall_telemetry: tuple[float, float] | None = None
    report_gripper: bool = True

    def __post_init__(self) -> None:
        if self.autopilot not in ap.AUTOPILOTS:
            raise ValueError(f"autopilot: expected ardupilot or px4, got {self.autopilot!r}")
        if not (math.isfinite(self.speed) and 0.0 < self.speed <= 100.0):
            raise ValueError(f"speed: expected a multiple of real time in (0, 100], got {self.speed!r}")
        if not 0.0 < self.tick_s <= 0.02:
            raise ValueError(f"tick: expected a step in (0, 0.02] s, got {self.tick_s!r}")
        if self.joint not in JOINTS:
            raise ValueError(f"joint: expected one of {', '.join(JOINTS)}, got {self.joint!r}")
        if not 0.05 < self.hover_norm_true < 0.95:
            raise ValueError(f"hover_norm_true: expected a value in (0.05, 0.95), got {self.hover_norm_true!r}")


@dataclass(frozen=True)
class SetpointRecord:
    """One SET_ATTITUDE_TARGET as the vehicle saw it: MAVLink sequence number, the sender's
    time_boot_ms, its thrust field, host monotonic time of receipt and of the tick that first
    applied it [s]."""

    seq: int
    time_boot_ms: int
    thrust: float
    host_recv: float
    host_apply: float


def default_plant_factory(config: SimVehicleConfig) -> PlantFactory:
    """The simulator resting on the ground at ``start_xy`` with ``config.objects`` to pick; the
    empty gripper is the vehicle's load mass."""

    def make() -> SimulatedVehicle:
        veh = config.vehicle
        quad = (config.start_xy[0], config.start_xy[1], veh.link_length)
        world = SimWorld(objects=config.objects, gripper_mass=veh.load_mass, capture_radius=config.capture_radius)
        return SimulatedVehicle(
            PlantParams(veh), rest_state(quad, (0.0, 0.0, 1.0), veh.link_length), physics_step=config.tick_s,
            joint=config.joint, world=world, resting=True,
        )  # fmt: skip

    return make


class GripperEmulator:
    """The vehicle's gripper around the simulator's: closing takes ``close_s``, then the
    simulator decides whether an object is caught (``state`` as reported in NAMED_VALUE_INT)."""

    def __init__(self, close_s: float) -> None:
        self.close_s = close_s
        self.state = GripperState.OPEN
        self._closing_until = 0.0

    def grab(self, t: float) -> None:
        if self.state in (GripperState.OPEN, GripperState.CLOSED_EMPTY):
            self.state = GripperState.CLOSING
            self._closing_until = t + self.close_s

    def release(self, plant: SimulatedVehicle) -> bool:
        """Open; True when an object was dropped."""
        dropped = plant.release()
        self.state = GripperState.OPEN
        return dropped

    def update(self, t: float, plant: SimulatedVehicle) -> bool | None:
        """Finish closing: True (holding) / False (empty) when it finished now, else None."""
        if self.state is not GripperState.CLOSING or t < self._closing_until:
            return None
        held = plant.grasp()
        self.state = GripperState.HOLDING if held else GripperState.CLOSED_EMPTY
        return held


_TELEMETRY = {
    "HEARTBEAT": 0, "SYS_STATUS": 1, "ATTITUDE": 30, "ATTITUDE_QUATERNION": 31, "LOCAL_POSITION_NED": 32,
    "BATTERY_STATUS": 147, "EXTENDED_SYS_STATE": 245, "DEBUG_VECT": 250, "NAMED_VALUE_INT": 252,
}  # fmt: skip
_TELEMETRY_BY_ID = {v: k for k, v in _TELEMETRY.items()}
_DEFAULT_INTERVALS = {"HEARTBEAT": 1.0, "SYS_STATUS": 1.0, "NAMED_VALUE_INT": 0.5}


class SimVehicleServer:
    """Serves one simulated vehicle on ``listen`` (a MAVLink URL). ``start()`` runs it in a
    thread, ``serve()`` in the caller's; ``stop()`` ends it and closes the link."""

    def __init__(
        self,
        listen: str,
        config: SimVehicleConfig,
        *,
        plant_factory: PlantFactory | None = None,
        signing_key: bytes | None = None,
        log: Callable[[str], None] | None = None,
    ) -> None:
        self.config = config
        self.profile = ap.profile(config.autopilot)
        self.plant = (plant_factory or default_plant_factory(config))()
        veh = self.plant.plant.vehicle
        full_thrust = veh.total_mass * veh.gravity / config.hover_norm_true
        self.params = self.profile.boot_values(config.stock_params)
        if not config.stock_params:
            self.params[self.profile.hover_param] = config.hover_norm_true
        self.params.setdefault("SYSID_THISMAV" if config.autopilot == "ardupilot" else "MAV_SYS_ID", config.system_id)
        for name in self.profile.level_params[:2]:
            self.params.setdefault(name, 0.0)
        self._param_types = {p.name: p.param_type for p in self.profile.params}
        self._param_order = list(self.params)
        self._after_ack: list[str] = []
        """STATUSTEXTs to send after the ACK of the command being answered (PX4's calibration texts)."""
        self.autopilot = AutopilotEmulator(config.autopilot, self.params, full_thrust, veh.gravity)
        self.gripper = GripperEmulator(config.gripper_close_s)
        self.crashed = False
        self._liftoff_z = 0.0
        self._cleared = False
        self.time = 0.0
        self.link = MavlinkLink(
            listen, system_id=config.system_id, component_id=config.component_id, signing_key=signing_key
        )
        self.setpoints: deque[SetpointRecord] = deque(maxlen=50000)
        self._pending: list[tuple[int, int, float, float]] = []
        self._intervals: dict[str, float] = dict(_DEFAULT_INTERVALS)
        if not config.report_gripper:
            self._intervals.pop("NAMED_VALUE_INT", None)
        self._ground_since: float | None = None
        self._armed_before = False
        self._next_due: dict[str, float] = {}
        self._stall_until = -1.0
        self._stall_from: float | None = None
        self._stall_length = 0.0
        self._events_sent = 0
        self._command = Command(0.0, ZERO)
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._log = log
        self.overruns = 0

    # -- public --------------------------------------------------------------------------------
    @property
    def events(self) -> list[SimEvent]:
        return list(self.autopilot.events)

    @property
    def mode(self) -> str:
        return self.autopilot.mode

    @property
    def armed(self) -> bool:
        return self.autopilot.armed

    @property
    def airborne(self) -> bool:
        return not self.plant.resting and not self.crashed

    def state(self) -> VehicleState:
        return self.plant.state()

    def stall_telemetry(self, duration_s: float) -> None:
        """Stop all telemetry but heartbeats and acks for ``duration_s`` of vehicle time."""
        self._stall_until = self.time + duration_s

    def start(self) -> SimVehicleServer:
        """Run in a daemon thread; returns self."""
        self._thread = threading.Thread(target=self.serve, name="sim-vehicle", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        """Stop serving and close the link (idempotent)."""
        self._stop.set()
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(timeout=5.0)
        self.link.close()

    def __enter__(self) -> SimVehicleServer:
        return self.start()

    def __exit__(self, *_exc: object) -> None:
        self.stop()

    def serve(self, duration_s: float | None = None) -> None:
        """Serve until stop() (or ``duration_s`` of vehicle time), paced at ``config.speed``."""
        tick, speed = self.config.tick_s, self.config.speed
        wall0, sim0 = time.monotonic(), self.time
        fd = self.link.fileno()
        try:
            while not self._stop.is_set():
                if duration_s is not None and self.time - sim0 >= duration_s:
                    break
                deadline = wall0 + (self.time + tick - sim0) / speed
                while True:
                    self._drain()
                    remaining = deadline - time.monotonic()
                    if remaining <= 0.0:
                        break
                    select.select([fd], [], [], remaining)
                if time.monotonic() - deadline > 0.25:  # far behind: re-anchor rather than race
                    self.overruns += 1
                    wall0, sim0 = time.monotonic(), self.time
                self._tick()
        finally:
            if self._thread is None:
                self.link.close()

    # -- the tick ------------------------------------------------------------------------------
    def _tick(self) -> None:
        tick = self.config.tick_s
        t = self.time
        emu = self.autopilot
        host_now = time.monotonic()
        for seq, boot_ms, thrust, recv in self._pending:
            self.setpoints.append(SetpointRecord(seq, boot_ms, thrust, recv, host_now))
        self._pending.clear()
        was_airborne = self.airborne
        state = self.plant.state()
        tip = state.load_pos
        emu.height_agl = tip[2] - surface_height(self.plant.world, tip[0], tip[1])
        emu.supervise(t, was_airborne)
        cmd = emu.command(t, tick, state, was_airborne)
        self._command = cmd
        if not self.crashed:
            self.plant.apply(cmd)
            self.plant.advance(tick)
        self.time = t + tick
        if self.airborne and not was_airborne:
            emu.events.append(SimEvent(self.time, "liftoff", f"thrust {cmd.thrust:.2f} N"))
            self._liftoff_z = state.quad_pos[2]
            self._cleared = False
        if self.airborne:
            self._check_touchdown()
        self._land_detector()
        held = self.gripper.update(self.time, self.plant)
        if held is not None:
            what = "holding an object" if held else "closed on nothing"
            emu.events.append(SimEvent(self.time, "grasp" if held else "grasp_missed", what))
            self._send_gripper_state()
        # arming happens while draining the link, between ticks: compare with the previous tick
        just_armed, self._armed_before = emu.armed and not self._armed_before, emu.armed
        if just_armed and self.config.stall_telemetry is not None:
            start, self._stall_length = self.config.stall_telemetry
            self._stall_from = self.time + start
        if self._stall_from is not None and self.time >= self._stall_from:
            self._stall_until = self.time + self._stall_length
            self._stall_from = None
            emu.events.append(SimEvent(self.time, "stall", f"telemetry stalled for {self._stall_length:g} s"))
        self._emit_telemetry()
        self._emit_events()

    def _check_touchdown(self) -> None:
        s = self.plant.state()
        if not self._cleared:  # no touchdown before having left the surface
            # a vehicle that lifted off its stand and sinks back at a landing speed lands too
            self._cleared = s.quad_pos[2] > self._liftoff_z + CLEARANCE_M or s.quad_vel[2] < -DESCENT_CLEAR_M_S
            if not self._cleared:
                return
        if s.quad_vel[2] > 0.05:
            return
        tip = s.load_pos
        surface = surface_height(self.plant.world, tip[0], tip[1])
        emu = self.autopilot
        # a vehicle flying the setpoint stream is the controller's: it hovers at a grasp point
        # just above a surface rather than landing there (the autopilot's land detector waits)
        flying_stream = emu.armed and emu.in_control_mode() and not emu.timed_out
        if not flying_stream and self.plant.land():
            emu.events.append(SimEvent(self.time, "touchdown", f"at {-s.quad_vel[2]:.2f} m/s"))
            if emu.mode in ("LAND", "AUTO_LAND"):
                emu.disarm(self.time, True, False, why="landed")
        elif (tip[2] < surface - CRASH_DEPTH_M and -s.quad_vel[2] > CRASH_SPEED_M_S) or (
            tip[2] < surface - MAX_PENETRATION_M
        ):
            self.crashed = True
            emu.events.append(SimEvent(self.time, "crash", f"hit the surface at {-s.quad_vel[2]:.2f} m/s"))
            emu.disarm(self.time, True, False, why="crashed")

    def _land_detector(self) -> None:
        """Disarm after LANDED_DISARM_S on the ground in the land mode (ArduPilot LAND, PX4
        AUTO_LAND), as both autopilots' land detectors do."""
        emu = self.autopilot
        if not (emu.armed and emu.mode == self.profile.land_mode and not self.airborne):
            self._ground_since = None
            return
        if self._ground_since is None:
            self._ground_since = self.time
        elif self.time - self._ground_since >= LANDED_DISARM_S:
            emu.disarm(self.time, True, False, why="landed")
            self._ground_since = None

    # -- incoming ------------------------------------------------------------------------------
    def _drain(self) -> None:
        while True:
            msg = self.link.recv(0.0)
            if msg is None:
                return
            self._handle(msg)

    def _handle(self, msg: Any) -> None:
        kind = msg.get_type()
        target = getattr(msg, "target_system", None)
        if target not in (None, 0, self.config.system_id):
            return
        handler = getattr(self, f"_on_{kind.lower()}", None)
        if handler is not None:
            try:
                handler(msg)
            except (ValueError, TypeError, AttributeError, KeyError, OverflowError) as exc:
                if self._log is not None:  # a malformed message must not stop the vehicle
                    self._log(f"[{self.time:8.3f}] ignored a malformed {kind}: {exc}")

    def _on_heartbeat(self, msg: Any) -> None:
        if msg.type == mavlink.MAV_TYPE_GCS or msg.autopilot == mavlink.MAV_AUTOPILOT_INVALID:
            self.autopilot.gcs_heartbeat(self.time, msg.get_srcSystem())

    def _on_set_attitude_target(self, msg: Any) -> None:
        sp = parse_setpoint(
            self.time,
            msg.type_mask,
            tuple(msg.q),
            (msg.body_roll_rate, msg.body_pitch_rate, msg.body_yaw_rate),
            msg.thrust,
        )
        if sp is not None and self.autopilot.accept_setpoint(sp):
            self._pending.append((msg.get_seq(), msg.time_boot_ms, msg.thrust, time.monotonic()))

    def _on_set_mode(self, msg: Any) -> None:
        custom = msg.custom_mode
        self.autopilot.set_mode(self.time, ap.mode_name(self.config.autopilot, custom))

    def _on_param_request_read(self, msg: Any) -> None:
        name = msg.param_id.rstrip("\x00") if isinstance(msg.param_id, str) else msg.param_id.decode()
        if msg.param_index >= 0 and msg.param_index < len(self._param_order):
            name = self._param_order[msg.param_index]
        if name in self.params:
            self._send_param(name)

    def _on_param_request_list(self, _msg: Any) -> None:
        for name in self._param_order:
            self._send_param(name)

    def _on_param_set(self, msg: Any) -> None:
        name = msg.param_id.rstrip("\x00") if isinstance(msg.param_id, str) else msg.param_id.decode()
        if name not in self.params:
            return
        ptype = self._param_types.get(name, ap.MAV_PARAM_TYPE_REAL32)
        self.params[name] = ap.decode_param_value(self.config.autopilot, msg.param_value, ptype)
        self._send_param(name)

    def _on_command_long(self, msg: Any) -> None:
        p = (msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6, msg.param7)
        self._command_received(msg, msg.command, p)

    def _on_command_int(self, msg: Any) -> None:
        p = (msg.param1, msg.param2, msg.param3, msg.param4, float(msg.x), float(msg.y), msg.z)
        self._command_received(msg, msg.command, p)

    def _command_received(self, msg: Any, command: int, p: tuple[float, ...]) -> None:
        result, reason = self._run_command(command, p)
        ack = self.link.mav.command_ack_encode(command, result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent())
        self.link.send(ack)
        if reason:
            self._statustext(reason, severity=4)
        for text in self._after_ack:
            self._statustext(text)
        self._after_ack.clear()

    def _run_command(self, command: int, p: tuple[float, ...]) -> tuple[int, str]:
        emu, t = self.autopilot, self.time
        if command == mavlink.MAV_CMD_COMPONENT_ARM_DISARM:
            force = _int(p[1]) == ap.FORCE_ARM_MAGIC
            if p[0] >= 0.5:
                return emu.arm(t, force)
            return emu.disarm(t, force, self.airborne)
        if command == mavlink.MAV_CMD_DO_SET_MODE:
            custom = ap.custom_mode_from_set_mode(self.config.autopilot, _int(p[1]), _int(p[2]))
            return emu.set_mode(t, ap.mode_name(self.config.autopilot, custom))
        if command == mavlink.MAV_CMD_NAV_LAND:
            emu.land(t, "NAV_LAND")
            return MavResult.ACCEPTED, ""
        if command == mavlink.MAV_CMD_DO_GRIPPER:
            return self._gripper(_int(p[1]))
        if command == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL:
            return self._set_interval(_int(p[0]), p[1] if math.isfinite(p[1]) else 0.0)
        if command == mavlink.MAV_CMD_REQUEST_MESSAGE:
            return self._request_message(_int(p[0]))
        if command == mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            self._send_autopilot_version()
            return MavResult.ACCEPTED, ""
        if command == mavlink.MAV_CMD_PREFLIGHT_CALIBRATION and _int(p[4]) == 2:
            return self._level_calibration()
        return MavResult.UNSUPPORTED, ""

    def _level_calibration(self) -> tuple[int, str]:
        """The level-horizon calibration (MAV_CMD_PREFLIGHT_CALIBRATION param5 = 2) as the
        autopilots answer it: refused armed (ArduPilot DENIED, PX4 TEMPORARILY_REJECTED) or in the
        air; else the roll and pitch this vehicle reports join the level offsets (ArduPilot
        AHRS_TRIM_X/Y in rad, its ACK at the end; PX4 SENS_BOARD_X/Y_OFF in degrees, ACCEPTED at
        once, then commander's "[cal]" texts). The state reported here has no estimate error, so
        the offsets stay ~0: the protocol is emulated, not an estimator (the bridge flies PX4's)."""
        px4 = self.config.autopilot == "px4"
        if self.autopilot.armed or self.airborne:
            return (MavResult.TEMPORARILY_REJECTED if px4 else MavResult.DENIED), "calibration refused: armed or flying"
        r = attitude_enu_flu_to_ned_frd(self.state().attitude)
        roll, pitch = math.atan2(r[2][1], r[2][2]), -math.asin(max(-1.0, min(1.0, r[2][0])))
        roll_name, pitch_name, unit = self.profile.level_params
        to_unit = math.degrees if unit == "deg" else float
        self.params[roll_name] += to_unit(roll)
        self.params[pitch_name] += to_unit(pitch)
        if self.profile.level_texts is not None:
            self._after_ack.extend(["[cal] calibration started: 2 level", self.profile.level_texts[0]])
        return MavResult.ACCEPTED, ""

    def _gripper(self, action: int) -> tuple[int, str]:
        t = self.time
        if action == mavlink.GRIPPER_ACTION_GRAB:
            self.gripper.grab(t)
            self.autopilot.events.append(SimEvent(t, "gripper", "grab"))
        elif action == mavlink.GRIPPER_ACTION_RELEASE:
            held = self.plant.held_object
            dropped = self.gripper.release(self.plant)
            what = "released (empty)"
            if dropped and held is not None:
                at = self.plant.object_position(held)
                what = f"released {held} at ({at[0]:.4f}, {at[1]:.4f}, {at[2]:.4f})"
            self.autopilot.events.append(SimEvent(t, "release", what))
        else:
            return MavResult.UNSUPPORTED, ""
        self._send_gripper_state()
        return MavResult.ACCEPTED, ""

    def _set_interval(self, msg_id: int, interval_us: float) -> tuple[int, str]:
        name = _TELEMETRY_BY_ID.get(msg_id)
        if name is None:
            return MavResult.UNSUPPORTED, ""
        if interval_us < 0:
            self._intervals.pop(name, None)
        elif interval_us == 0:
            if name in _DEFAULT_INTERVALS:
                self._intervals[name] = _DEFAULT_INTERVALS[name]
            else:
                self._intervals.pop(name, None)
        else:
            self._intervals[name] = max(self.config.tick_s, interval_us * 1e-6)
        self._next_due.pop(name, None)
        return MavResult.ACCEPTED, ""

    def _request_message(self, msg_id: int) -> tuple[int, str]:
        if msg_id == mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
            self._send_autopilot_version()
            return MavResult.ACCEPTED, ""
        name = _TELEMETRY_BY_ID.get(msg_id)
        if name is None:
            return MavResult.UNSUPPORTED, ""
        self._send_telemetry(name)
        return MavResult.ACCEPTED, ""

    # -- outgoing ------------------------------------------------------------------------------
    def _time_ms(self) -> int:
        return int(self.time * 1000.0) & 0xFFFFFFFF

    def _statustext(self, text: str, severity: int = 6) -> None:
        self.link.send(self.link.mav.statustext_encode(severity, text[:50].encode()))

    def _send_param(self, name: str) -> None:
        ptype = self._param_types.get(name, ap.MAV_PARAM_TYPE_REAL32)
        value = ap.encode_param_value(self.config.autopilot, self.params[name], ptype)
        self.link.send(
            self.link.mav.param_value_encode(
                name.encode(), value, ptype, len(self._param_order), self._param_order.index(name)
            )
        )

    def _send_autopilot_version(self) -> None:
        caps = (
            mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2
            | mavlink.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
            | mavlink.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
            | mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
        )
        if self.config.autopilot == "px4":
            caps |= mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
        else:
            caps |= mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST
        self.link.send(
            self.link.mav.autopilot_version_encode(caps, 0, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0, 1)
        )

    def _send_gripper_state(self) -> None:
        if self.config.report_gripper and self.time >= self._stall_until:
            self.link.send(self.link.mav.named_value_int_encode(self._time_ms(), b"GRIPPER", int(self.gripper.state)))

    def _emit_telemetry(self) -> None:
        t = self.time
        stalled = t < self._stall_until
        for name, interval in list(self._intervals.items()):
            due = self._next_due.get(name, t)
            if t + 1e-9 < due:
                continue
            self._next_due[name] = max(due + interval, t)
            if stalled and name != "HEARTBEAT":
                continue
            self._send_telemetry(name)

    def _emit_events(self) -> None:
        events = self.autopilot.events
        while self._events_sent < len(events):
            ev = events[self._events_sent]
            self._events_sent += 1
            if ev.kind in ("mode", "setpoint_timeout", "gcs_failsafe", "armed", "disarmed", "touchdown"):
                self._statustext(f"{ev.kind}: {ev.detail}", severity=4 if "failsafe" in ev.kind else 6)
            if self._log is not None:
                self._log(f"[{ev.time:8.3f}] {ev.kind}: {ev.detail}")

    def _send_telemetry(self, name: str) -> None:
        mav = self.link.mav
        ms = self._time_ms()
        s = self.state()
        if name == "HEARTBEAT":
            emu = self.autopilot
            base = ap.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (ap.MAV_MODE_FLAG_SAFETY_ARMED if emu.armed else 0)
            status = mavlink.MAV_STATE_ACTIVE if emu.armed else mavlink.MAV_STATE_STANDBY
            if emu.armed and emu.failsafe_active:
                status = mavlink.MAV_STATE_CRITICAL  # both firmwares, while a failsafe of theirs is in progress
            msg = mav.heartbeat_encode(ap.MAV_TYPE_QUADROTOR, self.profile.mav_autopilot, base, emu.custom_mode, status)
        elif name == "LOCAL_POSITION_NED":
            p, v = enu_to_ned(s.quad_pos), enu_to_ned(s.quad_vel)
            msg = mav.local_position_ned_encode(ms, *p, *v)
        elif name in ("ATTITUDE_QUATERNION", "ATTITUDE"):
            rate_frd = world_rate_to_body_frd(self._command.quad_rate if self.airborne else ZERO, s.attitude)
            if name == "ATTITUDE":
                r = attitude_enu_flu_to_ned_frd(s.attitude)
                roll = math.atan2(r[2][1], r[2][2])
                pitch = -math.asin(max(-1.0, min(1.0, r[2][0])))
                yaw = math.atan2(r[1][0], r[0][0])
                msg = mav.attitude_encode(ms, roll, pitch, yaw, *rate_frd)
            else:
                msg = mav.attitude_quaternion_encode(ms, *quaternion_ned_frd_from_attitude(s.attitude), *rate_frd)
        elif name == "SYS_STATUS":
            volts, remaining = self._battery()
            msg = mav.sys_status_encode(0, 0, 0, 200, int(volts * 1000), 1000, remaining, 0, 0, 0, 0, 0, 0)
        elif name == "BATTERY_STATUS":
            volts, remaining = self._battery()
            cells = [int(volts * 250)] * 4 + [65535] * 6
            msg = mav.battery_status_encode(0, 0, 0, 2500, cells, 1000, -1, -1, remaining)
        elif name == "EXTENDED_SYS_STATE":
            landed = mavlink.MAV_LANDED_STATE_IN_AIR if self.airborne else mavlink.MAV_LANDED_STATE_ON_GROUND
            msg = mav.extended_sys_state_encode(0, landed)
        elif name == "DEBUG_VECT":
            n = s.link_dir
            w = s.link_rate if self.airborne else ZERO
            self.link.send(mav.debug_vect_encode(b"LINK_N", int(self.time * 1e6), *enu_to_ned(n)))
            msg = mav.debug_vect_encode(b"LINK_W", int(self.time * 1e6), *enu_to_ned(w))
        elif name == "NAMED_VALUE_INT":
            if not self.config.report_gripper:
                return
            msg = mav.named_value_int_encode(ms, b"GRIPPER", int(self.gripper.state))
        else:
            return
        self.link.send(msg)

    def _battery(self) -> tuple[float, int]:
        """A 4S pack draining over ten minutes of armed time: (volts, percent)."""
        flown = self.time - self.autopilot.armed_at if self.autopilot.armed else 0.0
        remaining = max(0.0, 1.0 - flown / 600.0)
        return 14.0 + 2.8 * remaining, int(round(100 * remaining))


def _int(value: float) -> int:
    """A command parameter as an integer; NaN ("unused", as MAVSDK sends) is 0."""
    return int(round(value)) if math.isfinite(value) else 0
