"""What a Monte Carlo sweep may vary: the true world a simulated run flies in, where the mission's
declarations (load masses, object positions, the thrust disturbance, the gusts, where the vehicle
starts, how it responds and reports its state) may be wrong, and the table of perturbable
parameters (:data:`PERTURBATIONS`: name → how a drawn value changes the true world).

The mission itself is never changed: the controller and the state machine keep the declared
masses and positions; only the simulator is built from the :class:`Truth`
(:func:`truth_simulator`). World frame z up, SI units; each row states its unit.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, replace

from aeromanip.controller.vec3 import ZERO, Vec3, add
from aeromanip.mission.mission_model import Mission, TurbulenceSpec
from aeromanip.mission.sim_setup import mission_initial_state, mission_simulator, sim_world
from aeromanip.vehicles.dynamics import VehicleDynamics
from aeromanip.vehicles.rate_controller import PidParams
from aeromanip.vehicles.sim_world import STAND_RADIUS, SimObject
from aeromanip.vehicles.simulator import SimulatedVehicle
from aeromanip.vehicles.state_sensing import SensingParams


@dataclass(frozen=True)
class Truth:
    """The true world of one simulated run.

    objects: the objects as they really are (true mass [kg], true grasp-point position [m]), in
    the mission's order; thrust_disturbance: the true constant thrust disturbance b [N];
    turbulence: the true ground turbulence; start_offset: where the vehicle really starts on its
    stand, relative to home [m] (z = 0); start_heading: its true initial heading [rad];
    dynamics: how the vehicle really responds and reports its state; physics_step: the
    simulator's step [s] (not varied: sensing delays are whole steps of it).
    """

    objects: tuple[SimObject, ...]
    thrust_disturbance: float
    turbulence: TurbulenceSpec
    start_offset: Vec3
    start_heading: float
    dynamics: VehicleDynamics
    physics_step: float

    def with_object(self, name: str, change: Callable[[SimObject], SimObject]) -> Truth:
        """This truth with object ``name`` replaced by ``change(object)``."""
        return replace(self, objects=tuple(change(o) if o.name == name else o for o in self.objects))


def nominal_truth(mission: Mission) -> Truth:
    """The world exactly as the mission declares it (what ``aeromanip run`` flies)."""
    sim = mission.simulator
    return Truth(
        objects=tuple(SimObject(o.name, o.mass, o.position) for o in mission.world.objects),
        thrust_disturbance=sim.thrust_disturbance,
        turbulence=sim.turbulence,
        start_offset=ZERO,
        start_heading=mission.world.home_heading,
        dynamics=mission.dynamics,
        physics_step=sim.physics_step,
    )


def truth_simulator(mission: Mission, truth: Truth, seed: int, fast: bool = False) -> SimulatedVehicle:
    """The built-in simulator of ``mission`` flying in ``truth``, its turbulence seeded with
    ``seed``: the objects' pads (the surfaces they rest on) move with the objects (``fast``: its
    held steps compiled)."""
    world = replace(
        sim_world(mission),
        objects=truth.objects,
        pads=tuple(o.position for o in truth.objects) + tuple(t.position for t in mission.world.targets),
    )
    simulated = replace(
        mission,
        simulator=replace(mission.simulator, thrust_disturbance=truth.thrust_disturbance,
                          turbulence=truth.turbulence),
        dynamics=truth.dynamics,
    )
    initial = mission_initial_state(mission, truth.start_offset, truth.start_heading)
    return mission_simulator(simulated, seed, world=world, initial=initial, fast=fast)


Apply = Callable[[Truth, float, "str | None"], Truth]
"""``apply(truth, value, object_name) -> truth``: a drawn value applied (object_name: the object
of a per-object row, else None)."""

RangeCheck = Callable[[Mission, "str | None", float, float], "str | None"]
"""``check(mission, object_name, low, high)``: what is wrong with drawing values in [low, high]
for this mission (None: fine), as the end of an "expected ..." message."""


@dataclass(frozen=True)
class Perturbation:
    """One row of the table: a parameter a sweep may vary.

    name: the key in a sweep file; unit: of the drawn value; per_object: drawn separately for
    each object (the file says for which); meaning: how the value is applied, for a human;
    apply: applies a value; check: the values this mission allows.
    """

    name: str
    unit: str
    per_object: bool
    meaning: str
    apply: Apply
    check: RangeCheck


def _any_range(_m: Mission, _o: str | None, _lo: float, _hi: float) -> str | None:
    return None


def _positive(_m: Mission, _o: str | None, lo: float, _hi: float) -> str | None:
    return None if lo > 0.0 else f"values > 0, got a lower bound of {lo:g}"


def _non_negative(_m: Mission, _o: str | None, lo: float, _hi: float) -> str | None:
    return None if lo >= 0.0 else f"values >= 0, got a lower bound of {lo:g}"


def _object_mass(mission: Mission, obj: str | None) -> float:
    assert obj is not None
    return mission.object(obj).mass


def _mass_factor(t: Truth, value: float, obj: str | None) -> Truth:
    assert obj is not None
    return t.with_object(obj, lambda o: replace(o, mass=o.mass * value))


def _mass_offset(t: Truth, value: float, obj: str | None) -> Truth:
    assert obj is not None
    return t.with_object(obj, lambda o: replace(o, mass=o.mass + value))


def _mass_offset_range(m: Mission, obj: str | None, lo: float, _hi: float) -> str | None:
    declared = _object_mass(m, obj)
    if declared + lo > 0.0:
        return None
    return f"a lower bound above -{declared:g} kg (the true mass of '{obj}' must stay positive), got {lo:g}"


def _with_component(v: Vec3, axis: int, value: float) -> Vec3:
    """``v`` with component ``axis`` replaced by ``value``."""
    return (value if axis == 0 else v[0], value if axis == 1 else v[1], value if axis == 2 else v[2])


def _position_offset(axis: int) -> Apply:
    def apply(t: Truth, value: float, obj: str | None) -> Truth:
        assert obj is not None
        delta = _with_component(ZERO, axis, value)
        return t.with_object(obj, lambda o: replace(o, position=add(o.position, delta)))

    return apply


def _object_z_range(m: Mission, obj: str | None, lo: float, _hi: float) -> str | None:
    assert obj is not None
    above = m.object(obj).position[2] - m.world.ground_z
    if above + lo >= 0.0:
        return None
    return f"a lower bound of at least -{above:g} m (the grasp point of '{obj}' on or above the ground), got {lo:g}"


def _thrust_disturbance(t: Truth, value: float, _obj: str | None) -> Truth:
    return replace(t, thrust_disturbance=value)


def _gust_std(t: Truth, value: float, _obj: str | None) -> Truth:
    return replace(t, turbulence=replace(t.turbulence, force_std=value))


def _gust_std_factor(t: Truth, value: float, _obj: str | None) -> Truth:
    return replace(t, turbulence=replace(t.turbulence, force_std=t.turbulence.force_std * value))


def _gust_time(t: Truth, value: float, _obj: str | None) -> Truth:
    return replace(t, turbulence=replace(t.turbulence, correlation_time=value))


START_OFFSET_LIMIT = STAND_RADIUS / math.sqrt(2.0)
"""Largest start offset along x or y [m]: with both at the limit the vehicle is still on its
launch stand (radius :data:`aeromanip.vehicles.sim_world.STAND_RADIUS`)."""


def _start_offset(axis: int) -> Apply:
    def apply(t: Truth, value: float, _obj: str | None) -> Truth:
        return replace(t, start_offset=_with_component(t.start_offset, axis, value))

    return apply


def _start_offset_range(_m: Mission, _o: str | None, lo: float, hi: float) -> str | None:
    if -START_OFFSET_LIMIT <= lo and hi <= START_OFFSET_LIMIT:
        return None
    return (f"bounds within +-{START_OFFSET_LIMIT:.3g} m (the vehicle must start on its launch stand), "
            f"got [{lo:g}, {hi:g}]")


def _start_heading(t: Truth, value: float, _obj: str | None) -> Truth:
    return replace(t, start_heading=t.start_heading + value)


def _heading_range(_m: Mission, _o: str | None, lo: float, hi: float) -> str | None:
    if -math.pi <= lo and hi <= math.pi:
        return None
    return f"bounds within +-pi rad, got [{lo:g}, {hi:g}]"


WORLD_PERTURBATIONS: tuple[Perturbation, ...] = (
    Perturbation("load_mass_factor", "-", True, "true mass = declared mass x value", _mass_factor, _positive),
    Perturbation("load_mass_offset", "kg", True, "true mass = declared mass (x load_mass_factor) + value",
                 _mass_offset, _mass_offset_range),
    Perturbation("object_offset_x", "m", True, "true grasp point = declared + value along x",
                 _position_offset(0), _any_range),
    Perturbation("object_offset_y", "m", True, "true grasp point = declared + value along y",
                 _position_offset(1), _any_range),
    Perturbation("object_offset_z", "m", True, "true grasp point = declared + value along z",
                 _position_offset(2), _object_z_range),
    Perturbation("thrust_disturbance", "N", False, "true constant thrust disturbance b = value (replaces "
                 "simulator.thrust_disturbance)", _thrust_disturbance, _any_range),
    Perturbation("gust_force_std", "N", False, "gust std at the ground = value (replaces "
                 "simulator.turbulence.force_std)", _gust_std, _non_negative),
    Perturbation("gust_force_std_factor", "-", False, "gust std at the ground = the mission's x value",
                 _gust_std_factor, _non_negative),
    Perturbation("gust_correlation_time", "s", False, "gust correlation time = value (replaces "
                 "simulator.turbulence.correlation_time)", _gust_time, _positive),
    Perturbation("start_offset_x", "m", False, "the vehicle starts on its stand at home + value along x",
                 _start_offset(0), _start_offset_range),
    Perturbation("start_offset_y", "m", False, "the vehicle starts on its stand at home + value along y",
                 _start_offset(1), _start_offset_range),
    Perturbation("start_heading_offset", "rad", False, "initial heading = world.home_heading + value "
                 "(the mission still holds home_heading)", _start_heading, _heading_range),
)
"""The world's perturbable parameters."""

def _rigid(m: Mission, _o: str | None, lo: float, _hi: float) -> str | None:
    if not m.dynamics.rigid:
        return (f"a mission with rigid_body dynamics (its dynamics: section; the motors and the rate controller "
                f"exist only there), got {m.dynamics.kind}")
    return _positive(m, _o, lo, _hi)


def _motor_time_factor(t: Truth, value: float, _obj: str | None) -> Truth:
    motors = t.dynamics.motors
    assert motors is not None
    scaled = replace(motors, time_constant_up=motors.time_constant_up * value,
                     time_constant_down=motors.time_constant_down * value)
    return replace(t, dynamics=replace(t.dynamics, motors=scaled))


def _rate_gain_factor(t: Truth, value: float, _obj: str | None) -> Truth:
    rc = t.dynamics.rate_controller
    assert rc is not None

    def scaled(pid: PidParams) -> PidParams:
        return replace(pid, p=pid.p * value, i=pid.i * value, d=pid.d * value)

    rc = replace(rc, roll=scaled(rc.roll), pitch=scaled(rc.pitch), yaw=scaled(rc.yaw))
    return replace(t, dynamics=replace(t.dynamics, rate_controller=rc))


def _with_sensing(t: Truth, change: Callable[[SensingParams], SensingParams]) -> Truth:
    return replace(t, dynamics=replace(t.dynamics, sensing=change(t.dynamics.sensing)))


def _sensing_delay(t: Truth, value: float, _obj: str | None) -> Truth:
    delay = round(value / t.physics_step) * t.physics_step
    return _with_sensing(t, lambda s: replace(s, delay=delay))


def _position_noise(t: Truth, value: float, _obj: str | None) -> Truth:
    return _with_sensing(t, lambda s: replace(s, position_noise=value))


def _velocity_noise(t: Truth, value: float, _obj: str | None) -> Truth:
    return _with_sensing(t, lambda s: replace(s, velocity_noise=value))


def _attitude_noise(t: Truth, value: float, _obj: str | None) -> Truth:
    return _with_sensing(t, lambda s: replace(s, attitude_noise=value))


def _velocity_bias(axis: int) -> Apply:
    def apply(t: Truth, value: float, _obj: str | None) -> Truth:
        return _with_sensing(t, lambda s: replace(s, velocity_bias=_with_component(s.velocity_bias, axis, value)))

    return apply


VEHICLE_DYNAMICS_PERTURBATIONS: tuple[Perturbation, ...] = (
    Perturbation("motor_time_constant_factor", "-", False, "both rotor time constants (up, down) = the mission's "
                 "dynamics x value (rigid_body dynamics)", _motor_time_factor, _rigid),
    Perturbation("rate_gain_factor", "-", False, "the on-board rate controller's p, i and d of roll, pitch and yaw = "
                 "the mission's dynamics x value (rigid_body dynamics)", _rate_gain_factor, _rigid),
    Perturbation("sensing_delay", "s", False, "the reported state's delay = value, rounded to whole physics steps",
                 _sensing_delay, _non_negative),
    Perturbation("position_noise", "m", False, "std of the reported position per axis = value",
                 _position_noise, _non_negative),
    Perturbation("velocity_noise", "m/s", False, "std of the reported velocity per axis = value",
                 _velocity_noise, _non_negative),
    Perturbation("attitude_noise", "rad", False, "std of the reported attitude per axis = value",
                 _attitude_noise, _non_negative),
    Perturbation("velocity_bias_x", "m/s", False, "bias of the reported velocity along x = value",
                 _velocity_bias(0), _any_range),
    Perturbation("velocity_bias_y", "m/s", False, "bias of the reported velocity along y = value",
                 _velocity_bias(1), _any_range),
    Perturbation("velocity_bias_z", "m/s", False, "bias of the reported velocity along z = value",
                 _velocity_bias(2), _any_range),
)
"""The simulator's vehicle-dynamics parameters (:class:`aeromanip.vehicles.dynamics.VehicleDynamics`,
the mission's ``dynamics:`` section): each replaces or scales fields of the mission's dynamics. The
motor and rate-controller rows need ``kind: rigid_body``; the sensing rows work with either kind
(their noise is drawn from the run's simulator seed)."""

PERTURBATIONS: dict[str, Perturbation] = {p.name: p for p in WORLD_PERTURBATIONS + VEHICLE_DYNAMICS_PERTURBATIONS}
"""Every perturbable parameter by name, in the order drawn values are applied (a factor before
an offset of the same mass)."""

ORDER: dict[str, int] = {name: i for i, name in enumerate(PERTURBATIONS)}
"""The position of each row in :data:`PERTURBATIONS` (the order of application)."""
