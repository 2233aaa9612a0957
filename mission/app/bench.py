"""`aeromanip bench`: the controller's cost per call (plain, and through the compensation stage
with the iris preset's identified response), the simulator's cost per physics step, and
the 90 s Fig. 2 run sampled at 200 Hz (1 ms physics step, torque held, no logging) beside a
naive baseline that integrates the same plant and controller with scipy's ``solve_ivp``, and the
MCAP log of the shipped ``pick-and-place`` mission: its size per simulated minute and the log
writer's cost per control tick.

Figures are medians over repeated runs (the machine is shared and noisy)."""

from __future__ import annotations

import os
import statistics
import tempfile
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

from aeromanip.controller.compensation import CompensationParams, Compensator
from aeromanip.controller.decoupled import PLAIN_LAW, DecoupledController
from aeromanip.controller.types import DistEst
from aeromanip.logs.anatomy import anatomy
from aeromanip.mission.fast_compile import fast_path, predictor_kernels
from aeromanip.mission.loop import LoopTiming, compensated_tick
from aeromanip.mission.mission_file import example_path, load_example
from aeromanip.mission.run_log import RunLog
from aeromanip.mission.runner import run_mission
from aeromanip.mission.scenario import Scenario, load_scenario
from aeromanip.mission.scenario_runner import run_scenario
from aeromanip.mission.sim_setup import scenario_initial_state, scenario_simulator
from aeromanip.vehicles.dynamics import load_preset
from aeromanip.vehicles.identification import identified_response
from aeromanip.vehicles.plant import list_to_state, plant_rhs, state_to_list
from scipy.integrate import solve_ivp


def median_time(fn: Any, repeats: int, number: int) -> float:
    """Median over ``repeats`` of the mean wall time of one call of ``fn`` [s]."""
    out = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(number):
            fn()
        out.append((time.perf_counter() - t0) / number)
    return statistics.median(out)


def sampled_fig2(duration: float = 90.0) -> Scenario:
    sc = load_scenario("fig2")
    return replace(sc, control_rate=200.0, physics_step=0.001, torque_rate=None, duration=duration)


def compensated_call_times(repeats: int = 5, number: int = 500, fast: bool = False) -> tuple[float, float]:
    """Median wall time [s] of one control-tick call through the compensation stage (predict over
    the delay and the hold, the law, the joint torque at its own instant, the lead, remember) and
    of one torque sub-tick's (predict, the law), on Fig. 2 at 200 Hz with the torque at 1 kHz,
    flown 1.3 s on the iris preset with ``--compensate``'s response; ``fast``: the law and the
    stage's predictor compiled (``mission/fast_compile.py``, warmed before the flight)."""
    sc = replace(load_scenario("fig2"), control_rate=200.0, physics_step=0.001, torque_rate=1000.0,
                 dynamics=load_preset("iris"))
    assert sc.control_rate is not None
    timing = LoopTiming(sc.control_rate, sc.torque_rate)
    sub = timing.period / timing.sub_ticks
    params = CompensationParams(identified_response(sc.dynamics), predict_hold=True)
    stage = Compensator(params, timing.period, sub, predictor_kernels(fast, params))
    ctrl = DecoupledController(sc.vehicle, sc.gains, kernels=fast_path().law if fast else PLAIN_LAW)
    sim = scenario_simulator(sc)
    memory = None
    est: DistEst = 0.0
    for _ in range(260):
        tick = compensated_tick(sim, ctrl, sc.reference, est, timing, stage, memory)
        memory, est = tick.compensation, tick.next_dist_est
    state, t = sim.state(), sim.time

    def control_call() -> None:
        pred = stage.predict(memory, state, t, ctrl.vehicle, False, est, torque_hold=sub)
        law = ctrl.evaluate(pred.state, sc.reference.sample(pred.t_law), est)
        torque = None
        if pred.torque_state is not None and pred.t_torque is not None:
            torque = ctrl.link_torque_at(pred.torque_state, sc.reference.sample(pred.t_torque), est,
                                         law.internals.thrust_acc)
        stage.remember(memory, pred, stage.lead(pred, law.command, torque))

    def torque_call() -> None:
        pred = stage.predict(memory, state, t + sub, ctrl.vehicle, False, est, stage.torque_offset(sub))
        ctrl.evaluate(pred.state, sc.reference.sample(pred.t_law), est)

    return median_time(control_call, repeats, number), median_time(torque_call, repeats, number)


def baseline_run(sc: Scenario, max_step: float = float("inf")) -> float:
    """The obvious implementation: per control tick, ``solve_ivp`` (RK45, rtol 1e-8, atol 1e-10,
    optionally ``max_step``) over the tick with the held command, no constraint re-projection.
    Returns the final position error [m]."""
    ctrl = DecoupledController(sc.vehicle, sc.gains)
    assert sc.control_rate is not None
    period = 1.0 / sc.control_rate
    s = state_to_list(scenario_initial_state(sc))
    b_hat: DistEst = 0.0
    veh = sc.vehicle
    err = 0.0
    for k in range(round(sc.duration * sc.control_rate)):
        t = k * period
        st = list_to_state(s)
        rs = sc.reference.sample(t)
        out = ctrl.evaluate(st, rs, b_hat)
        cmd = out.command
        b_hat = ctrl.advance_dist_est(b_hat, out.dist_est_rate, period)
        total = cmd.thrust + sc.disturbance

        def f(_t: float, y: Any, total: float = total, cmd: Any = cmd) -> tuple[float, ...]:
            return plant_rhs(y, total, cmd.quad_rate, cmd.link_torque, veh.quad_mass, veh.load_mass, veh.gravity)

        sol = solve_ivp(f, (t, t + period), s, method="RK45", rtol=1e-8, atol=1e-10, max_step=max_step)
        s = [float(x) for x in sol.y[:, -1]]
        p = sc.reference.sample(t + period).quad_pos[0]
        err = ((s[6] - p[0]) ** 2 + (s[7] - p[1]) ** 2 + (s[8] - p[2]) ** 2) ** 0.5
    return err


class _TimedLog:
    """A run's log whose calls are timed: the wall time and the calling thread's CPU time spent
    building and writing the records (the timers' own ~1 us a call included)."""

    def __init__(self, log: RunLog) -> None:
        self.log = log
        self.wall = 0.0
        self.cpu = 0.0
        self.ticks = 0

    def _timed(self, call: Any, *args: Any, **kwargs: Any) -> None:
        w0, c0 = time.perf_counter(), time.thread_time()
        call(*args, **kwargs)
        self.cpu += time.thread_time() - c0
        self.wall += time.perf_counter() - w0

    def on_tick(self, *args: Any, **kwargs: Any) -> None:
        self._timed(self.log.on_tick, *args, **kwargs)
        self.ticks += 1

    def on_event(self, *args: Any) -> None:
        self._timed(self.log.on_event, *args)

    def close(self, summary: dict[str, Any] | None) -> None:
        self._timed(self.log.close, summary)


def log_bench(example: str = "pick-and-place", repeats: int = 3) -> dict[str, float]:
    """The example flown with its log as ``aeromanip run --example EXAMPLE`` writes it: the log's
    size per simulated minute and the time spent in the log (records built and written, events,
    close) per control tick, wall and CPU of the loop's thread, medians over ``repeats`` runs. The
    loop thread's CPU does not include zstd, which compresses in the writer's background thread:
    ``log_zstd_cpu_us_per_tick_median`` is that work, measured by compressing the log's chunks
    again at the same level (:func:`aeromanip.logs.anatomy.anatomy`)."""
    mission = load_example(example)
    sizes, walls, cpus, zstd_cpus = [], [], [], []
    with tempfile.TemporaryDirectory() as tmp:
        for i in range(repeats):
            path = Path(tmp) / f"{i}.mcap"
            timed = _TimedLog(RunLog.for_mission(path, mission, example_path(example), backend="sim",
                                                 seed=mission.simulator.seed, backend_settings={"speed": "max"}))
            result = run_mission(mission, seed=mission.simulator.seed, recorder=timed, events=timed.on_event)
            timed.close(result.summary)
            sizes.append(os.path.getsize(path) / 1e6 * 60.0 / result.summary["sim_time_s"])
            walls.append(timed.wall / timed.ticks)
            cpus.append(timed.cpu / timed.ticks)
            zstd_cpus.append(anatomy(path).compress_cpu_s / timed.ticks)
    return {"log_mb_per_sim_minute_median": statistics.median(sizes),
            "log_writer_us_per_tick_median": statistics.median(walls) * 1e6,
            "log_writer_cpu_us_per_tick_median": statistics.median(cpus) * 1e6,
            "log_zstd_cpu_us_per_tick_median": statistics.median(zstd_cpus) * 1e6}


def run_bench(repeats: int = 3, baseline_repeats: int = 1) -> dict[str, float]:
    sc = sampled_fig2()
    ctrl = DecoupledController(sc.vehicle, sc.gains)
    # a representative state: the Fig. 2 run 1.3 s in
    sim = scenario_simulator(sc)  # sampled: the 1 ms physics step
    sim.apply(ctrl.evaluate(sim.state(), sc.reference.sample(0.0), 0.0).command)
    sim.advance(1.3)
    state = sim.state()
    rs = sc.reference.sample(1.3)
    call_s = median_time(lambda: ctrl.evaluate(state, rs, 0.05), max(5, repeats), 2000)
    step_s = median_time(lambda: sim.advance(0.001), max(5, repeats), 2000)
    comp_call_s, comp_torque_s = compensated_call_times(max(5, repeats))
    walls = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        run_scenario(sc)
        walls.append(time.perf_counter() - t0)
    base = []
    base_fixed = []
    for _ in range(baseline_repeats):
        t0 = time.perf_counter()
        baseline_run(sc)
        base.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        baseline_run(sc, max_step=sc.physics_step)
        base_fixed.append(time.perf_counter() - t0)
    wall = statistics.median(walls)
    base_wall = statistics.median(base)
    logs = log_bench(repeats=repeats)
    return {
        "controller_call_us_median": call_s * 1e6,
        "compensated_call_us_median": comp_call_s * 1e6,
        "compensated_torque_subtick_us_median": comp_torque_s * 1e6,
        "physics_step_us_median": step_s * 1e6,
        "fig2_wall_s_median": wall,
        "fig2_real_time_factor": sc.duration / wall,
        "baseline_wall_s_median": base_wall,
        "speedup_vs_baseline": base_wall / wall,
        "baseline_max_step_wall_s_median": statistics.median(base_fixed),
        "speedup_vs_baseline_max_step": statistics.median(base_fixed) / wall,
        **logs,
        "repeats": float(repeats),
        "baseline_repeats": float(baseline_repeats),
    }
