"""The built-in simulator as a mission or a scenario configures it: the one place that builds a
:class:`aeromanip.vehicles.simulator.SimulatedVehicle` (for ``aeromanip run``, ``aeromanip sim``
and the MAVLink sim vehicle of ``aeromanip sim-vehicle``)."""

from __future__ import annotations

from aeromanip.controller.heading import attitude_from
from aeromanip.controller.types import VehicleState
from aeromanip.controller.vec3 import E3, ZERO, Vec3, add, axpy, cross, scale
from aeromanip.mission.fast_compile import fast_path
from aeromanip.mission.mission_model import PAD_RADIUS, Mission
from aeromanip.mission.scenario import Scenario
from aeromanip.vehicles.limits import CommandLimits
from aeromanip.vehicles.sim_world import SimObject, SimWorld
from aeromanip.vehicles.simulator import ExternalForce, PlantParams, SimulatedVehicle, rest_state
from aeromanip.vehicles.turbulence import GroundTurbulence


def command_limits(mission: Mission) -> CommandLimits:
    """The vehicle's actuator limits from the mission (no torque limit with a locked joint)."""
    v = mission.vehicle
    return CommandLimits(v.thrust_min, v.thrust_max, v.max_rate, None if v.locked else v.max_torque)


def sim_world(mission: Mission) -> SimWorld:
    """The simulator's world from the mission: the stand at home, the objects where the mission
    says they are, the mission's pads under every object and target."""
    w = mission.world
    return SimWorld(
        stand=w.home,
        objects=tuple(SimObject(o.name, o.mass, o.position) for o in w.objects),
        pads=w.pads,
        gripper_mass=mission.vehicle.gripper_mass,
        capture_radius=mission.vehicle.capture_radius,
        pad_radius=PAD_RADIUS,
        ground_z=w.ground_z,
    )


def mission_initial_state(mission: Mission, offset: Vec3 = ZERO, heading: float | None = None) -> VehicleState:
    """At rest on the launch stand at home (moved by ``offset`` [m]), link hanging down, heading
    the home heading (or ``heading`` [rad])."""
    w = mission.world
    s = rest_state(add(w.home, offset), E3, mission.vehicle.link_length)
    psi = w.home_heading if heading is None else heading
    return VehicleState(s.quad_pos, s.quad_vel, s.load_pos, s.load_vel, attitude_from(E3, psi))


def mission_simulator(
    mission: Mission,
    seed: int | None = None,
    *,
    world: SimWorld | None = None,
    physics_step: float | None = None,
    turbulence: bool = True,
    external_force: ExternalForce | None = None,
    initial: VehicleState | None = None,
    fast: bool = False,
) -> SimulatedVehicle:
    """The built-in simulator configured by the mission's ``simulator`` section: resting on its
    stand at home, the mission's world (or ``world``), its thrust disturbance and actuator limits,
    the ground turbulence (unless ``turbulence`` is False, or an ``external_force`` replaces it)
    seeded with ``seed`` (default: the mission's), stepped at ``physics_step`` (default: the
    mission's), starting from ``initial`` (default: :func:`mission_initial_state`); ``fast``: its
    held steps compiled (``mission/fast_compile.py``, the same results)."""
    sim = mission.simulator
    world = world if world is not None else sim_world(mission)
    step = sim.physics_step if physics_step is None else physics_step
    turb = sim.turbulence
    force = external_force
    if force is None and turbulence and turb.force_std > 0.0:
        force = GroundTurbulence(turb.height, turb.force_std, turb.correlation_time, step,
                                 sim.seed if seed is None else seed, world)
    return SimulatedVehicle(
        PlantParams(mission.vehicle.to_params(0.0), sim.thrust_disturbance),
        mission_initial_state(mission) if initial is None else initial,
        step,
        external_force=force,
        joint=mission.vehicle.joint,
        world=world,
        resting=True,
        limits=command_limits(mission),
        dynamics=mission.dynamics,
        seed=sim.seed if seed is None else seed,
        step_kernel=fast_path().held_steps if fast else None,
    )


def scenario_initial_state(sc: Scenario) -> VehicleState:
    """The scenario's initial condition: the load at ``L`` below the quadrotor along the link
    direction, moving with the link rate, the attitude with the given thrust direction."""
    ini = sc.initial
    length = sc.vehicle.link_length
    rel = scale(length, cross(ini.link_rate, ini.link_dir))  # V - v = L (w x n)
    return VehicleState(
        quad_pos=ini.quad_pos,
        quad_vel=ini.quad_vel,
        load_pos=axpy(-length, ini.link_dir, ini.quad_pos),
        load_vel=axpy(-1.0, rel, ini.quad_vel),
        attitude=attitude_from(ini.thrust_dir, 0.0),
    )


def scenario_simulator(sc: Scenario, fast: bool = False) -> SimulatedVehicle:
    """The simulator of a scenario: free flight from its initial state, its true vehicle and
    thrust disturbance, stepped at the continuous step or the physics step (``fast``: its held
    steps compiled)."""
    step = sc.continuous_step if sc.control_rate is None else sc.physics_step
    return SimulatedVehicle(PlantParams(sc.vehicle, sc.disturbance), scenario_initial_state(sc), step,
                            dynamics=sc.dynamics, step_kernel=fast_path().held_steps if fast else None)
