"""The mission as the runner sees it: a frozen dataclass tree, built and validated by
:mod:`aeromanip.mission.mission_file`.

World frame z up, gravity ``-g e3``, the ground at z = ``world.ground_z`` (0 by default), SI
units throughout. Every value
here has already passed the loader's checks (see the README's "The mission file"); the
dataclasses themselves only hold and derive. A field declared with
:func:`aeromanip.mission.yaml_source.key` is also the file key of the same name: its kind,
range, unit and default are stated there, once, and the loader reads it from that declaration.
"""

from __future__ import annotations

from dataclasses import dataclass

from aeromanip.controller.compensation import DEFAULT_LEAD_TIME_CONSTANT
from aeromanip.controller.params import Gains, VehicleParams
from aeromanip.controller.vec3 import E3, Vec3, axpy
from aeromanip.mission.yaml_source import key
from aeromanip.vehicles.dynamics import IDEAL, VehicleDynamics
from aeromanip.vehicles.sim_world import highest_surface
from aeromanip.vehicles.simulator import JOINTS

__all__ = ["JOINTS"]  # re-exported: the joint modes the mission file accepts

PAD_RADIUS = 0.15
"""Horizontal radius [m] of the surface pad every object rests on and every target is: the
surfaces the mission (and the built-in simulator) know besides the ground."""

GRASP_CONFIRMATIONS = ("auto", "lift", "ack")
"""How a grasp is confirmed: ``auto`` by the gripper's reported state where the vehicle has one,
else by the lift check; ``lift`` always by the lift check (switch the mass, lift slowly, watch the
disturbance estimate); ``ack`` by the gripper's acknowledgement alone (the user knows the grasp
holds when the gripper closes)."""

SAFE_ACTIONS = ("land", "hold")
"""What a safety abort does: ``land`` (hold, then land where it is) or ``hold`` (hover in place)."""


@dataclass(frozen=True, kw_only=True)
class VehicleSpec:
    """The vehicle (``vehicle:``).

    quad_mass: quadrotor mass M [kg], > 0.
    link_length: link length L [m], > 0.
    gripper_mass: mass at the link tip with no object [kg], >= 0.
    joint: ``"locked"`` or ``"actuated"`` (see :data:`JOINTS`).
    thrust_min, thrust_max: total-thrust limits [N], 0 <= thrust_min < thrust_max.
    max_rate: limit on the norm of the quadrotor's angular velocity [rad/s], > 0.
    max_torque: joint-torque limit (norm) [N m], > 0; always set when the joint is actuated,
        None when the joint is locked and the file does not give it.
    capture_radius: the gripper captures an object whose grasp point is within this distance
        of the link tip [m], > 0.
    gravity: g [m/s^2], > 0.
    """

    quad_mass: float = key("number", positive=True, unit="kg")
    link_length: float = key("number", positive=True, unit="m")
    gripper_mass: float = key("number", non_negative=True, unit="kg")
    joint: str = key("string", choices=JOINTS)
    thrust_min: float = key("number", 0.0, non_negative=True, unit="N")
    thrust_max: float = key("number", positive=True, unit="N")
    max_rate: float = key("number", positive=True, unit="rad/s")
    max_torque: float | None = key("number", None, positive=True, allow_none=True, unit="N m")
    capture_radius: float = key("number", positive=True, unit="m")
    gravity: float = key("number", 9.81, positive=True, unit="m/s^2")

    @property
    def locked(self) -> bool:
        """True when the joint is ``locked``."""
        return self.joint == "locked"

    def tip_mass(self, object_mass: float = 0.0) -> float:
        """Mass at the link tip [kg]: the gripper plus the object it carries (``object_mass``, kg)."""
        return self.gripper_mass + object_mass

    def to_params(self, object_mass: float = 0.0) -> VehicleParams:
        """Controller/plant parameters with ``object_mass`` [kg] in the gripper (0: empty).

        ``VehicleParams.load_mass`` is the whole tip mass, gripper included:
        ``gripper_mass + object_mass``.
        """
        return VehicleParams(
            quad_mass=self.quad_mass,
            load_mass=self.tip_mass(object_mass),
            link_length=self.link_length,
            gravity=self.gravity,
        )

    def hover_thrust(self, object_mass: float = 0.0) -> float:
        """Thrust that holds the vehicle in hover with ``object_mass`` [kg] in the gripper [N]."""
        return (self.quad_mass + self.tip_mass(object_mass)) * self.gravity


FENCE_TOLERANCE = 1e-9
"""Slack [m] of the geofence's boundary."""


def box_contains(lo: Vec3, hi: Vec3, p: Vec3, tol: float) -> bool:
    """Whether point ``p`` is in the box [lo, hi] (boundary included, ``tol`` of slack)."""
    return (lo[0] - tol <= p[0] <= hi[0] + tol and lo[1] - tol <= p[1] <= hi[1] + tol
            and lo[2] - tol <= p[2] <= hi[2] + tol)


@dataclass(frozen=True)
class Geofence:
    """An axis-aligned box [m] that the quadrotor and the link tip must stay in; ``min`` < ``max``
    component-wise."""

    min: Vec3 = key("vec3")
    max: Vec3 = key("vec3")

    def contains(self, p: Vec3, tol: float = FENCE_TOLERANCE) -> bool:
        """Whether point ``p`` [m] is inside the box (boundary included, ``tol`` m of slack)."""
        return box_contains(self.min, self.max, p, tol)


@dataclass(frozen=True)
class ObjectSpec:
    """An object to pick (``world.objects[i]``).

    name: unique among the objects; mass: [kg], > 0; position: where its grasp point rests [m].
    """

    name: str
    mass: float = key("number", positive=True, unit="kg")
    position: Vec3 = key("vec3")


@dataclass(frozen=True)
class TargetSpec:
    """A drop target (``world.targets[i]``).

    name: unique among the targets; position: where the grasp point of a placed object should
    end up [m]; placement_tolerance: largest horizontal distance from ``position`` that counts as
    placed [m], > 0 (default 0.05).
    """

    name: str
    position: Vec3 = key("vec3")
    placement_tolerance: float = key("number", 0.05, positive=True, unit="m")


@dataclass(frozen=True, kw_only=True)
class WorldSpec:
    """The world (``world:``).

    home: the quadrotor's position at rest on the launch stand [m] (link tip at ``home - L e3``,
    above the ground); home_heading: heading held through the mission [rad]; ground_z: the
    ground's height in the mission frame [m] (over MAVLink the autopilot's local frame, whose
    origin need not be on the ground: PX4's is at the GNSS height at boot); geofence: the box;
    objects, targets: non-empty, names unique within each.
    """

    home: Vec3 = key("vec3")
    home_heading: float = key("number", 0.0, unit="rad")
    ground_z: float = key("number", 0.0, unit="m")
    geofence: Geofence
    objects: tuple[ObjectSpec, ...]
    targets: tuple[TargetSpec, ...]

    @property
    def pads(self) -> tuple[Vec3, ...]:
        """The surface pads (centre and height [m], radius :data:`PAD_RADIUS`): under every
        object and at every target."""
        return tuple(o.position for o in self.objects) + tuple(t.position for t in self.targets)

    def surface_height(self, x: float, y: float) -> float:
        """Height [m] of the surface under (x, y) as the mission knows it: a pad within
        :data:`PAD_RADIUS`, else the ground (z = :attr:`ground_z`)."""
        return highest_surface(self.pads, PAD_RADIUS, x, y, self.ground_z)


@dataclass(frozen=True)
class Task:
    """One ``{pick: OBJECT, place: TARGET}`` entry of ``tasks:`` (names of a known object and
    target; an object is picked at most once)."""

    pick: str = key("string")
    place: str = key("string")


@dataclass(frozen=True)
class LinkDirections:
    """Link-direction references n_d per phase (``profile.link_dir``): unit vectors from the link
    tip to the quadrotor, z > 0 (the load below); default ``[0, 0, 1]`` (hanging straight down).
    Always ``[0, 0, 1]`` with a locked joint."""

    cruise: Vec3 = key("unit_vec3", E3)
    descend: Vec3 = key("unit_vec3", E3)
    grasp: Vec3 = key("unit_vec3", E3)
    release: Vec3 = key("unit_vec3", E3)


@dataclass(frozen=True, kw_only=True)
class ProfileSpec:
    """How the mission is flown (``profile:``).

    cruise_altitude: quadrotor altitude for transit [m], above home and every grasp/release
        height, inside the geofence.
    cruise_speed: transit speed [m/s], > 0. descent_speed: descent speed [m/s], > 0.
    gate_tolerance: radius of the descent gate on the position error [m], > 0.
    hover_time: settle time before a descent and after a grasp/release [s], >= 0.
    dwell_time: time held at the grasp/release point [s], >= 0.
    grasp_retries: retries after a missed grasp before aborting [-], integer >= 0.
    grasp_confirmation: ``auto``, ``lift`` or ``ack`` (see :data:`GRASP_CONFIRMATIONS`).
    link_dir: n_d per phase.
    """

    cruise_altitude: float = key("number", positive=True, unit="m")
    cruise_speed: float = key("number", positive=True, unit="m/s")
    descent_speed: float = key("number", positive=True, unit="m/s")
    gate_tolerance: float = key("number", positive=True, unit="m")
    hover_time: float = key("number", non_negative=True, unit="s")
    dwell_time: float = key("number", non_negative=True, unit="s")
    grasp_retries: int = key("integer", non_negative=True)
    grasp_confirmation: str = key("string", "auto", choices=GRASP_CONFIRMATIONS)
    link_dir: LinkDirections = LinkDirections()


@dataclass(frozen=True)
class ControlSpec:
    """The sampled-data loop (``control:``).

    rate_hz: control rate [Hz], > 0. torque_rate_hz: rate at which the joint torque alone is
    recomputed [Hz], a whole multiple of ``rate_hz``; None: the torque is held with the rest.
    velocity_bias_bandwidth: poles [rad/s] of the observer that removes a constant bias from the
    reported velocity (an EKF's at rest) before the law sees it; 0: off
    (controller/velocity_bias.md).
    rate_lag, thrust_lag: first-order time constants [s] of the vehicle's body-rate and thrust
    responses, state_delay: age of the reported state [s] (>= 0; 0: none), predict_hold: run the
    law on the state predicted to the instant the held command is meant for; what the
    compensation stage compensates (controller/compensation.md; all zero and false: off).
    ``aeromanip replay identify LOG`` estimates them from a flight. lead_time_constant: the
    first-order response [s] the stage's lead shapes the thrust and rate into (0: the exact
    one-period inverse; compensation.md §5), with these keys or ``--compensate``.
    """

    rate_hz: float = key("number", positive=True, unit="Hz")
    torque_rate_hz: float | None = key("number", None, positive=True, allow_none=True, unit="Hz")
    velocity_bias_bandwidth: float = key("number", 0.0, non_negative=True, unit="rad/s")
    rate_lag: float = key("number", 0.0, non_negative=True, unit="s")
    thrust_lag: float = key("number", 0.0, non_negative=True, unit="s")
    state_delay: float = key("number", 0.0, non_negative=True, unit="s")
    predict_hold: bool = key("boolean", False)
    lead_time_constant: float = key("number", DEFAULT_LEAD_TIME_CONSTANT, non_negative=True, unit="s")

    @property
    def period(self) -> float:
        """Control period [s]."""
        return 1.0 / self.rate_hz

    @property
    def torque_period(self) -> float:
        """Period of the torque updates [s] (the control period when ``torque_rate_hz`` is None)."""
        return 1.0 / (self.torque_rate_hz if self.torque_rate_hz is not None else self.rate_hz)

    @property
    def torque_ticks_per_control(self) -> int:
        """Torque updates per control period [-] (1 when ``torque_rate_hz`` is None)."""
        return round(self.period / self.torque_period)


@dataclass(frozen=True)
class TurbulenceSpec:
    """Ground-effect turbulence (``simulator.turbulence``): a seeded first-order Gauss-Markov
    force on the quadrotor while it is below ``height`` above the ground under it.

    height: [m], > 0. force_std: std of the gust force at the ground [N], >= 0 (0: off), fading
    linearly to 0 at ``height``. correlation_time: [s], > 0.
    """

    height: float = key("number", positive=True, unit="m")
    force_std: float = key("number", non_negative=True, unit="N")
    correlation_time: float = key("number", positive=True, unit="s")

    def std_at(self, height_above_ground: float) -> float:
        """Gust force std [N] with the quadrotor ``height_above_ground`` [m] above the ground."""
        if height_above_ground >= self.height:
            return 0.0
        return self.force_std * (1.0 - max(height_above_ground, 0.0) / self.height)


@dataclass(frozen=True, kw_only=True)
class SimulatorSpec:
    """The built-in simulator (``simulator:``).

    physics_step: integration step [s], > 0, divides the control (and torque) period.
    thrust_disturbance: constant thrust disturbance b [N], ``|b| <= dist_bound + proj_margin``.
    seed: random seed, integer >= 0. turbulence: ground-effect turbulence.
    """

    physics_step: float = key("number", positive=True, unit="s")
    thrust_disturbance: float = key("number", unit="N")
    seed: int = key("integer", non_negative=True)
    turbulence: TurbulenceSpec


@dataclass(frozen=True, kw_only=True)
class SafetySpec:
    """Safety limits (``safety:``).

    max_pos_err: abort when ``||P - P*||`` exceeds it [m], > 0.
    battery_min: abort below this battery fraction [-], in [0, 1] (MAVLink backends).
    safe_action: ``"land"`` or ``"hold"`` (see :data:`SAFE_ACTIONS`).
    max_hover_fraction: the pre-flight check's limit on hover thrust / full thrust with the
    heaviest object [-], in (0, 1] (MAVLink backends; default 0.7).
    max_state_age: the stale-state failsafe's limit [s], > 0: host seconds since the older of
    position and attitude arrived (MAVLink backends; default 0.25).
    """

    max_pos_err: float = key("number", positive=True, unit="m")
    battery_min: float = key("number")
    safe_action: str = key("string", choices=SAFE_ACTIONS)
    max_hover_fraction: float = key("number", 0.7, positive=True)
    max_state_age: float = key("number", 0.25, positive=True, unit="s")


@dataclass(frozen=True)
class Mission:
    """A validated mission file.

    name: the mission's name. source: the file it came from (as given to the loader, for
    messages). controller: the gains (``controller:`` over the paper's Fig. 2 defaults).
    dynamics: how the built-in simulator's vehicle responds (``dynamics:``: ideal by default, a
    preset name or a mapping, :mod:`aeromanip.vehicles.dynamics`).
    """

    name: str
    source: str
    vehicle: VehicleSpec
    world: WorldSpec
    tasks: tuple[Task, ...]
    profile: ProfileSpec
    controller: Gains
    control: ControlSpec
    simulator: SimulatorSpec
    safety: SafetySpec
    dynamics: VehicleDynamics = IDEAL

    def gains(self) -> Gains:
        """The controller gains and estimator settings."""
        return self.controller

    def object(self, name: str) -> ObjectSpec:
        """The object called ``name``; KeyError if there is none."""
        for o in self.world.objects:
            if o.name == name:
                return o
        raise KeyError(name)

    def target(self, name: str) -> TargetSpec:
        """The target called ``name``; KeyError if there is none."""
        for t in self.world.targets:
            if t.name == name:
                return t
        raise KeyError(name)

    @property
    def heaviest_object(self) -> ObjectSpec:
        """The heaviest object that a task picks."""
        return max((self.object(t.pick) for t in self.tasks), key=lambda o: o.mass)

    def grasp_point(self, obj: ObjectSpec | str) -> Vec3:
        """Quadrotor position [m] with the link tip on ``obj``'s grasp point and the link along
        ``profile.link_dir.grasp``."""
        o = self.object(obj) if isinstance(obj, str) else obj
        return point_above(o.position, self.vehicle.link_length, self.profile.link_dir.grasp)

    def release_point(self, target: TargetSpec | str) -> Vec3:
        """Quadrotor position [m] with the link tip on ``target``'s position and the link along
        ``profile.link_dir.release``."""
        t = self.target(target) if isinstance(target, str) else target
        return point_above(t.position, self.vehicle.link_length, self.profile.link_dir.release)


def point_above(tip: Vec3, length: float, link_dir: Vec3) -> Vec3:
    """The quadrotor's position [m] with the link tip at ``tip`` [m] and the link (``length``
    [m]) along the unit ``link_dir`` (from the tip to the quadrotor)."""
    return axpy(length, link_dir, tip)
