"""The mission file: load, validate and build a :class:`~mission.mission_model.Mission`.

Everything is checked before anything runs; the first problem found is raised as a
:class:`~mission.yaml_source.FileError` whose message is one line,
``FILE:LINE: key.path: what was expected``. The format is documented in the README
("The mission file") and by the shipped examples (:func:`example_names`), which
``aeromanip example NAME`` prints.

Units: SI (m, kg, s, N, rad); world frame z up, the ground at z = world.ground_z (default 0).
"""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

from aeromanip.controller.decoupled import DecoupledController
from aeromanip.controller.params import Gains, ParameterError, weight_sized_dist_bound
from aeromanip.controller.vec3 import E3, Vec3
from aeromanip.mission.mission_model import (
    ControlSpec,
    Geofence,
    LinkDirections,
    Mission,
    ObjectSpec,
    ProfileSpec,
    SafetySpec,
    SimulatorSpec,
    TargetSpec,
    Task,
    TurbulenceSpec,
    VehicleSpec,
    WorldSpec,
    point_above,
)
from aeromanip.mission.rates import physics_step_problem, torque_rate_problem
from aeromanip.mission.yaml_source import (
    Document,
    FileError,
    Section,
    file_keys,
    load_file,
    parse_text,
    shipped_names,
)
from aeromanip.vehicles.dynamics import dynamics_from_mapping

__all__ = [
    "EXAMPLES_DIR",
    "FileError",
    "Mission",
    "example_names",
    "example_path",
    "example_text",
    "load_example",
    "load_mission",
    "mission_from_document",
    "parse_mission",
]

EXAMPLES_DIR = Path(__file__).parent / "examples"
"""The shipped example missions (package data)."""



# ---------------------------------------------------------------------------------------------
# Public API


def load_mission(path: str | Path) -> Mission:
    """Read, validate and build the mission in the YAML file at ``path``.

    Raises :class:`FileError` (one-line message) on an unreadable file, invalid YAML or any
    invalid content.
    """
    return mission_from_document(load_file(path))


def parse_mission(text: str, path: str = "<mission>") -> Mission:
    """Validate and build the mission in YAML ``text``; ``path`` names it in messages."""
    return mission_from_document(parse_text(text, path))


def example_names() -> list[str]:
    """Names of the shipped example missions, sorted (``pick-and-place``, ``two-objects``)."""
    return shipped_names(EXAMPLES_DIR)


def example_path(name: str) -> Path:
    """Path of the shipped example ``name``; FileError if there is none of that name."""
    names = example_names()
    if name not in names:
        raise FileError(name, None, (), f"no shipped example of that name (examples: {', '.join(names)})")
    return EXAMPLES_DIR / f"{name}.yaml"


def example_text(name: str) -> str:
    """The YAML of the shipped example ``name``, verbatim (what ``aeromanip example NAME`` prints)."""
    return example_path(name).read_text(encoding="utf-8")


def load_example(name: str) -> Mission:
    """Load the shipped example ``name``."""
    return load_mission(example_path(name))


# ---------------------------------------------------------------------------------------------
# Helpers


def _name(sec: Section, what: str) -> str:
    value = sec.string("name")
    if not value.isprintable() or value.strip() != value:
        raise sec.error("name", f"expected a one-line {what} name without leading/trailing spaces, got {value!r}")
    return value


def _fmt(v: Vec3) -> str:
    return "[" + ", ".join(f"{c:.6g}" for c in v) + "]"


def _fence_text(fence: Geofence) -> str:
    return f"the geofence (min {_fmt(fence.min)}, max {_fmt(fence.max)})"


# ---------------------------------------------------------------------------------------------
# Sections


def _vehicle(root: Section) -> VehicleSpec:
    sec = root.section("vehicle")
    sec.only(file_keys(VehicleSpec))
    values = sec.read(VehicleSpec, skip=("max_torque",))
    if values["thrust_max"] <= values["thrust_min"]:
        raise sec.error("thrust_max", f"expected more than thrust_min ({values['thrust_min']:g} N), "
                        f"got {values['thrust_max']:g}")
    locked = values["joint"] == "locked"
    if not locked and not sec.has("max_torque"):
        raise sec.error(None, "missing required key 'max_torque' (the joint torque limit, needed with joint actuated)")
    values["max_torque"] = sec.number("max_torque", None, positive=True, allow_none=locked, unit="N m")
    sec.finish()
    return VehicleSpec(**values)


def _non_empty(sec: Section, key: str, what: str) -> None:
    value = sec.data.get(key)
    if isinstance(value, list) and not value:
        raise sec.error(key, f"expected a non-empty list of {what}, got an empty list")


def _world(root: Section, vehicle: VehicleSpec) -> WorldSpec:
    sec = root.section("world")
    sec.only(file_keys(WorldSpec))
    values = sec.read(WorldSpec)
    home = values["home"]

    gsec = sec.section("geofence")
    gsec.only(file_keys(Geofence))
    lo, hi = gsec.read(Geofence).values()
    gsec.finish()
    if not all(lo[i] < hi[i] for i in range(3)):
        raise gsec.error("max", f"expected greater than min {_fmt(lo)} in every component, got {_fmt(hi)}")
    fence = Geofence(min=lo, max=hi)

    if not fence.contains(home):
        raise sec.error("home", f"expected a point inside {_fence_text(fence)}, got {_fmt(home)}")
    ground = values["ground_z"]
    tip = point_above(home, -vehicle.link_length, E3)
    if tip[2] <= ground:
        need = (f"the link length {vehicle.link_length:g} m" if ground == 0.0 else
                f"world.ground_z + the link length ({ground + vehicle.link_length:g} m)")
        raise sec.error(
            "home",
            f"expected the link tip at home (home - L e3, z = {tip[2]:.6g} m) above the ground: "
            f"home z must exceed {need}, got {home[2]:g}",
        )
    if not fence.contains(tip):
        raise sec.error("home", f"expected the link tip at home ({_fmt(tip)}) inside {_fence_text(fence)}")

    objects: list[ObjectSpec] = []
    seen: dict[str, int] = {}
    _non_empty(sec, "objects", "objects")
    for i, osec in sec.mappings("objects"):
        osec.only(file_keys(ObjectSpec))
        name = _name(osec, "object")
        if name in seen:
            raise osec.error("name", f"expected a unique object name, '{name}' is already world.objects[{seen[name]}]")
        seen[name] = i
        obj = ObjectSpec(name=name, **osec.read(ObjectSpec))
        osec.finish()
        _check_placed(osec, obj.position, fence, ground, "object's grasp point")
        objects.append(obj)

    targets: list[TargetSpec] = []
    seen = {}
    _non_empty(sec, "targets", "targets")
    for i, tsec in sec.mappings("targets"):
        tsec.only(file_keys(TargetSpec))
        name = _name(tsec, "target")
        if name in seen:
            raise tsec.error("name", f"expected a unique target name, '{name}' is already world.targets[{seen[name]}]")
        seen[name] = i
        target = TargetSpec(name=name, **tsec.read(TargetSpec))
        tsec.finish()
        _check_placed(tsec, target.position, fence, ground, "target")
        targets.append(target)
    sec.finish()
    return WorldSpec(**values, geofence=fence, objects=tuple(objects), targets=tuple(targets))


def _check_placed(sec: Section, position: Vec3, fence: Geofence, ground: float, what: str) -> None:
    if position[2] < ground:
        raise sec.error("position", f"expected the {what} on or above the ground (z >= {ground:g}), got "
                                    f"{_fmt(position)}")
    if not fence.contains(position):
        raise sec.error("position", f"expected the {what} inside {_fence_text(fence)}, got {_fmt(position)}")


def _tasks(root: Section, world: WorldSpec) -> tuple[Task, ...]:
    object_names = [o.name for o in world.objects]
    target_names = [t.name for t in world.targets]
    tasks: list[Task] = []
    picked: dict[str, int] = {}
    if not root.has("tasks"):
        raise root.error(None, "missing required key 'tasks'")
    _non_empty(root, "tasks", "{pick: OBJECT, place: TARGET} entries")
    for i, sec in root.mappings("tasks"):
        sec.only(file_keys(Task))
        pick = sec.string("pick")
        if pick not in object_names:
            known = ", ".join(object_names)
            raise sec.error("pick", f"expected the name of an object in world.objects ({known}), got {pick!r}")
        if pick in picked:
            raise sec.error(
                "pick", f"expected an object picked at most once, '{pick}' is already picked by tasks[{picked[pick]}]"
            )
        picked[pick] = i
        place = sec.string("place")
        if place not in target_names:
            known = ", ".join(target_names)
            raise sec.error("place", f"expected the name of a target in world.targets ({known}), got {place!r}")
        sec.finish()
        tasks.append(Task(pick=pick, place=place))
    return tuple(tasks)


def _check_thrust(root: Section, vehicle: VehicleSpec, world: WorldSpec, tasks: tuple[Task, ...]) -> None:
    sec = root.section("vehicle")
    empty = vehicle.hover_thrust(0.0)
    if empty < vehicle.thrust_min:
        raise sec.error(
            "thrust_min",
            f"expected at most the empty vehicle's hover thrust ((quad_mass + gripper_mass) g = {empty:.4g} N), "
            f"got {vehicle.thrust_min:g}",
        )
    masses = {o.name: o.mass for o in world.objects}
    heaviest = max(tasks, key=lambda t: masses[t.pick]).pick
    loaded = vehicle.hover_thrust(masses[heaviest])
    if loaded >= vehicle.thrust_max:
        raise sec.error(
            "thrust_max",
            f"expected more than the hover thrust with the heaviest object '{heaviest}' "
            f"((quad_mass + gripper_mass + {masses[heaviest]:g} kg) g = {loaded:.4g} N), got {vehicle.thrust_max:g}",
        )


def _profile(root: Section, vehicle: VehicleSpec, world: WorldSpec, tasks: tuple[Task, ...]) -> ProfileSpec:
    sec = root.section("profile")
    sec.only(file_keys(ProfileSpec))
    values = sec.read(ProfileSpec)
    cruise_altitude = values["cruise_altitude"]
    if sec.has("link_dir") and vehicle.locked:
        raise sec.error(
            "link_dir",
            "expected no link_dir with joint locked (the link is fixed along the thrust axis); "
            "remove it or set vehicle.joint to actuated",
        )
    lsec = sec.section("link_dir", None)
    lsec.only(file_keys(LinkDirections))
    dirs = lsec.read(LinkDirections)
    for phase, n in dirs.items():
        if n[2] <= 0.0:
            raise lsec.error(
                phase, f"expected z > 0 (from the link tip up to the quadrotor, the load below), got {_fmt(n)}"
            )
    lsec.finish()
    sec.finish()
    link_dir = LinkDirections(**dirs)

    fence = world.geofence
    L = vehicle.link_length
    if not cruise_altitude > world.home[2]:
        raise sec.error("cruise_altitude", f"expected above home (z = {world.home[2]:g} m), got {cruise_altitude:g}")
    if cruise_altitude > fence.max[2]:
        raise sec.error(
            "cruise_altitude", f"expected at most the geofence's max z ({fence.max[2]:g} m), got {cruise_altitude:g}"
        )
    tip_z = cruise_altitude - L * link_dir.cruise[2]
    if tip_z < fence.min[2]:
        raise sec.error("cruise_altitude", f"expected the link tip at cruise (z = {tip_z:.4g} m) inside the geofence")

    # The quadrotor at every grasp and release point: inside the fence and below the cruise altitude.
    def check(path: tuple[str | int, ...], what: str, point: Vec3) -> None:
        if not fence.contains(point):
            raise root.doc.error(
                path, f"expected the quadrotor {_fmt(point)} {what} inside {_fence_text(fence)}"
            )
        if not point[2] < cruise_altitude:
            raise sec.error(
                "cruise_altitude",
                f"expected above the quadrotor's height {what} ({point[2]:.4g} m), got {cruise_altitude:g}",
            )

    index = {o.name: i for i, o in enumerate(world.objects)}
    tindex = {t.name: i for i, t in enumerate(world.targets)}
    for task in tasks:
        i = index[task.pick]
        check(("world", "objects", i, "position"), f"at the grasp of '{task.pick}'",
              point_above(world.objects[i].position, L, link_dir.grasp))
        j = tindex[task.place]
        check(("world", "targets", j, "position"), f"at the release over '{task.place}'",
              point_above(world.targets[j].position, L, link_dir.release))

    return ProfileSpec(**values, link_dir=link_dir)


MISSION_DISTURBANCE_MODEL = "force3"
"""A mission's default ``controller.disturbance_model``: a real vehicle's disturbances are forces
in any direction (wind, thrust-direction and thrust-scale errors), controller/disturbance_force3.md."""
MISSION_DIST_BOUND_WEIGHT_FRACTION = 0.1
"""With ``force3`` and no ``controller.dist_bound`` given, the bound is this fraction of the weight
of the vehicle with its heaviest load (a 6 % thrust-scale error is 6 % of the weight)."""


def _controller(root: Section, vehicle: VehicleSpec, tasks: tuple[Task, ...], world: WorldSpec) -> Gains:
    sec = root.section("controller", None)
    gains = sec.read_params(Gains)
    changes: dict[str, object] = {}
    if not sec.has("disturbance_model"):
        changes["disturbance_model"] = MISSION_DISTURBANCE_MODEL
    masses = [0.0] + [o.mass for o in world.objects if o.name in {t.pick for t in tasks}]
    if changes.get("disturbance_model", gains.disturbance_model) == "force3" and not sec.has("dist_bound"):
        heaviest = vehicle.to_params(max(masses))
        changes["dist_bound"] = weight_sized_dist_bound(heaviest, MISSION_DIST_BOUND_WEIGHT_FRACTION)
    try:
        gains = replace(gains, **changes)  # type: ignore[arg-type]
        for m in masses:  # the law must be valid with every load the mission will switch to
            DecoupledController(vehicle.to_params(m), gains, link_control=not vehicle.locked)
    except ParameterError as exc:
        raise root.doc.error(("controller", exc.name), exc.message) from None
    return gains


def _control(root: Section, vehicle: VehicleSpec) -> ControlSpec:
    sec = root.section("control")
    sec.only(file_keys(ControlSpec))
    control = ControlSpec(**sec.read(ControlSpec))
    sec.finish()
    if not math.isfinite(control.period):
        raise sec.error("rate_hz", f"expected a rate with a finite period 1/rate_hz, got {control.rate_hz:g}")
    torque_rate = control.torque_rate_hz
    if torque_rate is not None:
        if vehicle.locked:
            raise sec.error(
                "torque_rate_hz", f"expected null with joint locked (no torque is sent), got {torque_rate:g}"
            )
        problem = torque_rate_problem(control.rate_hz, torque_rate)
        if problem is not None:
            raise sec.error("torque_rate_hz", problem)
    return control


def _simulator(root: Section, control: ControlSpec, gains: Gains) -> SimulatorSpec:
    sec = root.section("simulator")
    sec.only(file_keys(SimulatorSpec))
    values = sec.read(SimulatorSpec)
    problem = physics_step_problem(control.rate_hz, control.torque_rate_hz, values["physics_step"])
    if problem is not None:
        raise sec.error("physics_step", problem)
    b = values["thrust_disturbance"]
    limit = gains.dist_bound + gains.proj_margin
    if abs(b) > limit:
        raise sec.error(
            "thrust_disturbance",
            f"expected |b| <= controller.dist_bound + controller.proj_margin ({limit:g} N, the estimator's range), "
            f"got {b:g}",
        )
    tsec = sec.section("turbulence")
    tsec.only(file_keys(TurbulenceSpec))
    turbulence = TurbulenceSpec(**tsec.read(TurbulenceSpec))
    tsec.finish()
    sec.finish()
    return SimulatorSpec(**values, turbulence=turbulence)


def _safety(root: Section) -> SafetySpec:
    sec = root.section("safety")
    sec.only(file_keys(SafetySpec))
    safety = SafetySpec(**sec.read(SafetySpec))
    if not 0.0 <= safety.battery_min <= 1.0:
        raise sec.error("battery_min", f"expected a fraction in [0, 1], got {safety.battery_min:g}")
    if safety.max_hover_fraction > 1.0:
        raise sec.error("max_hover_fraction", f"expected a fraction in (0, 1], got {safety.max_hover_fraction:g}")
    sec.finish()
    return safety


SWEEP_KEY = "sweep"
"""The mission file's optional ``sweep:`` section: a Monte Carlo sweep's perturbations, read by
:mod:`aeromanip.mission.sweep_file` (the mission itself ignores it)."""


def mission_from_document(doc: Document) -> Mission:
    """Validate and build the mission in a parsed document (its ``sweep:`` section, if any, is
    left to :func:`aeromanip.mission.sweep_file.sweep_from_document`)."""
    root = doc.root()
    root.only((*file_keys(Mission, exclude=("source",)), SWEEP_KEY))
    root.raw(SWEEP_KEY, None)
    name = _name(root, "mission")
    vehicle = _vehicle(root)
    world = _world(root, vehicle)
    tasks = _tasks(root, world)
    _check_thrust(root, vehicle, world, tasks)
    profile = _profile(root, vehicle, world, tasks)
    gains = _controller(root, vehicle, tasks, world)
    control = _control(root, vehicle)
    simulator = _simulator(root, control, gains)
    safety = _safety(root)
    dynamics = root.build("dynamics", dynamics_from_mapping, "ideal")
    root.finish()
    return Mission(name=name, source=doc.path, vehicle=vehicle, world=world, tasks=tasks, profile=profile,
                   controller=gains, control=control, simulator=simulator, safety=safety, dynamics=dynamics)
