"""The built-in simulator's ideal plant bears a locked link's tip on the surface under it
(``tip_support_force``, the same contact as the bridge's rigid body): a gripper pressed on a box
or a held box pushed onto the ground is carried by it, not sunk through it, and friction holds
the tip where it touches. Plain and compiled held steps stay bit-identical with the contact. With
an actuated joint the force acts on the load, and the link's tension carries every external
force along the link (the constraint's second derivative holds)."""

from __future__ import annotations

import math
from dataclasses import replace
from typing import Any

import pytest
from aeromanip.controller.heading import attitude_from
from aeromanip.controller.types import Command, VehicleState
from aeromanip.controller.vec3 import ZERO, Vec3
from aeromanip.mission.fast_compile import fast_path, numba_available
from aeromanip.mission.mission_file import load_example
from aeromanip.mission.perturbations import nominal_truth, truth_simulator
from aeromanip.mission.runner import run_mission
from aeromanip.mission.sim_setup import mission_simulator
from aeromanip.vehicles.dynamics import load_preset
from aeromanip.vehicles.plant import plant_rhs
from aeromanip.vehicles.sim_world import surface_height
from aeromanip.vehicles.simulator import TIP_FRICTION, TIP_SUPPORT_STIFFNESS, SimulatedVehicle, tip_support_force
from hypothesis import assume, given, settings
from hypothesis import strategies as st

H = 0.001


def _over_the_box(tip_height: float, load_vel: Vec3 = ZERO, fast: bool = False,
                  dynamics: str = "ideal") -> SimulatedVehicle:
    """The shipped example's built-in simulator (locked link, no gusts; the ideal plant, or the
    ``dynamics`` preset's rigid body) in the air, the tip ``tip_height`` [m] above the box's top (its
    pad), level, both bodies at ``load_vel``."""
    mission = replace(load_example("pick-and-place"), dynamics=load_preset(dynamics))
    box = mission.world.objects[0].position
    length = mission.vehicle.link_length
    tip = (box[0], box[1], box[2] + tip_height)
    start = VehicleState((tip[0], tip[1], tip[2] + length), load_vel, tip, load_vel,
                         attitude_from((0.0, 0.0, 1.0), 0.0))
    sim = mission_simulator(mission, turbulence=False, initial=start, fast=fast)
    sim.resting = False
    return sim


def _weight(sim: SimulatedVehicle) -> float:
    vehicle = sim.plant.vehicle
    return vehicle.total_mass * vehicle.gravity


def _thrust(sim: SimulatedVehicle, fraction: float) -> Command:
    """The command whose true thrust (with the plant's disturbance b) is ``fraction`` of the weight."""
    return Command(fraction * _weight(sim) - sim.plant.thrust_disturbance, ZERO, ZERO)


def _depth(sim: SimulatedVehicle) -> float:
    tip = sim.true_state().load_pos
    return surface_height(sim.world, tip[0], tip[1]) - tip[2]


def test_the_support_pushes_up_never_pulls_and_its_friction_opposes_the_slip() -> None:
    assert tip_support_force(0.002, 0.0, 0.0, 0.0) == (0.0, 0.0, 0.002 * TIP_SUPPORT_STIFFNESS)
    assert tip_support_force(0.001, 0.0, 0.0, 1.0) == (0.0, 0.0, 0.0)  # leaving fast: no pull
    fx, fy, fz = tip_support_force(0.005, 0.3, -0.4, 0.0)
    assert fz > 0.0
    assert fx < 0.0 < fy and fx * -0.4 == pytest.approx(fy * 0.3)  # against the slip
    assert math.hypot(fx, fy) == pytest.approx(TIP_FRICTION * fz)  # sliding: Coulomb


@pytest.mark.parametrize(("fraction", "dynamics"), [(0.9, "ideal"), (0.5, "ideal"), (0.9, "iris")])
def test_a_tip_pressed_on_a_surface_settles_on_its_spring(fraction: float, dynamics: str) -> None:
    """Thrust short of the weight by (1 - fraction): the surface carries the rest, the tip comes
    to rest the spring's static deflection into it, where without the contact it fell through; on
    the rigid body (motors, on-board rate loop holding zero rates) as on the ideal plant."""
    sim = _over_the_box(0.02, dynamics=dynamics)
    weight = _weight(sim)
    sim.apply(_thrust(sim, fraction))
    sim.advance(3.0)
    assert _depth(sim) == pytest.approx((1.0 - fraction) * weight / TIP_SUPPORT_STIFFNESS, rel=1e-3)
    assert math.hypot(*sim.true_state().load_vel) < 1e-4


def test_a_tip_above_every_surface_feels_no_support() -> None:
    sim = _over_the_box(0.5)
    sim.apply(_thrust(sim, 1.0))
    sim.advance(1.0)  # a hover is a hover: exactly the weight, no contact
    assert sim.true_state().load_pos[2] == pytest.approx(0.6, abs=1e-9)


def test_friction_only_ever_slows_a_tip_sliding_on_a_surface() -> None:
    """Level, thrust vertical: the only horizontal force is the friction, so the tip's horizontal
    speed never grows and the tip stops within the slide Coulomb friction allows."""
    sim = _over_the_box(0.0, (0.2, 0.0, 0.0))
    sim.apply(_thrust(sim, 0.5))
    speeds = []
    for _ in range(1000):
        sim.advance(H)
        speeds.append(math.hypot(*sim.true_state().load_vel[:2]))
    assert all(b <= a + 1e-15 for a, b in zip(speeds, speeds[1:], strict=False))
    assert speeds[-1] < 1e-6
    slide = sim.true_state().load_pos[0] - sim.world.objects[0].position[0]
    assert 0.0 < slide < 0.2**2 / (2.0 * TIP_FRICTION * 9.81 * 0.5) * 1.5


@pytest.mark.skipif(not numba_available(), reason="numba is not installed")
def test_the_compiled_held_steps_bear_the_tip_bit_for_bit_as_the_plain_ones() -> None:
    plain, compiled = _over_the_box(0.01, (0.05, -0.02, -0.1)), _over_the_box(0.01, (0.05, -0.02, -0.1), fast=True)
    assert fast_path()  # compiled (cached on disk after the first run)
    for sim in (plain, compiled):
        sim.apply(Command(0.8 * _weight(sim), (0.1, -0.05, 0.0), ZERO))
        sim.advance(0.5)
    assert _depth(plain) > 0.0  # in contact at the end
    assert plain.true_state() == compiled.true_state()


def _fly_a_heavier_box(dynamics: str) -> tuple[dict[str, Any], float]:
    """The shipped example (seed 1) with the box 30 % heavier than declared, on the ``dynamics``
    preset: its summary and the deepest the tip went into a surface [m]."""
    mission = replace(load_example("pick-and-place"), dynamics=load_preset(dynamics))
    truth = nominal_truth(mission).with_object("box", lambda o: replace(o, mass=o.mass * 1.3))
    sim = truth_simulator(mission, truth, 1)
    deepest = [0.0]
    advance = sim.advance

    def watched(duration: float) -> None:
        advance(duration)
        deepest[0] = max(deepest[0], _depth(sim))

    sim.advance = watched  # type: ignore[method-assign]
    return run_mission(mission, sim, seed=1).summary, deepest[0]


# The grasp's mass switch is short by 30 % of the 0.3 kg box's weight [N].
BOX_WEIGHT_SHORT = 0.3 * 0.3 * 9.81


@pytest.mark.slow
def test_a_box_heavier_than_declared_is_carried_by_the_ground_at_the_grasp_and_placed() -> None:
    """30 % heavier than declared: the grasp's mass switch is short by 0.9 N, the vehicle sags
    until the estimate has learnt it; the held box rests on the ground meanwhile (its bottom a few
    mm into it), where it had sunk 15 cm through it into the fence's floor."""
    summary, deepest = _fly_a_heavier_box("ideal")
    assert summary["outcome"] == "success"
    assert 0.0 < deepest < 2.0 * BOX_WEIGHT_SHORT / TIP_SUPPORT_STIFFNESS + 0.005


@pytest.mark.slow
def test_on_the_rigid_body_a_box_heavier_than_declared_rests_on_the_ground_and_is_placed() -> None:
    """``--dynamics iris`` (motors, rate loop, the tip borne on its path too), the box 30 % heavier
    than declared: after the grasp the ground carries what the mass switch missed while the
    friction there turns the airframe; the examples' thrust-direction gain (k_theta 5/s) holds it
    and the box is placed (at the paper's 1/s the vehicle rolled over about the tip, 6 of 6 seeds)."""
    summary, deepest = _fly_a_heavier_box("iris")
    assert summary["outcome"] == "success", summary["reason"]
    assert summary["objects"][0]["placement_error_m"] < 0.03
    assert 0.0 < deepest < 2.0 * BOX_WEIGHT_SHORT / TIP_SUPPORT_STIFFNESS + 0.005


VEC = st.tuples(*(st.floats(-3.0, 3.0),) * 3)


@settings(deadline=None, max_examples=200)
@given(VEC, VEC, VEC, VEC, st.floats(0.0, 30.0))
def test_the_tension_keeps_the_link_length_under_forces_on_either_body(
        link: tuple[float, float, float], rel_vel: tuple[float, float, float], quad_force: Vec3, load_force: Vec3,
        thrust: float) -> None:
    """On the constraint set (||P - p|| = L, (V - v) perpendicular to the link), the accelerations
    of plant_rhs satisfy n^T (V' - v') = -||V - v||^2 / L whatever the forces on the quadrotor and
    on the load: the tension takes up their parts along the link."""
    size = math.sqrt(sum(c * c for c in link))
    assume(size > 0.1)
    length = 0.35
    n = tuple(c / size for c in link)
    dot = sum(a * b for a, b in zip(rel_vel, n, strict=True))
    u = tuple(a - dot * b for a, b in zip(rel_vel, n, strict=True))  # perpendicular to the link
    load = (0.2, -0.1, 0.3)
    quad = tuple(p + length * c for p, c in zip(load, n, strict=True))
    vel = (0.1, 0.0, -0.2)
    s = (*load, *vel, *quad, *(a + b for a, b in zip(vel, u, strict=True)),
         1.0, 0.0, 0.0, 0.0, 0.9950041652780258, -0.09983341664682815, 0.0, 0.09983341664682815, 0.9950041652780258)
    d = plant_rhs(s, thrust, (0.1, 0.2, -0.3), (0.0, 0.0, 0.0), 1.5, 0.3, 9.81, quad_force, load_force)
    rel_acc = (d[9] - d[3], d[10] - d[4], d[11] - d[5])
    lhs = sum(a * b for a, b in zip(n, rel_acc, strict=True))
    assert lhs == pytest.approx(-sum(c * c for c in u) / length, abs=1e-9)


def test_an_actuated_link_pressed_on_a_surface_rests_on_its_tip() -> None:
    """Actuated joint, no torque, thrust short of the weight: the surface bears the load at the tip
    (the spring's static deflection), the quadrotor above it on the link."""
    mission = load_example("two-objects")
    box = mission.world.objects[0].position
    length = mission.vehicle.link_length
    tip = (box[0], box[1], box[2] + 0.02)
    start = VehicleState((tip[0], tip[1], tip[2] + length), ZERO, tip, ZERO, attitude_from((0.0, 0.0, 1.0), 0.0))
    sim = mission_simulator(mission, turbulence=False, initial=start)
    sim.resting = False
    sim.apply(_thrust(sim, 0.9))
    sim.advance(3.0)
    assert _depth(sim) == pytest.approx(0.1 * _weight(sim) / TIP_SUPPORT_STIFFNESS, rel=1e-3)
    state = sim.true_state()
    assert math.dist(state.quad_pos, state.load_pos) == pytest.approx(length, abs=1e-9)
    assert math.hypot(*state.quad_vel) < 1e-4
