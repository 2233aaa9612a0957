"""The compiled fast path (mission/fast_compile.py) against the plain-Python path it is compiled
from: the held plant steps on random inputs, the law on random states, Fig. 2 sampled at 200 Hz
and both shipped missions flown to the end, and a sweep of the CI's perturbations. The stated
tolerance is none: the two paths compute the same IEEE operations in the same order, so every
summary is equal and every state equal to the last bit (the issue asks for 1e-9 m; a test
checks that bound too, so that a failure says by how much they differ)."""

from __future__ import annotations

import math
from dataclasses import replace
from typing import Any

import numpy as np
import pytest
from aeromanip.controller import rk4, vec3
from aeromanip.controller.decoupled import PLAIN_LAW, DecoupledController, LawOutput
from aeromanip.controller.params import Gains
from aeromanip.controller.types import Command, RefSample, VehicleState
from aeromanip.controller.vec3 import normalized
from aeromanip.mission.app.bench import sampled_fig2
from aeromanip.mission.fast_compile import compile_functions, fast_path
from aeromanip.mission.mission_file import example_path, load_example
from aeromanip.mission.phase_reference import phase_sample
from aeromanip.mission.runner import run_mission
from aeromanip.mission.scenario_runner import run_scenario
from aeromanip.mission.sim_setup import mission_simulator
from aeromanip.mission.sweep_exec import run_sweep
from aeromanip.mission.sweep_file import load_mission_and_sweep
from aeromanip.vehicles import plant
from aeromanip.vehicles.plant import state_to_tuple
from aeromanip.vehicles.simulator import (
    PlantParams,
    SimulatedVehicle,
    SimulationDivergedError,
    held_steps,
    rest_state,
)
from hypothesis import given, settings
from hypothesis import strategies as st

STATE_TOLERANCE_M = 1e-9

finite = st.floats(-1.0, 1.0, allow_nan=False)
vec = st.tuples(finite, finite, finite)


def _max_position_gap(a: VehicleState, b: VehicleState) -> float:
    return max(math.dist(a.quad_pos, b.quad_pos), math.dist(a.load_pos, b.load_pos))


def _without_wall_time(summary: dict[str, Any]) -> dict[str, Any]:
    return {k: v for k, v in summary.items() if k != "wall_time_s"}


def _held(kernel: Any, arrays: bool, args: dict[str, Any]) -> Any:
    a = dict(args)
    if arrays:
        a["noise"] = np.array(a["noise"], dtype=np.float64)
        a["pads"] = np.array(a["pads"], dtype=np.float64).reshape(-1, 3)
    try:
        return kernel(**a)
    except ZeroDivisionError as exc:
        return type(exc)


@settings(max_examples=150, deadline=None)
@given(
    quad_pos=st.tuples(finite, finite, st.floats(0.0, 1.0)),
    tilt=vec,
    thrust=st.floats(0.0, 40.0),
    rate=st.tuples(st.floats(-3.0, 3.0), st.floats(-3.0, 3.0), st.floats(-3.0, 3.0)),
    torque=st.tuples(st.floats(-0.3, 0.3), st.floats(-0.3, 0.3), st.floats(-0.3, 0.3)),
    locked=st.booleans(),
    gusty=st.booleans(),
    resting=st.booleans(),
    n=st.integers(1, 80),
    noise_seed=st.integers(0, 2**32 - 1),
    noise_len=st.integers(0, 300),
    steps=st.integers(0, 200),
)
def test_held_steps_compiled_equal_plain(quad_pos: Any, tilt: Any, thrust: float, rate: Any, torque: Any,
                                         locked: bool, gusty: bool, resting: bool, n: int, noise_seed: int,
                                         noise_len: int, steps: int) -> None:
    """On random states, commands, gusts (including a block of normals that runs out), pads,
    locked or actuated, at rest or flying: the compiled held_steps returns exactly what the
    plain one returns (state, steps, rest, gusts, drifts, status)."""
    link_dir = normalized((tilt[0] * 0.5, tilt[1] * 0.5, 1.0))
    s = state_to_tuple(rest_state(quad_pos, link_dir, 0.5))
    s = plant.projected_onto_constraints(s, 1.4, 0.3, 0.5)
    noise = np.random.default_rng(noise_seed).standard_normal(noise_len).tolist()
    args = dict(s=s, n=n, h=0.001, steps=steps, resting=resting, total_thrust=thrust, quad_rate=rate,
                link_torque=(0.0, 0.0, 0.0) if locked else torque, quad_mass=1.4, load_mass=0.3, link_length=0.5,
                gravity=9.81, locked=locked, gusty=gusty, gust=(0.1, -0.2, 0.3), noise=noise, noise_index=0,
                gust_decay=0.99, gust_drive=math.sqrt(1.0 - 0.99 * 0.99), gust_std=0.5, gust_height=0.6,
                pads=((0.0, 0.0, 0.2), (0.5, -0.5, 0.4)), pad_radius=0.3, ground_z=0.0, max_drift=0.0,
                max_velocity_drift=0.0)
    assert _held(fast_path().held_steps, True, args) == _held(held_steps, False, args)


@settings(max_examples=150, deadline=None)
@given(
    quad_pos=vec, quad_vel=vec, tilt=vec, link_tilt=vec, load_rel_vel=vec, ref=st.tuples(vec, vec, vec, vec),
    heading=st.floats(-math.pi, math.pi), b_hat=st.floats(-1.0, 1.0), d_hat=vec, force3=st.booleans(),
    smooth=st.booleans(), load_mass=st.sampled_from([0.0, 0.3]),
)
def test_law_compiled_equal_plain(quad_pos: Any, quad_vel: Any, tilt: Any, link_tilt: Any, load_rel_vel: Any,
                                  ref: Any, heading: float, b_hat: float, d_hat: Any, force3: bool, smooth: bool,
                                  load_mass: float) -> None:
    """The compiled law (both disturbance models, both projections, with and without a load)
    gives exactly the plain law's output on random states and references; so does the joint
    torque of the compensation stage."""
    gains = Gains(disturbance_model="force3" if force3 else "thrust", projection="smooth" if smooth else "kkk",
                  dist_bound=2.0)
    plain = DecoupledController(gains=gains)
    plain = plain.with_load_mass(load_mass)
    fast = replace(plain, kernels=fast_path().law)
    r = normalized((tilt[0] * 0.3, tilt[1] * 0.3, 1.0))
    n = normalized((link_tilt[0] * 0.5, link_tilt[1] * 0.5, 1.0))
    L = plain.vehicle.link_length
    load_pos = (quad_pos[0] - L * n[0], quad_pos[1] - L * n[1], quad_pos[2] - L * n[2])
    e1 = normalized((1.0, 0.0, -r[0] / r[2]))
    e2 = (r[1] * e1[2] - r[2] * e1[1], r[2] * e1[0] - r[0] * e1[2], r[0] * e1[1] - r[1] * e1[0])
    attitude = ((e1[0], e2[0], r[0]), (e1[1], e2[1], r[1]), (e1[2], e2[2], r[2]))
    load_vel = tuple(v + w for v, w in zip(quad_vel, load_rel_vel, strict=True))
    state = VehicleState(quad_pos, quad_vel, load_pos, load_vel, attitude)  # type: ignore[arg-type]
    link_ref = (normalized((ref[0][0] * 0.3, ref[0][1] * 0.3, 1.0)), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    sample = RefSample(ref, link_ref, heading)
    est: Any = d_hat if force3 else b_hat
    a, b = fast.evaluate(state, sample, est), plain.evaluate(state, sample, est)
    assert a == b
    thrust_acc = a.internals.thrust_acc
    assert fast.link_torque_at(state, sample, est, thrust_acc) == plain.link_torque_at(state, sample, est, thrust_acc)


def test_phase_sample_compiled_equal_plain() -> None:
    """The compiled phase reference equals the plain one along a blended, warped phase."""
    compiled = fast_path().phase_sample
    for k in range(200):
        sigma = -0.5 + 0.05 * k
        warp = (sigma, 0.9 - 0.004 * k, 0.02 * math.sin(k), -0.01 * math.cos(k))
        args = ((0.0, 0.0, 1.0), (1.0, -2.0, 0.5), 6.0, True, (0.0, 0.0, 1.0), normalized((0.3, 0.2, 1.0)), 4.0, warp)
        assert compiled(*args) == phase_sample(*args)


def test_fig2_sampled_same_summary_and_state() -> None:
    """Fig. 2 (90 s at 200 Hz, 1 ms physics): the same summary and the same trace on both
    paths; the final states within 1e-9 m (in fact equal)."""
    sc = sampled_fig2()
    fast, plain = run_scenario(sc, fast=True), run_scenario(sc)
    assert fast.summary == plain.summary
    assert fast.trace.quad_pos[-1] == plain.trace.quad_pos[-1]
    gap = max(math.dist(a, b) for a, b in zip(fast.trace.quad_pos, plain.trace.quad_pos, strict=True))
    assert gap <= STATE_TOLERANCE_M
    assert fast.trace.quad_pos == plain.trace.quad_pos


@pytest.mark.parametrize("example", ["pick-and-place", "two-objects"])
def test_shipped_mission_same_summary_and_state(example: str) -> None:
    """Each shipped mission flown to the end on both paths: the same summary (wall time aside)
    and the same events; the final true states within 1e-9 m (in fact equal)."""
    mission = load_example(example)
    results, states = [], []
    for fast in (True, False):
        sim = mission_simulator(mission, fast=fast)
        results.append(run_mission(mission, sim, fast=fast))
        states.append(sim.true_state())
    fast_run, plain_run = results
    assert fast_run.summary["outcome"] == "success"
    assert _without_wall_time(fast_run.summary) == _without_wall_time(plain_run.summary)
    assert fast_run.events == plain_run.events
    assert _max_position_gap(states[0], states[1]) <= STATE_TOLERANCE_M
    assert states[0] == states[1]


@pytest.mark.long  # 16 s; the shipped missions' equality on both paths stays in the default run
def test_sweep_outcomes_do_not_depend_on_the_path() -> None:
    """A sweep of the CI's perturbations (load mass +-10 %, gusts x1.5): every run's summary is
    the same on the compiled and the plain path."""
    mission, spec = load_mission_and_sweep(example_path("pick-and-place"), "ci-mild")
    fast = run_sweep(mission, spec, runs=3, workers=1)
    plain = run_sweep(mission, spec, runs=3, workers=1, fast=False)
    assert [o.outcome for o in fast.outcomes] == [o.outcome for o in plain.outcomes]
    for a, b in zip(fast.outcomes, plain.outcomes, strict=True):
        assert a.summary is not None and b.summary is not None
        assert _without_wall_time(a.summary) == _without_wall_time(b.summary)


def test_divergence_named_alike() -> None:
    """A violent command that breaks the integration down: both paths stop at the same step with
    the same error (the compiled path reports its status; a division by zero is stepped again in
    Python to name the step)."""
    errors = []
    vehicle = DecoupledController().vehicle
    for kernel in (fast_path().held_steps, None):
        sim = SimulatedVehicle(PlantParams(vehicle), rest_state((0.0, 0.0, 2.0), (0.0, 0.0, 1.0), vehicle.link_length),
                               step_kernel=kernel)
        sim.apply(Command(1e6, (300.0, -200.0, 100.0), (50.0, 0.0, 0.0)))
        with pytest.raises(SimulationDivergedError) as info:
            sim.advance(1.0)
        errors.append((str(info.value), sim.time))
    assert errors[0] == errors[1]


def test_compiling_leaves_the_plain_functions_plain() -> None:
    """compile_functions returns compiled copies; the modules keep their Python functions (the
    plain path stays the reference), and a copy sees the other copies by name."""
    compiled = compile_functions([vec3.scale, vec3.dot, vec3.norm, vec3.normalized, vec3.perp, vec3.column, vec3.cross,
                                  vec3.orthonormalized, rk4.stage15, rk4.rk4_sum15, plant.locked_rhs,
                                  plant.full_to_locked, plant.locked_to_full, plant.locked_step])
    assert type(plant.locked_step).__name__ == "function"
    s = state_to_tuple(rest_state((0.0, 0.0, 1.0), (0.0, 0.0, 1.0), 0.5))
    args = (s, 0.001, 20.0, (0.1, 0.0, 0.0), 1.4, 0.3, 0.5, 9.81, None)
    assert compiled["locked_step"](*args) == plant.locked_step(*args)


def test_plain_law_is_the_default() -> None:
    """The controller evaluates the plain functions unless given the compiled ones."""
    assert DecoupledController().kernels is PLAIN_LAW
    assert isinstance(PLAIN_LAW.thrust(DecoupledController().law_params, (0.0, 0.0, 1.0), (0.0, 0.0, 0.0),
                                       (0.0, 0.0, 0.5), (0.0, 0.0, 0.0),
                                       ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0)),
                                       ((0.0, 0.0, 1.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)),
                                       ((0.0, 0.0, 1.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)),
                                       0.0, 0.0), LawOutput)
