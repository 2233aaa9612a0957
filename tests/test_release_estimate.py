"""A release hands the disturbance estimate back its value without the object
(controller/disturbance_force3.md §7): the controller's reset keeps the estimate's horizontal
part and its bound; over a mission with an object lighter or heavier than declared, the estimate's
change while the object was held measures the object's true mass, and handing back the estimate
without it keeps the vehicle on its reference after the release, where the carried-over estimate
drives it down towards the placed object."""

from __future__ import annotations

import math
from dataclasses import replace

import pytest
from aeromanip.controller import DecoupledController, Gains, VehicleParams
from aeromanip.mission.events import MassSwitched
from aeromanip.mission.executor import MissionExecutor, tip_fence_floor
from aeromanip.mission.mission_file import load_example
from aeromanip.mission.perturbations import nominal_truth, truth_simulator
from aeromanip.mission.runner import MissionResult, mission_controller, run_mission
from aeromanip.vehicles.simulator import rest_state
from hypothesis import given, settings
from hypothesis import strategies as st
from strategies import fl

BOUND, MARGIN = 2.0, 0.5  # [N]
RADIUS = BOUND + MARGIN


def controller(model: str) -> DecoupledController:
    return DecoupledController(VehicleParams(), Gains(disturbance_model=model, dist_bound=BOUND, proj_margin=MARGIN))


@settings(deadline=None, max_examples=200)
@given(st.tuples(fl(-2.0, 2.0), fl(-2.0, 2.0), fl(-2.0, 2.0)), fl(-3.0, 3.0))
def test_force3_reset_stands_for_the_force_within_the_bound(d: tuple[float, float, float],
                                                           vertical: float) -> None:
    out = controller("force3").dist_est_for_force((0.3, -0.2, 0.1), (d[0], d[1], vertical), (0.0, 0.0, 1.0))
    assert isinstance(out, tuple)
    size = math.sqrt(sum(c * c for c in out))
    assert size <= RADIUS * (1.0 + 1e-12)
    if d[0] ** 2 + d[1] ** 2 + vertical**2 <= RADIUS**2:
        assert out == (d[0], d[1], vertical)
    else:  # scaled back onto the sphere along the wanted vector
        wanted = (d[0], d[1], vertical)
        scale = RADIUS / math.sqrt(sum(c * c for c in wanted))
        assert out == pytest.approx(tuple(w * scale for w in wanted), abs=1e-12)


@settings(deadline=None, max_examples=200)
@given(fl(-2.0, 2.0), fl(-1.5, 1.5), fl(0.0, 1.2), fl(-math.pi, math.pi))
def test_thrust_reset_gives_the_force_the_vertical_component(b: float, vertical: float, tilt: float,
                                                             azimuth: float) -> None:
    r = (math.sin(tilt) * math.cos(azimuth), math.sin(tilt) * math.sin(azimuth), math.cos(tilt))
    ctrl = controller("thrust")
    out = ctrl.dist_est_for_force(b, (0.4, -0.7, vertical), r)
    assert isinstance(out, float)
    assert abs(out) <= RADIUS
    if abs(vertical / r[2]) <= RADIUS:
        assert ctrl.dist_est_force(out, r)[2] == pytest.approx(vertical, abs=1e-12)
    else:
        assert abs(out) == RADIUS


def test_thrust_reset_leaves_an_estimate_whose_thrust_does_not_point_up() -> None:
    assert controller("thrust").dist_est_for_force(0.7, (0.0, 0.0, 0.2), (1.0, 0.0, 0.0)) == 0.7


def fly(object_factor: float, reset: bool, monkeypatch: pytest.MonkeyPatch) -> MissionResult:
    """The shipped example without gusts, its box ``object_factor`` times as heavy as declared."""
    if not reset:
        monkeypatch.setattr(MissionExecutor, "take_dist_est_reset", lambda self: None)
    m = load_example("pick-and-place")
    m = replace(m, simulator=replace(m.simulator, turbulence=replace(m.simulator.turbulence, force_std=0.0)))
    truth = nominal_truth(m).with_object("box", lambda o: replace(o, mass=o.mass * object_factor))
    return run_mission(m, truth_simulator(m, truth, 1), seed=1)


def after_release_peak(result: MissionResult) -> float:
    phases = result.progress.phases
    start = next(k for k, p in enumerate(phases) if p.name == "release") + 1
    return max(p.peak_pos_err_m for p in phases[start:])


def release_switch(result: MissionResult) -> MassSwitched:
    switches = [e.payload for e in result.events
                if isinstance(e.payload, MassSwitched) and e.payload.cause == "release"]
    assert len(switches) == 1
    return switches[0]


@pytest.mark.slow
@pytest.mark.parametrize("factor", [0.7, 0.9])
def test_a_release_measures_the_object_and_keeps_the_vehicle_on_its_reference(
        factor: float, monkeypatch: pytest.MonkeyPatch) -> None:
    result = fly(factor, True, monkeypatch)
    assert result.summary["outcome"] == "success"
    switch = release_switch(result)
    true_mass = 0.3 * factor
    assert switch.object_mass_est_kg == pytest.approx(true_mass, rel=0.02)
    assert switch.vertical_dist_est is not None
    before, after = switch.vertical_dist_est
    # what the estimate learnt while holding is the weight the declaration got wrong
    assert before - after == pytest.approx((0.3 - true_mass) * 9.81, rel=0.03)
    # without the box, the estimate left is the vehicle's own disturbance (b = 0.1 N along the thrust)
    assert after == pytest.approx(0.1, abs=0.01)
    assert after_release_peak(result) < 0.005


@pytest.mark.slow
def test_carrying_the_held_estimate_over_a_release_drives_the_vehicle_down(monkeypatch: pytest.MonkeyPatch) -> None:
    """The regression the reset removes: 30 % lighter than declared, the estimate keeps +0.88 N
    the vehicle no longer needs, and the vehicle sinks below the gate's tolerance."""
    result = fly(0.7, False, monkeypatch)
    assert after_release_peak(result) > 0.10


def test_the_tips_floor_is_below_a_fence_floor_at_the_ground_and_keeps_one_above_it() -> None:
    assert tip_fence_floor(0.0, 0.0) == -0.05
    assert tip_fence_floor(-0.2, 0.0) == -0.2
    assert tip_fence_floor(0.3, 0.0) == 0.3
    assert tip_fence_floor(1.0, 1.0) == pytest.approx(0.95)


@pytest.mark.parametrize(("tip_z", "aborts"), [(-0.04, False), (-0.06, True)])
def test_the_executor_lets_the_tip_rest_on_the_ground_and_aborts_below_the_allowance(tip_z: float,
                                                                                    aborts: bool) -> None:
    mission = load_example("pick-and-place")
    ex = MissionExecutor(mission, mission_controller(mission), 0.0, lambda _e: None)
    length = mission.vehicle.link_length
    for k in range(5):
        ref = ex.reference.sample(k * 0.005)
        quad = (ref.quad_pos[0][0], ref.quad_pos[0][1], tip_z + length)
        ex.update(k * 0.005, rest_state(quad, (0.0, 0.0, 1.0), length), (0.0, 0.0, 0.0))
    assert ex.progress.aborted == aborts
    if aborts:
        assert ex.progress.reason is not None
        assert "link tip at" in ex.progress.reason and "[-3.00, -3.00, -0.05]" in ex.progress.reason
        assert "below the ground for the tip" in ex.progress.reason
