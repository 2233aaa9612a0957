"""The compensation stage (controller/compensation.py, controller/compensation.md): the predictor
exact on the model it assumes, the lead the exact inverse of a response over one hold interval
(towards its target shaped into a first-order lag of ``lead_time_constant``),
the identity when nothing is configured, the vehicle's limits, and the Fig. 2 closed loop on a
vehicle that applies its commands at once (the zero-order hold compensated)."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from aeromanip.controller import DecoupledController, VehicleParams, fig2_reference
from aeromanip.controller.compensation import (
    AppliedCommand,
    CompensationMemory,
    CompensationParams,
    Compensator,
    VehicleResponse,
)
from aeromanip.controller.heading import attitude_from
from aeromanip.controller.linear_response import LinearResponse
from aeromanip.controller.params import ParameterError
from aeromanip.controller.predictor import THRUST
from aeromanip.controller.types import Command, VehicleState
from aeromanip.controller.vec3 import E3, ZERO
from aeromanip.mission.loop import LoopTiming, compensated_tick, control_tick
from aeromanip.mission.scenario import load_scenario
from aeromanip.mission.scenario_runner import run_scenario
from aeromanip.vehicles.dynamics import VehicleDynamics
from aeromanip.vehicles.plant import list_to_state, plant_rhs, rk4_step, state_to_list
from aeromanip.vehicles.simulator import PlantParams, SimulatedVehicle
from aeromanip.vehicles.state_sensing import SensingParams
from hypothesis import given, settings
from hypothesis import strategies as st

PAPER = VehicleParams()
PERIOD = 0.005
THIRD_ORDER = LinearResponse.from_transfer_function([23.4, 614.4, 606.6], [1.0, 65.2, 603.9, 606.6], 0.0)
"""A rate loop's response with an integrator dipole (zeros -24.7, -1.03; poles -52, -9.7, -1.1
rad/s): the shape identified on the iris preset."""


def fig2_initial() -> VehicleState:
    L = PAPER.link_length
    return VehicleState(ZERO, ZERO, (0.0, 0.0, -L), ZERO, attitude_from(E3, 0.0))


def state_error(a: VehicleState, b: VehicleState) -> float:
    """The largest difference over positions, velocities and the attitude."""
    va = [*a.quad_pos, *a.quad_vel, *a.load_pos, *a.load_vel, *(x for row in a.attitude for x in row)]
    vb = [*b.quad_pos, *b.quad_vel, *b.load_pos, *b.load_vel, *(x for row in b.attitude for x in row)]
    return max(abs(x - y) for x, y in zip(va, vb, strict=True))


def flown(delay: float, ticks: int) -> tuple[SimulatedVehicle, Compensator, CompensationMemory, DecoupledController]:
    """The Fig. 2 vehicle (commands applied at once, the state reported ``delay`` late, no noise)
    flown ``ticks`` control ticks by the paper's law at 200 Hz, every applied command remembered
    by a stage that knows the delay."""
    dyn = VehicleDynamics(sensing=SensingParams(delay=delay))
    sim = SimulatedVehicle(PlantParams(PAPER, 0.1), fig2_initial(), 0.001, dynamics=dyn)
    ctrl = DecoupledController(PAPER)
    stage = Compensator(CompensationParams(VehicleResponse(state_delay=delay)), PERIOD, PERIOD)
    ref = fig2_reference()
    memory = None
    b_hat = 0.0
    for _ in range(ticks):
        pred = stage.predict(memory, sim.state(), sim.time, PAPER, False, b_hat, offset=0.0)
        out = ctrl.evaluate(sim.true_state(), ref.sample(sim.time), b_hat)
        sim.apply(out.command)
        memory = stage.remember(memory, pred, sim.applied_command)
        b_hat += PERIOD * float(out.dist_est_rate)  # type: ignore[arg-type]
        sim.advance(PERIOD)
    assert memory is not None
    return sim, stage, memory, ctrl


# --- the predictor -------------------------------------------------------------------------------------
@pytest.mark.parametrize("delay", [0.005, 0.01, 0.017])
def test_the_prediction_over_the_delay_is_the_plant_that_much_later(delay: float) -> None:
    """On the model it assumes (commands applied at once, a constant state delay, no noise) the
    state predicted from the late report over the delay, with the pending commands, is the true
    state now (the simulator and the predictor integrate the same plant in different
    coordinates, with RK4 at 1 ms and at the command intervals)."""
    sim, stage, memory, _ = flown(delay, 240)  # 1.2 s into Fig. 2: the link swinging, the vehicle turning
    reported = sim.state()
    assert state_error(reported, sim.true_state()) > 1e-3  # the report really is late
    pred = stage.predict(memory, reported, sim.time, PAPER, False, 0.1, offset=0.0)  # b_hat = the true b
    assert pred.t_law == sim.time
    assert state_error(pred.state, sim.true_state()) < 1e-9


def test_the_prediction_over_the_hold_interval_is_the_plant_under_the_held_command() -> None:
    """Past the tick the last command is held: the prediction 3 ms ahead is the plant 3 ms later
    when the vehicle keeps that command."""
    sim, stage, memory, _ = flown(0.01, 200)
    pred = stage.predict(memory, sim.state(), sim.time, PAPER, False, 0.1, offset=0.003)
    sim.advance(0.003)  # no new command: the last one is held
    assert state_error(pred.state, sim.true_state()) < 1e-9


def lagged_plant(state: VehicleState, thrust0: float, rate0: tuple[float, float, float],
                 commands: list[tuple[float, Command]], tau_u: float, tau_w: float, t0: float, t1: float,
                 dist: float) -> VehicleState:
    """The reference solution: the plant of vehicles/plant.py from ``state`` at ``t0`` with the thrust
    and the body rate first-order lags of the held commands (body = world axes at the commands'
    conversion: the identity attitude), the lags' states integrated with the plant by RK4 at
    0.1 ms, the world rate R omega; the joint torque applied at once."""
    s = [*state_to_list(state), thrust0, *rate0]
    t = t0
    big, small, g = PAPER.quad_mass, PAPER.load_mass, PAPER.gravity
    while t < t1 - 1e-12:
        cmd = [c for tc, c in commands if tc <= t + 1e-12][-1]

        def f(_t: float, x: list[float], cmd: Command = cmd) -> list[float]:
            w = x[22:25]
            world = tuple(x[12 + 3 * i] * w[0] + x[13 + 3 * i] * w[1] + x[14 + 3 * i] * w[2] for i in range(3))
            out = plant_rhs(x[:21], x[21] + dist, world, cmd.link_torque, big, small, g)  # type: ignore[arg-type]
            return [*out, (cmd.thrust - x[21]) / tau_u, *((cmd.quad_rate[i] - w[i]) / tau_w for i in range(3))]

        step = min(1e-4, t1 - t)
        s = rk4_step(f, t, s, step)
        t += step
    return list_to_state(s[:21])


def test_the_prediction_with_lags_is_the_lagged_plant() -> None:
    """With first-order lags on the thrust and the body rates and a state delay (the model of a
    mission file's ``control`` section) the prediction over the delay, the pending commands and
    the hold interval equals an independent, fine integration of the plant driven by the lagged
    commands from the report's moment, to 1e-9."""
    tau_u, tau_w, d = 0.02, 0.03, 0.01
    response = VehicleResponse.first_order(tau_w, tau_u, d)
    stage = Compensator(CompensationParams(response), PERIOD, PERIOD)
    state = fig2_initial()
    weight = PAPER.total_mass * PAPER.gravity
    rng = np.random.default_rng(3)
    t = 2.0
    commands: list[tuple[float, Command]] = []
    memory = None
    for k in range(6):  # a command every period from t - 30 ms to t - 5 ms
        tc = t - 0.03 + k * PERIOD
        rate = rng.normal(0.0, 0.1, 3)
        cmd = Command(weight + float(rng.normal(0.0, 0.2)), (float(rate[0]), float(rate[1]), float(rate[2])),
                      (0.05, -0.02, 0.0))
        pred = stage.predict(memory, state, tc, PAPER, False, 0.1)
        memory = stage.remember(memory, replace(pred, attitude_hold=state.attitude), cmd)
        commands.append((tc, cmd))
    pred = stage.predict(memory, state, t, PAPER, False, 0.1, offset=0.004)
    mem = pred.memory
    assert mem is not None and mem.anchor == pytest.approx(t - d)
    lag_u, lag_w = response.thrust, response.roll_rate
    assert lag_u is not None and lag_w is not None
    modes = mem.modes
    thrust_now = lag_u.output(modes[3])  # type: ignore[arg-type]
    rate_now = (lag_w.output(modes[0]), lag_w.output(modes[1]), lag_w.output(modes[2]))  # type: ignore[arg-type]
    expected = lagged_plant(state, thrust_now, rate_now, commands, tau_u, tau_w, t - d, t + 0.004, 0.1)
    assert state_error(state, expected) > 1e-3  # the prediction has work to do
    assert state_error(pred.state, expected) < 1e-9


# --- the lead ------------------------------------------------------------------------------------------
@pytest.mark.parametrize("model", [LinearResponse.first_order_lag(0.0176), THIRD_ORDER,
                                   LinearResponse.first_order_lag(0.06, 0.004)])
def test_the_lag_undoes_the_lead(model: LinearResponse) -> None:
    """lag o lead = identity: each input :meth:`held_input_for` gives, held over a period, brings
    the response exactly to the target at the period's end, whatever the signal."""
    rng = np.random.default_rng(7)
    targets = np.cumsum(rng.normal(0.0, 0.05, 200)) + np.sin(np.arange(200) * 0.03)
    z = model.at_rest(0.0)
    for target in targets:
        u = model.held_input_for(z, float(target), PERIOD)
        z = model.advance(z, u, PERIOD)
        assert model.output(z) == pytest.approx(float(target), abs=1e-10)


@settings(max_examples=50, deadline=None)
@given(st.floats(1e-3, 1.0), st.floats(-1.0, 1.0), st.floats(-1.0, 1.0))
def test_the_first_order_lead_is_the_closed_form(tau: float, y: float, target: float) -> None:
    """For a lag the inverse is ``(target - a y)/(1 - a)``, ``a = e^{-T/tau}``."""
    lag = LinearResponse.first_order_lag(tau)
    z = lag.at_rest(y)
    a = math.exp(-PERIOD / tau)
    assert lag.held_input_for(z, target, PERIOD) == pytest.approx((target - a * y) / (1.0 - a), rel=1e-9, abs=1e-9)


def test_the_mean_fraction_of_a_lag() -> None:
    """beta, the mean of the step response over the hold interval relative to its end value: the
    closed form of a lag, 1/2 for a slow lag, 1 for a fast one."""
    for tau in (1e-4, 0.01, 0.05, 10.0):
        a = math.exp(-PERIOD / tau)
        expected = (1.0 - (tau / PERIOD) * (1.0 - a)) / (1.0 - a)
        assert LinearResponse.first_order_lag(tau).mean_fraction(PERIOD) == pytest.approx(expected, rel=1e-9)
    assert LinearResponse.first_order_lag(10.0).mean_fraction(PERIOD) == pytest.approx(0.5, abs=1e-3)
    assert LinearResponse.first_order_lag(1e-5).mean_fraction(PERIOD) == pytest.approx(1.0, abs=1e-2)


def test_the_lead_stays_within_the_limits() -> None:
    """A law's command beyond the vehicle's limits, or a lead that would be, is clipped: thrust to
    its range, the rate's norm to its bound (direction kept)."""
    params = CompensationParams(VehicleResponse.first_order(0.05, 0.02), True, thrust_min=5.0, thrust_max=20.0,
                                max_rate=1.0)
    stage = Compensator(params, PERIOD, PERIOD)
    state = fig2_initial()
    pred = stage.predict(None, state, 0.0, PAPER, False, 0.0)
    memory = stage.remember(None, pred, Command(17.5, ZERO))
    pred = stage.predict(memory, state, PERIOD, PAPER, False, 0.0)
    led = stage.lead(pred, Command(25.0, (0.4, 0.3, 0.0)))  # the lead multiplies the step by ~10
    assert led.thrust == 20.0
    assert math.isclose(math.hypot(*led.quad_rate), 1.0)
    assert led.quad_rate[0] / led.quad_rate[1] == pytest.approx(0.4 / 0.3)
    low = stage.lead(pred, Command(1.0, ZERO))
    assert low.thrust == 5.0


THRUST_LAG = 0.0176


@pytest.mark.parametrize("lead_time_constant", [0.0, 0.005, 0.01, THRUST_LAG, 0.05])
def test_the_lead_shapes_the_response_into_a_lag_of_its_time_constant(lead_time_constant: float) -> None:
    """From the state the response is in when the command acts, the led thrust held over one
    period moves the modelled response the share 1 - e^{-T/tau_f} of the way to the law's thrust
    (all of it with tau_f = 0, the exact inverse); shaping it into the vehicle's own lag leads
    nothing (the law's command goes out as it is), a slower one damps it."""
    params = CompensationParams(VehicleResponse.first_order(0.0, THRUST_LAG), True,
                                lead_time_constant=lead_time_constant)
    stage = Compensator(params, PERIOD, PERIOD)
    state = fig2_initial()
    pred = stage.predict(None, state, 0.0, PAPER, False, 0.0)
    memory = stage.remember(None, pred, Command(17.5, ZERO))
    pred = stage.predict(memory, state, PERIOD, PAPER, False, 0.0)
    model, z = params.response.thrust, pred.effect_modes[THRUST]
    assert model is not None and z is not None
    before = model.output(z)
    led = stage.lead(pred, Command(18.5, ZERO)).thrust
    after = model.output(model.advance(z, led, PERIOD))
    share = 1.0 if lead_time_constant == 0.0 else 1.0 - math.exp(-PERIOD / lead_time_constant)
    assert after == pytest.approx(before + share * (18.5 - before), abs=1e-9)
    if lead_time_constant == THRUST_LAG:
        assert led == pytest.approx(18.5, abs=1e-9)
    assert (led > 18.5) == (0.0 <= lead_time_constant < THRUST_LAG)


def test_a_negative_lead_time_constant_is_refused() -> None:
    with pytest.raises(ParameterError, match="lead_time_constant"):
        CompensationParams(lead_time_constant=-0.01)


# --- nothing configured ----------------------------------------------------------------------------------
def test_with_nothing_configured_the_stage_is_the_identity() -> None:
    stage = Compensator(CompensationParams(), PERIOD, PERIOD)
    assert not stage.active
    state = fig2_initial()
    command = Command(17.0, (0.1, 0.2, 0.3), (0.01, 0.0, 0.0))
    memory = CompensationMemory(0.0, (None,) * 6, (AppliedCommand(0.0, 17.0, ZERO, ZERO, ZERO, ZERO),))
    pred = stage.predict(memory, state, 1.0, PAPER, False, 0.05)
    assert pred.state is state and pred.t_law == 1.0
    assert stage.lead(pred, command) is command


def test_an_unconfigured_stage_in_the_loop_changes_no_bit() -> None:
    """The loop's compensated tick with a stage that has nothing configured flies exactly as the
    plain tick: same states, same commands, to the bit."""
    sc = load_scenario("fig2")
    timing = LoopTiming(200.0, 1000.0)

    def fly(compensated: bool) -> list[tuple[float, ...]]:
        sim = SimulatedVehicle(PlantParams(sc.vehicle, sc.disturbance), fig2_initial(), 0.001)
        ctrl = DecoupledController(sc.vehicle, sc.gains)
        stage = Compensator(CompensationParams(), timing.period, timing.period / timing.sub_ticks)
        b_hat: float = 0.0
        memory = None
        out = []
        for _ in range(100):
            if compensated:
                tick = compensated_tick(sim, ctrl, sc.reference, b_hat, timing, stage, memory)
                memory = tick.compensation
            else:
                tick = control_tick(sim, ctrl, sc.reference, b_hat, timing)
            b_hat = float(tick.next_dist_est)  # type: ignore[arg-type]
            c = tick.out.command
            out.append((c.thrust, *c.quad_rate, *c.link_torque, b_hat, *sim.true_state().quad_pos))
        return out

    assert fly(True) == fly(False)


def test_a_response_is_checked() -> None:
    with pytest.raises(ParameterError, match="unit DC gain"):
        VehicleResponse(thrust=LinearResponse((-10.0,), (5.0,)))
    with pytest.raises(ParameterError, match="zero DC gain"):
        VehicleResponse(roll_torque=LinearResponse.first_order_lag(0.01))
    with pytest.raises(ParameterError, match="stable"):
        LinearResponse((1.0,), (1.0,))
    with pytest.raises(ParameterError, match="state_delay"):
        VehicleResponse(state_delay=-0.01)


def test_the_torque_of_the_link_law_alone_is_the_law_s() -> None:
    """The joint torque the stage places at its own instant is the law's: with the law's own
    thrust per mass, ``link_torque_at`` gives ``evaluate``'s torque."""
    sim, _, _, ctrl = flown(0.0, 150)
    state = sim.true_state()
    ref = fig2_reference().sample(sim.time)
    out = ctrl.evaluate(state, ref, 0.08)
    torque = ctrl.link_torque_at(state, ref, 0.08, out.internals.thrust_acc)
    assert max(abs(a - b) for a, b in zip(torque, out.command.link_torque, strict=True)) < 1e-15


# --- the closed loop -------------------------------------------------------------------------------------
def test_fig2_with_the_hold_compensated_converges_below_a_millimetre() -> None:
    """Fig. 2 sampled at 200 Hz with the torque at 1 kHz, on a vehicle that applies its commands at
    once: the half-period delay of the zero-order hold costs 3 mm uncompensated (README); with the
    hold interval predicted the error is below 1 mm from about the continuous loop's 23.3 s on, and
    b_hat within 1e-3 N of the disturbance."""
    sc = replace(load_scenario("fig2"), control_rate=200.0, torque_rate=1000.0, duration=28.0,
                 compensation=CompensationParams(predict_hold=True))
    s = run_scenario(sc).summary
    assert s["t_pos_err_below_1mm_s"] is not None and s["t_pos_err_below_1mm_s"] < 26.0
    assert s["final_pos_err_m"] < 5e-4
    assert abs(s["final_dist_est_N"] - 0.1) < 1e-3
