"""Flying a mission: its state machine (:class:`aeromanip.mission.executor.MissionExecutor`) in the
control loop (:func:`aeromanip.mission.loop.run_loop`) on a vehicle — the built-in simulator by
default, or a MAVLink backend's mission adapter — and the mission's summary."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from aeromanip.controller.compensation import CompensationParams, Compensator, VehicleResponse
from aeromanip.controller.decoupled import (
    PLAIN_LAW,
    ControlOutput,
    DecoupledController,
    dist_est_along_thrust,
    dist_est_force,
)
from aeromanip.controller.types import Command, DistEst, RefSample, VehicleState
from aeromanip.controller.velocity_bias import VelocityBiasObserver
from aeromanip.mission.events import EventSink, MissionEvent
from aeromanip.mission.executor import MissionExecutor, MissionProgress, position_error
from aeromanip.mission.fast_compile import fast_path, predictor_kernels
from aeromanip.mission.loop import LoopHooks, LoopRun, LoopTiming, TickRecorder, TickTee, run_loop
from aeromanip.mission.mission_model import Mission
from aeromanip.mission.sim_setup import mission_simulator
from aeromanip.vehicles.simulator import SimulatedVehicle, rest_state
from aeromanip.vehicles.vehicle import Vehicle


class TrueErrorMonitor:
    """A tick recorder of the built-in simulator's truth: at every control tick, the true position's
    distance from the reference (:func:`~aeromanip.mission.executor.position_error`) into the
    current phase's and the mission's ``peak_true_pos_err_m`` (the lift-off wait's only into its
    phase's, as the executor counts the reported one). The executor sees the state as reported,
    ``state_delay`` late: at speed v that alone reads ``v state_delay`` of error, which a controller
    that compensates the delay shows although it flies on the reference (controller/compensation.md
    §7)."""

    def __init__(self, vehicle: SimulatedVehicle, executor: MissionExecutor) -> None:
        self.vehicle = vehicle
        self.executor = executor

    def on_tick(self, t: float, tick: str, state: VehicleState, ref: RefSample, out: ControlOutput,
                dist_est: DistEst, controller_load_mass: float, applied: Command | None = None) -> None:
        stats = self.executor.counted_phase
        if tick != "control" or stats is None:
            return
        prog = self.executor.progress
        err = position_error(self.vehicle.true_quad_pos, ref.quad_pos[0])
        stats.peak_true_pos_err_m = max(err, stats.peak_true_pos_err_m or 0.0)
        if stats.name != "liftoff":
            prog.peak_true_pos_err_m = max(err, prog.peak_true_pos_err_m or 0.0)


def mission_controller(mission: Mission, fast: bool = False) -> DecoupledController:
    """The controller with the empty gripper's parameters (the link law only with an actuated
    joint); ``fast``: the law compiled (``mission/fast_compile.py``, the same results)."""
    return DecoupledController(mission.vehicle.to_params(0.0), mission.gains(), link_control=not mission.vehicle.locked,
                               kernels=fast_path().law if fast else PLAIN_LAW)


def mission_compensation(mission: Mission, response: VehicleResponse | None = None) -> CompensationParams:
    """The compensation stage of a mission: the first-order lags, state delay and hold prediction
    of its ``control`` section, or ``response`` (an identified vehicle, ``--compensate``) with the
    hold prediction; within the vehicle's thrust and rate limits, led with the section's
    ``lead_time_constant``."""
    c, v = mission.control, mission.vehicle
    if response is None:
        response = VehicleResponse.first_order(c.rate_lag, c.thrust_lag, c.state_delay)
        hold = c.predict_hold
    else:
        hold = True
    return CompensationParams(response, hold, v.thrust_min, v.thrust_max, v.max_rate,
                              lead_time_constant=c.lead_time_constant)


@dataclass(frozen=True)
class MissionResult:
    """The summary (JSON-ready), the state machine's bookkeeping and every event, in order."""

    summary: dict[str, Any]
    progress: MissionProgress
    events: tuple[MissionEvent, ...]

    @property
    def exit_code(self) -> int:
        return 0 if self.summary["outcome"] == "success" else 1


def warm_fast_path(mission: Mission) -> None:
    """Call once every compiled kernel a flight of ``mission`` on the fast path uses (the law,
    the reference's phase sampler, the compensation stage's predictor): compiled, or loaded from
    the disk cache, here rather than at a real-time loop's first tick after arming."""
    controller = mission_controller(mission, fast=True)
    executor = MissionExecutor(mission, controller, 0.0, lambda _event: None, phase_sampler=fast_path().phase_sample,
                               ground_phase=True)  # fmt: skip
    state = rest_state(mission.world.home, (0.0, 0.0, 1.0), mission.vehicle.link_length)
    ref = executor.reference.sample(0.0)
    out = controller.evaluate(state, ref, controller.zero_dist_est())
    controller.link_torque_at(state, ref, controller.zero_dist_est(), out.internals.thrust_acc)
    predictor_kernels(True, mission_compensation(mission))


def run_mission(
    mission: Mission,
    vehicle: Vehicle | None = None,
    *,
    seed: int | None = None,
    recorder: TickRecorder | None = None,
    events: EventSink | None = None,
    hooks: LoopHooks | None = None,
    backend: str = "sim",
    lift_check: bool | None = None,
    compensation: CompensationParams | None = None,
    fast: bool = False,
) -> MissionResult:
    """Fly ``mission`` on ``vehicle`` (default: the built-in simulator seeded with ``seed``) until
    it lands or aborts.

    ``recorder`` gets every tick, ``events`` every mission event; ``hooks`` are the loop's stop
    check (a MAVLink flight's failsafes: a reason ends the run at once, aborted) and pacing;
    ``lift_check``: confirm each grasp by lifting (default: as ``profile.grasp_confirmation`` and
    the vehicle say, :func:`confirms_by_lifting`); ``compensation``: the compensation stage
    (default: the mission's, :func:`mission_compensation`); ``fast``: the compiled fast path for
    the law, the compensation stage's predictor and (for the default simulator) its held steps,
    with the same results."""
    if vehicle is None:
        vehicle = mission_simulator(mission, seed, fast=fast)
    if lift_check is None:
        lift_check = confirms_by_lifting(mission, vehicle)
    seen: list[MissionEvent] = []

    def emit(event: MissionEvent) -> None:
        seen.append(event)
        if events is not None:
            events(event)

    ground_phase = hooks is not None and hooks.airborne is not None
    executor = MissionExecutor(mission, mission_controller(mission, fast), vehicle.time, emit, lift_check=lift_check,
                               gripper_reports_state=vehicle.reports_gripper_state,
                               phase_sampler=fast_path().phase_sample if fast else None, ground_phase=ground_phase)
    timing = LoopTiming(mission.control.rate_hz, mission.control.torque_rate_hz)
    params = compensation if compensation is not None else mission_compensation(mission)
    if isinstance(vehicle, SimulatedVehicle):
        recorder = TickTee(TrueErrorMonitor(vehicle, executor), recorder)
    run = run_loop(executor, vehicle, timing, recorder=recorder, hooks=hooks,
                   velocity_bias=VelocityBiasObserver(mission.control.velocity_bias_bandwidth),
                   compensator=Compensator(params, timing.period, timing.period / timing.sub_ticks,
                                           predictor_kernels(fast, params)))
    summary = summarize(mission, executor.progress, run, backend,
                        seed if seed is not None else mission.simulator.seed)
    return MissionResult(summary, executor.progress, tuple(seen))


def confirms_by_lifting(mission: Mission, vehicle: Vehicle) -> bool:
    """Whether grasps are confirmed by the lift check: with ``grasp_confirmation: lift``, or with
    ``auto`` on a vehicle whose gripper reports no state."""
    mode = mission.profile.grasp_confirmation
    return mode == "lift" or (mode == "auto" and not vehicle.reports_gripper_state)


def outcome_of(progress: MissionProgress) -> tuple[str, str | None]:
    """The mission's outcome (success, failed, aborted) and its reason (None on success)."""
    if progress.aborted:
        return "aborted", progress.reason
    missed = [o for o in progress.objects if not o.placed]
    if missed:
        names = ", ".join(o.name for o in missed)
        return "failed", f"not placed within tolerance: {names}"
    if not progress.landed:
        return "failed", progress.reason or "the vehicle did not land"
    return "success", None


def summarize(mission: Mission, progress: MissionProgress, run: LoopRun, backend: str,
              seed: int | None) -> dict[str, Any]:
    """The mission summary (JSON-ready; only ``wall_time_s`` depends on the machine)."""
    outcome, reason = outcome_of(progress)
    return {
        "mission": mission.name,
        "backend": backend,
        "seed": seed,
        "outcome": outcome,
        "reason": reason,
        "landed": progress.landed,
        "objects": [
            {"name": o.name, "target": o.target, "placed": o.placed, "placement_error_m": o.placement_error_m,
             "grasp_attempts": o.grasp_attempts}
            for o in progress.objects
        ],
        "gate_pauses": len(progress.gate_pauses),
        "gate_pause_events": [
            {"phase": g.phase, "task": g.task, "start_s": g.start_s, "end_s": g.end_s, "peak_error_m": g.peak_error_m}
            for g in progress.gate_pauses
        ],
        "phases": [
            {"name": p.name, "task": p.task, "start_s": p.start_s, "end_s": p.end_s,
             "duration_s": None if p.end_s is None else p.end_s - p.start_s,
             "peak_pos_err_m": p.peak_pos_err_m, "rms_pos_err_m": p.rms_pos_err_m,
             "peak_true_pos_err_m": p.peak_true_pos_err_m}
            for p in progress.phases
        ],
        "peak_pos_err_m": progress.peak_pos_err_m,
        "peak_true_pos_err_m": progress.peak_true_pos_err_m,
        "final_dist_est_N": dist_est_along_thrust(run.dist_est, run.thrust_dir),
        "final_dist_est_vec_N": list(dist_est_force(run.dist_est, run.thrust_dir)),
        "peak_thrust_N": run.peaks.thrust,
        "peak_torque_Nm": run.peaks.torque,
        "peak_rate_rad_s": run.peaks.rate,
        "sim_time_s": run.duration_s,
        "wall_time_s": run.wall_time_s,
    }
