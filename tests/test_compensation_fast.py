"""The compensation stage's compiled predictor (mission/fast_compile.py, the functions of
controller/predictor.py compiled) against the plain one: bit-identical predictions, effect modes
and led commands on random states, response models and command histories, and the same
compensated Fig. 2 flight on the iris preset."""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path
from typing import Any

from aeromanip.controller import VehicleParams
from aeromanip.controller.compensation import (
    PLAIN_PREDICTOR,
    AppliedCommand,
    CompensationMemory,
    CompensationParams,
    Compensator,
    VehicleResponse,
)
from aeromanip.controller.decoupled import PLAIN_LAW, DecoupledController
from aeromanip.controller.linear_response import LinearResponse
from aeromanip.controller.types import Command, VehicleState
from aeromanip.controller.vec3 import matTvec, normalized
from aeromanip.mission.fast_compile import fast_path, warmed_predictor
from aeromanip.mission.loop import LoopTiming, compensated_tick
from aeromanip.mission.mission_file import load_mission
from aeromanip.mission.runner import mission_compensation, run_mission, warm_fast_path
from aeromanip.mission.scenario import load_scenario
from aeromanip.mission.sim_setup import scenario_simulator
from aeromanip.vehicles.dynamics import load_preset
from aeromanip.vehicles.identification import identified_response
from hypothesis import given, settings
from hypothesis import strategies as st

PERIOD = 0.005
THIRD_ORDER = LinearResponse.from_transfer_function([23.4, 614.4, 606.6], [1.0, 65.2, 603.9, 606.6], 0.004)
"""A rate loop's response with an integrator dipole and a dead time (complex-free, three modes)."""
UNDERDAMPED = LinearResponse.from_transfer_function([400.0], [1.0, 16.0, 400.0], 0.002)
"""Complex poles (-8 +- 18.3j): the modes' complex arithmetic."""
REACTION = LinearResponse.from_transfer_function([3.0, 0.0], [1.0, 30.0, 200.0], 0.001)
"""A torque reaction: zero DC gain."""

vec = st.tuples(*(st.floats(-1.0, 1.0),) * 3)
lag = st.one_of(st.none(), st.floats(0.005, 0.05).map(LinearResponse.first_order_lag),
                st.sampled_from([THIRD_ORDER, UNDERDAMPED]))
responses = st.builds(VehicleResponse, lag, lag, lag, st.one_of(st.none(), st.floats(0.01, 0.04).map(
    LinearResponse.first_order_lag)), st.one_of(st.none(), st.just(REACTION)), st.one_of(st.none(), st.just(REACTION)),
    st.sampled_from([0.0, 0.0043, 0.01, 0.021]))


def _attitude(tilt: Any) -> tuple[tuple[float, float, float], ...]:
    r = normalized((0.3 * tilt[0], 0.3 * tilt[1], 1.0))
    e1 = normalized((1.0, 0.0, -r[0] / r[2]))
    e2 = (r[1] * e1[2] - r[2] * e1[1], r[2] * e1[0] - r[0] * e1[2], r[0] * e1[1] - r[1] * e1[0])
    return ((e1[0], e2[0], r[0]), (e1[1], e2[1], r[1]), (e1[2], e2[2], r[2]))


def _state(vehicle: VehicleParams, pos: Any, vel: Any, tilt: Any, link_tilt: Any, rel_vel: Any) -> VehicleState:
    n = normalized((0.5 * link_tilt[0], 0.5 * link_tilt[1], 1.0))
    L = vehicle.link_length
    load = (pos[0] - L * n[0], pos[1] - L * n[1], pos[2] - L * n[2])
    load_vel = tuple(v + w for v, w in zip(vel, rel_vel, strict=True))
    return VehicleState(pos, vel, load, load_vel, _attitude(tilt))  # type: ignore[arg-type]


def _history(commands: list[Any], attitude: Any, t_end: float) -> tuple[AppliedCommand, ...]:
    """Commands at 1 kHz ending at ``t_end`` (every fifth a control tick, the others torque sub-ticks)."""
    out = []
    t = t_end - 0.001 * (len(commands) - 1)
    for j, (thrust, rate, torque) in enumerate(commands):
        ti = t + 0.001 * j
        out.append(AppliedCommand(ti, 10.0 + thrust, rate, torque, matTvec(attitude, rate), matTvec(attitude, torque),
                                  j % 5 == 0))
    return tuple(out)


@settings(max_examples=120, deadline=None)
@given(response=responses, hold=st.booleans(), locked=st.booleans(), force3=st.booleans(),
       pos=vec, vel=vec, tilt=vec, link_tilt=vec, rel_vel=vec, d_hat=vec, b_hat=st.floats(-1.0, 1.0),
       commands=st.lists(st.tuples(st.floats(-2.0, 2.0), vec, vec), min_size=0, max_size=40),
       since=st.floats(0.0, 0.03), mode_scale=st.floats(-2.0, 2.0), law=st.tuples(st.floats(5.0, 20.0), vec, vec))
def test_the_compiled_predictor_gives_the_plain_one_s_bits(
        response: VehicleResponse, hold: bool, locked: bool, force3: bool, pos: Any, vel: Any, tilt: Any,
        link_tilt: Any, rel_vel: Any, d_hat: Any, b_hat: float, commands: list[Any], since: float,
        mode_scale: float, law: Any) -> None:
    """On random response models (lags, three modes with a dead time, complex poles, torque
    reactions, none), delays, states, disturbance estimates and histories of applied commands
    (none, or up to 40 at 1 kHz), the compiled predictor's prediction (the memory moved to the
    reported state, the states and rates at the law's, the hold's and the torque's instants, the
    effect modes), a torque sub-tick's, and the led command are exactly the plain path's."""
    vehicle = VehicleParams()
    params = CompensationParams(response, predict_hold=hold, thrust_max=40.0, max_rate=6.0)
    if not params.active:
        return
    plain = Compensator(params, PERIOD, 0.001, PLAIN_PREDICTOR)
    fast = replace(plain, kernels=warmed_predictor())
    state = _state(vehicle, pos, vel, tilt, link_tilt, rel_vel)
    t = 1.0
    anchor = t - response.state_delay - since
    history = _history(commands, state.attitude, anchor + since)
    modes = tuple(None if m is None else tuple(complex(mode_scale * (i + 1), -0.5 * mode_scale * i)
                                               for i in range(m.order)) for m in response.channels)
    memory = CompensationMemory(anchor, modes, history)
    est: Any = d_hat if force3 else b_hat
    a = fast.predict(memory, state, t, vehicle, locked, est, torque_hold=0.001)
    b = plain.predict(memory, state, t, vehicle, locked, est, torque_hold=0.001)
    assert a == b
    command = Command(law[0], law[1], law[2])
    assert fast.lead(a, command) == plain.lead(b, command)
    sub = (fast.predict(memory, state, t + 0.001, vehicle, locked, est, fast.torque_offset(0.001)),
           plain.predict(memory, state, t + 0.001, vehicle, locked, est, plain.torque_offset(0.001)))
    assert sub[0] == sub[1]


def _flown(fast: bool, ticks: int) -> list[Any]:
    sc = replace(load_scenario("fig2"), control_rate=200.0, physics_step=0.001, torque_rate=1000.0,
                 dynamics=load_preset("iris"))
    timing = LoopTiming(200.0, 1000.0)
    params = CompensationParams(identified_response(sc.dynamics), predict_hold=True)
    stage = Compensator(params, timing.period, timing.period / timing.sub_ticks,
                        warmed_predictor() if fast else PLAIN_PREDICTOR)
    ctrl = DecoupledController(sc.vehicle, sc.gains, kernels=fast_path().law if fast else PLAIN_LAW)
    sim = scenario_simulator(sc)
    memory, est, out = None, 0.0, []
    for _ in range(ticks):
        tick = compensated_tick(sim, ctrl, sc.reference, est, timing, stage, memory)
        memory, est = tick.compensation, tick.next_dist_est
        out.append((tick.out.command, memory, est, sim.state()))
    return out


def test_a_compensated_flight_on_the_compiled_predictor_is_the_plain_one() -> None:
    """Fig. 2 at 200 Hz, torque at 1 kHz, on the iris preset with its identified response, 1 s:
    every command sent, the stage's memory, b_hat and the vehicle's state are the same bits."""
    fast, plain = _flown(True, 200), _flown(False, 200)
    assert fast == plain
    assert all(math.isfinite(c.thrust) for c, *_ in fast)


def test_the_warmed_kernel_is_compiled_once() -> None:
    """The warm-up call has the types of a real tick's: a flight adds no signature (no compile in
    the loop)."""
    kernel = warmed_predictor().predict
    before = len(kernel.signatures)
    _flown(True, 20)
    assert len(kernel.signatures) == before == 1


def test_warming_a_mission_leaves_nothing_to_compile_in_its_compensated_flight(tmp_path: Path) -> None:
    """What a MAVLink flight with compensation warms before connecting (the law, the phase sampler,
    the predictor; ``warm_fast_path``) has the types of every tick of the mission: the flight adds
    no signature to any of them."""
    text = (Path(__file__).parent / "data" / "tiny.yaml").read_text(encoding="utf-8")
    keys = "  rate_lag: 0.0604\n  thrust_lag: 0.0\n  state_delay: 0.1\n  predict_hold: true\n"
    path = tmp_path / "compensated.yaml"
    path.write_text(text.replace("\ncontrol:\n", "\ncontrol:\n" + keys, 1), encoding="utf-8")
    mission = load_mission(path)
    assert mission_compensation(mission).active
    warm_fast_path(mission)
    fp = fast_path()
    kernels = {"force3": fp.law.force3, "link_torque": fp.law.link_torque, "phase_sample": fp.phase_sample,
               "predict": fp.predictor.predict}
    before = {name: len(k.signatures) for name, k in kernels.items()}
    assert all(before[name] >= 1 for name in ("force3", "phase_sample", "predict")), before
    result = run_mission(mission, fast=True)
    assert result.summary["outcome"] == "success"
    assert {name: len(k.signatures) for name, k in kernels.items()} == before
