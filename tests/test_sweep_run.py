"""One run of a sweep and many: the true world a run's values make (the mission itself unchanged),
run k alone is run k of the sweep, and the per-run outcomes do not depend on the number of local
workers or on a Dask cluster (a LocalCluster, through the futures API)."""

from __future__ import annotations

import math
import pickle
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest
from aeromanip.controller.heading import heading_of
from aeromanip.controller.vec3 import add
from aeromanip.mission.events import MassSwitched, MissionEvent
from aeromanip.mission.mission_model import Mission
from aeromanip.mission.runner import run_mission
from aeromanip.mission.sweep_exec import run_sweep
from aeromanip.mission.sweep_file import load_mission_and_sweep
from aeromanip.mission.sweep_run import RunOutcome, RunTask, case_simulator, run_one, sweep_case
from aeromanip.mission.sweep_spec import Fixed, SweepSpec, Varied
from aeromanip.mission.sweep_stats import SweepResult
from distributed import LocalCluster
from sweep_missions import SPLIT_SWEEP, short_mission_text, write_file


@pytest.fixture(scope="module")
def short(tmp_path_factory: pytest.TempPathFactory) -> tuple[Mission, SweepSpec, Path]:
    d = tmp_path_factory.mktemp("sweep")
    path = write_file(d / "short.yaml", short_mission_text())
    sweep = write_file(d / "split.yaml", SPLIT_SWEEP)
    mission, spec = load_mission_and_sweep(path, sweep)
    return mission, spec, path


FIXED = SweepSpec(seed=1, runs=1, varied=(
    Varied("load_mass_factor", "box", Fixed(1.5)),
    Varied("load_mass_offset", "box", Fixed(0.02)),
    Varied("object_offset_x", "box", Fixed(0.01)),
    Varied("object_offset_y", "box", Fixed(-0.02)),
    Varied("object_offset_z", "box", Fixed(0.005)),
    Varied("thrust_disturbance", None, Fixed(-0.15)),
    Varied("gust_force_std_factor", None, Fixed(2.0)),
    Varied("gust_correlation_time", None, Fixed(0.7)),
    Varied("start_offset_x", None, Fixed(0.05)),
    Varied("start_offset_y", None, Fixed(-0.04)),
    Varied("start_heading_offset", None, Fixed(0.3)),
))


def test_a_runs_values_make_its_true_world_and_leave_the_mission_as_declared(
    short: tuple[Mission, SweepSpec, Path],
) -> None:
    mission = short[0]
    before = pickle.dumps(mission)
    case = sweep_case(mission, FIXED, 0)
    box = mission.object("box")
    (true_box,) = case.truth.objects
    assert true_box.mass == pytest.approx(box.mass * 1.5 + 0.02, abs=1e-15)  # the factor, then the offset
    assert true_box.position == pytest.approx(add(box.position, (0.01, -0.02, 0.005)), abs=1e-15)
    turb = case.truth.turbulence
    assert turb.force_std == 2.0 * mission.simulator.turbulence.force_std and turb.correlation_time == 0.7
    assert turb.height == mission.simulator.turbulence.height

    vehicle = case_simulator(mission, case)
    assert vehicle.world.objects == case.truth.objects
    assert true_box.position in vehicle.world.pads  # the box's pad moved with it
    assert vehicle.plant.thrust_disturbance == -0.15
    start = vehicle.state()
    assert start.quad_pos == pytest.approx(add(mission.world.home, (0.05, -0.04, 0.0)), abs=1e-12)
    assert heading_of(start.attitude) == pytest.approx(mission.world.home_heading + 0.3, abs=1e-12)
    assert vehicle.resting  # on its stand, off its centre
    assert pickle.dumps(mission) == before


def test_a_runs_values_change_the_vehicle_dynamics_of_its_simulator(tmp_path: Path) -> None:
    path = write_file(tmp_path / "iris.yaml", short_mission_text() + "dynamics: iris\n")
    mission, _ = load_mission_and_sweep(path, None)
    declared = mission.dynamics
    assert declared.rigid and declared.motors is not None and declared.rate_controller is not None
    step = mission.simulator.physics_step
    spec = SweepSpec(seed=1, runs=1, varied=(
        Varied("motor_time_constant_factor", None, Fixed(2.0)),
        Varied("rate_gain_factor", None, Fixed(0.8)),
        Varied("sensing_delay", None, Fixed(1.6 * step)),  # rounded to whole physics steps: 2
        Varied("position_noise", None, Fixed(0.01)),
        Varied("velocity_noise", None, Fixed(0.02)),
        Varied("attitude_noise", None, Fixed(0.003)),
        Varied("velocity_bias_y", None, Fixed(0.05)),
        Varied("velocity_bias_z", None, Fixed(-0.01)),
    ))
    case = sweep_case(mission, spec, 0)
    true = case.truth.dynamics
    assert true.motors is not None and true.rate_controller is not None
    assert true.motors.time_constant_up == 2.0 * declared.motors.time_constant_up
    assert true.motors.time_constant_down == 2.0 * declared.motors.time_constant_down
    for axis in ("roll", "pitch", "yaw"):
        pid, before = getattr(true.rate_controller, axis), getattr(declared.rate_controller, axis)
        assert (pid.p, pid.i, pid.d) == (0.8 * before.p, 0.8 * before.i, 0.8 * before.d)
        assert (pid.imax, pid.filt_d_hz) == (before.imax, before.filt_d_hz)
    s = true.sensing
    assert s.delay == pytest.approx(2 * step, abs=1e-15)
    assert (s.position_noise, s.velocity_noise, s.attitude_noise) == (0.01, 0.02, 0.003)
    assert s.velocity_bias == (declared.sensing.velocity_bias[0], 0.05, -0.01)
    assert case_simulator(mission, case).dynamics == true
    assert mission.dynamics == declared


def test_a_run_flies_the_declared_masses_in_the_true_world(short: tuple[Mission, SweepSpec, Path]) -> None:
    mission = short[0]
    spec = SweepSpec(seed=1, runs=1, varied=(Varied("load_mass_factor", "box", Fixed(1.3)),))
    vehicle = case_simulator(mission, sweep_case(mission, spec, 0))
    seen: list[tuple[MassSwitched, float]] = []

    def watch(e: MissionEvent) -> None:
        if isinstance(e.payload, MassSwitched) and e.payload.cause == "grasp":
            seen.append((e.payload, vehicle.plant.vehicle.load_mass))

    run_mission(mission, vehicle, seed=1, events=watch)
    ((switch, true_tip),) = seen
    gripper, declared = mission.vehicle.gripper_mass, mission.object("box").mass
    assert switch.new == pytest.approx(gripper + declared, abs=1e-15)  # the controller: the declared mass
    assert true_tip == pytest.approx(gripper + 1.3 * declared, abs=1e-15)  # the plant: the true one


def test_a_run_under_way_at_the_deadline_is_cut_and_not_counted(short: tuple[Mission, SweepSpec, Path]) -> None:
    mission, spec, _ = short
    cut = run_one(RunTask(mission, spec, 0, deadline=time.time() - 1.0))
    assert (cut.outcome, cut.summary, cut.completed) == ("cut", None, False)


def comparable(o: RunOutcome) -> tuple[Any, ...]:
    """Everything of an outcome but the wall times."""
    summary = None if o.summary is None else {k: v for k, v in o.summary.items() if k != "wall_time_s"}
    return o.index, o.sim_seed, o.values, o.outcome, o.reason, summary


@dataclass
class Sweeps:
    alone: list[RunOutcome]
    one_worker: SweepResult
    two_workers: SweepResult
    cluster: SweepResult
    address: str


@pytest.fixture(scope="module")
def sweeps(short: tuple[Mission, SweepSpec, Path]) -> Sweeps:
    mission, spec, _ = short
    alone = [run_one(RunTask(mission, spec, k)) for k in reversed(range(spec.runs))][::-1]
    one = run_sweep(mission, spec, workers=1)
    two = run_sweep(mission, spec, workers=2)
    with LocalCluster(n_workers=1, threads_per_worker=2, processes=False, dashboard_address=None) as cluster:
        address = cluster.scheduler_address
        on_cluster = run_sweep(mission, spec, cluster=address)
    return Sweeps(alone, one, two, on_cluster, address)


@pytest.mark.slow
def test_the_split_sweep_has_the_successes_and_failures_its_draws_say(sweeps: Sweeps) -> None:
    outcomes = sweeps.one_worker.outcomes
    offsets = [dict(o.values)["object_offset_y[box]"] for o in outcomes]
    assert [abs(y) < 0.02 for y in offsets] == [True, False, False, True]
    assert [o.outcome for o in outcomes] == ["success", "aborted", "aborted", "success"]
    assert all(o.reason == "grasp of 'box' failed after 1 attempts" for o in outcomes if not o.succeeded)
    assert sweeps.one_worker.successes == 2 and not sweeps.one_worker.stopped_early


@pytest.mark.slow
def test_run_k_alone_is_run_k_of_the_sweep(sweeps: Sweeps) -> None:
    assert [comparable(o) for o in sweeps.alone] == [comparable(o) for o in sweeps.one_worker.outcomes]


@pytest.mark.slow
def test_the_outcomes_do_not_depend_on_the_workers_or_the_cluster(sweeps: Sweeps) -> None:
    one = [comparable(o) for o in sweeps.one_worker.outcomes]
    assert [comparable(o) for o in sweeps.two_workers.outcomes] == one
    assert [comparable(o) for o in sweeps.cluster.outcomes] == one
    assert (sweeps.one_worker.workers, sweeps.two_workers.workers) == (1, 2)
    assert (sweeps.cluster.workers, sweeps.cluster.cluster) == (2, sweeps.address)
    # and so do the figures
    for r in (sweeps.two_workers, sweeps.cluster):
        assert (r.success_ci95, r.failures_by_reason) == (sweeps.one_worker.success_ci95,
                                                         sweeps.one_worker.failures_by_reason)
        assert r.placement_errors_m == sweeps.one_worker.placement_errors_m
    assert all(math.isfinite(o.wall_time_s) and o.wall_time_s > 0 for o in sweeps.cluster.outcomes)


def test_a_run_with_rigid_dynamics_and_noisy_sensing_flies_the_same_twice(tmp_path: Path) -> None:
    path = write_file(tmp_path / "iris.yaml", short_mission_text() + "dynamics: iris\n")
    sweep = write_file(tmp_path / "dyn.yaml", """\
sweep:
  vary:
    motor_time_constant_factor: {dist: uniform, low: 0.8, high: 1.5}
    position_noise: 0.005
    velocity_bias_x: {dist: uniform, low: -0.05, high: 0.05}
""")
    mission, spec = load_mission_and_sweep(path, sweep)
    first, again = run_one(RunTask(mission, spec, 0)), run_one(RunTask(mission, spec, 0))
    assert first.summary is not None and first.outcome == "success"
    assert comparable(first) == comparable(again)  # the sensing noise is drawn from the run's seed
