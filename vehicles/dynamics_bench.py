"""Benchmark of the vehicle dynamics: the simulator's cost per physics step with each preset
against ideal dynamics, and each preset's body-rate step response.

``python -m aeromanip.vehicles.dynamics_bench`` prints medians over interleaved repeats (the
machine is shared and noisy: ideal and the presets are timed in turns, so a load change hits all
of them alike) and the ratio to ideal. The state is the Fig. 2 flight (spec §12, actuated joint,
the joint torque on) 1.3 s in, reached with the paper's controller sampled at 200 Hz.
"""

from __future__ import annotations

import argparse
import copy
import functools
import statistics
import time
from collections.abc import Callable, Sequence

from aeromanip.controller import DecoupledController, VehicleParams, fig2_reference
from aeromanip.controller.heading import attitude_from
from aeromanip.controller.types import DistEst, VehicleState
from aeromanip.controller.vec3 import E3, ZERO
from aeromanip.vehicles.dynamics import PRESETS, load_preset
from aeromanip.vehicles.rate_response import AXES, rate_step_response
from aeromanip.vehicles.simulator import PlantParams, SimulatedVehicle


def _mean_call(fn: Callable[[], object], number: int) -> float:
    """Mean CPU time of one call [s] (the process's own CPU time: another process taking the core
    does not count, a shared cache still does)."""
    t0 = time.process_time()
    for _ in range(number):
        fn()
    return (time.process_time() - t0) / number


def fig2_vehicle(preset: str, physics_step: float = 0.001) -> SimulatedVehicle:
    """The Fig. 2 vehicle with ``preset`` dynamics, flown 1.3 s by the paper's controller."""
    veh = VehicleParams()
    L = veh.link_length
    initial = VehicleState(ZERO, ZERO, (0.0, 0.0, -L), ZERO, attitude_from(E3, 0.0))
    sim = SimulatedVehicle(PlantParams(veh, 0.1), initial, physics_step, dynamics=load_preset(preset), seed=1)
    ctrl = DecoupledController(veh)
    ref = fig2_reference()
    b_hat: DistEst = 0.0
    for _ in range(260):
        out = ctrl.evaluate(sim.state(), ref.sample(sim.time), b_hat)
        b_hat = ctrl.advance_dist_est(b_hat, out.dist_est_rate, 0.005)
        sim.apply(out.command)
        sim.advance(0.005)
    return sim


def physics_step_costs(presets: Sequence[str] = PRESETS, repeats: int = 21,
                       number: int = 500) -> dict[str, tuple[float, float]]:
    """Per preset, (median cost of one ``advance(physics_step)`` [s], median over the repeats of
    its ratio to ideal's in the same repeat): interleaved repeats of ``number`` steps, each from a
    copy of the same Fig. 2 state (the command is held, so a long batch would time a vehicle
    drifting away open-loop)."""
    names = ["ideal", *(p for p in presets if p != "ideal")]
    snapshots = {p: fig2_vehicle(p) for p in names}
    times: dict[str, list[float]] = {p: [] for p in names}
    for _ in range(repeats):
        for p, snap in snapshots.items():
            sim = copy.deepcopy(snap)
            times[p].append(_mean_call(functools.partial(sim.advance, sim.physics_step), number))
    base = times["ideal"]
    return {p: (statistics.median(v), statistics.median(a / b for a, b in zip(v, base, strict=True)))
            for p, v in times.items()}


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=21, help="interleaved repeats per preset (default 21)")
    args = ap.parse_args(argv)
    costs = physics_step_costs(repeats=args.repeats)
    print("physics step (Fig. 2 state, 1 ms step; CPU time, medians of interleaved repeats):")
    for p, (c, ratio) in costs.items():
        print(f"  {p:10s} {1e6 * c:7.1f} us   x{ratio:.2f} of ideal")
    print("body-rate step response (1 rad/s, the preset's own vehicle hovering):")
    for p in PRESETS:
        dyn = load_preset(p)
        for axis in AXES:
            print("  " + rate_step_response(dyn, axis, 1.0, duration=1.0).summary())
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
