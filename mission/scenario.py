"""Closed-loop simulation scenarios (`aeromanip sim SCENARIO`): the YAML format and its parser.

The format is documented in the README; ``fig2`` is the paper's Fig. 2 scenario, shipped in
``mission/scenarios/``. Every error is a one-line :class:`mission.yaml_source.FileError`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

from aeromanip.controller.compensation import CompensationParams
from aeromanip.controller.decoupled import DecoupledController
from aeromanip.controller.params import Gains, ParameterError, VehicleParams
from aeromanip.controller.references import CircleRef, CompositeRef, FixedDirRef, PointRef, SwingDirRef
from aeromanip.controller.vec3 import E3, Vec3, dot, norm
from aeromanip.mission.rates import physics_step_problem, torque_rate_problem
from aeromanip.mission.yaml_source import (
    Document,
    Section,
    load_file,
    parse_text,
    shipped_names,
    shipped_or_path,
)
from aeromanip.vehicles.dynamics import IDEAL, SensingParams, VehicleDynamics, dynamics_from_mapping

SCENARIO_DIR = Path(__file__).parent / "scenarios"


@dataclass(frozen=True)
class InitialState:
    """Initial condition, world frame z up: quadrotor position/velocity [m, m/s], link direction
    (unit, load → quadrotor), link rate [rad/s] (perpendicular to link_dir), thrust direction."""

    quad_pos: Vec3 = (0.0, 0.0, 0.0)
    quad_vel: Vec3 = (0.0, 0.0, 0.0)
    link_dir: Vec3 = E3
    link_rate: Vec3 = (0.0, 0.0, 0.0)
    thrust_dir: Vec3 = E3


@dataclass(frozen=True)
class MassEvent:
    """At time ``t`` [s] the plant's load mass becomes ``load_mass`` [kg] and the controller's
    ``controller_load_mass`` (the same unless given: a stale controller for experiments)."""

    t: float
    load_mass: float
    controller_load_mass: float


@dataclass(frozen=True)
class Scenario:
    """A closed-loop simulation: the true vehicle, the controller gains, the disturbance b [N],
    estimator on/off, duration [s], the control mode (``None`` = continuous, else a rate in Hz),
    the physics step [s] of sampled-data runs, the RK4 step [s] of continuous runs, the optional
    joint-torque rate [Hz], the initial state, the references, the load-mass events, the
    simulated vehicle's dynamics (``dynamics:``, ideal by default) and the controller's
    compensation stage (None: off; ``aeromanip sim --compensate``, controller/compensation.md)."""

    name: str
    vehicle: VehicleParams
    gains: Gains
    disturbance: float
    estimator: bool
    duration: float
    control_rate: float | None
    physics_step: float
    continuous_step: float
    torque_rate: float | None
    initial: InitialState
    reference: CompositeRef
    events: tuple[MassEvent, ...]
    dynamics: VehicleDynamics = IDEAL
    compensation: CompensationParams | None = None


def shipped_scenarios() -> list[str]:
    return shipped_names(SCENARIO_DIR)


def resolve_scenario_path(name_or_path: str) -> Path:
    """A shipped scenario's name (``fig2``) or a file path."""
    return shipped_or_path(name_or_path, SCENARIO_DIR, "scenario")


def load_scenario(name_or_path: str) -> Scenario:
    path = resolve_scenario_path(name_or_path)
    return _parse(load_file(path), path.stem)


def parse_scenario(text: str, path: str) -> Scenario:
    return _parse(parse_text(text, path), Path(path).stem)


def _parse(doc: Document, name: str) -> Scenario:
    root = doc.root()
    vehicle = root.section("vehicle", None).read_params(VehicleParams)
    gains = root.section("controller", None).read_params(Gains)
    disturbance = root.number("disturbance", 0.1, unit="N")
    estimator = root.boolean("estimator", True)
    duration = root.number("duration", 90.0, positive=True, unit="s")

    control = root.raw("control", "continuous")
    if control == "continuous":
        control_rate = None
    elif isinstance(control, (int, float)) and not isinstance(control, bool) and control > 0 and math.isfinite(control):
        control_rate = float(control)
    else:
        raise root.error("control", f"expected 'continuous' or a positive control rate in Hz, got {control!r}")
    physics_step = root.number("physics_step", 0.001, positive=True, unit="s")
    continuous_step = root.number("continuous_step", 0.01, positive=True, unit="s")
    torque_rate = root.number("torque_rate", None, positive=True, allow_none=True, unit="Hz")
    if control_rate is not None:
        check_rates(root, control_rate, torque_rate, physics_step)
    elif torque_rate is not None:
        raise root.error("torque_rate", "needs a sampled control rate (control: HZ), not continuous")
    dynamics = root.build("dynamics", dynamics_from_mapping, "ideal")
    problem = continuous_problem(control_rate, gains, dynamics)
    if problem is not None:
        raise root.doc.error(("control",) if "dynamics" in problem else ("controller", "disturbance_model"), problem)
    try:
        DecoupledController(vehicle, gains)
    except ParameterError as exc:
        raise root.doc.error(("controller", exc.name), exc.message) from None

    isec = root.section("initial", None)
    initial = InitialState(
        quad_pos=isec.vec3("quad_pos", (0.0, 0.0, 0.0)),
        quad_vel=isec.vec3("quad_vel", (0.0, 0.0, 0.0)),
        link_dir=isec.vec3("link_dir", [0.0, 0.0, 1.0], unit_vector=True),
        link_rate=isec.vec3("link_rate", (0.0, 0.0, 0.0)),
        thrust_dir=isec.vec3("thrust_dir", [0.0, 0.0, 1.0], unit_vector=True),
    )
    if abs(dot(initial.link_rate, initial.link_dir)) > 1e-9 * max(1.0, norm(initial.link_rate)):
        raise isec.error("link_rate", "expected a vector perpendicular to link_dir")
    isec.finish()

    rsec = root.section("reference", None)
    reference = CompositeRef(_position_ref(rsec), _direction_ref(rsec), heading=0.0)
    rsec.finish()

    events: list[MassEvent] = []
    last_t = -math.inf
    for _, esec in root.mappings("events", []):
        t = esec.number("t", positive=False, non_negative=True, unit="s")
        if t < last_t:
            raise esec.error("t", f"expected events in time order, {t} comes after {last_t}")
        last_t = t
        m = esec.number("load_mass", non_negative=True, unit="kg")
        mc = esec.number("controller_load_mass", m, non_negative=True, unit="kg")
        esec.finish()
        events.append(MassEvent(t, m, mc))
    root.finish()
    return Scenario(
        name=name,
        vehicle=vehicle,
        gains=gains,
        disturbance=disturbance,
        estimator=estimator,
        duration=duration,
        control_rate=control_rate,
        physics_step=physics_step,
        continuous_step=continuous_step,
        torque_rate=torque_rate,
        initial=initial,
        reference=reference,
        events=tuple(events),
        dynamics=dynamics,
    )


def continuous_problem(control_rate: float | None, gains: Gains, dynamics: VehicleDynamics = IDEAL) -> str | None:
    """Why this controller and vehicle cannot run in the continuous closed loop (None: they can)."""
    if control_rate is not None:
        return None
    if gains.disturbance_model == "force3":
        return ("force3 needs a sampled control rate (control: HZ): the continuous closed loop integrates "
                "the thrust model's scalar estimate only")
    if dynamics.rigid or dynamics.lagged or dynamics.sensing != SensingParams():
        return (f"dynamics {dynamics.name or dynamics.kind} needs a sampled control rate (control: HZ): the "
                "continuous closed loop is the paper's ideal plant, its state exact")
    return None


def check_rates(sec: Section, control_rate: float, torque_rate: float | None, physics_step: float) -> None:
    """Raise a file error at the offending key when the rates do not fit (mission/rates.py)."""
    problem = torque_rate_problem(control_rate, torque_rate)
    if problem is not None:
        raise sec.error("torque_rate", problem)
    problem = physics_step_problem(control_rate, torque_rate, physics_step)
    if problem is not None:
        raise sec.error("physics_step", problem)


def _one_of(sec: Section, key: str, kinds: tuple[str, ...]) -> tuple[str, Section | None]:
    value = sec.raw(key, None)
    if value is None:
        return "", None
    if not isinstance(value, dict) or len(value) != 1 or next(iter(value)) not in kinds:
        raise sec.error(key, f"expected a mapping with one of {', '.join(kinds)}")
    kind = next(iter(value))
    return kind, Section(sec.doc, (*sec.key_path, key), value)


def _position_ref(rsec: Section) -> CircleRef | PointRef:
    kind, sub = _one_of(rsec, "quad_pos", ("circle", "point"))
    if sub is None:
        return CircleRef()
    if kind == "point":
        return PointRef(sub.vec3("point"))
    csec = sub.section("circle")
    ref = CircleRef(
        center=csec.vec3("center", (0.0, 0.0, 0.0)),
        radius=csec.number("radius", 1.0, positive=True, unit="m"),
        rev_per_s=csec.number("rev_per_s", 0.2, unit="rev/s"),
        phase=csec.number("phase", 0.0, unit="rad"),
    )
    csec.finish()
    return ref


def _direction_ref(rsec: Section) -> SwingDirRef | FixedDirRef:
    kind, sub = _one_of(rsec, "link_dir", ("swing", "fixed"))
    if sub is None:
        return SwingDirRef()
    if kind == "fixed":
        return FixedDirRef(sub.vec3("fixed", unit_vector=True))
    ssec = sub.section("swing")
    ref = SwingDirRef(
        amplitude=ssec.number("amplitude", math.pi / 4, unit="rad"),
        frequency=ssec.number("frequency", math.pi / 5, unit="rad/s"),
    )
    ssec.finish()
    return ref
