"""`aeromanip bench`'s figures of the compiled fast path (mission/fast_compile.py) beside the
plain-Python path: the sampled Fig. 2 run (90 s at 200 Hz, 1 ms physics), one law evaluation, one
control tick and one torque sub-tick through the compensation stage, one physics step, and a
seeds-only sweep of a shipped mission from a cold compile cache: its wall time (including the
compilation in every worker), runs per minute and vehicle-steps per second (one vehicle-step: one
physics step of one simulated vehicle). Medians over repeats; the machine is shared, so the
figures say how they were taken."""

from __future__ import annotations

import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

from aeromanip.controller.decoupled import DecoupledController
from aeromanip.mission.app.bench import compensated_call_times, median_time, sampled_fig2
from aeromanip.mission.errors import UserError
from aeromanip.mission.fast_compile import fast_path
from aeromanip.mission.mission_file import load_example
from aeromanip.mission.scenario_runner import run_scenario
from aeromanip.mission.sim_setup import scenario_simulator


def first_compile_s() -> float:
    """Wall time [s] of the first sampled Fig. 2 run on the compiled path in a fresh process with
    an empty compile cache (the compilation of every kernel, then the run), minus the same run
    once the cache is filled, measured in a second fresh process."""

    def run_child(cache: str) -> float:
        code = ("import time; from aeromanip.mission.app.bench import sampled_fig2; "
                "from aeromanip.mission.scenario_runner import run_scenario; t0 = time.perf_counter(); "
                "run_scenario(sampled_fig2(), fast=True); print(time.perf_counter() - t0)")
        done = subprocess.run([sys.executable, "-c", code], env={**os.environ, "NUMBA_CACHE_DIR": cache},
                              capture_output=True, text=True, check=True)
        return float(done.stdout.strip().splitlines()[-1])

    with tempfile.TemporaryDirectory() as cache:
        cold = run_child(cache)
        warm = run_child(cache)
    return cold - warm


def fast_path_bench(repeats: int = 5) -> dict[str, float]:
    """The compiled and the plain path side by side (medians over ``repeats`` >= 5 for the
    compiled Fig. 2, over ``max(1, repeats // 2)`` for the slower plain one)."""
    fast_path()  # compiled (or loaded from the cache) before any timing
    sc = sampled_fig2()
    run_scenario(sc, fast=True)  # the first call of each kernel loads it
    fig2_fast = median_time(lambda: run_scenario(sc, fast=True), max(5, repeats), 1)
    fig2_plain = median_time(lambda: run_scenario(sc), max(1, repeats // 2), 1)
    plain_ctrl = DecoupledController(sc.vehicle, sc.gains)
    fast_ctrl = replace(plain_ctrl, kernels=fast_path().law)
    sim = scenario_simulator(sc)
    sim.apply(plain_ctrl.evaluate(sim.state(), sc.reference.sample(0.0), 0.0).command)
    sim.advance(1.3)
    state, ref = sim.state(), sc.reference.sample(1.3)
    law_fast = median_time(lambda: fast_ctrl.evaluate(state, ref, 0.05), max(5, repeats), 2000)
    law_plain = median_time(lambda: plain_ctrl.evaluate(state, ref, 0.05), max(5, repeats), 2000)
    comp_fast = compensated_call_times(max(5, repeats), fast=True)
    comp_plain = compensated_call_times(max(5, repeats))
    steps = {}
    for fast in (True, False):
        s = scenario_simulator(sc, fast=fast)
        s.apply(plain_ctrl.evaluate(s.state(), sc.reference.sample(0.0), 0.0).command)
        steps[fast] = median_time(lambda s=s: s.advance(0.005), max(5, repeats), 400) / 5.0
    return {
        "fast_fig2_wall_s_median": fig2_fast,
        "fast_fig2_real_time_factor": sc.duration / fig2_fast,
        "plain_fig2_wall_s_median": fig2_plain,
        "fast_fig2_speedup": fig2_plain / fig2_fast,
        "fast_controller_call_us_median": law_fast * 1e6,
        "plain_controller_call_us_median": law_plain * 1e6,
        "fast_controller_speedup": law_plain / law_fast,
        "fast_compensated_call_us_median": comp_fast[0] * 1e6,
        "plain_compensated_call_us_median": comp_plain[0] * 1e6,
        "fast_compensated_call_speedup": comp_plain[0] / comp_fast[0],
        "fast_compensated_torque_subtick_us_median": comp_fast[1] * 1e6,
        "plain_compensated_torque_subtick_us_median": comp_plain[1] * 1e6,
        "fast_compensated_torque_subtick_speedup": comp_plain[1] / comp_fast[1],
        "fast_physics_step_us_median": steps[True] * 1e6,
        "plain_physics_step_us_median": steps[False] * 1e6,
        "fast_physics_step_speedup": steps[False] / steps[True],
        "fast_first_compile_s": first_compile_s(),
        "fast_repeats": float(max(5, repeats)),
    }


def cold_sweep_bench(example: str, runs: int, workers: int | None = None, plain: bool = False) -> dict[str, float]:
    """``aeromanip sweep --example EXAMPLE --runs RUNS`` (seeds only, no logs) in a fresh process
    with an empty compile cache: its wall time from the command's start (imports, workers,
    compilation and runs), the sweep's own wall time, runs per minute and vehicle-steps per
    second over all workers; and the CPU time of the command and its workers, which says what
    the wall time would be on otherwise idle cores (``cpu_s / workers``) when the machine is
    shared."""
    mission = load_example(example)
    step = mission.simulator.physics_step
    with tempfile.TemporaryDirectory() as tmp:
        report = Path(tmp) / "sweep.json"
        cmd = [sys.executable, "-m", "aeromanip", "sweep", "--example", example, "--runs", str(runs),
               "--json", str(report)]
        if workers is not None:
            cmd += ["--workers", str(workers)]
        if plain:
            cmd.append("--plain")
        env = {**os.environ, "NUMBA_CACHE_DIR": str(Path(tmp) / "numba-cache")}
        t0, before = time.perf_counter(), resource.getrusage(resource.RUSAGE_CHILDREN)
        done = subprocess.run(cmd, env=env, capture_output=True, text=True)
        wall, after = time.perf_counter() - t0, resource.getrusage(resource.RUSAGE_CHILDREN)
        cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
        if done.returncode not in (0, 1):
            raise UserError(f"bench: the sweep failed: {done.stderr.strip().splitlines()[-1:]}")
        data = json.loads(report.read_text())
    vehicle_steps = sum(round(r["sim_time_s"] / step) for r in data["per_run"])
    tag = "plain" if plain else "fast"
    return {
        f"{tag}_sweep_runs": float(data["runs"]),
        f"{tag}_sweep_workers": float(data["workers"]),
        f"{tag}_sweep_command_wall_s": wall,
        f"{tag}_sweep_wall_s": float(data["wall_time_s"]),
        f"{tag}_sweep_runs_per_min": 60.0 * data["runs"] / wall,
        f"{tag}_sweep_vehicle_steps_per_s": vehicle_steps / float(data["wall_time_s"]),
        f"{tag}_sweep_success_rate": float(data["success_rate"]),
        f"{tag}_sweep_cpu_s": cpu,
        f"{tag}_sweep_idle_cores_wall_s": cpu / float(data["workers"]),
        f"{tag}_sweep_load_average_1min": os.getloadavg()[0],
    }
