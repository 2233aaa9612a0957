"""The simulator flown by a real autopilot: its motor outputs through the thrust curve to per-motor
thrust commands, its gripper output to the simulator's gripper, and back the truth an IMU and a
position source are made from.

The simulator is the one a mission builds (``mission/sim_setup.py``: stand, objects, pads,
ground, turbulence, the link locked, the load) with ``rigid_body`` dynamics; its on-board rate
controller is not used: the autopilot is the rate controller
(:meth:`vehicles.simulator.SimulatedVehicle.advance_motors`).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

from aeromanip.controller.types import VehicleState
from aeromanip.controller.vec3 import Vec3
from aeromanip.vehicles.bridge.thrust_curve import ThrustCurve
from aeromanip.vehicles.mavlink.frames import flu_to_frd
from aeromanip.vehicles.motors import MOTOR_COUNT
from aeromanip.vehicles.simulator import SimulatedVehicle


@dataclass(frozen=True)
class GripperOutput:
    """How the autopilot's gripper output reads as open or closed: at or above ``closed_at`` the
    gripper closes, at or below ``open_at`` it opens, in between it keeps its state (ArduPilot's
    neutral PWM at boot, PX4's 0 while disarmed)."""

    closed_at: float
    open_at: float

    def __post_init__(self) -> None:
        if not self.open_at < self.closed_at:
            raise ValueError(f"gripper output: expected open_at < closed_at, got {self.open_at}, {self.closed_at}")


@dataclass(frozen=True)
class GripperEvent:
    """The gripper closed (``grasp``: ``held`` the object it captured, or None: it closed on
    nothing) or opened (``release``: ``held`` the object it let go, or None)."""

    t: float
    kind: str
    held: str | None


@dataclass(frozen=True)
class Truth:
    """The true state at time ``t`` [s]: the state, the body rate [rad/s, FLU], the specific
    force an IMU at the quadrotor measures [m/s^2, FLU], the load mass at the link tip [kg], the
    object held (None: none), resting on a surface or standing on its feet on the launch stand
    (:attr:`vehicles.simulator.SimulatedVehicle.standing`), each rotor's thrust [N]."""

    t: float
    state: VehicleState
    body_rate: Vec3
    specific_force: Vec3
    load_mass: float
    held: str | None
    resting: bool
    rotor_thrusts: tuple[float, ...]

    @property
    def gyro_frd(self) -> Vec3:
        return flu_to_frd(self.body_rate)

    @property
    def specific_force_frd(self) -> Vec3:
        return flu_to_frd(self.specific_force)


class BridgePhysics:
    """``sim`` (rigid_body dynamics) driven by normalised motor outputs through ``curve`` and by a
    gripper output read through ``gripper``. ``on_gripper`` hears every gripper change.
    ``air_density_ratio``: the air's density over sea level's, by which the rotors' thrust scales
    (the motors' ``thrust_max`` is at sea level)."""

    def __init__(self, sim: SimulatedVehicle, curve: ThrustCurve, gripper: GripperOutput,
                 on_gripper: Callable[[GripperEvent], None] | None = None, air_density_ratio: float = 1.0) -> None:
        motors = sim.dynamics.motors
        if motors is None:
            raise ValueError("dynamics: the bridge needs rigid_body dynamics (a preset such as iris)")
        self.sim = sim
        self.curve = curve
        self.gripper = gripper
        if not 0.3 < air_density_ratio <= 1.5:
            raise ValueError(f"air density ratio: expected 0.3 .. 1.5, got {air_density_ratio}")
        self.thrust_max = motors.thrust_max * air_density_ratio
        """Full thrust of one rotor [N] in this air."""
        self.gripper_closed = False
        self._on_gripper = on_gripper
        self.gripper_events: list[GripperEvent] = []

    @property
    def time(self) -> float:
        return self.sim.time

    def thrust_commands(self, outputs: Sequence[float]) -> list[float]:
        """Per-motor thrust [N] of the first four normalised motor outputs."""
        if len(outputs) < MOTOR_COUNT:
            raise ValueError(f"motor outputs: expected {MOTOR_COUNT}, got {len(outputs)}")
        t_max, fraction = self.thrust_max, self.curve.thrust_fraction
        return [t_max * fraction(outputs[i]) for i in range(MOTOR_COUNT)]

    def set_gripper_output(self, value: float) -> None:
        """The autopilot's gripper output now: closing captures the object in reach (if any),
        opening releases the held one."""
        if not self.gripper_closed and value >= self.gripper.closed_at:
            self.gripper_closed = True
            self.sim.grasp()
            self._event("grasp", self.sim.held_object)
        elif self.gripper_closed and value <= self.gripper.open_at:
            self.gripper_closed = False
            held = self.sim.held_object
            self.sim.release()
            self._event("release", held)

    def _event(self, kind: str, held: str | None) -> None:
        event = GripperEvent(self.sim.time, kind, held)
        self.gripper_events.append(event)
        if self._on_gripper is not None:
            self._on_gripper(event)

    def step(self, outputs: Sequence[float], duration: float) -> None:
        """Hold the motor outputs for ``duration`` [s] (whole physics steps)."""
        self.sim.advance_motors(self.thrust_commands(outputs), duration)

    def truth(self) -> Truth:
        sim = self.sim
        thrusts = sim.motor_thrusts
        return Truth(sim.time, sim.true_state(), sim.body_rate, sim.specific_force, sim.plant.vehicle.load_mass,
                     sim.held_object, sim.standing, tuple(thrusts) if thrusts is not None else ())
