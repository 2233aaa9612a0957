"""Runs a :class:`aeromanip.mission.scenario.Scenario` on the built-in simulator: the continuous closed
loop of the paper or the sampled-data loop of a real vehicle (zero-order hold, b_hat advanced by
one Euler step per control tick, optionally the joint torque recomputed at ``torque_rate``).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from aeromanip.controller.compensation import Compensator
from aeromanip.controller.decoupled import (
    PLAIN_LAW,
    ControlOutput,
    DecoupledController,
    dist_est_along_thrust,
    dist_est_force,
)
from aeromanip.controller.references import Reference
from aeromanip.controller.types import Command, DistEst, RefSample, VehicleState
from aeromanip.controller.vec3 import Vec3, axpy, dot, norm, sub
from aeromanip.mission.events import EventSink, MassSwitched, MissionEvent, no_events
from aeromanip.mission.fast_compile import fast_path, predictor_kernels
from aeromanip.mission.loop import LoopTiming, TickRecorder, TickTee, run_loop
from aeromanip.mission.metrics import settling_time
from aeromanip.mission.scenario import Scenario
from aeromanip.mission.sim_setup import scenario_simulator
from aeromanip.vehicles.simulator import SimulatedVehicle
from aeromanip.vehicles.vehicle import ActionKind, ActionOutcome, VehicleAction


@dataclass
class Trace:
    """Samples of a run at the recording rate (every control tick, or every continuous step):
    a :class:`aeromanip.mission.loop.TickRecorder` of the control ticks. ``truth``: the
    simulator's true state now (its error goes to ``true_pos_err``; the other errors are those of
    the state as reported)."""

    link_length: float
    truth: Callable[[], VehicleState] | None = None
    t: list[float] = field(default_factory=list)
    quad_pos: list[Vec3] = field(default_factory=list)
    load_pos: list[Vec3] = field(default_factory=list)
    quad_pos_ref: list[Vec3] = field(default_factory=list)
    load_pos_ref: list[Vec3] = field(default_factory=list)
    pos_err: list[float] = field(default_factory=list)
    link_err: list[float] = field(default_factory=list)
    dist_est: list[float] = field(default_factory=list)
    """The estimate's thrust-axis component [N] (b_hat, or r . d_hat with ``force3``)."""
    dist_est_vec: Vec3 = (0.0, 0.0, 0.0)
    """The last estimate as a force on the quadrotor [N, world] (b_hat r, or d_hat)."""
    thrust: list[float] = field(default_factory=list)
    rate_norm: list[float] = field(default_factory=list)
    torque_norm: list[float] = field(default_factory=list)
    true_pos_err: list[float] = field(default_factory=list)
    """||P - P*|| of the true state (with sensing delay and noise, not the one the law saw)."""

    def on_tick(self, t: float, tick: str, state: VehicleState, ref: RefSample, out: ControlOutput,
                dist_est: DistEst, controller_load_mass: float, applied: Command | None = None) -> None:
        if tick != "control":
            return
        qr = ref.quad_pos[0]
        nd = ref.link_dir[0]
        self.t.append(t)
        self.quad_pos.append(state.quad_pos)
        self.load_pos.append(state.load_pos)
        self.quad_pos_ref.append(qr)
        self.load_pos_ref.append(axpy(-self.link_length, nd, qr))
        self.pos_err.append(norm(sub(state.quad_pos, qr)))
        self.true_pos_err.append(self.pos_err[-1] if self.truth is None else norm(sub(self.truth().quad_pos, qr)))
        self.link_err.append(1.0 - dot(state.link_dir, nd))
        self.dist_est.append(dist_est_along_thrust(dist_est, state.thrust_dir))
        self.dist_est_vec = dist_est_force(dist_est, state.thrust_dir)
        self.thrust.append(out.command.thrust)
        self.rate_norm.append(norm(out.command.quad_rate))
        self.torque_norm.append(norm(out.command.link_torque))


@dataclass(frozen=True)
class ScenarioResult:
    summary: dict[str, Any]
    trace: Trace


class ScenarioScript:
    """A scenario as the loop's director (:class:`aeromanip.mission.loop.Director`): its fixed
    reference, its load-mass events at their times (the plant's mass through the simulator's
    ``set_load_mass`` action, the controller's at once) and its duration, counted in control
    ticks so that the last tick falls exactly on it."""

    def __init__(self, sc: Scenario, emit: EventSink = no_events, fast: bool = False) -> None:
        self.scenario = sc
        self.controller = DecoupledController(sc.vehicle, sc.gains, kernels=fast_path().law if fast else PLAIN_LAW)
        self._emit = emit
        self._events = list(sc.events)
        assert sc.control_rate is not None
        self._period = 1.0 / sc.control_rate
        self._ticks = round(sc.duration * sc.control_rate)
        self._k = -1  # the current control tick
        self._plant_mass = sc.vehicle.load_mass
        self.done = False

    @property
    def reference(self) -> Reference:
        return self.scenario.reference

    def _due(self) -> VehicleAction | None:
        if not self._events or self._events[0].t > self._k * self._period + 1e-9:
            return None
        ev = self._events.pop(0)
        old = self._plant_mass
        self._plant_mass = ev.load_mass
        self.controller = self.controller.with_load_mass(ev.controller_load_mass)
        self._emit(MissionEvent(self._k * self._period, None, None,
                                MassSwitched(old, ev.load_mass, controller=ev.controller_load_mass)))
        return VehicleAction(ActionKind.SET_LOAD_MASS, ev.load_mass)

    def update(self, t: float, state: VehicleState, dist_est: DistEst) -> VehicleAction | None:
        self._k += 1
        self.done = self._k == self._ticks
        return self._due()

    def action_finished(self, t: float, outcome: ActionOutcome) -> VehicleAction | None:
        return self._due()  # the next event due at this tick, if any

    def stop(self, t: float, reason: str) -> None:
        self.done = True

    def lifted_off(self, t: float, state: VehicleState, state_delay: float = 0.0) -> None:
        """A scenario flies the simulator, which has no ground phase."""

    def take_dist_est_reset(self) -> Vec3 | None:
        """A scenario's mass switches keep the estimate as it is (the paper's, spec §10)."""
        return None


def run_scenario(sc: Scenario, recorder: TickRecorder | None = None, events: EventSink = no_events,
                 fast: bool = False) -> ScenarioResult:
    """Simulate ``sc`` and return its spec-§13 summary and a trace; ``recorder`` gets every tick,
    ``events`` the load-mass switches; ``fast``: the compiled fast path for the law, the
    compensation stage's predictor and the held steps of a sampled loop (the same results; the
    continuous loop stays plain)."""
    sampled = sc.control_rate is not None
    sim = scenario_simulator(sc, fast=fast and sampled)
    trace = Trace(sc.vehicle.link_length, sim.true_state)
    if sc.control_rate is None:
        _run_continuous(sc, sim, TickTee(trace, recorder), events)
    else:
        timing = LoopTiming(sc.control_rate, sc.torque_rate)
        stage = None if sc.compensation is None else Compensator(
            sc.compensation, timing.period, timing.period / timing.sub_ticks, predictor_kernels(fast, sc.compensation))
        run_loop(ScenarioScript(sc, events, fast), sim, timing, estimator=sc.estimator,
                 recorder=TickTee(trace, recorder), record_final=True, compensator=stage)
    return ScenarioResult(summarize(trace, sc.disturbance, sim), trace)


def _run_continuous(sc: Scenario, sim: SimulatedVehicle, recorder: TickTee, emit: EventSink) -> None:
    """The paper's continuous closed loop (a simulator-only special case of the loop): the law
    in every Runge-Kutta stage and b_hat integrated as a state, recorded every step."""
    ctrl = DecoupledController(sc.vehicle, sc.gains)
    ref = sc.reference
    events = list(sc.events)
    out_step = sc.continuous_step
    n = round(sc.duration / out_step)

    def feedback(t: float, state: VehicleState, b_hat: float) -> tuple[Command, float]:
        o = ctrl.evaluate(state, ref.sample(t), b_hat)
        rate = o.dist_est_rate
        assert not isinstance(rate, tuple), "the continuous loop runs the thrust model (continuous_problem)"
        return o.command, (rate if sc.estimator else 0.0)

    dist_est = 0.0
    for k in range(n + 1):
        t = k * out_step
        while events and events[0].t <= t + 1e-9:
            ev = events.pop(0)
            old = sim.plant.vehicle.load_mass
            sim.set_load_mass(ev.load_mass)
            ctrl = ctrl.with_load_mass(ev.controller_load_mass)
            emit(MissionEvent(t, None, None, MassSwitched(old, ev.load_mass, controller=ev.controller_load_mass)))
        state = sim.state()
        rs = ref.sample(t)
        out = ctrl.evaluate(state, rs, dist_est)
        recorder.on_tick(t, "control", state, rs, out, dist_est, ctrl.vehicle.load_mass)
        if k < n:
            dist_est = sim.advance_closed_loop(out_step, feedback, dist_est)


SUMMARY_KEYS = (
    "t_pos_err_below_1cm_s", "t_pos_err_below_1mm_s", "t_link_err_below_1e-3_s", "t_link_err_below_1e-5_s",
    "t_dist_err_below_0.01_s", "t_dist_err_below_0.001_s", "final_pos_err_m", "final_link_err",
    "final_dist_est_N", "final_dist_est_vec_N", "peak_thrust_N", "peak_torque_Nm", "peak_rate_rad_s",
    "max_constraint_drift_m", "max_velocity_constraint_drift_m_s", "final_true_pos_err_m",
    "mean_true_pos_err_last_10s_m",
)
LAST_SECONDS = 10.0
"""The window [s] at the end of a run over which ``mean_true_pos_err_last_10s_m`` is averaged."""


def _mean_after(t: list[float], values: list[float], start: float) -> float:
    """The mean of the samples at or after ``start`` (all of them when the run is shorter)."""
    tail = [v for ti, v in zip(t, values, strict=True) if ti >= start - 1e-9]
    return sum(tail) / len(tail)


def summarize(trace: Trace, thrust_disturbance: float, sim: SimulatedVehicle) -> dict[str, Any]:
    """The metrics of spec §13 with the keys of ``SUMMARY_KEYS``."""
    t = trace.t
    dist_err = [abs(x - thrust_disturbance) for x in trace.dist_est]
    st: Callable[[list[float], float], float | None] = lambda e, thr: settling_time(t, e, thr)  # noqa: E731
    out: dict[str, Any] = {
        "t_pos_err_below_1cm_s": st(trace.pos_err, 1e-2),
        "t_pos_err_below_1mm_s": st(trace.pos_err, 1e-3),
        "t_link_err_below_1e-3_s": st(trace.link_err, 1e-3),
        "t_link_err_below_1e-5_s": st(trace.link_err, 1e-5),
        "t_dist_err_below_0.01_s": st(dist_err, 1e-2),
        "t_dist_err_below_0.001_s": st(dist_err, 1e-3),
        "final_pos_err_m": trace.pos_err[-1],
        "final_link_err": trace.link_err[-1],
        "final_dist_est_N": trace.dist_est[-1],
        "final_dist_est_vec_N": list(trace.dist_est_vec),
        "peak_thrust_N": max(trace.thrust),
        "peak_torque_Nm": max(trace.torque_norm),
        "peak_rate_rad_s": max(trace.rate_norm),
        "max_constraint_drift_m": sim.max_constraint_drift,
        "max_velocity_constraint_drift_m_s": sim.max_velocity_constraint_drift,
        "final_true_pos_err_m": trace.true_pos_err[-1],
        "mean_true_pos_err_last_10s_m": _mean_after(t, trace.true_pos_err, t[-1] - LAST_SECONDS),
    }
    assert tuple(out) == SUMMARY_KEYS
    return out
