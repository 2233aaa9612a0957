"""The mission file: the shipped examples load, every validation rule refuses with a one-line
``FILE:LINE: key.path: expected ...`` message, and malformed documents never escape as anything
but such a message."""

from __future__ import annotations

import copy
import math
import re
from dataclasses import FrozenInstanceError, replace
from pathlib import Path
from typing import Any

import pytest
import yaml
from aeromanip.controller.params import Gains, VehicleParams
from aeromanip.mission.mission_file import (
    EXAMPLES_DIR,
    example_names,
    example_path,
    example_text,
    load_example,
    load_mission,
    parse_mission,
)
from aeromanip.mission.mission_model import Mission
from aeromanip.mission.yaml_source import FileError, format_key_path
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

FILE = "m.yaml"

# A valid mission, every line unique enough to be edited by text substitution below.
BASE = """\
name: test-mission
vehicle:
  quad_mass: 1.442
  link_length: 0.35
  gripper_mass: 0.055
  joint: actuated
  thrust_min: 0.0
  thrust_max: 30.0
  max_rate: 3.0
  max_torque: 2.0
  capture_radius: 0.03
  gravity: 9.81
world:
  home: [0.0, 0.0, 0.45]
  home_heading: 0.0
  geofence:
    min: [-3.0, -3.0, 0.0]
    max: [3.0, 3.0, 3.0]
  objects:
    - name: box
      mass: 0.3
      position: [1.0, 0.5, 0.0]
    - name: can
      mass: 0.2
      position: [0.5, -1.0, 0.0]
  targets:
    - name: bin
      position: [-1.0, 1.0, 0.0]
      placement_tolerance: 0.05
    - name: tray
      position: [-1.0, -1.0, 0.2]
tasks:
  - pick: box
    place: bin
  - pick: can
    place: tray
profile:
  cruise_altitude: 1.5
  cruise_speed: 0.5
  descent_speed: 0.15
  gate_tolerance: 0.05
  hover_time: 1.0
  dwell_time: 0.5
  grasp_retries: 2
  link_dir:
    cruise: [0, 0, 1]
    descend: [0, 0, 1]
    grasp: [0, 0, 1]
    release: [0, 0, 1]
controller:
  pos_sat_amp: 1.5
  vel_sat_amp: 2.5
  di_lyap_weight: 2.5
  dist_bound: 0.3
  proj_margin: 0.1
control:
  rate_hz: 200
  torque_rate_hz: 1000
simulator:
  physics_step: 0.001
  thrust_disturbance: 0.1
  seed: 1
  turbulence:
    height: 0.6
    force_std: 0.3
    correlation_time: 0.3
safety:
  max_pos_err: 1.0
  battery_min: 0.2
  safe_action: land
"""

LINK_DIR_BLOCK = """\
  link_dir:
    cruise: [0, 0, 1]
    descend: [0, 0, 1]
    grasp: [0, 0, 1]
    release: [0, 0, 1]
"""


def edit(text: str, old: str, new: str) -> str:
    assert text.count(old) == 1, f"{old!r} is not unique in the document"
    return text.replace(old, new)


def line_of(text: str, needle: str) -> int:
    hits = [i for i, line in enumerate(text.splitlines(), 1) if needle in line]
    assert len(hits) == 1, f"{needle!r} on lines {hits}"
    return hits[0]


def refuse(text: str) -> FileError:
    with pytest.raises(FileError) as info:
        parse_mission(text, FILE)
    return info.value


def assert_one_line(err: FileError, path: str = FILE) -> None:
    msg = str(err)
    assert "\n" not in msg and "\r" not in msg, msg
    assert msg.startswith(path), msg


# ---------------------------------------------------------------------------------------------
# The shipped examples


def test_example_names() -> None:
    assert example_names() == ["pick-and-place", "sitl-ardupilot", "sitl-px4-gnss", "two-objects"]
    for name in example_names():
        assert example_path(name) == EXAMPLES_DIR / f"{name}.yaml"
        assert example_path(name).is_file()


def test_pick_and_place_example() -> None:
    m = load_example("pick-and-place")
    assert m.name == "pick-and-place"
    assert m.vehicle.joint == "locked" and m.vehicle.locked
    assert m.vehicle.quad_mass == 1.442 and m.vehicle.link_length == 0.35
    assert len(m.tasks) == 1 and len(m.world.objects) == 1
    box = m.object(m.tasks[0].pick)
    # the paper's Fig. 4 experiment: gripper + object = 0.355 kg
    assert m.vehicle.tip_mass(box.mass) == pytest.approx(0.355)
    assert m.vehicle.to_params(box.mass) == VehicleParams(1.442, 0.355, 0.35, 9.81)
    assert m.control.torque_rate_hz is None
    assert m.profile.link_dir.grasp == (0.0, 0.0, 1.0)


def test_sitl_examples_match_their_sitl_vehicles() -> None:
    """The ArduPilot SITL + frame (3.0 kg) and PX4's SIH quadx (1.0 kg), with 10 g gripper and
    object (SITL carries no load), confirmed by the gripper's ack, standing on the ground at home."""
    for name, mass, heading in (("sitl-ardupilot", 3.0, math.pi / 2 - math.radians(353) + 2 * math.pi),
                                ("sitl-px4-gnss", 1.0, math.pi / 2)):
        m = load_example(name)
        assert m.vehicle.quad_mass == mass and m.vehicle.gripper_mass == 0.01 and m.vehicle.locked
        assert all(o.mass == 0.01 for o in m.world.objects)
        assert m.profile.grasp_confirmation == "ack" and m.controller.disturbance_model == "force3"
        assert m.world.home == (0.0, 0.0, 0.0) and m.world.home_heading == pytest.approx(heading, abs=1e-3)
    assert load_example("sitl-ardupilot").profile.gate_tolerance == 0.03
    assert load_example("sitl-px4-gnss").profile.gate_tolerance > 0.03  # a GNSS-grade source's gate


def test_two_objects_example() -> None:
    m = load_example("two-objects")
    assert m.vehicle.joint == "actuated" and not m.vehicle.locked
    assert m.vehicle.max_torque is not None and m.vehicle.max_torque > 0
    assert len(m.tasks) == 2
    assert len({t.pick for t in m.tasks}) == 2
    assert m.control.torque_rate_hz is None  # held: 1 kHz costs 5x the logged ticks (see the file)


@pytest.mark.parametrize("name", ["pick-and-place", "two-objects"])
def test_examples_are_short_and_within_reach(name: str) -> None:
    """Paths stay within ~1.5 m of home so a simulated mission takes about a minute."""
    m = load_example(name)
    home = m.world.home
    for p in [o.position for o in m.world.objects] + [t.position for t in m.world.targets]:
        assert math.hypot(p[0] - home[0], p[1] - home[1]) <= 1.5
    # every example uses gains that the loader accepts (stiffer than the paper's, see the README)
    assert m.gains().pos_sat_amp > Gains().pos_sat_amp


def test_example_text_is_the_file_verbatim() -> None:
    for name in example_names():
        assert example_text(name) == example_path(name).read_text(encoding="utf-8")
        assert example_text(name).startswith(f"# {name}:")


def test_unknown_example() -> None:
    names = "pick-and-place, sitl-ardupilot, sitl-px4-gnss, two-objects"
    with pytest.raises(FileError, match=rf"no shipped example.*{names}"):
        example_path("nope")
    with pytest.raises(FileError):
        example_path("../mission_file")


# ---------------------------------------------------------------------------------------------
# The API and the dataclasses


def test_base_is_valid() -> None:
    m = parse_mission(BASE, FILE)
    assert isinstance(m, Mission)
    assert m.source == FILE
    assert [t.pick for t in m.tasks] == ["box", "can"]
    assert m.target("tray").placement_tolerance == 0.05  # the default
    assert m.object("box").position == (1.0, 0.5, 0.0)
    assert m.heaviest_object.name == "box"
    assert m.grasp_point("box") == pytest.approx((1.0, 0.5, 0.35))
    assert m.release_point("tray") == pytest.approx((-1.0, -1.0, 0.55))
    with pytest.raises(KeyError):
        m.object("nope")
    with pytest.raises(KeyError):
        m.target("nope")


def test_dataclasses_are_frozen_and_convenient() -> None:
    m = parse_mission(BASE, FILE)
    with pytest.raises(FrozenInstanceError):
        m.name = "x"  # type: ignore[misc]
    with pytest.raises(FrozenInstanceError):
        m.vehicle.quad_mass = 2.0  # type: ignore[misc]
    g = m.gains()
    assert isinstance(g, Gains) and g is m.controller
    assert (g.pos_sat_amp, g.vel_sat_amp, g.di_lyap_weight) == (1.5, 2.5, 2.5)
    assert g.thrust_dir_weight == Gains().thrust_dir_weight  # not in the file: the paper's default
    p = m.vehicle.to_params()
    assert p.load_mass == pytest.approx(0.055)  # empty gripper
    assert m.vehicle.to_params(0.3).load_mass == pytest.approx(0.355)
    assert m.vehicle.hover_thrust(0.3) == pytest.approx((1.442 + 0.355) * 9.81)
    assert m.control.period == pytest.approx(0.005)
    assert m.control.torque_period == pytest.approx(0.001)
    t = m.simulator.turbulence
    assert t.std_at(0.0) == pytest.approx(0.3)
    assert t.std_at(0.3) == pytest.approx(0.15)
    assert t.std_at(0.6) == 0.0 and t.std_at(5.0) == 0.0
    fence = m.world.geofence
    assert fence.contains((0.0, 0.0, 0.0)) and not fence.contains((0.0, 0.0, -0.01))


def test_defaults() -> None:
    text = BASE
    for line in ("  thrust_min: 0.0\n", "  gravity: 9.81\n", "  home_heading: 0.0\n",
                 "      placement_tolerance: 0.05\n", LINK_DIR_BLOCK, "  torque_rate_hz: 1000\n"):
        text = edit(text, line, "")
    text = edit(text, "controller:\n  pos_sat_amp: 1.5\n  vel_sat_amp: 2.5\n  di_lyap_weight: 2.5\n"
                      "  dist_bound: 0.3\n  proj_margin: 0.1\n", "")
    m = parse_mission(text, FILE)
    assert m.vehicle.thrust_min == 0.0 and m.vehicle.gravity == 9.81
    assert m.world.home_heading == 0.0
    assert m.target("bin").placement_tolerance == 0.05
    assert m.profile.link_dir.cruise == m.profile.link_dir.release == (0.0, 0.0, 1.0)
    assert m.control.torque_rate_hz is None and m.control.torque_ticks_per_control == 1
    assert m.control.velocity_bias_bandwidth == 0.0 and m.profile.grasp_confirmation == "auto"
    # the paper's gains, but a mission's disturbance model is force3 with a bound of 10 % of the
    # weight with the heaviest object
    heaviest = m.vehicle.to_params(max(o.mass for o in m.world.objects))
    assert m.gains() == replace(Gains(), disturbance_model="force3",
                                dist_bound=0.1 * heaviest.total_mass * heaviest.gravity)


def test_disturbance_model_and_bound_as_given() -> None:
    text = edit(BASE, "  dist_bound: 0.3\n", "  dist_bound: 0.3\n  disturbance_model: thrust\n")
    assert parse_mission(text, FILE).gains().disturbance_model == "thrust"
    m = parse_mission(edit(BASE, "  dist_bound: 0.3\n", "  dist_bound: 0.7\n"), FILE)
    assert (m.gains().disturbance_model, m.gains().dist_bound) == ("force3", 0.7)


def test_a_force3_bound_that_could_cancel_the_thrust_is_refused() -> None:
    """(dist_bound + proj_margin)/(M+m) < g - (a_s + a_r) with every load the mission carries."""
    with pytest.raises(FileError, match=r"controller\.dist_bound: force3 needs"):
        parse_mission(edit(BASE, "  dist_bound: 0.3\n", "  dist_bound: 12.0\n"), FILE)


def test_locked_joint_needs_no_torque_limit() -> None:
    text = edit(BASE, "  joint: actuated", "  joint: locked")
    text = edit(text, LINK_DIR_BLOCK, "")
    text = edit(text, "  torque_rate_hz: 1000", "  torque_rate_hz: null")
    text = edit(text, "  max_torque: 2.0\n", "")
    m = parse_mission(text, FILE)
    assert m.vehicle.locked and m.vehicle.max_torque is None


def test_load_mission_from_a_file(tmp_path: Path) -> None:
    p = tmp_path / "mine.yaml"
    p.write_text(BASE, encoding="utf-8")
    assert load_mission(p).name == "test-mission"
    assert load_mission(str(p)).source == str(p)
    p.write_text(edit(BASE, "  quad_mass: 1.442", "  quad_mass: -1"), encoding="utf-8")
    with pytest.raises(FileError) as info:
        load_mission(p)
    assert str(info.value).startswith(f"{p}:3: vehicle.quad_mass: expected a positive number")
    with pytest.raises(FileError, match="no such file"):
        load_mission(tmp_path / "missing.yaml")
    with pytest.raises(FileError, match="is a directory"):
        load_mission(tmp_path)


# ---------------------------------------------------------------------------------------------
# Every rule, refused with FILE:LINE: key.path: message

# (id, [(old, new), ...], key path, anchor of the expected line, expected text in the message)
Sub = tuple[str, str]
CASES: list[tuple[str, list[Sub], str, str, str]] = [
    # unknown keys, at every level
    ("unknown-top", [("safe_action: land\n", "safe_action: land\nextras: 1\n")], "extras", "extras: 1",
     "unknown key"),
    ("unknown-vehicle", [("  gravity: 9.81", "  gravity: 9.81\n  gravty: 9.8")], "vehicle.gravty", "gravty",
     "did you mean 'gravity'"),
    ("unknown-object", [("      mass: 0.3", "      mass: 0.3\n      colour: red")], "world.objects[0].colour",
     "colour", "unknown key"),
    ("unknown-geofence", [("    max: [3.0, 3.0, 3.0]", "    max: [3.0, 3.0, 3.0]\n    margin: 1")],
     "world.geofence.margin", "margin: 1", "unknown key"),
    ("unknown-task", [("    place: bin", "    place: bin\n    speed: 1")], "tasks[0].speed", "speed: 1",
     "unknown key"),
    ("unknown-link-dir", [("    release: [0, 0, 1]", "    release: [0, 0, 1]\n    transport: [0, 0, 1]")],
     "profile.link_dir.transport", "transport", "unknown key"),
    ("unknown-gain", [("  dist_bound: 0.3", "  dist_bound: 0.3\n  kp: 2")], "controller.kp", "kp: 2",
     "unknown key"),
    ("unknown-turbulence", [("    force_std: 0.3", "    force_std: 0.3\n    seed: 3")],
     "simulator.turbulence.seed", "    seed: 3", "unknown key"),
    ("unknown-safety", [("  battery_min: 0.2", "  battery_min: 0.2\n  geofence: true")], "safety.geofence",
     "  geofence: true", "unknown key"),
    # wrong types
    ("type-number", [("  quad_mass: 1.442", "  quad_mass: heavy")], "vehicle.quad_mass", "quad_mass",
     "expected a positive number [kg], got a string ('heavy')"),
    ("type-bool", [("  thrust_max: 30.0", "  thrust_max: true")], "vehicle.thrust_max", "thrust_max",
     "got a boolean"),
    ("type-vec3", [("  home: [0.0, 0.0, 0.45]", "  home: [0.0, 0.45]")], "world.home", "home:",
     "expected a list of 3 numbers"),
    ("type-name", [("name: test-mission", "name: 42")], "name", "name: 42", "expected a non-empty string"),
    ("type-joint", [("  joint: actuated", "  joint: free")], "vehicle.joint", "joint:",
     "expected one of locked, actuated"),
    ("type-integer", [("  seed: 1", "  seed: 1.5")], "simulator.seed", "seed:", "expected an integer"),
    ("type-retries", [("  grasp_retries: 2", "  grasp_retries: two")], "profile.grasp_retries", "grasp_retries",
     "expected an integer"),
    ("type-list", [("tasks:\n  - pick: box\n    place: bin\n  - pick: can\n    place: tray\n", "tasks: box\n")],
     "tasks", "tasks: box", "expected a list"),
    ("type-item", [("    - name: can\n      mass: 0.2\n      position: [0.5, -1.0, 0.0]\n", "    - can\n")],
     "world.objects[1]", "    - can", "expected a mapping"),
    ("type-section", [("  turbulence:\n    height: 0.6\n    force_std: 0.3\n    correlation_time: 0.3\n",
                       "  turbulence: strong\n")], "simulator.turbulence", "turbulence:", "expected a mapping"),
    ("type-projection", [("  proj_margin: 0.1", "  proj_margin: 0.1\n  projection: 3")], "controller.projection",
     "projection", "expected a non-empty string"),
    ("type-inf", [("  cruise_speed: 0.5", "  cruise_speed: .inf")], "profile.cruise_speed", "cruise_speed",
     "got inf"),
    ("type-name-newline", [("    - name: box", '    - name: "bo\\nx"')], "world.objects[0].name", "bo\\nx",
     "expected a one-line object name"),
    # missing required fields
    ("missing-vehicle-key", [("  quad_mass: 1.442\n", "")], "vehicle", "vehicle:",
     "missing required key 'quad_mass'"),
    ("missing-torque-actuated", [("  max_torque: 2.0\n", "")], "vehicle", "vehicle:",
     "missing required key 'max_torque'"),
    ("missing-profile-key", [("  cruise_speed: 0.5\n", "")], "profile", "profile:",
     "missing required key 'cruise_speed'"),
    ("missing-object-name", [("    - name: box\n      mass: 0.3\n", "    - mass: 0.3\n")], "world.objects[0]",
     "    - mass: 0.3", "missing required key 'name'"),
    ("missing-place", [("  - pick: can\n    place: tray\n", "  - pick: can\n")], "tasks[1]", "  - pick: can",
     "missing required key 'place'"),
    ("missing-section", [("safety:\n  max_pos_err: 1.0\n  battery_min: 0.2\n  safe_action: land\n", "")], "",
     "name: test-mission", "missing required key 'safety'"),
    ("missing-turbulence-key", [("    correlation_time: 0.3\n", "")], "simulator.turbulence", "turbulence:",
     "missing required key 'correlation_time'"),
    # non-positive (or negative) masses, speeds, rates, lengths, times
    ("zero-quad-mass", [("  quad_mass: 1.442", "  quad_mass: 0")], "vehicle.quad_mass", "quad_mass",
     "expected a positive number [kg], got 0"),
    ("negative-link", [("  link_length: 0.35", "  link_length: -0.35")], "vehicle.link_length", "link_length",
     "expected a positive number [m]"),
    ("negative-gripper", [("  gripper_mass: 0.055", "  gripper_mass: -0.1")], "vehicle.gripper_mass",
     "gripper_mass", "expected a number >= 0 [kg]"),
    ("zero-object-mass", [("      mass: 0.2", "      mass: 0  # here")], "world.objects[1].mass", "# here",
     "expected a positive number [kg]"),
    ("zero-cruise-speed", [("  cruise_speed: 0.5", "  cruise_speed: 0")], "profile.cruise_speed", "cruise_speed",
     "expected a positive number [m/s]"),
    ("negative-descent-speed", [("  descent_speed: 0.15", "  descent_speed: -0.15")], "profile.descent_speed",
     "descent_speed", "expected a positive number [m/s]"),
    ("zero-rate", [("  rate_hz: 200", "  rate_hz: 0")], "control.rate_hz", "rate_hz: 0",
     "expected a positive number [Hz]"),
    ("negative-lead", [("  rate_hz: 200", "  rate_hz: 200\n  lead_time_constant: -0.01")],
     "control.lead_time_constant", "lead_time_constant", "expected a number >= 0 [s]"),
    ("zero-max-rate", [("  max_rate: 3.0", "  max_rate: 0.0")], "vehicle.max_rate", "max_rate",
     "expected a positive number [rad/s]"),
    ("zero-capture", [("  capture_radius: 0.03", "  capture_radius: 0")], "vehicle.capture_radius",
     "capture_radius", "expected a positive number [m]"),
    ("zero-torque", [("  max_torque: 2.0", "  max_torque: 0")], "vehicle.max_torque", "max_torque",
     "expected a positive number [N m]"),
    ("zero-tolerance", [("      placement_tolerance: 0.05", "      placement_tolerance: 0")],
     "world.targets[0].placement_tolerance", "placement_tolerance", "expected a positive number [m]"),
    ("zero-gate", [("  gate_tolerance: 0.05", "  gate_tolerance: 0")], "profile.gate_tolerance", "gate_tolerance",
     "expected a positive number [m]"),
    ("negative-hover", [("  hover_time: 1.0", "  hover_time: -1")], "profile.hover_time", "hover_time",
     "expected a number >= 0 [s]"),
    ("negative-retries", [("  grasp_retries: 2", "  grasp_retries: -1")], "profile.grasp_retries",
     "grasp_retries", "expected an integer >= 0"),
    ("zero-physics-step", [("  physics_step: 0.001", "  physics_step: 0")], "simulator.physics_step",
     "physics_step", "expected a positive number [s]"),
    ("zero-turbulence-height", [("    height: 0.6", "    height: 0")], "simulator.turbulence.height",
     "    height: 0", "expected a positive number [m]"),
    ("negative-force-std", [("    force_std: 0.3", "    force_std: -0.3")], "simulator.turbulence.force_std",
     "force_std", "expected a number >= 0 [N]"),
    ("zero-abort-limit", [("  max_pos_err: 1.0", "  max_pos_err: 0")], "safety.max_pos_err", "max_pos_err",
     "expected a positive number [m]"),
    ("battery-fraction", [("  battery_min: 0.2", "  battery_min: 1.5")], "safety.battery_min", "battery_min",
     "expected a fraction in [0, 1]"),
    ("safe-action", [("  safe_action: land", "  safe_action: crash")], "safety.safe_action", "safe_action",
     "expected one of land, hold"),
    ("negative-seed", [("  seed: 1", "  seed: -1")], "simulator.seed", "seed:", "expected an integer >= 0"),
    # the world's geometry
    ("target-outside", [("      position: [-1.0, 1.0, 0.0]", "      position: [-4.0, 1.0, 0.0]")],
     "world.targets[0].position", "[-4.0, 1.0, 0.0]", "expected the target inside the geofence"),
    ("object-outside", [("      position: [1.0, 0.5, 0.0]", "      position: [1.0, 3.5, 0.0]")],
     "world.objects[0].position", "[1.0, 3.5, 0.0]", "inside the geofence"),
    ("object-underground", [("      position: [0.5, -1.0, 0.0]", "      position: [0.5, -1.0, -0.1]")],
     "world.objects[1].position", "[0.5, -1.0, -0.1]", "on or above the ground"),
    ("home-outside", [("  home: [0.0, 0.0, 0.45]", "  home: [0.0, 0.0, 3.5]")], "world.home", "home:",
     "expected a point inside the geofence"),
    ("tip-below-ground", [("  home: [0.0, 0.0, 0.45]", "  home: [0.0, 0.0, 0.3]")], "world.home", "home:",
     "link tip at home"),
    ("geofence-inverted", [("    max: [3.0, 3.0, 3.0]", "    max: [3.0, -3.0, 3.0]")], "world.geofence.max",
     "    max:", "expected greater than min"),
    ("release-outside", [("      position: [-1.0, -1.0, 0.2]", "      position: [-1.0, -1.0, 2.9]")],
     "world.targets[1].position", "[-1.0, -1.0, 2.9]", "expected the quadrotor [-1, -1, 3.25] at the release"),
    ("grasp-above-cruise", [("      position: [1.0, 0.5, 0.0]", "      position: [1.0, 0.5, 1.3]")],
     "profile.cruise_altitude", "cruise_altitude", "above the quadrotor's height at the grasp of 'box' (1.65 m)"),
    ("cruise-outside", [("  cruise_altitude: 1.5", "  cruise_altitude: 3.5")], "profile.cruise_altitude",
     "cruise_altitude", "expected at most the geofence's max z (3 m)"),
    ("cruise-below-home", [("  cruise_altitude: 1.5", "  cruise_altitude: 0.4")], "profile.cruise_altitude",
     "cruise_altitude", "expected above home"),
    ("link-dir-not-unit", [("    grasp: [0, 0, 1]", "    grasp: [0, 0, 2]")], "profile.link_dir.grasp",
     "    grasp:", "expected a unit vector"),
    ("link-dir-huge", [("    cruise: [0, 0, 1]", "    cruise: [1.3407807929942597e+154, 0, 1]")],
     "profile.link_dir.cruise", "    cruise:", "expected a unit vector"),  # squared, it overflowed
    ("link-dir-upside-down", [("    cruise: [0, 0, 1]", "    cruise: [0, 0, -1]")], "profile.link_dir.cruise",
     "    cruise:", "expected z > 0"),
    # names and tasks
    ("task-unknown-object", [("  - pick: box", "  - pick: ball")], "tasks[0].pick", "pick: ball",
     "expected the name of an object in world.objects (box, can), got 'ball'"),
    ("task-unknown-target", [("    place: bin", "    place: shelf")], "tasks[0].place", "place: shelf",
     "expected the name of a target in world.targets (bin, tray), got 'shelf'"),
    ("duplicate-object", [("    - name: can", "    - name: box  # again")], "world.objects[1].name", "# again",
     "expected a unique object name, 'box' is already world.objects[0]"),
    ("duplicate-target", [("    - name: tray", "    - name: bin  # again")], "world.targets[1].name", "# again",
     "expected a unique target name"),
    ("picked-twice", [("  - pick: can", "  - pick: box  # again")], "tasks[1].pick", "# again",
     "expected an object picked at most once, 'box' is already picked by tasks[0]"),
    ("empty-objects", [("    - name: box\n      mass: 0.3\n      position: [1.0, 0.5, 0.0]\n"
                        "    - name: can\n      mass: 0.2\n      position: [0.5, -1.0, 0.0]\n", ""),
                       ("  objects:\n", "  objects: []\n")], "world.objects", "objects:", "expected a non-empty list"),
    ("empty-tasks", [("tasks:\n  - pick: box\n    place: bin\n  - pick: can\n    place: tray\n", "tasks: []\n")],
     "tasks", "tasks:", "expected a non-empty list"),
    # thrust
    ("hover-thrust", [("  thrust_max: 30.0", "  thrust_max: 17.0")], "vehicle.thrust_max", "thrust_max",
     "hover thrust with the heaviest object 'box'"),
    ("hover-thrust-heavy-object", [("      mass: 0.2", "      mass: 2.0")], "vehicle.thrust_max", "thrust_max",
     "hover thrust with the heaviest object 'can' ((quad_mass + gripper_mass + 2 kg) g = 34.31 N), got 30"),
    ("empty-below-thrust-min", [("  thrust_min: 0.0", "  thrust_min: 16.0")], "vehicle.thrust_min", "thrust_min",
     "expected at most the empty vehicle's hover thrust"),
    ("thrust-max-below-min", [("  thrust_min: 0.0", "  thrust_min: 40.0")], "vehicle.thrust_max", "thrust_max",
     "expected more than thrust_min (40 N)"),
    # controller gains, refused by Gains (spec §5) and mapped to controller.<name>
    ("gain-as-over-ar", [("  pos_sat_amp: 1.5", "  pos_sat_amp: 2.0")], "controller.pos_sat_amp", "pos_sat_amp",
     "a_s < a_r/sqrt2 needed"),
    ("gain-k-squared", [("  di_lyap_weight: 2.5", "  di_lyap_weight: 1.0")], "controller.di_lyap_weight",
     "di_lyap_weight", "k^2 > pos_sat_amp needed"),
    ("gain-ar-squared", [("  vel_sat_amp: 2.5", "  vel_sat_amp: 7.0")], "controller.vel_sat_amp", "vel_sat_amp",
     "a_r^2 < 4(k a_r/sqrt2 - a_s) needed"),
    ("gain-default-k", [("  di_lyap_weight: 2.5\n", "")], "controller.di_lyap_weight", "controller:",
     "k^2 > pos_sat_amp needed"),
    ("gain-negative", [("  proj_margin: 0.1", "  proj_margin: 0.1\n  thrust_dir_gain: -1")],
     "controller.thrust_dir_gain", "thrust_dir_gain", "expected a positive number"),
    ("gain-projection", [("  proj_margin: 0.1", "  proj_margin: 0.1\n  projection: pid")], "controller.projection",
     "projection", "expected one of kkk, smooth"),
    ("dist-bound-zero", [("  dist_bound: 0.3", "  dist_bound: 0")], "controller.dist_bound", "dist_bound",
     "expected a positive number"),
    ("dist-bound-negative", [("  dist_bound: 0.3", "  dist_bound: -0.3")], "controller.dist_bound", "dist_bound",
     "expected a positive number"),
    ("disturbance-too-large", [("  thrust_disturbance: 0.1", "  thrust_disturbance: -0.5")],
     "simulator.thrust_disturbance", "thrust_disturbance", "expected |b| <= controller.dist_bound"),
    # rates and steps
    ("torque-rate-not-multiple", [("  torque_rate_hz: 1000", "  torque_rate_hz: 300")], "control.torque_rate_hz",
     "torque_rate_hz", "expected a whole multiple of the control rate 200 Hz, got 300"),
    ("torque-rate-slower", [("  torque_rate_hz: 1000", "  torque_rate_hz: 100")], "control.torque_rate_hz",
     "torque_rate_hz", "expected a whole multiple"),
    ("physics-step-control", [("  physics_step: 0.001", "  physics_step: 0.003")], "simulator.physics_step",
     "physics_step", "divides the control period"),
    ("physics-step-torque", [("  physics_step: 0.001", "  physics_step: 0.0025")], "simulator.physics_step",
     "physics_step", "divides the torque period"),
    ("physics-step-longer-than-torque-period", [("  torque_rate_hz: 1000", "  torque_rate_hz: 1.0e12")],
     "simulator.physics_step", "physics_step", "divides the torque period"),
    ("physics-step-too-long", [("  physics_step: 0.001", "  physics_step: 0.02")], "simulator.physics_step",
     "physics_step", "divides the control period"),
    # a locked joint has no link direction or torque to command
    ("locked-link-dir", [("  joint: actuated", "  joint: locked")], "profile.link_dir", "link_dir:",
     "expected no link_dir with joint locked"),
    ("locked-torque-rate", [("  joint: actuated", "  joint: locked"), (LINK_DIR_BLOCK, "")],
     "control.torque_rate_hz", "torque_rate_hz", "expected null with joint locked"),
]


@pytest.mark.parametrize(("subs", "key", "anchor", "expect"), [c[1:] for c in CASES], ids=[c[0] for c in CASES])
def test_rule_refused(subs: list[Sub], key: str, anchor: str, expect: str) -> None:
    text = BASE
    for old, new in subs:
        text = edit(text, old, new)
    line = line_of(text, anchor)
    err = refuse(text)
    assert_one_line(err)
    prefix = f"{FILE}:{line}: {key + ': ' if key else ''}"
    assert str(err).startswith(prefix), f"{str(err)!r} does not start with {prefix!r}"
    assert err.line == line and format_key_path(err.key_path) == key
    assert expect in str(err), str(err)
    if key:
        assert err.message.startswith(("expected", "unknown key", "missing required key", "k^2", "a_r^2", "a_s")), err


def test_case_ids_unique() -> None:
    ids = [c[0] for c in CASES]
    assert len(ids) == len(set(ids))


@pytest.mark.parametrize(
    ("text", "line", "expect"),
    [
        ("- a\n- b\n", 1, "expected a mapping at the top level"),
        ("", 1, "expected a mapping at the top level, got nothing"),
        ("name: x\nvehicle: [1, 2\n", 3, "invalid YAML"),
        ("name: x\n\tvehicle: 1\n", 2, "invalid YAML"),
        ("name: x\nname: y\n", 2, "duplicate key 'name'"),
        ("name: x\nvehicle: a\x03b\n", 2, "unacceptable character #x0003"),
    ],
)
def test_garbage_yaml(text: str, line: int, expect: str) -> None:
    err = refuse(text)
    assert_one_line(err)
    assert err.line == line, str(err)
    assert str(err).startswith(f"{FILE}:{line}: ") and expect in str(err)


def test_garbage_yaml_without_line() -> None:
    for text in ("a: 2001-13-45\n", "? [a, b]\n: 1\n", "a: &x [*x]\nb: *x\n", "seed: 1" + "0" * 400 + "\n"):
        err = refuse(text)
        assert_one_line(err)


def test_exponent_notation_is_a_number() -> None:
    """PyYAML alone reads 1e-3 as a string; mission files read it as YAML 1.2 does."""
    text = edit(BASE, "  physics_step: 0.001", "  physics_step: 1e-3")
    text = edit(text, "  descent_speed: 0.15", "  descent_speed: 1.5e-1")
    m = parse_mission(text, FILE)
    assert m.simulator.physics_step == 0.001 and m.profile.descent_speed == 0.15
    err = refuse(edit(BASE, "  physics_step: 0.001", '  physics_step: "1e-3"'))
    assert "got a string ('1e-3')" in str(err)


def test_key_with_a_newline_stays_on_one_line() -> None:
    err = refuse(edit(BASE, "  gravity: 9.81", '  gravity: 9.81\n  "gra\\nvity": 1'))
    assert_one_line(err)
    assert str(err).startswith(f"{FILE}:13: vehicle.'gra\\nvity': unknown key")


def test_unknown_key_reported_before_missing() -> None:
    """A misspelt section is reported as the typo, not as the section it should have been."""
    err = refuse(edit(BASE, "vehicle:\n", "vehicel:\n"))
    assert str(err) == f"{FILE}:2: vehicel: unknown key (did you mean 'vehicle'?)"


def test_readme_reference_is_a_valid_mission() -> None:
    """The annotated reference in the README is a valid mission that shows every key."""
    readme = (Path(__file__).resolve().parents[1] / "README.md").read_text(encoding="utf-8")
    section = readme.split("<!-- mission-format:start -->", 1)[1].split("<!-- mission-format:end -->", 1)[0]
    blocks = re.findall(r"```yaml\n(.*?)```", section, flags=re.S)
    assert blocks, "no yaml block in the README's mission-format section"
    m = parse_mission(blocks[0], "README.md")
    assert m.vehicle.joint in ("locked", "actuated")
    # every key of the format appears in the README reference
    for key in ("torque_rate_hz", "link_dir", "capture_radius", "placement_tolerance", "turbulence", "safe_action"):
        assert f"{key}:" in blocks[0]


# ---------------------------------------------------------------------------------------------
# Property: malformed documents are accepted or refused with a one-line FileError, nothing else

BASE_DATA: dict[str, Any] = yaml.safe_load(BASE)


def _paths(node: Any, prefix: tuple[Any, ...] = ()) -> list[tuple[Any, ...]]:
    out = [prefix]
    if isinstance(node, dict):
        for k, v in node.items():
            out += _paths(v, (*prefix, k))
    elif isinstance(node, list):
        for i, v in enumerate(node):
            out += _paths(v, (*prefix, i))
    return out


ALL_PATHS = _paths(BASE_DATA)[1:]

scalars = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(min_value=-(10**6), max_value=10**6),
    st.floats(allow_nan=True, allow_infinity=True),
    st.text(max_size=12),
    st.sampled_from(["", "locked", "actuated", "box", "bin", "kkk", "land", "-1", "1e400", "\n", "\t"]),
)
values = st.recursive(
    scalars,
    lambda inner: st.one_of(st.lists(inner, max_size=4), st.dictionaries(st.text(max_size=6), inner, max_size=3)),
    max_leaves=8,
)


@st.composite
def mutated_documents(draw: st.DrawFn) -> str:
    data = copy.deepcopy(BASE_DATA)
    for _ in range(draw(st.integers(min_value=1, max_value=3))):
        path = draw(st.sampled_from(ALL_PATHS))
        parent: Any = data
        try:
            for k in path[:-1]:
                parent = parent[k]
            parent[path[-1]]
        except (KeyError, IndexError, TypeError):
            continue  # an earlier mutation removed or replaced this part
        if not isinstance(parent, (dict, list)):
            continue  # an earlier mutation made the parent a string (indexable, but not a container)
        key = path[-1]
        op = draw(st.sampled_from(["delete", "replace", "unknown", "negate", "scale"]))
        if op == "delete":
            del parent[key]
        elif op == "replace":
            parent[key] = draw(values)
        elif op == "unknown" and isinstance(parent, dict):
            parent[draw(st.one_of(st.text(min_size=1, max_size=8), st.integers()))] = draw(values)
        elif op == "negate" and isinstance(parent[key], (int, float)) and not isinstance(parent[key], bool):
            parent[key] = -parent[key]
        elif op == "scale" and isinstance(parent[key], (int, float)) and not isinstance(parent[key], bool):
            parent[key] = parent[key] * draw(st.sampled_from([0, 1e-9, 0.5, 2, 10, 1e9]))
    return yaml.safe_dump(data, sort_keys=False, default_flow_style=draw(st.sampled_from([False, None, True])))


@st.composite
def text_mutations(draw: st.DrawFn) -> str:
    lines = BASE.splitlines(keepends=True)
    for _ in range(draw(st.integers(min_value=1, max_value=3))):
        i = draw(st.integers(min_value=0, max_value=len(lines) - 1))
        op = draw(st.sampled_from(["delete", "duplicate", "insert", "truncate", "indent", "dedent"]))
        if op == "delete":
            del lines[i]
        elif op == "duplicate":
            lines.insert(i, lines[i])
        elif op == "insert":
            j = draw(st.integers(min_value=0, max_value=len(lines[i])))
            lines[i] = lines[i][:j] + draw(st.text(max_size=6)) + lines[i][j:]
        elif op == "truncate":
            j = draw(st.integers(min_value=0, max_value=len(lines[i])))
            lines[i] = lines[i][:j] + "\n"
        elif op == "indent":
            lines[i] = "  " + lines[i]
        elif op == "dedent":
            lines[i] = lines[i][2:] if lines[i].startswith("  ") else lines[i]
        if not lines:
            break
    return "".join(lines)


def _check(text: str) -> None:
    try:
        m = parse_mission(text, FILE)
    except FileError as err:
        msg = str(err)
        assert "\n" not in msg and "\r" not in msg, repr(msg)
        assert msg.startswith(FILE + ":") or msg.startswith(FILE + " ") or msg.startswith(FILE), msg
        if err.line is not None:
            assert 1 <= err.line <= text.count("\n") + 2
            assert msg.startswith(f"{FILE}:{err.line}: ")
        assert err.message and "\n" not in err.message
    else:
        assert isinstance(m, Mission)
        # what was accepted satisfies the rules the runner relies on
        assert m.tasks and m.world.objects and m.world.targets
        assert m.vehicle.hover_thrust(m.heaviest_object.mass) < m.vehicle.thrust_max
        assert all(m.world.geofence.contains(o.position) for o in m.world.objects)


PROPERTY = settings(max_examples=400, deadline=None, suppress_health_check=[HealthCheck.too_slow])


@PROPERTY
@given(mutated_documents())
def test_property_mutated_documents(text: str) -> None:
    _check(text)


@PROPERTY
@given(text_mutations())
def test_property_text_mutations(text: str) -> None:
    _check(text)


@settings(max_examples=200, deadline=None)
@given(st.text(max_size=200))
def test_property_garbage(text: str) -> None:
    _check(text)


def test_max_hover_fraction_defaults_and_is_bounded() -> None:
    text = example_path("pick-and-place").read_text(encoding="utf-8")
    assert load_mission(example_path("pick-and-place")).safety.max_hover_fraction == 0.7
    without = "\n".join(line for line in text.splitlines() if "max_hover_fraction" not in line
                        and "must stay below this, default 0.7" not in line)
    assert parse_mission(without, "m.yaml").safety.max_hover_fraction == 0.7
    bad = text.replace("max_hover_fraction: 0.7 ", "max_hover_fraction: 1.5 ")
    with pytest.raises(FileError) as info:
        parse_mission(bad, "m.yaml")
    assert "safety.max_hover_fraction" in str(info.value) and "\n" not in str(info.value)


@pytest.mark.parametrize("value", ["0", "-0.1", "fast"])
def test_max_state_age_defaults_to_a_quarter_second_and_must_be_positive(value: str) -> None:
    text = example_path("pick-and-place").read_text(encoding="utf-8")
    assert "max_state_age" not in text and load_mission(example_path("pick-and-place")).safety.max_state_age == 0.25
    with_key = text.replace("  max_hover_fraction: 0.7 ", "  max_state_age: 0.5\n  max_hover_fraction: 0.7 ")
    assert parse_mission(with_key, "m.yaml").safety.max_state_age == 0.5
    with pytest.raises(FileError) as info:
        parse_mission(with_key.replace("max_state_age: 0.5", f"max_state_age: {value}"), "m.yaml")
    assert "safety.max_state_age" in str(info.value) and "m.yaml" in str(info.value) and "\n" not in str(info.value)
