"""The built-in simulator: the original plant of spec §2 with a constant thrust disturbance b,
integrated with fixed-step RK4, with the full attitude (R' = S(varpi) R).

Two ways to run it:
- ``apply(command)`` then ``advance(duration)``: the command is held (zero-order hold) while the
  plant is integrated at ``physics_step`` — the sampled-data loop of a real vehicle;
- ``advance_closed_loop(duration, feedback, aux)``: the feedback law is evaluated inside every
  Runge-Kutta stage and an auxiliary state (the estimate b_hat) is integrated along — the
  continuous-time closed loop of the paper.

Joint ``"actuated"`` is the paper's model (the link swings on the joint, driven by the torque);
``"locked"`` makes quadrotor, link and load one rigid body with the link along the thrust axis
(the paper's experiments): the torque is ignored.

The drift from the constraint set is measured after every step (``max_constraint_drift``,
``max_velocity_constraint_drift``) and the state re-projected onto it when that drift exceeds
1e-13 (and every 50 steps regardless).
With a :class:`vehicles.sim_world.SimWorld` it also has a launch stand and ground to rest on, and
a gripper that grasps the objects it can reach; in flight, the link's tip below the surface under
it is borne by it (:func:`tip_support_force`: normal force and friction; none in free flight).

``dynamics`` (:class:`vehicles.dynamics.VehicleDynamics`) says how the vehicle responds: ``ideal``
(the default, the paper's plant: the commanded thrust and rate act at once) or ``rigid_body``
(``vehicles/airframe.py``: the commanded world rate becomes a body-rate target for the on-board
rate controller and mixer, which drive four motors on a rigid body). With either, its ``sensing``
makes :meth:`SimulatedVehicle.state` report the state late and noisy (``vehicles/state_sensing.py``);
:meth:`SimulatedVehicle.true_state` is always the truth.

With ``rigid_body`` dynamics the simulator can also be flown by someone else's rate controller:
:meth:`SimulatedVehicle.advance_motors` holds per-motor thrust commands (a real autopilot's motor
outputs, ``vehicles/bridge/``) instead of a command for the on-board rate controller; the vehicle
then touches down by itself when it reaches the stand, a pad or the ground (:meth:`touch_down`),
and :attr:`SimulatedVehicle.specific_force` is what an IMU on the quadrotor measures.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, NamedTuple, Protocol

import numpy as np
from aeromanip.controller.params import ParameterError, VehicleParams, require_positive
from aeromanip.controller.types import Command, VehicleState
from aeromanip.controller.vec3 import ZERO, Vec3
from aeromanip.vehicles.airframe import Contact, RigidAirframe
from aeromanip.vehicles.dynamics import IDEAL, VehicleDynamics
from aeromanip.vehicles.limits import CommandLimits, saturate
from aeromanip.vehicles.motors import MOTOR_COUNT
from aeromanip.vehicles.plant import (
    Rhs,
    State,
    constraint_drift,
    list_to_state,
    locked_step,
    plant_rhs,
    plant_step,
    projected_onto_constraints,
    rk4_step,
    state_to_tuple,
)
from aeromanip.vehicles.rate_controller import RateController
from aeromanip.vehicles.sim_world import (
    LANDING_HEIGHT,
    LANDING_SPEED,
    STAND_RADIUS,
    ObjectStates,
    SimWorld,
    highest_surface,
    surface_height,
)
from aeromanip.vehicles.state_sensing import StateSensor
from aeromanip.vehicles.turbulence import GroundTurbulence, gust_force, gust_step
from aeromanip.vehicles.vehicle import ActionKind, ActionOutcome, VehicleAction

Feedback = Callable[[float, VehicleState, float], tuple[Command, float]]
"""``feedback(t, state, aux) -> (command, aux_rate)`` for the continuous closed loop."""

ExternalForce = Callable[[float, VehicleState], Vec3]
"""``force(t, state) -> F`` [N] on the quadrotor, world frame; held over each physics step."""

JOINTS = ("locked", "actuated")
"""The joint modes. ``locked``: the link is fixed along the thrust axis; quadrotor, link and load
are one rigid body and the torque is ignored (the paper's experiments). ``actuated``: the link
swings on the ball joint, driven by the joint torque (the paper's model and simulation)."""
# A surface bearing the link's tip in flight (tip_support_force: the ideal plant's held steps and
# the rigid body flown by an autopilot, advance_motors of the bridge): normal stiffness [N/m] and
# damping [N s/m] (5 mm and about critical damping under the shipped example's 17.6 N and 1.8 kg),
# Coulomb friction coefficient, and the damping [N s/m] that regularises friction below the slip
# speed. With less than TIP_REST_THRUST_FRACTION of the weight in vertical thrust the tip's touch
# is a landing instead (advance_motors): the vehicle comes to rest (touch_down).
TIP_SUPPORT_STIFFNESS = 3500.0
TIP_SUPPORT_DAMPING = 160.0
TIP_FRICTION = 0.6
TIP_FRICTION_DAMPING = 100.0
TIP_REST_THRUST_FRACTION = 0.5
# The feet an autopilot's rigid body stands on (advance_motors): one under each rotor, in the plane
# of the quadrotor's centre (which rests at the stand's height). While the rotors carry at least
# TIP_REST_THRUST_FRACTION of the weight the stand bears the feet as a surface bears the tip
# (tip_support_force shared out over them: the same stiffness and damping under the whole weight),
# so the vehicle pivots and slides on its legs under the autopilot's torques; with less it rests.
# A stand that held the airframe frozen until the thrust exceeded the weight let PX4's rate loop
# wind up against a body that could not turn (PX4's own log: its estimate 1-2 deg off level, the
# rate integrator growing from arming to 0.08-0.14, the motors 0.34 against 0.69; the vehicle
# pitched 8-9 deg within 0.25 s of leaving the stand).


def tip_support_force(depth: float, tip_vel_x: float, tip_vel_y: float, tip_vel_z: float) -> Vec3:
    """The surface's force [N, world] on the link's tip ``depth`` [m] (> 0) below the surface
    under it, moving at the given velocity [m/s]: a normal force, a stiff damped spring that never
    pulls (TIP_SUPPORT_STIFFNESS, TIP_SUPPORT_DAMPING: 5 mm under the whole weight of the shipped
    example), and Coulomb friction (TIP_FRICTION, regularised below a slip speed by
    TIP_FRICTION_DAMPING) against the tip's horizontal velocity. Held over a physics step, like the
    gusts."""
    normal = max(0.0, TIP_SUPPORT_STIFFNESS * depth - TIP_SUPPORT_DAMPING * tip_vel_z)
    speed = math.sqrt(tip_vel_x * tip_vel_x + tip_vel_y * tip_vel_y)
    if speed == 0.0 or normal == 0.0:
        return (0.0, 0.0, normal)
    grip = min(TIP_FRICTION_DAMPING * speed, TIP_FRICTION * normal) / speed
    return (-grip * tip_vel_x, -grip * tip_vel_y, normal)


class SimulationDivergedError(RuntimeError):
    """The integration broke down (non-finite state, or the state left the constraint set by more
    than the integrator can correct): the closed loop is unstable at this physics step."""

    def __init__(self, t: float, reason: str) -> None:
        super().__init__(f"simulation diverged at t = {t:.3f} s: {reason}")
        self.t = t
        self.reason = reason


# Drift from the constraint set, relative to the link length, past which a step is a breakdown.
_MAX_RELATIVE_DRIFT = 1e-3
# Re-projection onto the constraint set (and of R onto SO(3)) runs when a step drifts more than
# _PROJECT_ABOVE [m, m/s], and every _PROJECT_EVERY steps regardless. At a 1 ms step RK4 drifts
# ~1e-16 per step, so projecting every step would cost a quarter of the Fig. 2 run's wall time.
_PROJECT_ABOVE = 1e-13
_PROJECT_EVERY = 50


def state_is_finite(s: State) -> bool:
    """Whether every float of the plant state is finite."""
    for x in s:
        if not math.isfinite(x):
            return False
    return True


def drift_breaks_down(drift: float, link_length: float) -> bool:
    """Whether a step's drift from the link length [m] is a breakdown of the integration."""
    return drift > _MAX_RELATIVE_DRIFT * link_length


def needs_projection(drift: float, velocity_drift: float, steps: int) -> bool:
    """Whether the state is re-projected onto the constraint set after physics step ``steps``."""
    return drift > _PROJECT_ABOVE or velocity_drift > _PROJECT_ABOVE or steps % _PROJECT_EVERY == 0


def lifts_off(total_thrust: float, thrust_dir_z: float, total_mass: float, gravity: float) -> bool:
    """Whether a vehicle resting on a surface lifts off: the thrust's vertical part (true thrust
    ``total_thrust`` [N]) exceeds the weight."""
    return total_thrust * thrust_dir_z > total_mass * gravity


class HeldSteps(NamedTuple):
    """What :func:`held_steps` leaves: the plant state, the physics steps taken in all, whether at
    rest, the gusts' processes and the next unused normal, the largest drifts so far, and
    ``status``: :data:`HELD_DONE`, :data:`HELD_NEED_NOISE` (stopped before a step whose gust needs
    the next block of normals), :data:`HELD_NOT_FINITE` or :data:`HELD_DRIFTED` (the step that broke
    down was taken: ``drift`` is its drift)."""

    state: State
    steps: int
    resting: bool
    gust: Vec3
    noise_index: int
    max_drift: float
    max_velocity_drift: float
    status: int
    drift: float


HELD_DONE = 0
HELD_NEED_NOISE = 1
HELD_NOT_FINITE = 2
HELD_DRIFTED = 3
_NO_NOISE = np.zeros(0)
_NO_PADS = np.zeros((0, 3))


class HeldStepper(Protocol):
    """:func:`held_steps`, plain or compiled."""

    def __call__(
        self, s: State, n: int, h: float, steps: int, resting: bool, total_thrust: float, quad_rate: Vec3,
        link_torque: Vec3, quad_mass: float, load_mass: float, link_length: float, gravity: float, locked: bool,
        gusty: bool, gust: Vec3, noise: Sequence[float], noise_index: int, gust_decay: float, gust_drive: float,
        gust_std: float, gust_height: float, pads: Sequence[Sequence[float]], pad_radius: float, ground_z: float,
        max_drift: float, max_velocity_drift: float,
    ) -> HeldSteps: ...


def checked_step(
    s: State, steps: int, quad_mass: float, load_mass: float, link_length: float, max_drift: float,
    max_velocity_drift: float,
) -> tuple[State, int, float, float, float]:
    """The checks after physics step ``steps``: the state finite (else :data:`HELD_NOT_FINITE`),
    its drift from the constraint set no breakdown (else :data:`HELD_DRIFTED`), the largest drifts
    updated and the state re-projected when due. Returns (state, status, drift, max_drift,
    max_velocity_drift); the status is :data:`HELD_DONE` when the step is fine."""
    if not state_is_finite(s):
        return s, HELD_NOT_FINITE, 0.0, max_drift, max_velocity_drift
    d, dv = constraint_drift(s, link_length)
    if drift_breaks_down(d, link_length):
        return s, HELD_DRIFTED, d, max_drift, max_velocity_drift
    if d > max_drift:
        max_drift = d
    if dv > max_velocity_drift:
        max_velocity_drift = dv
    if needs_projection(d, dv, steps):
        s = projected_onto_constraints(s, quad_mass, load_mass, link_length)
    return s, HELD_DONE, d, max_drift, max_velocity_drift


def held_steps(
    s: State, n: int, h: float, steps: int, resting: bool, total_thrust: float, quad_rate: Vec3, link_torque: Vec3,
    quad_mass: float, load_mass: float, link_length: float, gravity: float, locked: bool,
    gusty: bool, gust: Vec3, noise: Sequence[float], noise_index: int, gust_decay: float, gust_drive: float,
    gust_std: float, gust_height: float, pads: Sequence[Sequence[float]], pad_radius: float, ground_z: float,
    max_drift: float, max_velocity_drift: float,
) -> HeldSteps:
    """``n`` physics steps of ``h`` [s] of the plant holding its inputs (the true thrust
    ``total_thrust`` = U + b [N], rate, torque; the locked body with ``locked``), one definition for
    the plain and the compiled path: per step, lift-off from rest, the ground turbulence's gust
    (``gusty``: :func:`gust_step` on three normals from ``noise`` at ``noise_index``, the force of
    :func:`gust_force` at the quadrotor's height above the surface under it, ``pads``/``pad_radius``/
    ``ground_z``), the surface's support of the link's tip below the surface under it
    (:func:`tip_support_force`: with a locked link added to the gust's force on the body, with an
    actuated one a force on the load; ``pads`` empty and ``ground_z`` -inf in free flight), the RK4
    step, the finiteness and drift checks and the re-projection onto the constraint set of
    :meth:`SimulatedVehicle._finish_step`. Stops early with the status of :class:`HeldSteps`."""
    tot = quad_mass + load_mass
    for _ in range(n):
        if resting:
            if not lifts_off(total_thrust, s[20], tot, gravity):
                steps += 1
                continue
            resting = False
        fx = fy = fz = 0.0
        forced = False
        if gusty:
            if noise_index + 3 > len(noise):
                return HeldSteps(s, steps, resting, gust, noise_index, max_drift, max_velocity_drift,
                                 HELD_NEED_NOISE, 0.0)
            gust = gust_step(gust, noise[noise_index], noise[noise_index + 1], noise[noise_index + 2], gust_decay,
                             gust_drive)
            noise_index += 3
            fx, fy, fz = gust_force(gust, gust_std, gust_height,
                                    s[8] - highest_surface(pads, pad_radius, s[6], s[7], ground_z))
            forced = True
        if locked:
            depth = highest_surface(pads, pad_radius, s[0], s[1], ground_z) - s[2]
            if depth > 0.0:
                sx, sy, sz = tip_support_force(depth, s[3], s[4], s[5])
                if forced:
                    fx, fy, fz = fx + sx, fy + sy, fz + sz
                else:
                    fx, fy, fz = sx, sy, sz
                forced = True
            if forced:
                s = locked_step(s, h, total_thrust, quad_rate, quad_mass, load_mass, link_length, gravity,
                                (fx, fy, fz))
            else:
                s = locked_step(s, h, total_thrust, quad_rate, quad_mass, load_mass, link_length, gravity, None)
        else:
            depth = highest_surface(pads, pad_radius, s[0], s[1], ground_z) - s[2]
            if depth > 0.0 and load_mass > 0.0:  # the surface bears the load at the tip
                support = tip_support_force(depth, s[3], s[4], s[5])
                if forced:
                    s = plant_step(s, h, total_thrust, quad_rate, link_torque, quad_mass, load_mass, gravity,
                                   (fx, fy, fz), support)
                else:
                    s = plant_step(s, h, total_thrust, quad_rate, link_torque, quad_mass, load_mass, gravity, None,
                                   support)
            elif forced:
                s = plant_step(s, h, total_thrust, quad_rate, link_torque, quad_mass, load_mass, gravity, (fx, fy, fz))
            else:
                s = plant_step(s, h, total_thrust, quad_rate, link_torque, quad_mass, load_mass, gravity, None)
        steps += 1
        s, status, d, max_drift, max_velocity_drift = checked_step(s, steps, quad_mass, load_mass, link_length,
                                                                   max_drift, max_velocity_drift)
        if status != HELD_DONE:
            return HeldSteps(s, steps, resting, gust, noise_index, max_drift, max_velocity_drift, status, d)
    return HeldSteps(s, steps, resting, gust, noise_index, max_drift, max_velocity_drift, HELD_DONE, 0.0)


def landing_accepted(s: State, has_stand: bool, stand: Vec3, surface_z: float) -> bool:
    """Whether a landing is accepted: slow, and the quadrotor on the launch stand (``stand``, when
    ``has_stand``) or the link tip just above the surface under it (height ``surface_z`` [m])."""
    speed = math.sqrt(s[9] * s[9] + s[10] * s[10] + s[11] * s[11])
    if speed > LANDING_SPEED:
        return False
    dx, dy = s[6] - stand[0], s[7] - stand[1]
    on_stand = has_stand and dx * dx + dy * dy <= STAND_RADIUS * STAND_RADIUS and abs(s[8] - stand[2]) <= LANDING_HEIGHT
    tip_down = s[2] - surface_z <= LANDING_HEIGHT
    return on_stand or tip_down


def landed_state(s: State) -> State:
    """``s`` with both velocities zero (the vehicle has landed)."""
    return (s[0], s[1], s[2], 0.0, 0.0, 0.0, s[6], s[7], s[8], 0.0, 0.0, 0.0,
            s[12], s[13], s[14], s[15], s[16], s[17], s[18], s[19], s[20])


def steps_in(duration: float, step: float, what: str) -> int:
    """The whole number of ``step`` in ``duration``; raises naming ``what`` when it is not one."""
    n = round(duration / step)
    if n < 0 or abs(n * step - duration) > 1e-9 * max(1.0, abs(duration)):
        raise ParameterError(
            "physics_step", f"{step} s does not divide the {what} ({duration} s) into whole steps"
        )
    return n


@dataclass(frozen=True)
class PlantParams:
    """The true plant: vehicle parameters and the constant thrust disturbance b [N]."""

    vehicle: VehicleParams
    thrust_disturbance: float = 0.0


def rest_state(quad_pos: Vec3, link_dir: Vec3, link_length: float) -> VehicleState:
    """The vehicle at rest at ``quad_pos`` with identity attitude and the load at
    ``quad_pos - L link_dir``."""
    p = (quad_pos[0] - link_length * link_dir[0], quad_pos[1] - link_length * link_dir[1],
         quad_pos[2] - link_length * link_dir[2])
    return VehicleState(quad_pos, ZERO, p, ZERO, ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0)))


class SimulatedVehicle:
    """The simulator as a :class:`aeromanip.vehicles.vehicle.Vehicle`.

    plant: the true parameters; initial: the initial state; physics_step [s]; external_force:
    e.g. turbulence; joint: ``"actuated"`` or ``"locked"``; world: stand, objects and gripper
    (None: free flight, no gripper); resting: start at rest on a surface (thrust must exceed the
    weight to lift off); limits: actuator limits applied to every command (None: none);
    dynamics: the vehicle's dynamics and state sensing (None: ideal, the true state); seed: the
    seed of the sensing noise; step_kernel: the held plant's steps, :func:`held_steps` (None) or
    the same function compiled (``mission/fast_compile.py``), which takes the gusts' normals and
    the world's pads as float arrays.
    """

    def __init__(
        self,
        plant: PlantParams,
        initial: VehicleState,
        physics_step: float = 0.001,
        external_force: ExternalForce | None = None,
        start_time: float = 0.0,
        joint: str = "actuated",
        world: SimWorld | None = None,
        resting: bool = False,
        limits: CommandLimits | None = None,
        dynamics: VehicleDynamics | None = None,
        seed: int = 0,
        step_kernel: HeldStepper | None = None,
    ) -> None:
        self.physics_step = require_positive("physics_step", physics_step)
        self._step_kernel: HeldStepper = held_steps if step_kernel is None else step_kernel
        self._pads: tuple[SimWorld, Any] | None = None
        self._noise: tuple[list[float], Any] | None = None
        if joint not in JOINTS:
            raise ParameterError("joint", f"expected one of {', '.join(JOINTS)}, got {joint!r}")
        self.joint = joint
        self._plant = plant
        self._s: State = state_to_tuple(initial)
        length = plant.vehicle.link_length
        d0, _ = constraint_drift(self._s, length)
        if d0 > 1e-6 * length:
            raise ParameterError(
                "initial", f"load and quadrotor are {d0:.3g} m off the link length {length} m"
            )
        self._s = projected_onto_constraints(self._s, plant.vehicle.quad_mass, plant.vehicle.load_mass, length)
        self._t0 = float(start_time)
        self._steps = 0
        self._t = self._t0
        self._cmd = Command(0.0, ZERO, ZERO)
        self._force = external_force
        self.world = world if world is not None else SimWorld()
        self._surfaces = world is not None
        """Whether the surfaces of the world bear the link's tip in flight (no world: free flight)."""
        self._objects = ObjectStates({o.name: o.position for o in self.world.objects})
        self.resting = resting
        self.limits = limits
        self._requested = self._cmd
        self.max_constraint_drift = 0.0
        self.max_velocity_constraint_drift = 0.0
        self._action: VehicleAction | None = None
        self._outcome: ActionOutcome | None = None
        self.dynamics = dynamics if dynamics is not None else IDEAL
        sensing = self.dynamics.sensing
        self._sensor = StateSensor(sensing, self.physics_step, seed) if sensing.active else None
        if self._sensor is not None:
            self._sensor.record(0, self._s)
        self._airframe: RigidAirframe | None = None
        self._rate_ctrl: RateController | None = None
        if self.dynamics.rigid:
            dyn = self.dynamics
            assert dyn.body is not None and dyn.motors is not None and dyn.rate_controller is not None
            self._airframe = RigidAirframe(dyn.body, dyn.motors, self.physics_step, plant.vehicle, joint,
                                           hovering=not resting)
            self._rate_ctrl = RateController(dyn.rate_controller, dyn.mixer, dyn.motors, self.physics_step)
        self._rate_countdown = 0
        self._motor_commands: list[float] = []
        self._lag: tuple[float, Vec3] | None = None
        """kind lagged: the thrust [N] and world rate [rad/s] the vehicle applies now (None before
        the first command: they start at it)."""
        self._specific_force: Vec3 = (0.0, 0.0, plant.vehicle.gravity)
        self.touchdowns: list[tuple[float, float]] = []
        """(time [s], speed [m/s]) of every touchdown of :meth:`advance_motors`."""

    # -- Vehicle interface -------------------------------------------------------------------
    @property
    def time(self) -> float:
        return self._t

    @property
    def plant(self) -> PlantParams:
        return self._plant

    @property
    def command(self) -> Command:
        """The command being held, as applied (after the actuator limits)."""
        return self._cmd

    @property
    def applied_command(self) -> Command:
        """The command as the actuators apply it (after the limits); the same as :attr:`command`."""
        return self._cmd

    @property
    def requested_command(self) -> Command:
        """The last command given to :meth:`apply`, before the actuator limits."""
        return self._requested

    def state(self) -> VehicleState:
        """The state the vehicle reports: the true state, or with the dynamics' sensing the state
        some time ago with noise and bias."""
        if self._sensor is not None:
            return self._sensor.report(self._steps)
        return list_to_state(self._s)

    def true_state(self) -> VehicleState:
        """The true current state (the same as :meth:`state` without sensing)."""
        return list_to_state(self._s)

    @property
    def true_quad_pos(self) -> Vec3:
        """The quadrotor's true current position [m] (:meth:`true_state`'s ``quad_pos``)."""
        s = self._s
        return (s[6], s[7], s[8])

    @property
    def body_rate(self) -> Vec3:
        """The quadrotor's true angular velocity in the body frame FLU [rad/s] (with ideal
        dynamics: the commanded rate)."""
        if self._airframe is not None:
            return self._airframe.omega
        r = self._s
        w = self._cmd.quad_rate if self._lag is None else self._lag[1]
        return (r[12] * w[0] + r[15] * w[1] + r[18] * w[2], r[13] * w[0] + r[16] * w[1] + r[19] * w[2],
                r[14] * w[0] + r[17] * w[1] + r[20] * w[2])

    @property
    def filtered_gyro(self) -> Vec3:
        """The body rate [rad/s, FLU] the on-board rate controller last saw through its gyro filter
        (with ideal dynamics: :attr:`body_rate`)."""
        return self.body_rate if self._rate_ctrl is None else self._rate_ctrl.gyro_filtered

    @property
    def produced_thrust(self) -> float:
        """The total thrust the vehicle makes now [N] (without the disturbance): the motors' sum
        (rigid_body), the lagged thrust (lagged), the command (ideal)."""
        if self._airframe is not None:
            return sum(self._airframe.motors.thrusts)
        if self._lag is not None:
            return self._lag[0]
        return self._cmd.thrust

    @property
    def motor_thrusts(self) -> list[float] | None:
        """Each rotor's thrust now [N] (rigid_body dynamics; None with ideal)."""
        return None if self._airframe is None else self._airframe.motors.thrusts

    def apply(self, command: Command) -> None:
        if not (math.isfinite(command.thrust) and all(math.isfinite(c) for c in command.quad_rate)):
            raise ValueError(f"command: not finite: {command}")
        self._requested = command
        self._cmd = command if self.limits is None else saturate(command, self.limits)

    @property
    def held_object(self) -> str | None:
        """The name of the object in the gripper, or None (the gripper's reported state)."""
        return self._objects.held

    def object_position(self, name: str) -> Vec3:
        """Where object ``name`` is now (at the link tip while held) [m]."""
        if self._objects.held == name:
            return (self._s[0], self._s[1], self._s[2])
        return self._objects.positions[name]

    def grasp(self) -> bool:
        """Close the gripper: capture the nearest free object whose grasp point is within the
        capture radius of the link tip; the tip mass becomes gripper + object. True when holding."""
        if self._objects.held is not None:
            return True
        tip = (self._s[0], self._s[1], self._s[2])
        best, best_d = None, self.world.capture_radius
        for obj in self.world.objects:
            pos = self._objects.positions[obj.name]
            d = math.dist(pos, tip)
            if d <= best_d:
                best, best_d = obj, d
        if best is None:
            return False
        self._objects.held = best.name
        self.set_load_mass(self.world.gripper_mass + best.mass)
        return True

    def release(self) -> bool:
        """Open the gripper: the held object comes to rest on the surface under the link tip."""
        name = self._objects.held
        if name is None:
            return False
        x, y = self._s[0], self._s[1]
        self._objects.positions[name] = (x, y, surface_height(self.world, x, y))
        self._objects.held = None
        self.set_load_mass(self.world.gripper_mass)
        return True

    def land(self) -> bool:
        """Touch down and stop: accepted when slow and the quadrotor is on the launch stand or the
        link tip is just above the surface under it. True when landed."""
        if self.resting:
            return True
        s = self._s
        stand = self.world.stand
        if not landing_accepted(s, stand is not None, stand if stand is not None else ZERO,
                                surface_height(self.world, s[0], s[1])):
            return False
        self._s = landed_state(s)
        self.resting = True
        if self._airframe is not None and self._rate_ctrl is not None:
            self._airframe.land()
            self._rate_ctrl.reset()
            self._rate_countdown = 0
        return True

    def close(self) -> None:
        pass

    # -- actions (the Vehicle interface) -------------------------------------------------------
    @property
    def reports_gripper_state(self) -> bool:
        """The simulated gripper knows what it holds (:attr:`held_object`)."""
        return True

    def start_action(self, action: VehicleAction) -> None:
        """Start ``action``: grasp, release and a load-mass change complete at once; a landing
        completes at the first :meth:`action_outcome` that finds the vehicle down (:meth:`land`)."""
        if self._action is not None:
            raise RuntimeError(f"{action.kind.value}: the {self._action.kind.value} action has not finished")
        self._action, self._outcome = action, None
        if action.kind is ActionKind.GRASP:
            self._outcome = ActionOutcome(action, self.grasp())
        elif action.kind is ActionKind.RELEASE:
            self._outcome = ActionOutcome(action, self.release())
        elif action.kind is ActionKind.SET_LOAD_MASS:
            assert action.load_mass is not None
            self.set_load_mass(action.load_mass)
            self._outcome = ActionOutcome(action, True)

    def action_outcome(self) -> ActionOutcome | None:
        """The running action's outcome once it has finished (then the vehicle takes the next),
        None while it runs."""
        action = self._action
        if action is None:
            return None
        if self._outcome is None and action.kind is ActionKind.LAND and self.land():
            self._outcome = ActionOutcome(action, True)
        outcome = self._outcome
        if outcome is not None:
            self._action, self._outcome = None, None
        return outcome

    # -- simulation ----------------------------------------------------------------------------
    def set_load_mass(self, load_mass: float) -> None:
        """Change the true mass at the link tip (an object grasped or released)."""
        self._plant = PlantParams(self._plant.vehicle.with_load_mass(load_mass), self._plant.thrust_disturbance)
        if self._airframe is not None:
            self._airframe.set_vehicle(self._plant.vehicle)

    def _finish_step(self) -> None:
        veh = self._plant.vehicle
        self._s, status, d, self.max_constraint_drift, self.max_velocity_constraint_drift = checked_step(
            self._s, self._steps, veh.quad_mass, veh.load_mass, veh.link_length, self.max_constraint_drift,
            self.max_velocity_constraint_drift)
        self._raise_for(status, d)

    def _raise_for(self, status: int, drift: float) -> None:
        """The error of a step's status (:func:`checked_step`), if any."""
        if status == HELD_NOT_FINITE:
            raise SimulationDivergedError(self._t, "the state is no longer finite")
        if status == HELD_DRIFTED:
            raise SimulationDivergedError(self._t, f"link length off by {drift:.3g} m in one step")

    def _rk4(self, f: Rhs, t: float, s: list[float], h: float) -> list[float]:
        try:
            return rk4_step(f, t, s, h)
        except (ZeroDivisionError, OverflowError):
            self._t = t
            raise SimulationDivergedError(t, "the link collapsed (zero length) or a value overflowed") from None

    def _tick(self) -> None:
        """One physics step has passed (time kept as a whole number of steps: no drift)."""
        self._steps += 1
        self._t = self._t0 + self._steps * self.physics_step

    def _record(self) -> None:
        """Keep the step's true state for the delayed report."""
        if self._sensor is not None:
            self._sensor.record(self._steps, self._s)

    def _lifts_off(self, total_thrust: float) -> bool:
        veh = self._plant.vehicle
        return lifts_off(total_thrust, self._s[20], veh.total_mass, veh.gravity)

    def advance(self, duration: float) -> None:
        """Integrate the plant for ``duration`` [s] (a whole number of physics steps) holding the
        current command."""
        n = steps_in(duration, self.physics_step, "duration")
        if self._airframe is not None:
            self._advance_rigid(n)
            return
        if self.dynamics.lagged:
            for _ in range(n):
                self._advance_held(1, self._lagged_step())
            return
        self._advance_held(n, self._cmd)

    def _advance_held(self, n: int, cmd: Command) -> None:
        """``n`` physics steps of the plant holding ``cmd`` (applied at once): :func:`held_steps`
        (the plain or the compiled one, ``step_kernel``), with the ground turbulence's normals
        drawn as it needs them and the sensed state recorded after every step; another external
        force (any callable) steps in Python (:meth:`_advance_held_with`)."""
        force = self._force
        if force is not None and not isinstance(force, GroundTurbulence):
            self._advance_held_with(n, cmd)
            return
        if self._sensor is None:
            self._held(n, cmd, force, self._step_kernel)
        else:
            for _ in range(n):
                self._held(1, cmd, force, self._step_kernel)
                self._record()

    def _held(self, n: int, cmd: Command, turbulence: GroundTurbulence | None, kernel: HeldStepper) -> None:
        """:meth:`_advance_held` without the sensor, through ``kernel``. A batch that fails with a
        division by zero or an overflow is stepped again, one step at a time, by the plain
        :func:`held_steps` from where it started (the same arithmetic), to name the step that fails."""
        veh = self._plant.vehicle
        total = cmd.thrust + self._plant.thrust_disturbance
        locked = self.joint == "locked"
        compiled = kernel is not held_steps
        world = turbulence.world if turbulence is not None else self.world
        pads = self._pads_array(world) if compiled else world.pads
        ground_z = world.ground_z
        if turbulence is None and not self._surfaces:  # free flight: nothing under the tip
            pads, ground_z = (_NO_PADS if compiled else ()), -math.inf
        left = n
        while left > 0:
            noise: Any = _NO_NOISE if compiled else []
            gust, index, decay, drive, std, height = ZERO, 0, 0.0, 0.0, 0.0, 1.0
            if turbulence is not None:
                gust, noise_list, index = turbulence.gust_state()
                noise = self._noise_array(noise_list) if compiled else noise_list
                decay, drive, std, height = turbulence.decay, turbulence.drive, turbulence.force_std, turbulence.height
            start = self._steps
            try:
                out = kernel(self._s, left, self.physics_step, start, self.resting, total, cmd.quad_rate,
                             cmd.link_torque, veh.quad_mass, veh.load_mass, veh.link_length, veh.gravity, locked,
                             turbulence is not None, gust, noise, index, decay, drive, std, height, pads,
                             world.pad_radius, ground_z, self.max_constraint_drift,
                             self.max_velocity_constraint_drift)
            except (ZeroDivisionError, OverflowError):
                if left == 1 and not compiled:
                    raise SimulationDivergedError(self._t, "the link collapsed (zero length) or a value "
                                                  "overflowed") from None
                for _ in range(left):
                    self._held(1, cmd, turbulence, held_steps)
                return
            self._s, self._steps, self.resting = out.state, out.steps, out.resting
            self._t = self._t0 + out.steps * self.physics_step
            self.max_constraint_drift = out.max_drift
            self.max_velocity_constraint_drift = out.max_velocity_drift
            if turbulence is not None:
                turbulence.set_gust_state(out.gust, out.noise_index)
            left -= out.steps - start
            if out.status == HELD_NEED_NOISE:
                assert turbulence is not None
                turbulence.draw_more()
            else:
                self._raise_for(out.status, out.drift)

    def _pads_array(self, world: SimWorld) -> Any:
        if self._pads is None or self._pads[0] is not world:
            self._pads = (world, np.array(world.pads, dtype=np.float64).reshape(-1, 3))
        return self._pads[1]

    def _noise_array(self, noise: list[float]) -> Any:
        if self._noise is None or self._noise[0] is not noise:
            self._noise = (noise, np.array(noise, dtype=np.float64))
        return self._noise[1]

    def _advance_held_with(self, n: int, cmd: Command) -> None:
        """``n`` physics steps of the plant holding ``cmd`` under an external force that is not the
        ground turbulence (any callable, stepped in Python)."""
        veh = self._plant.vehicle
        big, small, g, L = veh.quad_mass, veh.load_mass, veh.gravity, veh.link_length
        total = cmd.thrust + self._plant.thrust_disturbance
        rate, torque = cmd.quad_rate, cmd.link_torque
        h = self.physics_step
        start = self._t
        locked = self.joint == "locked"
        for k in range(n):
            t = start + k * h
            if self.resting:
                if not self._lifts_off(total):
                    self._tick()
                    self._record()
                    continue
                self.resting = False
            force = self._force(t, list_to_state(self._s)) if self._force is not None else None
            support = self._surface_force(self._s)
            if support is not None and locked:
                force = support if force is None else (force[0] + support[0], force[1] + support[1],
                                                       force[2] + support[2])
            try:
                if locked:
                    self._s = locked_step(self._s, h, total, rate, big, small, L, g, force)
                else:
                    self._s = plant_step(self._s, h, total, rate, torque, big, small, g, force,
                                         support if small > 0.0 else None)
            except (ZeroDivisionError, OverflowError):
                self._t = t
                raise SimulationDivergedError(t, "the link collapsed (zero length) or a value overflowed") from None
            self._tick()
            self._finish_step()
            self._record()

    def _lagged_step(self) -> Command:
        """Kind ``lagged``: move the applied thrust and world rate one physics step along their
        first-order lags towards the held command (exactly) and return their means over the step,
        which the plant then holds (exact for the step's impulse, second order within it)."""
        cmd, h, dyn = self._cmd, self.physics_step, self.dynamics
        u0, w0 = self._lag if self._lag is not None else (cmd.thrust, cmd.quad_rate)

        def lag(y: float, target: float, tau: float) -> tuple[float, float]:
            if tau <= 0.0:
                return target, target
            a = math.exp(-h / tau)
            return target + (y - target) * tau / h * (1.0 - a), target + (y - target) * a

        mean_u, u1 = lag(u0, cmd.thrust, dyn.thrust_lag)
        wx, wy, wz = (lag(w0[i], cmd.quad_rate[i], dyn.rate_lag) for i in range(3))
        rate = ZERO if self.resting else (wx[1], wy[1], wz[1])  # on the ground: not turning
        self._lag = (u1, rate)
        return Command(mean_u, (wx[0], wy[0], wz[0]) if not self.resting else ZERO, cmd.link_torque)

    def _advance_rigid(self, n: int) -> None:
        """``advance`` with rigid_body dynamics: per physics step, the rate controller turns the
        held command (its world rate seen in the body frame, its thrust) into motor commands, the
        motors respond and the rigid body and the plant move; the surface under a locked link's
        tip bears it (:meth:`_tip_support`: its friction turns the airframe, which the law's
        thrust-direction gain must hold; at the paper's k_theta = 1/s 3 of 20 iris pick-and-place
        runs rolled over about the tip on the pad, none at the examples' 5/s)."""
        airframe, ctrl = self._airframe, self._rate_ctrl
        assert airframe is not None and ctrl is not None
        cmd = self._cmd
        b = self._plant.thrust_disturbance
        wx, wy, wz = cmd.quad_rate
        thrust, torque = cmd.thrust, cmd.link_torque
        jx, jy, jz = torque
        reacts = self.joint == "actuated" and (jx != 0.0 or jy != 0.0 or jz != 0.0)
        h = self.physics_step
        start = self._t
        update, step_motors, step_field = ctrl.update, airframe.step_motors, airframe.step_field
        pack, unpack, rk4 = airframe.pack, airframe.unpack, self._rk4
        every = ctrl.steps_per_update
        commands = self._motor_commands
        countdown = self._rate_countdown
        for k in range(n):
            t = start + k * h
            s = self._s
            if self.resting:
                total, _ = step_motors(ctrl.collective(thrust))
                if not self._lifts_off(total + b):
                    self._tick()
                    self._record()
                    continue
                self.resting = False
            if countdown <= 0:  # the on-board loop runs: new motor commands
                r00, r01, r02, r10, r11, r12, r20, r21, r22 = s[12:21]
                # the commanded world-frame rate in the body frame: R^T varpi
                target = (r00 * wx + r10 * wy + r20 * wz, r01 * wx + r11 * wy + r21 * wz,
                          r02 * wx + r12 * wy + r22 * wz)
                # the joint torque reacts on the airframe as -R^T tau; the on-board controller knows it
                ff = (r00 * jx + r10 * jy + r20 * jz, r01 * jx + r11 * jy + r21 * jz,
                      r02 * jx + r12 * jy + r22 * jz) if reacts else None
                commands = self._motor_commands = update(target, airframe.omega, thrust, ff)
                countdown = every
            countdown -= 1
            self._rate_countdown = countdown
            force = self._force(t, list_to_state(s)) if self._force is not None else None
            self._s = tuple(unpack(rk4(step_field(list(s), commands, b, torque, force, self._tip_contact(s)), t,
                                       pack(list(s)), h)))
            self._tick()
            self._finish_step()
            self._record()

    @property
    def specific_force(self) -> Vec3:
        """What an accelerometer at the quadrotor's centre of mass measured over the last call of
        :meth:`advance_motors`: the mean over its physics steps of each step's mean acceleration
        minus gravity, ``R^T ((V(t+h) - V(t))/h + g e3)`` (R the attitude at the end of the step),
        in the body frame FLU [m/s^2] (at rest level: ``(0, 0, +g)``). A mean, as an integrating
        IMU reports it: an impact inside a sensor period keeps its velocity change (a sample of
        the last step alone lost it 3 times in 4 at PX4's 4 ms step, and quadrupled it the 4th)."""
        return self._specific_force

    def advance_motors(self, thrust_commands: Sequence[float], duration: float) -> None:
        """Integrate ``duration`` [s] (a whole number of physics steps) holding the per-motor thrust
        commands [N] (motor order of ``vehicles/motors.py``): the motors, rigid body and plant of
        ``rigid_body`` dynamics without the on-board rate controller, for an autopilot that is
        the rate controller itself. Lift-off needs the thrust to exceed the weight; reaching the
        stand, a pad or the ground brings the vehicle to rest (:meth:`touch_down`)."""
        airframe = self._airframe
        if airframe is None:
            raise ValueError("dynamics: motor commands need rigid_body dynamics (a preset such as iris)")
        n = steps_in(duration, self.physics_step, "duration")
        commands = list(thrust_commands)
        b = self._plant.thrust_disturbance
        g = self._plant.vehicle.gravity
        h = self.physics_step
        start = self._t
        fx = fy = fz = 0.0  # the sum of the steps' specific forces, whose mean the IMU reports
        for k in range(n):
            t = start + k * h
            s = self._s
            if self.resting:
                total, _ = airframe.step_motors(commands)
                if not (self._lifts_off(total + b) or (self._on_stand(s) and self._flying_on_contact())):
                    rest = self._at_rest_force(g)
                    fx, fy, fz = fx + rest[0], fy + rest[1], fz + rest[2]
                    self._tick()
                    self._record()
                    continue
                self.resting = False
            v0x, v0y, v0z = s[9], s[10], s[11]
            force = self._force(t, list_to_state(s)) if self._force is not None else None
            contacts = self._tip_contact(s) + self._foot_contacts(s)
            self._s = tuple(airframe.unpack(self._rk4(airframe.step_field(list(s), commands, b, ZERO, force, contacts),
                                                      t, airframe.pack(list(s)), h)))
            self._tick()
            self._finish_step()
            self.touch_down()
            s = self._s
            ax, ay, az = (s[9] - v0x) / h, (s[10] - v0y) / h, (s[11] - v0z) / h + g
            fx += s[12] * ax + s[15] * ay + s[18] * az
            fy += s[13] * ax + s[16] * ay + s[19] * az
            fz += s[14] * ax + s[17] * ay + s[20] * az
            self._record()
        if n > 0:
            self._specific_force = (fx / n, fy / n, fz / n)

    def _at_rest_force(self, gravity: float) -> Vec3:
        """The accelerometer at rest: ``R^T g e3``."""
        s = self._s
        return (s[18] * gravity, s[19] * gravity, s[20] * gravity)

    def _tip_contact(self, s: State) -> tuple[Contact, ...]:
        """The surface's push on a locked link's tip below the surface under it
        (:meth:`_surface_force`; none above it, or with an actuated joint)."""
        if self.joint != "locked":
            return ()
        force = self._surface_force(s)
        return () if force is None else (((0.0, 0.0, -self._plant.vehicle.link_length), force),)

    @property
    def standing(self) -> bool:
        """Whether the vehicle stands on something: at rest (:attr:`resting`), or on its feet on the
        launch stand, which bears part of its weight (:meth:`_foot_contacts`)."""
        return self.resting or bool(self._foot_contacts(self._s))

    def _on_stand(self, s: State) -> bool:
        """Whether the quadrotor is over the launch stand (within its radius)."""
        stand = self.world.stand
        return stand is not None and (s[6] - stand[0]) ** 2 + (s[7] - stand[1]) ** 2 <= STAND_RADIUS**2

    def _foot_contacts(self, s: State) -> tuple[Contact, ...]:
        """The launch stand's push on the feet below its top (one under each rotor, see the
        comment at TIP_REST_THRUST_FRACTION) of a locked rigid body over it: :func:`tip_support_force` of each
        foot's depth and velocity, shared out over the feet (none off the stand)."""
        stand = self.world.stand
        if stand is None or self._airframe is None or self.joint != "locked" or not self._on_stand(s):
            return ()
        if s[8] - stand[2] >= self._airframe.motor_params.arm_length:  # no foot can reach down that far
            return ()
        r00, r01, _, r10, r11, _, r20, r21, _ = s[12:21]
        wx, wy, wz = self._airframe.world_rate(s)
        out = []
        for rotor in self._airframe.motors.rotors:
            # the foot from the quadrotor's centre, world frame: R (x, y, 0)
            ox, oy, oz = r00 * rotor.x + r01 * rotor.y, r10 * rotor.x + r11 * rotor.y, r20 * rotor.x + r21 * rotor.y
            depth = stand[2] - (s[8] + oz)
            if depth <= 0.0:
                continue
            vx, vy, vz = s[9] + wy * oz - wz * oy, s[10] + wz * ox - wx * oz, s[11] + wx * oy - wy * ox
            fx, fy, fz = tip_support_force(depth, vx, vy, vz)
            out.append(((rotor.x, rotor.y, 0.0), (fx / MOTOR_COUNT, fy / MOTOR_COUNT, fz / MOTOR_COUNT)))
        return tuple(out)

    def _surface_force(self, s: State) -> Vec3 | None:
        """The surface's force [N, world] on the link's tip below the surface under it
        (:func:`tip_support_force`; None above it, and in free flight)."""
        if not self._surfaces:
            return None
        depth = surface_height(self.world, s[0], s[1]) - s[2]
        if depth <= 0.0:
            return None
        return tip_support_force(depth, s[3], s[4], s[5])

    def _flying_on_contact(self) -> bool:
        """Whether a surface the vehicle touches bears it while it flies (a locked link with at
        least TIP_REST_THRUST_FRACTION of the weight in vertical thrust: the gripper resting on a
        box, the feet on the stand, the vehicle free to pivot and slide, :meth:`_tip_contact`,
        :meth:`_foot_contacts`), rather than it landing there (:meth:`touch_down`)."""
        if self.joint != "locked" or self._airframe is None:
            return False
        veh = self._plant.vehicle
        vertical = sum(self._airframe.motors.thrusts) * self._s[20]
        return vertical >= TIP_REST_THRUST_FRACTION * veh.total_mass * veh.gravity

    def touch_down(self) -> bool:
        """Ground contact of :meth:`advance_motors`: when the quadrotor, moving down, reaches the
        launch stand (within its radius), or the link tip reaches the pad or ground under it, with
        less than TIP_REST_THRUST_FRACTION of the weight in thrust (a landing; with more, the
        surface bears the feet or the tip, :meth:`_flying_on_contact`), the vehicle comes to rest on it: raised onto
        the surface as it is (its attitude does not jump, which an IMU could not follow), its
        velocities and body rate zero (an impact, which the accelerometer measures; the speed at
        contact is kept in :attr:`touchdowns`). True when it touched down in this step."""
        s = self._s
        if self.resting or s[11] > 0.0:
            return False
        stand = self.world.stand
        if self._flying_on_contact():
            return False
        lift = -math.inf  # how far the vehicle rises to stand on what it touched
        if stand is not None and self._on_stand(s) and s[8] <= stand[2]:
            lift = stand[2] - s[8]
        surface = surface_height(self.world, s[0], s[1])
        if s[2] <= surface:
            lift = max(lift, surface - s[2])
        if lift == -math.inf:
            return False
        self.touchdowns.append((self._t, math.sqrt(s[9] ** 2 + s[10] ** 2 + s[11] ** 2)))
        attitude = ((s[12], s[13], s[14]), (s[15], s[16], s[17]), (s[18], s[19], s[20]))
        self._s = state_to_tuple(VehicleState((s[6], s[7], s[8] + lift), ZERO, (s[0], s[1], s[2] + lift), ZERO,
                                              attitude))
        self.resting = True
        if self._airframe is not None:
            self._airframe.land()
        return True

    def advance_closed_loop(self, duration: float, feedback: Feedback, aux: float) -> float:
        """Integrate the plant with ``feedback`` evaluated at every Runge-Kutta stage and the
        auxiliary scalar ``aux`` integrated along (``aux' = aux_rate``); returns the new ``aux``.
        Actuated joint, free flight only."""
        if self.joint != "actuated" or self.resting:
            raise ValueError("joint: the continuous closed loop needs an actuated joint in free flight")
        if self.dynamics.rigid or self.dynamics.lagged or self._sensor is not None:
            raise ValueError("dynamics: the continuous closed loop needs ideal dynamics without sensing")
        n = steps_in(duration, self.physics_step, "duration")
        veh = self._plant.vehicle
        big, small, g = veh.quad_mass, veh.load_mass, veh.gravity
        b = self._plant.thrust_disturbance
        h = self.physics_step
        start = self._t
        force_fn = self._force

        def f(t: float, s: list[float]) -> list[float]:
            st = list_to_state(s)
            cmd, aux_rate = feedback(t, st, s[21])
            self._cmd = cmd
            force = force_fn(t, st) if force_fn is not None else None
            return [*plant_rhs(s, cmd.thrust + b, cmd.quad_rate, cmd.link_torque, big, small, g, force), aux_rate]

        for k in range(n):
            ext = self._rk4(f, start + k * h, [*self._s, aux], h)
            aux = ext[21]
            self._s = tuple(ext[:21])
            self._tick()
            self._finish_step()
        return aux
