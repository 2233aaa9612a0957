"""The pick-and-place state machine (the paper's Sec. VI-B).

Phases: take off → go to above the object (cruise altitude) → hover → descend with the tolerance
gate → grasp → re-compute the centre of mass → ascend → transport → hover → descend with the gate
→ release → re-compute → ascend → next task … → return home → hover → land.

Each phase is a C^3 rest-to-rest reference in its own progress variable, so the reference and
its derivatives up to order 3 are continuous across every boundary; the gate and an abort slow
that progress smoothly (:class:`aeromanip.mission.trajectory.TimeWarp`). The script of phases
is a generator: the code between two ``yield``s runs at the phase boundary (grasp, release, mass
switch), which keeps the mission's logic in one readable place. It yields phases to fly and
vehicle actions to carry out (grasp, release); the loop (:mod:`aeromanip.mission.loop`) starts
an action on the vehicle and sends its outcome back, at once in the simulator or ticks later on a
real vehicle, while the control loop goes on. The executor never calls the vehicle.
"""

from __future__ import annotations

import math
import statistics
from collections import deque
from collections.abc import Generator
from dataclasses import dataclass, field, replace

from aeromanip.controller.decoupled import DecoupledController, dist_est_force
from aeromanip.controller.types import DistEst, RefSample, VehicleState
from aeromanip.controller.vec3 import E3, ZERO, Vec3, axpy, norm, scale, sub
from aeromanip.mission.events import (
    Aborted,
    EventSink,
    GatePaused,
    GateResumed,
    GraspAttempted,
    GraspChecked,
    GraspFinished,
    Landed,
    LiftedOff,
    MassSwitched,
    MissionEvent,
    Notice,
    Payload,
    PhaseStarted,
    Released,
)
from aeromanip.mission.mission_model import FENCE_TOLERANCE, Mission, ObjectSpec, box_contains
from aeromanip.mission.phase_reference import FixedDirection, Phase, PhaseReference, PhaseSampler
from aeromanip.mission.trajectory import DirectionBlend, Segment, launch, segment_duration
from aeromanip.vehicles.vehicle import GRASP, LAND, RELEASE, ActionKind, ActionOutcome, VehicleAction

ScriptStep = Phase | VehicleAction
"""What the phase script yields: a phase to fly, or an action whose outcome it is sent back."""

# Resume a paused descent once the error is back below this fraction of the gate tolerance.
GATE_RESUME_FRACTION = 0.9
# Longest a phase may run past its nominal duration (gate pauses) before the mission aborts [s].
PHASE_OVERRUN_LIMIT = 30.0
# Height of the link tip above the surface when an abort lands [m].
LANDING_TIP_CLEARANCE = 0.03
# Longest wait for the vehicle to report the landing done (disarmed) after the land phase [s]:
# PX4 SITL disarms 1.6-11.6 s after NAV_LAND (its land detector), ArduPilot 1.0-3.7 s.
LANDING_WAIT = 15.0
# Height of the ascent before a grasp is retried [m].
RETRY_ASCENT = 0.3
# A release hold whose gate has stayed shut this long [s] (the load resting outside the placement
# tolerance: friction holds it, the vehicle resting on it cannot close the error) lifts the load
# PLACE_RETRY_LIFT [m] and places it again, PLACE_RETRIES times; then it releases where it is and
# the placement test judges (PX4 over the bridge: a box touched down 5.07 cm off, the gate waited
# 30 s and the mission aborted holding it).
PLACE_GATE_WAIT = 5.0
PLACE_RETRY_LIFT = 0.05
PLACE_RETRIES = 2
# For its first PLACE_TIGHT_WAIT [s] past its nominal duration the release hold's gate holds the
# load to PLACE_TIGHT_FRACTION of the target's placement tolerance, so that the release is commanded
# while the link tip is over the target: over the bridge the box resting on the pad moved 1 -> 4.7 cm
# in the last second before a release at the tolerance's edge (the vehicle drags it; the gusts near
# the ground move the tip 2-6 cm within a second), after 0.9 cm a moment before. Then the whole
# tolerance (and the re-placement above).
PLACE_TIGHT_FRACTION = 0.4
PLACE_TIGHT_WAIT = 3.0
# Longest link-direction blend at the start of a phase [s].
DIRECTION_BLEND_TIME = 2.0
# Grasp confirmation by lifting (a vehicle that reports no gripper state): height [m] and speed
# [m/s] of the slow lift after the mass switch, and the share of the object's weight (capped at
# the estimator's range) by which b_hat may move before the grasp counts as missed.
LIFT_CHECK_HEIGHT = 0.08
LIFT_CHECK_SPEED = 0.04
LIFT_CHECK_FRACTION = 0.5
# Vertical position error [m] that ends the lift at once as a miss (the mass switch alone moves it a
# few cm; a missed grasp with the mass switched up climbs). Vertical only: a gust near the ground
# moved a held box 10 cm sideways within 0.2 s over the bridge on PX4, and the check dropped it.
LIFT_CHECK_MAX_ERROR = 0.1
# The lift check cannot confirm a grasp whose decision bound (half the object's weight) is within
# this many standard deviations of the estimate's vertical component over the last
# LIFT_CHECK_NOISE_WINDOW seconds before the grasp: the grasp then counts as missed.
LIFT_CHECK_NOISE_FACTOR = 3.0
LIFT_CHECK_NOISE_WINDOW = 2.0  # s
# Time held at the grasp point for the gripper to close before the mass switch [s].
LIFT_CHECK_GRIPPER_WAIT = 0.35
# Longest wait on the ground for a vehicle with a ground phase to lift off [s] (then: abort).
LIFTOFF_WAIT = 30.0
# Bound on the lift-off acceleration [m/s^2] the take-off reference starts at (its norm is clipped to it).
LAUNCH_MAX_START_ACC = 3.0
# The lift-off acceleration the take-off reference starts with is the reported velocity's change
# over at least this long before the lift-off [s] (the ground phase has cut its thrust by then:
# ArduCopter SITL was handed over at 1.2 m/s decelerating ~1.3 m/s^2; a reference starting at zero
# acceleration left it 5.4 cm below it 1 s later).
LAUNCH_ACC_WINDOW = 0.1
# A mission that has not ended after this many seconds beyond its nominal length is aborted.
MISSION_OVERRUN_LIMIT = 300.0
# How far below the ground the link tip may be reported before it counts as leaving the geofence
# [m]: the gripper is meant to touch what lies on the ground, and a tip (or the object it holds)
# resting on it reads a little below it (the estimate's error, the contact's give: -0.03 m on PX4
# SIH over the bridge), so a fence floor at the ground is, for the tip, the ground less this.
TIP_BELOW_GROUND_ALLOWANCE = 0.05
PHASE_NAMES = frozenset({
    "liftoff", "takeoff", "goto_pick", "hover", "descend_pick", "grasp", "grasp_wait", "lift_check", "retry_ascend",
    "recompute_cm", "ascend", "transport", "descend_place", "release", "place_lift", "return_home", "land",
    "abort_hold", "abort_land",
})
"""Every phase name the executor's script can start (the ``phase`` of its events)."""


# -- the per-tick checks, on floats and tuples (the compiled path calls these same functions) --

SAFE = 0
QUAD_OUTSIDE_FENCE = 1
TIP_OUTSIDE_FENCE = 2
POSITION_ERROR_TOO_LARGE = 3
GATE_HOLDS = 0
GATE_PAUSES = 1
GATE_RESUMES = 2


def position_error(quad_pos: Vec3, ref_pos: Vec3) -> float:
    """||P - P*|| [m], the error the gate, the safety check and the statistics use."""
    return norm(sub(quad_pos, ref_pos))


def safety_breach(fence_min: Vec3, fence_max: Vec3, quad_pos: Vec3, load_pos: Vec3, err: float,
                  max_pos_err: float, tip_floor: float) -> int:
    """Which safety limit the tick breaks: :data:`SAFE`, :data:`QUAD_OUTSIDE_FENCE`,
    :data:`TIP_OUTSIDE_FENCE` (the link tip outside the fence's box with its floor at
    ``tip_floor`` [m], :func:`tip_fence_floor`) or :data:`POSITION_ERROR_TOO_LARGE` (checked in
    that order)."""
    if not box_contains(fence_min, fence_max, quad_pos, FENCE_TOLERANCE):
        return QUAD_OUTSIDE_FENCE
    if not box_contains((fence_min[0], fence_min[1], tip_floor), fence_max, load_pos, FENCE_TOLERANCE):
        return TIP_OUTSIDE_FENCE
    if err > max_pos_err:
        return POSITION_ERROR_TOO_LARGE
    return SAFE


def tip_fence_floor(fence_floor: float, ground_z: float) -> float:
    """The link tip's floor [m]: a fence floor at or below the ground ``ground_z`` becomes the
    ground less TIP_BELOW_GROUND_ALLOWANCE for the tip, if that is lower (a fence whose floor is
    the ground must not abort a gripper resting on it); a floor above the ground is kept."""
    if fence_floor > ground_z + FENCE_TOLERANCE:
        return fence_floor
    return min(fence_floor, ground_z - TIP_BELOW_GROUND_ALLOWANCE)


def gate_transition(paused: bool, err: float, tolerance: float, resume_fraction: float = GATE_RESUME_FRACTION) -> int:
    """The tolerance gate at a tick: :data:`GATE_PAUSES` (running, error above the tolerance),
    :data:`GATE_RESUMES` (paused, error back below ``resume_fraction`` of it) or :data:`GATE_HOLDS`."""
    if not paused:
        return GATE_PAUSES if err > tolerance else GATE_HOLDS
    return GATE_RESUMES if err <= resume_fraction * tolerance else GATE_HOLDS


def phase_complete(warp_target: float, progress: float, duration: float) -> bool:
    """Whether the phase is over: running (not slowed to a stop) and its progress at its duration."""
    return warp_target == 1.0 and progress >= duration - 1e-9


def phase_overrun(t: float, started: float, duration: float) -> bool:
    """Whether the phase has run PHASE_OVERRUN_LIMIT past its nominal duration."""
    return t - started > duration + PHASE_OVERRUN_LIMIT


def lift_mismatch(vertical_dist_est: float, before: float, bound: float, vertical_err: float) -> bool:
    """Whether the lift check sees a missed grasp: the estimate's vertical component moved by
    more than ``bound`` [N] from ``before``, or the vertical position error [m] exceeds
    LIFT_CHECK_MAX_ERROR."""
    return abs(vertical_dist_est - before) > bound or vertical_err > LIFT_CHECK_MAX_ERROR


def mission_overdue(t: float, deadline: float) -> bool:
    """Whether the mission has run past its deadline [s]."""
    return t > deadline


@dataclass
class PhaseStats:
    name: str
    task: int | None
    start_s: float
    end_s: float | None = None
    peak_pos_err_m: float = 0.0
    sum_sq_err: float = 0.0
    samples: int = 0
    peak_true_pos_err_m: float | None = None
    """The largest error of the true position (the built-in simulator's; None where the truth is
    not known): ``peak_pos_err_m`` is the reported state's, late and noisy as the vehicle sends it."""

    @property
    def rms_pos_err_m(self) -> float:
        return math.sqrt(self.sum_sq_err / self.samples) if self.samples else 0.0


@dataclass
class ObjectOutcome:
    name: str
    target: str
    placed: bool = False
    placement_error_m: float | None = None
    grasp_attempts: int = 0


@dataclass
class GatePause:
    phase: str
    task: int | None
    start_s: float
    end_s: float | None = None
    peak_error_m: float = 0.0


@dataclass
class MissionProgress:
    """Everything the summary needs, accumulated tick by tick."""

    phases: list[PhaseStats] = field(default_factory=list)
    objects: list[ObjectOutcome] = field(default_factory=list)
    gate_pauses: list[GatePause] = field(default_factory=list)
    aborted: bool = False
    reason: str | None = None
    landed: bool = False
    finished: bool = False
    peak_pos_err_m: float = 0.0
    peak_true_pos_err_m: float | None = None


def nominal_length(mission: Mission) -> float:
    """A generous bound on the mission's nominal length [s] (for the overrun abort)."""
    w, p = mission.world, mission.profile
    span = max(max(abs(a - b) for a, b in zip(w.geofence.min, w.geofence.max, strict=True)), 1.0)
    per_leg = 3.0 * span / min(p.cruise_speed, p.descent_speed) + 2.0 * p.hover_time + p.dwell_time
    return (6.0 * len(mission.tasks) + 4.0) * per_leg


@dataclass(frozen=True)
class PendingGrasp:
    """A grasp the lift check confirms, from its command on: sent at ``sent_s`` [s] with the
    estimate's vertical component ``before`` [N] and its ``noise`` (std over the window before)
    then; the object's ``tip_mass`` [kg] for task ``task``; ``switched``: the controller was told
    it carries the object (``LIFT_CHECK_GRIPPER_WAIT`` after the command, whether or not the
    gripper's acknowledgement has come: PX4 acknowledges 1.1 s after its output closed)."""

    sent_s: float
    before: float
    noise: float
    tip_mass: float
    task: int
    switched: bool = False


def liftoff_acceleration(samples: deque[tuple[float, Vec3]], t: float, velocity: Vec3) -> Vec3:
    """The acceleration [m/s^2] at lift-off (tick ``t``, reported ``velocity``): the velocity's change
    since the newest of ``samples`` (t, velocity) at least LAUNCH_ACC_WINDOW older; zero without one."""
    for ts, vs in reversed(samples):
        if t - ts >= LAUNCH_ACC_WINDOW:
            return scale(1.0 / (t - ts), sub(velocity, vs))
    return ZERO


def state_carried(state: VehicleState, acceleration: Vec3, seconds: float) -> VehicleState:
    """``state`` ``seconds`` [s] later, quadrotor and load moving together at constant
    ``acceleration`` [m/s^2] (the attitude kept): positions ``+ v s + a s^2 / 2``, velocities
    ``+ a s``; ``state`` itself for ``seconds`` 0."""
    if seconds == 0.0:
        return state
    if not seconds > 0.0:
        raise ValueError(f"state delay: expected >= 0 s, got {seconds}")
    half = 0.5 * seconds * seconds
    return VehicleState(axpy(half, acceleration, axpy(seconds, state.quad_vel, state.quad_pos)),
                        axpy(seconds, acceleration, state.quad_vel),
                        axpy(half, acceleration, axpy(seconds, state.load_vel, state.load_pos)),
                        axpy(seconds, acceleration, state.load_vel), state.attitude)


class MissionExecutor:
    """The mission's state machine, as the loop's director (:class:`aeromanip.mission.loop.Director`):
    call :meth:`update` at every control tick with the state at the tick and carry out the action
    it returns; hand the action's outcome to :meth:`action_finished`; read :attr:`reference` and
    :attr:`controller` for the tick."""

    def __init__(self, mission: Mission, controller: DecoupledController, t0: float, emit: EventSink,
                 lift_check: bool = False, gripper_reports_state: bool = True,
                 phase_sampler: PhaseSampler | None = None, ground_phase: bool = False) -> None:
        self.mission = mission
        self._sampler = phase_sampler
        """What samples the phases' references (:func:`~aeromanip.mission.phase_reference.phase_sample`,
        plain when None, or compiled)."""
        self.lift_check = lift_check
        self.ground_phase = ground_phase
        """The vehicle takes off through a ground phase of its own: the script waits at home
        ("liftoff") until :meth:`lifted_off`, then the take-off starts where the vehicle is, at
        its velocity and acceleration (:func:`aeromanip.mission.trajectory.launch`)."""
        self._liftoff_state: VehicleState | None = None
        self._liftoff_acc: Vec3 = ZERO
        self._ground_velocities: deque[tuple[float, Vec3]] = deque(maxlen=64)
        """(t, reported velocity) of the last ticks of the "liftoff" wait."""
        self.counted_phase: PhaseStats | None = None
        """The phase whose figures the last :meth:`update` counted its tick in (a phase that ended
        at that tick is no longer the last of ``progress.phases``)."""
        self.gripper_reports_state = gripper_reports_state
        """Whether a grasp's outcome says the gripper has closed (else only that it accepted)."""
        self.vertical_dist_est = 0.0
        """The disturbance estimate's vertical component [N] at the current tick (b_hat r_z, or
        d_hat_z with ``force3``), which the lift check reads."""
        window = max(2, round(LIFT_CHECK_NOISE_WINDOW * mission.control.rate_hz))
        self._recent_vertical: deque[float] = deque(maxlen=window)
        self._lift_watch: tuple[float, float] | None = None
        self._lift_failed = False
        self._place_again = False
        self._pending_grasp: PendingGrasp | None = None
        self._unloaded_vertical: float | None = None
        self._dist_force: Vec3 = ZERO
        """The disturbance estimate as a force [N, world] at the current tick."""
        self._air_force: Vec3 = ZERO
        """... at the start of the last descent to a grasp (in the air, without the object)."""
        self._air_force_held: Vec3 = ZERO
        """... at the start of the last descent to a placement (in the air, the object held)."""
        self._dist_est_reset: Vec3 | None = None
        self.controller = controller
        self._emit = emit
        self.progress = MissionProgress(objects=[ObjectOutcome(t.pick, t.place) for t in mission.tasks])
        self._locked = mission.vehicle.locked
        self._pos: Vec3 = mission.world.home
        self._dir: Vec3 = E3 if self._locked else mission.profile.link_dir.cruise
        self._t0 = self._t = t0
        self._state: VehicleState | None = None
        self._deadline = t0 + MISSION_OVERRUN_LIMIT + nominal_length(mission)
        self._stopped = False
        self._script: Generator[ScriptStep, ActionOutcome | None, None] = self._mission_script()
        self._aborting = False
        self._paused: GatePause | None = None
        self._stopping = False
        self._waiting: VehicleAction | None = None
        self._landing_since = 0.0
        self._phase_started = t0
        first = next(self._script)
        assert isinstance(first, Phase)
        self.reference = PhaseReference(first, t0, mission.world.home_heading, phase_sampler)
        self._begin(first, t0)

    def emit(self, t: float, phase: str | None, task: int | None, payload: Payload) -> None:
        self._emit(MissionEvent(t, phase, task, payload))

    # -- phase construction --------------------------------------------------------------------
    def _direction(self, phase_dir: Vec3, duration: float) -> DirectionBlend | FixedDirection:
        target = E3 if self._locked else phase_dir
        if norm(sub(target, self._dir)) < 1e-12:
            return FixedDirection(target)
        return DirectionBlend(self._dir, target, min(DIRECTION_BLEND_TIME, duration) if duration > 0 else 0.0)

    def _move(self, name: str, task: int | None, end: Vec3, speed: float, phase_dir: Vec3,
              gated: bool = False) -> Phase:
        duration = segment_duration(norm(sub(end, self._pos)), speed)
        dir_path = self._direction(phase_dir, duration)
        phase = Phase(name, task, Segment(self._pos, end, duration), dir_path, duration, gated)
        self._pos, self._dir = end, phase.end_dir
        return phase

    def _launch(self, end: Vec3, speed: float, phase_dir: Vec3) -> Phase:
        """The take-off from the lift-off state (position, velocity and acceleration) to ``end``."""
        st = self._liftoff_state
        assert st is not None
        path = launch(st.quad_pos, st.quad_vel, end, speed, LAUNCH_MAX_START_ACC, self._liftoff_acc)
        dir_path = self._direction(phase_dir, path.duration)
        phase = Phase("takeoff", None, path, dir_path, path.duration)
        self._pos, self._dir = end, phase.end_dir
        return phase

    def _hold(self, name: str, task: int | None, duration: float, phase_dir: Vec3, gated: bool = False) -> Phase:
        dir_path = self._direction(phase_dir, duration)
        phase = Phase(name, task, Segment(self._pos, self._pos, duration), dir_path, duration, gated)
        self._dir = phase.end_dir
        return phase

    # -- the script ----------------------------------------------------------------------------
    def _mission_script(self) -> Generator[ScriptStep, ActionOutcome | None, None]:
        m = self.mission
        prof = m.profile
        dirs = prof.link_dir
        home = m.world.home
        cruise = prof.cruise_altitude
        if self.ground_phase:
            yield self._hold("liftoff", None, LIFTOFF_WAIT, dirs.cruise)
            yield self._launch((home[0], home[1], cruise), prof.descent_speed, dirs.cruise)
        else:
            yield self._move("takeoff", None, (home[0], home[1], cruise), prof.descent_speed, dirs.cruise)
        for i, task in enumerate(m.tasks):
            obj = m.object(task.pick)
            target = m.target(task.place)
            outcome = self.progress.objects[i]
            grasp_at = m.grasp_point(obj)
            yield self._move("goto_pick", i, (grasp_at[0], grasp_at[1], cruise), prof.cruise_speed, dirs.cruise)
            if not self.gripper_reports_state:
                # a gripper that reports nothing may be closed already (PX4 closes its gripper at
                # arming): opened here, so that the grasp is a close on the object
                yield RELEASE
            yield self._hold("hover", i, prof.hover_time, dirs.descend)
            while True:
                self._air_force = self._dist_force  # settled in the air without the object
                yield self._move("descend_pick", i, grasp_at, prof.descent_speed, dirs.descend, gated=True)
                yield self._hold("grasp", i, prof.dwell_time, dirs.grasp, gated=True)
                outcome.grasp_attempts += 1
                self.emit(self._t, "grasp", i, GraspAttempted(obj.name, outcome.grasp_attempts))
                if self.lift_check and not self.gripper_reports_state:
                    self._pending_grasp = PendingGrasp(self._t, self.vertical_dist_est, self._vertical_noise(),
                                                       m.vehicle.tip_mass(obj.mass), i)  # fmt: skip
                ok = _succeeded((yield GRASP))
                self.emit(self._t, "grasp", i, GraspFinished(obj.name, ok, outcome.grasp_attempts))
                if ok and self.lift_check:
                    ok = yield from self._lift_check(obj, i, grasp_at)
                elif self._pending_grasp is not None:
                    if self._pending_grasp.switched:
                        self._switch_mass(m.vehicle.tip_mass(0.0), "grasp_check", i)
                    self._pending_grasp = None
                if ok:
                    break
                if outcome.grasp_attempts > prof.grasp_retries:
                    # Out of tries: ascend, return home and land (the rest of the script below).
                    # Not self.abort(): that replaces this script, whose own ending flies home.
                    self._record_abort(f"grasp of '{obj.name}' failed after {outcome.grasp_attempts} attempts")
                    break
                up = (grasp_at[0], grasp_at[1], min(cruise, grasp_at[2] + RETRY_ASCENT))
                yield self._move("retry_ascend", i, up, prof.descent_speed, dirs.descend)
                yield self._hold("hover", i, prof.hover_time, dirs.descend)
            if self.progress.aborted:
                yield self._move("ascend", i, (grasp_at[0], grasp_at[1], cruise), prof.descent_speed, dirs.cruise)
                break
            if not self.lift_check:
                self._switch_mass(m.vehicle.tip_mass(obj.mass), "grasp", i)
            yield self._hold("recompute_cm", i, prof.hover_time, dirs.grasp)
            yield self._move("ascend", i, (grasp_at[0], grasp_at[1], cruise), prof.descent_speed, dirs.cruise)
            release_at = m.release_point(target)
            yield self._move("transport", i, (release_at[0], release_at[1], cruise), prof.cruise_speed, dirs.cruise)
            yield self._hold("hover", i, prof.hover_time, dirs.descend)
            for attempt in range(PLACE_RETRIES + 1):
                if attempt == 0:  # settled in the air with the object, before it touches anything
                    self._air_force_held = self._dist_force
                yield self._move("descend_place", i, release_at, prof.descent_speed, dirs.descend, gated=True)
                yield self._hold("release", i, prof.dwell_time, dirs.release, gated=True)
                if not self._place_again:
                    break
                self._place_again = False
                if attempt == PLACE_RETRIES:
                    self.emit(self._t, "release", i, Notice("warning", f"placement: the load still rests outside "
                              f"{target.name}'s tolerance after {PLACE_RETRIES} re-placements: released where it is"))
                    break
                self.emit(self._t, "release", i, Notice("info", f"placement: the load rested outside {target.name}'s "
                          f"tolerance for {PLACE_GATE_WAIT:g} s: lifting {PLACE_RETRY_LIFT * 100:g} cm to place it "
                          f"again ({attempt + 1}/{PLACE_RETRIES})"))
                up = (release_at[0], release_at[1], release_at[2] + PLACE_RETRY_LIFT)
                # resting on the target the estimate took the surface's support for a disturbance
                # (ArduPilot over the bridge: the lift stayed on the pad, the gate shut, 30 s, abort):
                # hand it back its value in the air with the load, as a release does without it
                self._dist_est_reset = self._air_force_held
                yield self._move("place_lift", i, up, prof.descent_speed, dirs.release)
                yield self._hold("hover", i, prof.hover_time, dirs.descend)
            assert self._state is not None
            tip = self._state.load_pos
            # switched at the command, not at the acknowledgement: the load rests on the target, so
            # its weight's feed-forward leaving a moment early only presses it down, while PX4
            # acknowledges 1 s after its output opened (the vehicle, rid of the box and still
            # lifting it, rose 46 cm over the bridge)
            self._switch_mass(m.vehicle.tip_mass(0.0), "release", i)
            ok = _succeeded((yield RELEASE))
            err = math.hypot(tip[0] - target.position[0], tip[1] - target.position[1])
            outcome.placement_error_m = err
            outcome.placed = ok and err <= target.placement_tolerance
            self.emit(self._t, "release", i, Released(obj.name, target.name, ok, err, tip))
            yield self._hold("recompute_cm", i, prof.hover_time, dirs.release)
            yield self._move("ascend", i, (release_at[0], release_at[1], cruise), prof.descent_speed, dirs.cruise)
        yield self._move("return_home", None, (home[0], home[1], cruise), prof.cruise_speed, dirs.cruise)
        yield self._hold("hover", None, prof.hover_time, dirs.cruise)
        yield self._move("land", None, home, prof.descent_speed, dirs.cruise)

    def _lift_check(self, obj: ObjectSpec, i: int,
                    grasp_at: Vec3) -> Generator[ScriptStep, ActionOutcome | None, bool]:
        """Confirm a grasp the vehicle cannot report: switch the mass, lift slowly and check that
        b_hat stays within the bound (a missed grasp drives it towards the object's weight); on
        a mismatch switch back and open the gripper (the caller descends and retries)."""
        m = self.mission
        dirs = m.profile.link_dir
        pending, self._pending_grasp = self._pending_grasp, None
        if pending is None:
            before, noise = self.vertical_dist_est, self._vertical_noise()
        else:  # as they were before the gripper closed
            before, noise = pending.before, pending.noise
        gains = self.controller.gains
        bound = LIFT_CHECK_FRACTION * min(obj.mass * m.vehicle.gravity, gains.dist_bound + gains.proj_margin)
        # a miss moves the estimate by the object's weight, a hold by the thrust-scale error's share
        # of it (controller/disturbance_force3.md §7); below the estimate's own noise it cannot tell
        confirmable = bound > LIFT_CHECK_NOISE_FACTOR * noise
        if pending is None or not pending.switched:
            if not self.gripper_reports_state:
                # only the command was acknowledged: give the gripper its time to close (from the
                # command on) before the vehicle is told it carries the object (a reported state
                # already says it closed)
                since = 0.0 if pending is None else self._t - pending.sent_s
                left = LIFT_CHECK_GRIPPER_WAIT - since
                if left > 0.0:
                    yield self._hold("grasp_wait", i, left, dirs.grasp)
            self._switch_mass(m.vehicle.tip_mass(obj.mass), "grasp", i, before)
        self._lift_watch = (before, bound)
        up = (grasp_at[0], grasp_at[1], grasp_at[2] + LIFT_CHECK_HEIGHT)
        yield self._move("lift_check", i, up, LIFT_CHECK_SPEED, dirs.grasp)
        if not self._lift_failed:
            yield self._hold("lift_check", i, m.profile.hover_time, dirs.grasp)
        self._lift_watch = None
        held = confirmable and not self._lift_failed and abs(self.vertical_dist_est - before) <= bound
        self._lift_failed = False
        self.emit(self._t, "lift_check", i,
                  GraspChecked(obj.name, held, self.vertical_dist_est, before, bound, noise, confirmable))
        if not held:
            self._switch_mass(m.vehicle.tip_mass(0.0), "grasp_check", i)
            yield RELEASE
        return held

    def _abort_script(self) -> Generator[ScriptStep, ActionOutcome | None, None]:
        m = self.mission
        if m.safety.safe_action == "hold":
            yield self._hold("abort_hold", None, m.profile.hover_time, self._dir)
            return
        x, y, _ = self._pos
        z = m.world.surface_height(x, y) + m.vehicle.link_length * self._dir[2] + LANDING_TIP_CLEARANCE
        yield self._move("abort_land", None, (x, y, min(z, self._pos[2])), m.profile.descent_speed, self._dir)

    def _vertical_noise(self) -> float:
        """The std [N] of the estimate's vertical component over the last LIFT_CHECK_NOISE_WINDOW."""
        return statistics.pstdev(self._recent_vertical) if len(self._recent_vertical) > 1 else 0.0

    def _switch_mass(self, new_mass: float, why: str, task: int, vertical_before: float | None = None) -> None:
        """Switch the controller's load mass. To an object's mass: remember the estimate's vertical
        component without it (``vertical_before`` [N], the value before the gripper closed, else
        the current one). Back to the gripper's: hand that value back to the estimator
        (:meth:`take_dist_est_reset`; a release with the horizontal part it had in the air before
        the descent to the target): what the estimate learnt while the object was held is the
        error in its declared weight (and the thrust-scale error's share of it), which leaves with
        it (controller/disturbance_force3.md §7). A release also reports the object's mass that the
        estimate's change implies, from its values in the air at the starts of the descents to the
        grasp and to the placement (at the release the load rests on the target, which carries some of it)."""
        old = self.controller.vehicle.load_mass
        self.controller = self.controller.with_load_mass(new_mass)
        measured: float | None = None
        reset: float | None = None
        if new_mass > old:
            self._unloaded_vertical = self.vertical_dist_est if vertical_before is None else vertical_before
        elif self._unloaded_vertical is not None:
            reset, self._unloaded_vertical = self._unloaded_vertical, None
            if why == "release":
                # the horizontal part from the air too: resting on the target, the estimate wound up
                # what friction held (PX4 over the bridge: 1.8 N after 15 s on the drop zone; the
                # released vehicle shot 28 cm sideways and the tip hit the ground)
                self._dist_est_reset = (self._air_force_held[0], self._air_force_held[1], reset)
                learnt = self._air_force_held[2] - self._air_force[2]  # in the air, with and without it
                measured = (old - new_mass) - learnt / self.mission.vehicle.gravity
            else:  # a grasp called missed, in the air: the horizontal part as it is
                self._dist_est_reset = (self._dist_force[0], self._dist_force[1], reset)
        self.emit(self._t, "recompute_cm", task,
                  MassSwitched(old, new_mass, cause=why, cm_offset_m=self.controller.vehicle.cm_offset,
                               vertical_dist_est=None if reset is None else (self.vertical_dist_est, reset),
                               object_mass_est_kg=measured))

    def take_dist_est_reset(self) -> Vec3 | None:
        """The force [N, world] the disturbance estimate is to stand for from this tick (once, after
        a switch back to the gripper's mass or before a re-placement's lift), or None: the loop
        applies it (:meth:`DecoupledController.dist_est_for_force`)."""
        reset, self._dist_est_reset = self._dist_est_reset, None
        return reset

    # -- the director's interface --------------------------------------------------------------
    def abort(self, reason: str) -> None:
        """Stop the current phase smoothly, then land (or hold) where the vehicle is."""
        if self._aborting:
            return
        self._aborting = True
        self._waiting = None  # an action still running is no longer waited for
        self._pending_grasp = None
        self._record_abort(reason)
        self._close_pause(self._t)
        self.reference.warp.set_target(self._t, 0.0)
        self._script = self._abort_script()
        self._stopping = True

    def lifted_off(self, t: float, state: VehicleState, state_delay: float = 0.0) -> None:
        """The vehicle's ground phase is over: end the "liftoff" wait, the take-off starts from
        ``state`` — as reported ``state_delay`` [s] ago (a compensation stage's state delay), so
        carried over that delay at its velocity and lift-off acceleration (:func:`state_carried`):
        where the vehicle is at ``t``, as the compensated law predicts it. A take-off launched from
        the late state itself started the reference where the vehicle had been (ArduPilot over the
        bridge with its identified 0.1 s: the law saw 3 cm of height error at the first tick,
        cut the thrust by 30 % and rang at up to 3 rad/s for 0.2 s)."""
        self._t = t
        if self.reference.phase.name != "liftoff" or self._aborting:
            return
        self._liftoff_acc = liftoff_acceleration(self._ground_velocities, t, state.quad_vel)
        state = state_carried(state, self._liftoff_acc, state_delay)
        self._liftoff_state = state
        self.emit(t, "liftoff", None, LiftedOff(t - self._phase_started, state.quad_pos, state.quad_vel))
        self._next_phase(t)

    def stop(self, t: float, reason: str) -> None:
        """End the mission at once (a failsafe has already made the vehicle safe)."""
        self._t = t
        self.progress.aborted, self.progress.reason = True, reason
        self._stopped = True

    def _record_abort(self, reason: str) -> None:
        self.progress.aborted = True
        self.progress.reason = reason
        self.emit(self._t, self.reference.phase.name, self.reference.phase.task, Aborted(reason))

    def _begin(self, phase: Phase, t: float) -> None:
        self.progress.phases.append(PhaseStats(phase.name, phase.task, t))
        self._phase_started = t
        self.emit(t, phase.name, phase.task, PhaseStarted(phase.duration, phase.gated, phase.end_pos))

    def _close_pause(self, t: float) -> None:
        if self._paused is not None:
            p = self._paused
            p.end_s = t
            self.emit(t, p.phase, p.task, GateResumed(p.start_s, t, p.peak_error_m))
            self._paused = None

    def _next_phase(self, t: float) -> VehicleAction | None:
        self.progress.phases[-1].end_s = t
        return self._advance(t, None)

    def _advance(self, t: float, sent: ActionOutcome | None) -> VehicleAction | None:
        """Run the script to its next phase (begun at ``t``) or its next action (returned)."""
        try:
            step = self._script.send(sent)
        except StopIteration:
            self._finish(t)
            return None
        if isinstance(step, VehicleAction):
            self._waiting = step
            return step
        self.reference = PhaseReference(step, t, self.mission.world.home_heading, self._sampler)
        self._begin(step, t)
        return None

    def _finish(self, t: float) -> None:
        """All phases flown: land."""
        self._landing_since = t
        self.progress.finished = True

    def action_finished(self, t: float, outcome: ActionOutcome) -> VehicleAction | None:
        """The vehicle finished the action the script asked for: go on with the script."""
        self._t = t
        if self._waiting is None or outcome.action != self._waiting:
            return None  # an action the mission no longer waits for (it aborted meanwhile)
        self._waiting = None
        if outcome.action.kind is ActionKind.LAND:
            self._landed(t, outcome)
            return None
        return self._advance(t, outcome)

    def update(self, t: float, state: VehicleState, dist_est: DistEst) -> VehicleAction | None:
        """Advance the state machine to tick ``t`` with the vehicle state and b_hat at the tick;
        returns the action to carry out on the vehicle, or None."""
        self._t = t
        self._state = state
        self._dist_force = dist_est_force(dist_est, state.thrust_dir)
        self.vertical_dist_est = self._dist_force[2]
        self._recent_vertical.append(self.vertical_dist_est)
        g = self._pending_grasp
        if g is not None and not g.switched and self._waiting is not None and t - g.sent_s >= LIFT_CHECK_GRIPPER_WAIT:
            # the gripper has had its closing time; its acknowledgement may come later
            self._switch_mass(g.tip_mass, "grasp", g.task, g.before)
            self._pending_grasp = replace(g, switched=True)
        prog = self.progress
        if prog.finished:
            return self._land(t)
        self.reference.warp.commit(t)
        ref = self.reference.sample(t)
        err = position_error(state.quad_pos, ref.quad_pos[0])
        stats = prog.phases[-1]
        self.counted_phase = stats
        stats.samples += 1
        stats.sum_sq_err += err * err
        stats.peak_pos_err_m = max(stats.peak_pos_err_m, err)
        # on the ground phase's thrust the vehicle climbs away from its rest position by design:
        # the "liftoff" wait's error is its own (in its phase's figures), not a tracking error,
        # and only its horizontal part is checked against max_pos_err
        liftoff = self.reference.phase.name == "liftoff"
        if not liftoff:
            prog.peak_pos_err_m = max(prog.peak_pos_err_m, err)
        else:
            self._ground_velocities.append((t, state.quad_vel))
        if not self._aborting:
            reason = self._safety(state, math.hypot(state.quad_pos[0] - ref.quad_pos[0][0],
                                                    state.quad_pos[1] - ref.quad_pos[0][1]) if liftoff else err,
                                  floor=not liftoff)
            if reason is not None:
                self.abort(reason)
        action = self._step_phase(t, err, abs(state.quad_pos[2] - ref.quad_pos[0][2]), ref)
        if mission_overdue(t, self._deadline) and not self._aborting:
            self.abort(f"the mission ran past {self._deadline - self._t0:.0f} s")
        return action

    def _step_phase(self, t: float, err: float, vertical_err: float, ref: RefSample) -> VehicleAction | None:
        if self._waiting is not None:
            return None  # the phase is over; its action is still running on the vehicle
        phase = self.reference.phase
        warp = self.reference.warp
        if self._stopping:
            if warp.stopped:
                self._stopping = False
                self._pos = ref.quad_pos[0]
                self._dir = ref.link_dir[0]
                return self._next_phase(t)
            return None
        if phase.gated and not self._aborting:
            self._gate(t, phase, *self._gate_error(phase, err, ref))
            if phase.name == "release" and self._paused is not None and t - self._paused.start_s >= PLACE_GATE_WAIT:
                self._place_again = True  # the load rests outside the tolerance: lift it and place again
                self._close_pause(t)
                self._pos, self._dir = ref.quad_pos[0], ref.link_dir[0]
                return self._next_phase(t)
        if self._lift_watch is not None and not self._aborting and lift_mismatch(
                self.vertical_dist_est, self._lift_watch[0], self._lift_watch[1], vertical_err):
            self._lift_failed = True  # a missed grasp with the mass switched climbs: stop at once
            self._pos, self._dir = ref.quad_pos[0], ref.link_dir[0]
            return self._next_phase(t)
        if phase.name == "liftoff":
            if t - self._phase_started > phase.duration and not self._aborting:
                self.abort(f"no lift-off within {phase.duration:g} s")
            return None
        if phase_complete(warp.target, self.reference.progress(t), phase.duration):
            return self._next_phase(t)
        if phase_overrun(t, self._phase_started, phase.duration) and not self._aborting:
            self.abort(f"phase {phase.name} ran {PHASE_OVERRUN_LIMIT:g} s past its nominal duration")
        return None

    def _gate_error(self, phase: Phase, err: float, ref: RefSample) -> tuple[float, float, float]:
        """What a gated phase's gate compares (error [m], tolerance [m], the share of the tolerance it
        resumes at): the position error against ``profile.gate_tolerance``, but in the release hold
        the link tip's horizontal
        distance from where the reference puts it (on the target once the link has turned to its
        release direction) against the target's ``placement_tolerance`` (the mission's own test of
        a placement): the load rests on the target there, held by friction, and the vehicle cannot
        close a tracking error (over the bridge a box resting 3.7 cm off the reference kept a 3 cm
        gate shut for 30 s); for the hold's first PLACE_TIGHT_WAIT past its nominal duration,
        PLACE_TIGHT_FRACTION of that tolerance (the release is commanded with the tip over the
        target). Resuming at GATE_RESUME_FRACTION of the tolerance, the release hold's whole
        tolerance at the tolerance itself: a resting load's error does not settle further (PX4 over
        the bridge: a box resting 4.7 cm off, within the 5 cm, kept the gate shut after one reading
        of 5.07 cm)."""
        if phase.name == "release" and phase.task is not None and self._state is not None:
            target = self.mission.target(self.mission.tasks[phase.task].place)
            length = self.mission.vehicle.link_length
            want = sub(ref.quad_pos[0], scale(length, ref.link_dir[0]))
            tip = self._state.load_pos
            tight = self._t - self._phase_started < phase.duration + PLACE_TIGHT_WAIT
            tol = target.placement_tolerance * (PLACE_TIGHT_FRACTION if tight else 1.0)
            return math.hypot(tip[0] - want[0], tip[1] - want[1]), tol, GATE_RESUME_FRACTION if tight else 1.0
        return err, self.mission.profile.gate_tolerance, GATE_RESUME_FRACTION

    def _gate(self, t: float, phase: Phase, err: float, tol: float, fraction: float) -> None:
        warp = self.reference.warp
        change = gate_transition(self._paused is not None, err, tol, fraction)
        if self._paused is None:
            if change == GATE_PAUSES:
                warp.set_target(t, 0.0)
                self._paused = GatePause(phase.name, phase.task, t, peak_error_m=err)
                self.progress.gate_pauses.append(self._paused)
                self.emit(t, phase.name, phase.task, GatePaused(err, tol))
        else:
            self._paused.peak_error_m = max(self._paused.peak_error_m, err)
            if change == GATE_RESUMES:
                warp.set_target(t, 1.0)
                self._close_pause(t)

    def _safety(self, state: VehicleState, err: float, floor: bool = True) -> str | None:
        """Why the tick breaks a safety limit (one line), or None. ``floor`` False: the fence has no
        floor (the vehicle stands on the ground waiting for its lift-off: a position below the floor
        is the estimate drifting — PX4 SIH's EKF2 sank 0.65 m on the ground after arming and the tip
        read 5 cm below a floor 0.65 m under the ground; the walls and the ceiling hold)."""
        fence, limit = self.mission.world.geofence, self.mission.safety.max_pos_err
        tip_floor = tip_fence_floor(fence.min[2], self.mission.world.ground_z) if floor else -math.inf
        fence_min = fence.min if floor else (fence.min[0], fence.min[1], -math.inf)
        breach = safety_breach(fence_min, fence.max, state.quad_pos, state.load_pos, err, limit, tip_floor)
        if breach == QUAD_OUTSIDE_FENCE:
            return f"geofence: quadrotor at {_fmt(state.quad_pos)} left the box {_fmt(fence.min)}..{_fmt(fence.max)}"
        if breach == TIP_OUTSIDE_FENCE:
            tip_box = (fence.min[0], fence.min[1], tip_floor)
            why = "" if tip_floor == fence.min[2] else (
                f" (the fence's, its floor {TIP_BELOW_GROUND_ALLOWANCE:g} m below the ground for the tip)")
            return f"geofence: link tip at {_fmt(state.load_pos)} left the box {_fmt(tip_box)}..{_fmt(fence.max)}{why}"
        if breach == POSITION_ERROR_TOO_LARGE:
            return f"position error {err:.3f} m exceeds safety.max_pos_err {limit:g} m"
        return None

    def _land(self, t: float) -> VehicleAction | None:
        """After the last phase: ask the vehicle to land (once), and give up after LANDING_WAIT."""
        prog = self.progress
        if prog.landed or self._landing_since == math.inf:
            return None
        if self.mission.safety.safe_action == "hold" and prog.aborted:
            return None
        if self._waiting is None:
            self._waiting = LAND
            return LAND
        if t - self._landing_since > LANDING_WAIT:
            self._gave_up_landing()
        return None

    def _landed(self, t: float, outcome: ActionOutcome) -> None:
        if outcome.ok:
            self.progress.landed = True
            self.emit(t, None, None, Landed())
        else:
            self._gave_up_landing()

    def _gave_up_landing(self) -> None:
        prog = self.progress
        prog.landed = False
        if prog.reason is None:
            prog.reason = "the vehicle did not accept the landing"
        self._landing_since = math.inf
        self._waiting = None

    @property
    def done(self) -> bool:
        p = self.progress
        if self._stopped:
            return True
        if not p.finished:
            return False
        if p.landed or self._landing_since == math.inf:
            return True
        return self.mission.safety.safe_action == "hold" and p.aborted


def _succeeded(outcome: ActionOutcome | None) -> bool:
    return outcome is not None and outcome.ok


def _fmt(v: Vec3) -> str:
    return "[" + ", ".join(f"{x:.2f}" for x in v) + "]"
