"""The sampled-data control loop: one loop for missions and scenarios, for the built-in simulator
and the MAVLink backends.

At each control tick the loop reads the vehicle's state, lets its *director* (the mission's state
machine, :class:`aeromanip.mission.executor.MissionExecutor`, or a scenario's script,
:class:`aeromanip.mission.scenario_run.ScenarioScript`) update the reference and the controller,
carries out the vehicle actions the director asks for (grasp, release, land: started and polled,
never waited for), evaluates the law on the state at the tick, applies the command, and lets one
control period pass on the vehicle's clock (zero-order hold; b_hat advances one Euler step of its
vector field). With a torque rate k times the control rate the joint torque alone is recomputed at
k sub-ticks, with the b_hat of the tick; thrust and rate stay held. Time passes through
``vehicle.advance(dt)``: the simulator integrates, a real vehicle waits.

What differs between a simulated and a real flight are the loop's hooks: a per-tick stop check
(the MAVLink failsafes) and pacing (real time for a simulated run at ``--speed realtime``).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import partial
from typing import Protocol

from aeromanip.controller.compensation import CompensationMemory, Compensator
from aeromanip.controller.decoupled import ControlOutput, DecoupledController
from aeromanip.controller.references import Reference
from aeromanip.controller.types import Command, DistEst, RefSample, VehicleState
from aeromanip.controller.vec3 import Vec3, norm
from aeromanip.controller.velocity_bias import VelocityBiasEstimate, VelocityBiasObserver
from aeromanip.vehicles.vehicle import ActionOutcome, Vehicle, VehicleAction


class TickRecorder(Protocol):
    """Receives every controller evaluation the loop applies (a log writer, a trace)."""

    def on_tick(
        self, t: float, tick: str, state: VehicleState, ref: RefSample, out: ControlOutput,
        dist_est: DistEst, controller_load_mass: float, applied: Command | None = None,
    ) -> None: ...


class TickTee:
    """Hands every tick to several recorders."""

    def __init__(self, *recorders: TickRecorder | None) -> None:
        self.recorders = tuple(r for r in recorders if r is not None)

    def on_tick(self, t: float, tick: str, state: VehicleState, ref: RefSample, out: ControlOutput,
                dist_est: DistEst, controller_load_mass: float, applied: Command | None = None) -> None:
        for r in self.recorders:
            r.on_tick(t, tick, state, ref, out, dist_est, controller_load_mass, applied)


class Director(Protocol):
    """What the loop flies: the reference and the controller of each tick, and the vehicle
    actions to carry out.

    ``update(t, state, dist_est)`` advances the director to the tick (state at the tick, b_hat)
    and returns an action to start, or None; ``action_finished(t, outcome)`` hands it the outcome
    of the action it asked for and returns the next action, or None; ``stop(t, reason)`` ends the
    run at once (a failsafe has made the vehicle safe); ``lifted_off(t, state)`` tells it that a
    vehicle with a ground phase (``LoopHooks.airborne``) has lifted off; ``done`` is True when the
    run is over; ``take_dist_est_reset()`` returns, once, the force [N, world] the disturbance
    estimate is to stand for from this tick (a release hands back the estimate without the object
    and without what resting on the target taught it: controller/disturbance_force3.md §7), else
    None.
    """

    @property
    def reference(self) -> Reference: ...

    @property
    def controller(self) -> DecoupledController: ...

    @property
    def done(self) -> bool: ...

    def update(self, t: float, state: VehicleState, dist_est: DistEst) -> VehicleAction | None: ...

    def action_finished(self, t: float, outcome: ActionOutcome) -> VehicleAction | None: ...

    def stop(self, t: float, reason: str) -> None: ...

    def take_dist_est_reset(self) -> Vec3 | None: ...

    def lifted_off(self, t: float, state: VehicleState, state_delay: float = 0.0) -> None: ...


StopCheck = Callable[[float, VehicleState], "str | None"]
"""Per-tick check of a real vehicle (the failsafes), before anything else at the tick: a reason
ends the run at once; the check has already made the vehicle safe."""

Pacer = Callable[[float], None]
"""Called after every tick with the vehicle time elapsed since the start [s]: waits as needed."""


class RealTimePacer:
    """Keeps a simulated run in step with the wall clock (``--speed realtime``)."""

    def __init__(self) -> None:
        self._wall0 = time.perf_counter()

    def __call__(self, elapsed: float) -> None:
        lag = elapsed - (time.perf_counter() - self._wall0)
        if lag > 0:
            time.sleep(lag)


@dataclass(frozen=True)
class LoopTiming:
    """control_rate [Hz]; torque_rate [Hz] (None: the torque is held with the rest)."""

    control_rate: float
    torque_rate: float | None = None

    @property
    def period(self) -> float:
        return 1.0 / self.control_rate

    @property
    def sub_ticks(self) -> int:
        return 1 if self.torque_rate is None else round(self.torque_rate / self.control_rate)


@dataclass(frozen=True)
class TickResult:
    """The state (as the law saw it), references and output at the control tick, and the
    disturbance estimate for the next tick."""

    t: float
    state: VehicleState
    ref: RefSample
    out: ControlOutput
    next_dist_est: DistEst
    compensation: CompensationMemory | None = None


def control_tick(
    vehicle: Vehicle,
    ctrl: DecoupledController,
    reference: Reference,
    dist_est: DistEst,
    timing: LoopTiming,
    estimator: bool = True,
    recorder: TickRecorder | None = None,
    state: VehicleState | None = None,
    correct: Callable[[VehicleState], VehicleState] | None = None,
) -> TickResult:
    """Evaluate, apply, and let one control period pass (with torque sub-ticks).

    ``state``: the state at the tick as the law is to see it (default: the vehicle's);
    ``correct``: the pre-stage applied to the sub-ticks' states (the velocity-bias correction)."""
    t = vehicle.time
    if state is None:
        state = vehicle.state()
    rs = reference.sample(t)
    out = ctrl.evaluate(state, rs, dist_est)
    held = out.command
    vehicle.apply(held)
    if recorder is not None:
        recorder.on_tick(t, "control", state, rs, out, dist_est, ctrl.vehicle.load_mass, vehicle.applied_command)
    next_est = ctrl.advance_dist_est(dist_est, out.dist_est_rate, timing.period) if estimator else dist_est
    n = timing.sub_ticks
    sub = timing.period / n
    vehicle.advance(sub)
    for j in range(1, n):
        ts = t + j * sub
        st = vehicle.state() if correct is None else correct(vehicle.state())
        rj = reference.sample(ts)
        oj = ctrl.evaluate(st, rj, dist_est)
        cmd = Command(held.thrust, held.quad_rate, oj.command.link_torque)
        vehicle.apply(cmd)
        if recorder is not None:
            recorder.on_tick(ts, "torque", st, rj, ControlOutput(cmd, oj.dist_est_rate, oj.internals),
                             dist_est, ctrl.vehicle.load_mass, vehicle.applied_command)
        vehicle.advance(sub)
    return TickResult(t, state, rs, out, next_est)


def compensated_tick(
    vehicle: Vehicle,
    ctrl: DecoupledController,
    reference: Reference,
    dist_est: DistEst,
    timing: LoopTiming,
    compensator: Compensator,
    memory: CompensationMemory | None,
    estimator: bool = True,
    recorder: TickRecorder | None = None,
    state: VehicleState | None = None,
    correct: Callable[[VehicleState], VehicleState] | None = None,
) -> TickResult:
    """:func:`control_tick` through the compensation stage (controller/compensation.md): the law
    runs on the state predicted to the instant its command is meant for, with the reference there,
    its thrust and rate are led through the vehicle's responses, and the stage's ``memory`` learns
    every command the vehicle applied, when. The recorder gets the state as reported (after
    ``correct``), the reference at the tick and the command sent."""
    t = vehicle.time
    if state is None:
        state = vehicle.state()
    locked = not ctrl.link_control
    sub = timing.period / timing.sub_ticks
    pred = compensator.predict(memory, state, t, ctrl.vehicle, locked, dist_est, torque_hold=sub)
    law = ctrl.evaluate(pred.state, reference.sample(pred.t_law), dist_est)
    torque = None
    if pred.torque_state is not None and pred.t_torque is not None:
        torque = ctrl.link_torque_at(pred.torque_state, reference.sample(pred.t_torque), dist_est,
                                     law.internals.thrust_acc)
    held = compensator.lead(pred, law.command, torque)
    vehicle.apply(held)
    applied = vehicle.applied_command
    memory = compensator.remember(memory, pred, applied or held)
    out = ControlOutput(held, law.dist_est_rate, law.internals)
    rs = reference.sample(t)
    if recorder is not None:
        recorder.on_tick(t, "control", state, rs, out, dist_est, ctrl.vehicle.load_mass, applied)
    next_est = ctrl.advance_dist_est(dist_est, law.dist_est_rate, timing.period) if estimator else dist_est
    vehicle.advance(sub)
    for j in range(1, timing.sub_ticks):
        ts = t + j * sub
        st = vehicle.state() if correct is None else correct(vehicle.state())
        pj = compensator.predict(memory, st, ts, ctrl.vehicle, locked, dist_est, compensator.torque_offset(sub))
        oj = ctrl.evaluate(pj.state, reference.sample(pj.t_law), dist_est)
        cmd = Command(held.thrust, held.quad_rate, oj.command.link_torque)
        vehicle.apply(cmd)
        memory = compensator.remember(memory, pj, vehicle.applied_command or cmd, False)
        if recorder is not None:
            recorder.on_tick(ts, "torque", st, reference.sample(ts), ControlOutput(cmd, oj.dist_est_rate, oj.internals),
                             dist_est, ctrl.vehicle.load_mass, vehicle.applied_command)
        vehicle.advance(sub)
    return TickResult(t, state, rs, out, next_est, memory)


@dataclass
class Peaks:
    """The largest commanded thrust [N], joint torque norm [N m] and rate norm [rad/s] of the
    control ticks."""

    thrust: float = 0.0
    torque: float = 0.0
    rate: float = 0.0

    def add(self, command: Command) -> None:
        self.thrust = max(self.thrust, command.thrust)
        self.rate = max(self.rate, norm(command.quad_rate))
        self.torque = max(self.torque, norm(command.link_torque))


@dataclass(frozen=True)
class LoopHooks:
    """What a real vehicle adds to the loop: the per-tick stop check (failsafes), pacing, and
    ``airborne`` for a vehicle whose take-off starts with a ground phase of its own (the MAVLink
    backends: thrust ramp, the attitude it stands at): False until it has lifted off. Until then the
    controller's commands are not flown, so at lift-off the loop restarts the disturbance
    estimate, from the hover thrust the ground phase measured (``hover_thrust`` [N], None: not
    measured; :meth:`DecoupledController.dist_est_for_hover`) or else from zero, and tells the
    director (:meth:`Director.lifted_off`, with the compensation stage's state delay). A
    compensation stage's memory is kept: it learned what the vehicle applied, the ground phase's
    thrust and no rates."""

    stop_check: StopCheck | None = None
    pace: Pacer | None = None
    airborne: Callable[[], bool] | None = None
    hover_thrust: Callable[[], float | None] | None = None


@dataclass
class LoopRun:
    """What the loop measured: the peaks of the commands, the vehicle time it ran [s], its wall
    time [s], the final disturbance estimate (b_hat [N], or d_hat [N, world] with ``force3``)
    and the thrust direction of the last state."""

    peaks: Peaks = field(default_factory=Peaks)
    duration_s: float = 0.0
    wall_time_s: float = 0.0
    dist_est: DistEst = 0.0
    thrust_dir: tuple[float, float, float] = (0.0, 0.0, 1.0)


def _carry_out(director: Director, vehicle: Vehicle, t: float, action: VehicleAction | None) -> bool:
    """Start ``action`` and every action its outcome leads to, as long as they finish at once;
    True when one is still running."""
    while action is not None:
        vehicle.start_action(action)
        outcome = vehicle.action_outcome()
        if outcome is None:
            return True
        action = director.action_finished(t, outcome)
    return False


def run_loop(
    director: Director,
    vehicle: Vehicle,
    timing: LoopTiming,
    *,
    estimator: bool = True,
    recorder: TickRecorder | None = None,
    hooks: LoopHooks | None = None,
    record_final: bool = False,
    velocity_bias: VelocityBiasObserver | None = None,
    compensator: Compensator | None = None,
) -> LoopRun:
    """Fly ``director`` on ``vehicle`` until it is done (or a stop check ends the run).

    ``estimator``: integrate the disturbance estimate (else it stays 0); ``record_final``: evaluate
    the law once more on the final state and record it (not applied: a scenario's last sample);
    ``velocity_bias``: the observer that removes a constant bias from the reported velocity before
    the law sees the state (controller/velocity_bias.md; off by default); ``compensator``: the
    compensation stage after it (controller/compensation.md, :func:`compensated_tick`; off by
    default, or when it has nothing configured)."""
    hooks = hooks if hooks is not None else LoopHooks()
    observer = velocity_bias if velocity_bias is not None and velocity_bias.enabled else None
    bias: VelocityBiasEstimate | None = None
    wall0 = time.perf_counter()
    t0 = vehicle.time
    run = LoopRun()
    dist_est = director.controller.zero_dist_est()
    pending = False
    correct: Callable[[VehicleState], VehicleState] | None = None
    stage = compensator if compensator is not None and compensator.active else None
    memory: CompensationMemory | None = None
    on_ground = hooks.airborne is not None
    while True:
        t = vehicle.time
        state = vehicle.state()
        if observer is not None:
            bias = observer.initial(state) if bias is None else observer.update(bias, state, timing.period)
            state = observer.corrected(state, bias)
            correct = partial(observer.corrected, est=bias)
        if hooks.stop_check is not None:
            reason = hooks.stop_check(t, state)
            if reason is not None:
                director.stop(t, reason)
                break
        if on_ground and hooks.airborne is not None and hooks.airborne():
            on_ground = False
            hover = None if hooks.hover_thrust is None else hooks.hover_thrust()
            # the estimate integrated errors the vehicle could not fly: restart it. The stage's
            # memory stays: it holds what the ground phase flew (its thrust, no rates), which is
            # what the prediction over the state delay needs; the take-off starts where that
            # prediction puts the vehicle, not where the late state had it
            ctrl = director.controller
            dist_est = ctrl.zero_dist_est() if hover is None else ctrl.dist_est_for_hover(hover)
            director.lifted_off(t, state, 0.0 if stage is None else stage.params.response.state_delay)
        if pending:
            outcome = vehicle.action_outcome()
            if outcome is not None:
                pending = _carry_out(director, vehicle, t, director.action_finished(t, outcome))
        action = director.update(t, state, dist_est)
        if action is not None:
            pending = _carry_out(director, vehicle, t, action)
        reset = director.take_dist_est_reset()
        if reset is not None:
            dist_est = director.controller.dist_est_for_force(dist_est, reset, state.thrust_dir)
        if director.done:
            if record_final:
                ref = director.reference.sample(t)
                out = _final_output(director.controller, director.reference, state, t, dist_est, stage, memory)
                run.peaks.add(out.command)
                run.thrust_dir = state.thrust_dir
                if recorder is not None:
                    recorder.on_tick(t, "control", state, ref, out, dist_est, director.controller.vehicle.load_mass)
            break
        if stage is None:
            tick = control_tick(vehicle, director.controller, director.reference, dist_est, timing, estimator,
                                recorder, state, correct)
        else:
            tick = compensated_tick(vehicle, director.controller, director.reference, dist_est, timing, stage,
                                    memory, estimator, recorder, state, correct)
            memory = tick.compensation
        dist_est = tick.next_dist_est
        run.peaks.add(tick.out.command)
        run.thrust_dir = state.thrust_dir
        if hooks.pace is not None:
            hooks.pace(vehicle.time - t0)
    run.duration_s = vehicle.time - t0
    run.wall_time_s = time.perf_counter() - wall0
    run.dist_est = dist_est
    return run


def _final_output(ctrl: DecoupledController, reference: Reference, state: VehicleState, t: float, dist_est: DistEst,
                  stage: Compensator | None, memory: CompensationMemory | None) -> ControlOutput:
    """The law's output on the final state, as the loop would send it (not applied)."""
    if stage is None:
        return ctrl.evaluate(state, reference.sample(t), dist_est)
    pred = stage.predict(memory, state, t, ctrl.vehicle, not ctrl.link_control, dist_est)
    law = ctrl.evaluate(pred.state, reference.sample(pred.t_law), dist_est)
    return ControlOutput(stage.lead(pred, law.command), law.dist_est_rate, law.internals)
