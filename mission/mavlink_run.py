"""The MAVLink run path of ``aeromanip run --backend mavlink|mavsdk``: connect, pre-flight checks,
arm (only with ``--arm``), fly the mission's state machine with the same controller, loop and log
as the simulator, watch the failsafes every tick, and hand the vehicle back safely.

The pieces:

- the vehicle is a backend behind :class:`vehicles.mavlink.mission_vehicle.MissionVehicle` (the
  Vehicle protocol, non-blocking actions the loop starts and polls); the loop's stop check is
  :class:`vehicles.mavlink.failsafe.FailsafeMonitor`, whose trip this module turns into a
  :class:`mission.events.FailsafeFired` event.
- :class:`MavlinkRun`: how to fly (backend, link, rate, whether to configure and arm, a fault to
  inject for a failsafe dry run: :class:`InjectedFault`), typed;
  :func:`fly_mission`: the whole sequence, reporting through an event sink (the mission's events
  and :class:`mission.events.Notice` lines); ``mission/app`` calls it from the ``run`` options.
"""

from __future__ import annotations

import signal
from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Any, Literal, Protocol

from aeromanip.controller.types import Command, VehicleState
from aeromanip.controller.vec3 import ZERO
from aeromanip.mission.errors import UserError
from aeromanip.mission.events import EventSink, FailsafeFired, Landed, MissionEvent, Notice, PhaseStarted
from aeromanip.mission.executor import PHASE_NAMES, tip_fence_floor
from aeromanip.mission.fast_compile import numba_available
from aeromanip.mission.loop import LoopHooks, TickRecorder
from aeromanip.mission.mission_model import Mission
from aeromanip.mission.runner import confirms_by_lifting, mission_compensation, run_mission, warm_fast_path
from aeromanip.vehicles.mavlink.autopilot import AutopilotName
from aeromanip.vehicles.mavlink.backend import MavlinkBackend, MavlinkConfig, SafeAction, VehicleError
from aeromanip.vehicles.mavlink.failsafe import FailsafeCause, FailsafeLimits, FailsafeMonitor, FailsafeTrip
from aeromanip.vehicles.mavlink.link import LinkError, link_load, parse_url
from aeromanip.vehicles.mavlink.mavsdk_backend import SIGNING_REFUSED, MavsdkVehicle
from aeromanip.vehicles.mavlink.mission_vehicle import MissionVehicle
from aeromanip.vehicles.mavlink.preflight import PreflightError, PreflightLimits
from aeromanip.vehicles.mavlink.pymavlink_backend import MavlinkVehicle

LOOP_STALL_PERIODS = 25
"""A control loop whose tick took this many periods (and at least LOOP_STALL_MIN_S, host time)
has stalled: well inside ArduPilot's GUID_TIMEOUT (3 s), half PX4's COM_OF_LOSS_T (1 s)."""
LOOP_STALL_MIN_S = 0.5
PREFLIGHT_WAIT_S = 30.0
"""Longest wait for the streams to become ready (the estimator can take ~30 s after boot)."""
LINK_LOAD_LIMIT = 0.8
GRASP_LIFT_M = 0.08
"""How far the lift check raises a grasp before judging it (no gripper state reported)."""
GRASP_LIFT_SPEED_M_S = 0.05
FAILSAFE_LANDING_WAIT_S = 45.0
"""How long [host s] the runner watches the autopilot land after a failsafe before it gives up
(the vehicle stays with the autopilot): PX4 SITL took 14.7 s from 2 m to "Disarmed by landing"."""


RunError = UserError  # a refusal before or during the connection: one line, exit code 2
BackendName = Literal["mavlink", "mavsdk"]
FAULT_KINDS = ("gcs-heartbeat-loss",)
"""The faults ``run --inject-fault`` knows: ``gcs-heartbeat-loss``, our ground-station heartbeats
stop while the setpoints, commands and telemetry go on (ArduCopter: FS_GCS_ENABLE after
FS_GCS_TIMEOUT; PX4: NAV_DLL_ACT after COM_DL_LOSS_T)."""


@dataclass(frozen=True)
class InjectedFault:
    """A fault the runner injects on its own side of the link, for a failsafe dry run: ``kind``
    (one of FAULT_KINDS) at the start of the first phase named ``phase`` (one of the executor's
    PHASE_NAMES). Invalid values raise ValueError naming the allowed ones."""

    kind: str
    phase: str

    def __post_init__(self) -> None:
        if self.kind not in FAULT_KINDS:
            raise ValueError(f"--inject-fault: unknown fault {self.kind!r} (known: {', '.join(FAULT_KINDS)})")
        if self.phase not in PHASE_NAMES:
            raise ValueError(f"--inject-fault: unknown phase {self.phase!r} (known: {', '.join(sorted(PHASE_NAMES))})")

    @classmethod
    def parse(cls, text: str) -> InjectedFault:
        """``KIND@PHASE``, e.g. ``gcs-heartbeat-loss@transport``."""
        kind, at, phase = text.partition("@")
        if not at:
            raise ValueError(f"--inject-fault: expected KIND@PHASE (e.g. gcs-heartbeat-loss@transport), got {text!r}")
        return cls(kind.strip(), phase.strip())


@dataclass(frozen=True)
class MavlinkRun:
    """How to fly a mission over MAVLink.

    backend: ``mavlink`` (pymavlink) or ``mavsdk``; url: the MAVLink URL
    (``vehicles.mavlink.link.parse_url``); rate_hz: control rate [Hz]; autopilot: the expected
    autopilot (None: from the heartbeat); signing_key: 32-byte MAVLink 2 key (pymavlink only);
    arm: arm and fly (without it only the pre-flight checks run); configure: set the parameters
    the pre-flight checks ask for; calibrate_level: calibrate the autopilot's level horizon before
    the pre-flight checks (the vehicle standing level; ``MavlinkBackend.calibrate_level``);
    inject_fault: a fault to inject in flight (pymavlink only).
    Invalid values raise ValueError (LinkError for the URL).
    """

    backend: BackendName
    url: str
    rate_hz: float = 50.0
    autopilot: AutopilotName | None = None
    signing_key: bytes | None = None
    arm: bool = False
    configure: bool = False
    inject_fault: InjectedFault | None = None
    calibrate_level: bool = False

    def __post_init__(self) -> None:
        if self.backend not in ("mavlink", "mavsdk"):
            raise ValueError(f"backend: expected mavlink or mavsdk, got {self.backend!r}")
        parse_url(self.url)
        if not self.rate_hz > 0.0:
            raise ValueError(f"rate: expected a positive number of Hz, got {self.rate_hz!r}")


class FlightLog(TickRecorder, Protocol):
    """The run's log as the flight writes it: every mission event, then the summary on close
    (None: the run did not finish)."""

    def on_event(self, event: MissionEvent) -> None: ...

    def close(self, summary: dict[str, Any] | None) -> None: ...


# -- limits from the mission ----------------------------------------------------------------------
def preflight_limits(mission: Mission) -> PreflightLimits:
    """The pre-flight limits: thrust margin with the heaviest object, the geofence, the battery."""
    v = mission.vehicle
    heaviest = v.quad_mass + v.tip_mass(mission.heaviest_object.mass)
    fence, safety = mission.world.geofence, mission.safety
    return PreflightLimits(heaviest_total_mass_kg=heaviest, geofence_min_enu=fence.min, geofence_max_enu=fence.max,
                           min_battery_fraction=safety.battery_min, max_state_age_s=safety.max_state_age,
                           max_hover_fraction=safety.max_hover_fraction, home_enu=mission.world.home,
                           home_heading=mission.world.home_heading, ground_z=mission.world.ground_z)


def refusal(mission: Mission, backend: str, signed: bool, fault: InjectedFault | None = None) -> str | None:
    """Why this mission cannot fly over this backend (one line), or None."""
    if not mission.vehicle.locked:
        return (f"{mission.source}: vehicle.joint is {mission.vehicle.joint}: over MAVLink the joint must be locked "
                "(no standard MAVLink message carries a joint torque at the control rate)")
    if backend == "mavsdk" and signed:
        return SIGNING_REFUSED
    if backend == "mavsdk" and fault is not None:
        return (f"--inject-fault {fault.kind}: MAVSDK sends its own heartbeats from inside its library and cannot "
                "stop them; use --backend mavlink")
    return None


def failsafe_limits(mission: Mission, loop_stall_s: float) -> FailsafeLimits:
    """The per-tick failsafe limits from the mission: state age, loop stall [host s], battery,
    geofence, safe action."""
    fence = mission.world.geofence
    return FailsafeLimits(mission.safety.max_state_age, loop_stall_s, mission.safety.battery_min, fence.min, fence.max,
                          SafeAction(mission.safety.safe_action),
                          tip_fence_floor(fence.min[2], mission.world.ground_z))  # fmt: skip


def failsafe_event(trip: FailsafeTrip) -> FailsafeFired:
    """The mission event's payload of a failsafe trip."""
    action = "none" if trip.action is None else trip.action.value
    return FailsafeFired(trip.cause.value, trip.reason, action, trip.result, trip.details)


# -- the run -------------------------------------------------------------------------------------
def _watch_failsafe_landing(vehicle: MissionVehicle, notice: Callable[[str, str], None],
                            on_event: Callable[[MissionEvent], None]) -> bool:
    """After a failsafe's land command or the autopilot's own failsafe landing: wait for the
    autopilot's disarm (True), reporting it as the mission's ``landed`` event, or give up after
    FAILSAFE_LANDING_WAIT_S (False)."""
    notice("failsafe: the autopilot is landing; waiting for its disarm (Ctrl-C stops waiting)", "warning")
    try:
        waited = vehicle.await_autopilot_landing(FAILSAFE_LANDING_WAIT_S)
    except KeyboardInterrupt:
        waited = None
    if waited is None:
        notice("failsafe: the vehicle did not report disarmed; it stays with the autopilot", "error")
        return False
    notice(f"failsafe: landed and disarmed (watched for {waited:.1f} s)", "info")
    on_event(MissionEvent(vehicle.time, None, None, Landed()))
    return True


def _connect(backend: str, cfg: MavlinkConfig, loop_stall_s: float) -> MavlinkBackend:
    if backend == "mavsdk":
        return MavsdkVehicle.connect(cfg, loop_stall_s=loop_stall_s)
    return MavlinkVehicle.connect(cfg)


def _link_warning(url: str, rate_hz: float, signed: bool) -> str | None:
    ep = parse_url(url)
    if not ep.baud:
        return None
    load = link_load(rate_hz, ep.baud, signed)
    if load <= LINK_LOAD_LIMIT:
        return None
    return (f"warning: --rate {rate_hz:g} Hz needs {100 * load:.0f} % of a {ep.baud} baud link: it cannot keep up; "
            "lower --rate")


def fly_mission(mission: Mission, run: MavlinkRun, events: EventSink,
                open_log: Callable[[dict[str, Any]], FlightLog | None]) -> tuple[int, dict[str, Any] | None]:
    """Fly ``mission`` as ``run`` says; returns (exit code, summary or None when nothing flew).

    Refusals raise :class:`RunError` with one line. ``events`` receives the mission's events and
    the flight's :class:`Notice` lines; ``open_log(backend_settings)`` opens the run's log (a
        :class:`FlightLog`, or None for no log) once the vehicle is ready to arm.
    """

    def notice(message: str, level: str = "info") -> None:
        events(MissionEvent(0.0, None, None, Notice(level, message)))

    why = refusal(mission, run.backend, run.signing_key is not None, run.inject_fault)
    if why is not None:
        raise RunError(why)
    rate = run.rate_hz
    veh = mission.vehicle
    try:
        cfg = MavlinkConfig(url=run.url, mass_cal_kg=veh.quad_mass + veh.gripper_mass, link_length_m=veh.link_length,
                            autopilot=run.autopilot, rate_hz=rate, signing_key=run.signing_key, gravity=veh.gravity,
                            max_state_age_s=mission.safety.max_state_age)  # fmt: skip
    except ValueError as exc:
        raise RunError(str(exc)) from None
    warning = _link_warning(cfg.url, rate, cfg.signing_key is not None)
    if warning:
        notice(warning, "warning")
    stall_s = max(LOOP_STALL_MIN_S, LOOP_STALL_PERIODS / rate)
    # a compensated tick costs ~1.2 ms in Python, ~0.2 ms compiled (the same bits): compiled, and
    # warmed here, so that nothing compiles at the first tick after arming
    fast = mission_compensation(mission).active and numba_available()
    if fast:
        notice("compensation on: loading its compiled kernels (the first run after an install compiles them)")
        warm_fast_path(mission)
    try:
        backend = _connect(run.backend, cfg, stall_s)  # MAVSDK watchdog: host seconds
    except (LinkError, VehicleError) as exc:
        raise RunError(str(exc)) from None
    log = None
    try:
        cal = backend.calibration
        notice(f"connected: {backend.autopilot} on {cfg.url} ({run.backend}), mode {backend.mode}, hover thrust "
               f"{cal.hover_norm:.3f} ({backend.profile.hover_param}) = {cal.mass_cal_kg:.3f} kg, full thrust "
               f"{cal.max_thrust_n:.1f} N")  # fmt: skip
        if cal.max_thrust_n < veh.thrust_max:
            notice(f"warning: the calibration gives {cal.max_thrust_n:.1f} N at full throttle, below "
                   f"vehicle.thrust_max {veh.thrust_max:g} N: larger commands are clamped", "warning")  # fmt: skip
        limits = preflight_limits(mission)
        if run.configure:
            for line in backend.configure(limits):
                notice(f"configured: {line}")
        if run.calibrate_level:
            notice(backend.calibrate_level())
        report = backend.preflight(limits, PREFLIGHT_WAIT_S)
        for w in report.warnings:
            notice(f"pre-flight warning: {w.message}", "warning")
        for e in report.errors:
            notice(f"pre-flight: {e.message}", "warning")
        if not report.ok:
            fix = " (--configure sets the parameters)" if report.fixes else ""
            raise RunError(f"arming refused: {report.summary()}{fix}")
        if not run.arm:
            notice("pre-flight checks passed; not arming without --arm (nothing was flown)")
            return 0, None
        mission = replace(mission, control=replace(mission.control, rate_hz=rate, torque_rate_hz=None))
        vehicle = MissionVehicle(backend)
        lift_check = confirms_by_lifting(mission, vehicle)
        safe_action = SafeAction(mission.safety.safe_action)
        settings = {"url": cfg.url, "autopilot": backend.autopilot, "rate_hz": rate, "clock": "vehicle",
                    "hover_norm": cal.hover_norm, "mass_cal_kg": cal.mass_cal_kg, "signed": cfg.signing_key is not None,
                    "grasp_confirmation": "lift" if lift_check else mission.profile.grasp_confirmation}  # fmt: skip
        log = open_log(settings)

        pending_fault = [run.inject_fault] if run.inject_fault is not None else []

        def on_event(event: MissionEvent) -> None:
            events(event)
            if log is not None:
                log.on_event(event)
            if pending_fault and isinstance(event.payload, PhaseStarted) and event.phase == pending_fault[0].phase:
                on_event(MissionEvent(event.t, event.phase, event.task, Notice("warning", inject(pending_fault.pop()))))

        def inject(fault: InjectedFault) -> str:
            backend.stop_heartbeats()
            return (f"fault injected: {fault.kind} at the start of {fault.phase}: our heartbeats stopped, setpoints "
                    "and commands go on")

        monitor = FailsafeMonitor(vehicle, failsafe_limits(mission, stall_s))

        def failsafe_check(t: float, state: VehicleState) -> str | None:
            reported = monitor.tripped is not None
            trip = monitor.check(state)
            if trip is None:
                return None
            if not reported:
                on_event(MissionEvent(t, None, None, failsafe_event(trip)))
            return f"failsafe ({trip.cause.value}): {trip.reason}"

        backend.enter_control_mode(Command(0.0, ZERO))
        try:
            backend.arm(limits)
        except PreflightError as exc:
            backend.failsafe(SafeAction.LAND)
            raise RunError(str(exc)) from None
        notice(f"armed in {backend.mode}; flying at {rate:g} Hz (Ctrl-C: {mission.safety.safe_action})")
        previous = signal.signal(signal.SIGINT, monitor.interrupt)
        try:
            hooks = LoopHooks(stop_check=failsafe_check, airborne=lambda: not backend.in_ground_phase,
                              hover_thrust=backend.measured_hover_n)
            result = run_mission(mission, vehicle, recorder=log, events=on_event, backend=run.backend,
                                 hooks=hooks, lift_check=lift_check, fast=fast)  # fmt: skip
        except KeyboardInterrupt:
            notice(backend.failsafe(safe_action), "error")
            raise
        finally:
            signal.signal(signal.SIGINT, previous)
        measured = backend.measured_hover_norm
        ground = backend.ground_phase_state
        if measured is not None:
            notice(f"take-off: hover thrust measured on the ground {measured:.3f}, calibration {cal.hover_norm:.3f} "
                   f"({100 * (measured / cal.hover_norm - 1):+.1f} %)")
        elif ground is not None and ground.lifted_off:
            notice(f"take-off: hover thrust not measured: the estimate wandered {ground.ground_spread_m:.3f} m and "
                   f"{ground.ground_speed_m_s:.2f} m/s while the vehicle stood; calibration {cal.hover_norm:.3f} kept")
        if backend.streaming and backend.health().armed:
            # the script ended in the air (an abort with hold) or the landing was not accepted
            notice(f"end of the run in the air: {backend.failsafe(safe_action)}", "warning")
        summary = dict(result.summary)
        trip = monitor.tripped
        autopilot_lands = trip is not None and trip.cause is FailsafeCause.AUTOPILOT
        if trip is not None and (trip.action is SafeAction.LAND or autopilot_lands) and not summary.get("landed"):
            summary["landed"] = _watch_failsafe_landing(vehicle, notice, on_event)
        summary["seed"] = None
        figures = vehicle.loop_figures()
        fired = None if monitor.tripped is None else failsafe_event(monitor.tripped).data()
        summary["link"] = {**figures, "reanchors": vehicle.reanchors, "failsafe": fired,
                           "torque_dropped": backend.torque_ignored}  # fmt: skip
        if figures:
            notice(f"control loop {figures['loop_rate_hz']:.1f} Hz over {run.backend}, tick interval median "
                   f"{figures['tick_interval_median_ms']:.2f} ms, jitter {figures['tick_interval_jitter_ms']:.2f} ms "
                   f"(std), {100 * figures['late_tick_fraction']:.1f} % late (vehicle time)")  # fmt: skip
        if log is not None:
            log.close(summary)
            log = None
        return result.exit_code, summary
    except (LinkError, VehicleError) as exc:
        raise RunError(str(exc)) from None
    finally:
        if log is not None:
            log.close(None)
        backend.close()

