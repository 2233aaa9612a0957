"""The release hold's gate (mission/executor.py): the load rests on the target there, so the gate
reads the mission's own placement test (the link tip's horizontal distance from the target against
its placement tolerance), not the tracking error the vehicle cannot close while friction holds
the load."""

from __future__ import annotations

import pytest
from aeromanip.controller.vec3 import Vec3, add
from aeromanip.mission.events import (
    Aborted,
    GatePaused,
    GateResumed,
    MassSwitched,
    MissionEvent,
    Notice,
    PhaseStarted,
    Released,
)
from aeromanip.mission.executor import (
    PLACE_APPROACH_FRACTION,
    PLACE_APPROACH_HEIGHT,
    PLACE_APPROACH_WAIT,
    PLACE_GATE_WAIT,
    PLACE_RETRIES,
    MissionExecutor,
)
from aeromanip.mission.mission_file import load_example
from aeromanip.mission.runner import mission_controller
from aeromanip.vehicles.simulator import rest_state
from aeromanip.vehicles.vehicle import RELEASE, ActionOutcome


def _release_pauses(offset_y: float) -> list[GatePaused]:
    """Fly the shipped example's executor on its reference (every action succeeding at once) and,
    from the release hold on, ``offset_y`` [m] beside it: the gate pauses of the release hold."""
    events: list[MissionEvent] = []
    mission = load_example("pick-and-place")
    ex = MissionExecutor(mission, mission_controller(mission), 0.0, events.append)
    dt = 1.0 / mission.control.rate_hz
    t, released_at = 0.0, None
    while t < 200.0 and (released_at is None or t < released_at + 2.0):
        ref = ex.reference.sample(t)
        in_release = ex.reference.phase.name == "release"
        if in_release and released_at is None:
            released_at = t
        pos = add(ref.quad_pos[0], (0.0, offset_y, 0.0)) if in_release else ref.quad_pos[0]
        action = ex.update(t, rest_state(pos, ref.link_dir[0], mission.vehicle.link_length), (0.0, 0.0, 0.0))
        if action is not None:
            ex.action_finished(t, ActionOutcome(action, True))
        t += dt
    assert released_at is not None, "no release hold"
    return [e.payload for e in events if isinstance(e.payload, GatePaused) and e.phase == "release"]


def test_a_load_resting_within_the_placement_tolerance_is_released() -> None:
    """3.7 cm off: beyond the 3 cm gate tolerance, within the target's 5 cm."""
    assert _release_pauses(0.037) == []


def test_a_load_outside_the_placement_tolerance_keeps_the_gate_shut() -> None:
    pauses = _release_pauses(0.06)
    assert len(pauses) == 1 and pauses[0].error == pytest.approx(0.06, abs=0.005)
    assert pauses[0].tolerance == pytest.approx(0.05)


def _fly_release(offsets_y: list[float], resets: list[tuple[str, Vec3]] | None = None) -> list[MissionEvent]:
    """As :func:`_release_pauses`, the load resting ``offsets_y[k]`` [m] beside the reference in
    the k-th release hold (the last offset for any later one): every event. The estimate's vertical
    estimate is (0.2, -0.1, 0.5) N in the air and (1.2, 0.4, 1.5) N in a release hold (what resting
    there teaches it); the forces handed back go to ``resets`` with the phase they start."""
    events: list[MissionEvent] = []
    mission = load_example("pick-and-place")
    ex = MissionExecutor(mission, mission_controller(mission), 0.0, events.append)
    dt = 1.0 / mission.control.rate_hz
    t, holds, was_release = 0.0, 0, False
    while t < 400.0 and not ex.progress.finished:
        ref = ex.reference.sample(t)
        in_release = ex.reference.phase.name == "release"
        if in_release and not was_release:
            holds += 1
        was_release = in_release
        offset = offsets_y[min(holds, len(offsets_y)) - 1] if in_release else 0.0
        pos = add(ref.quad_pos[0], (0.0, offset, 0.0))
        action = ex.update(t, rest_state(pos, ref.link_dir[0], mission.vehicle.link_length),
                           (1.2, 0.4, 1.5) if in_release else (0.2, -0.1, 0.5))
        if action is not None:
            ex.action_finished(t, ActionOutcome(action, True))
        reset = ex.take_dist_est_reset()
        if reset is not None and resets is not None:
            resets.append((ex.reference.phase.name, reset))
        t += dt
    return events


def _phases(events: list[MissionEvent]) -> list[str]:
    return [e.phase for e in events if isinstance(e.payload, PhaseStarted) and e.phase is not None]


def test_a_load_back_within_the_tolerance_is_released_without_the_tracking_gates_margin() -> None:
    """A reading of 5.5 cm beyond the 5 cm tolerance pauses the hold; the load then resting at
    4.7 cm, inside the tolerance but outside a tracking gate's resume margin (90 %: 4.5 cm),
    resumes it at once and is released there."""
    events: list[MissionEvent] = []
    mission = load_example("pick-and-place")
    ex = MissionExecutor(mission, mission_controller(mission), 0.0, events.append)
    dt = 1.0 / mission.control.rate_hz
    t, hold_start = 0.0, None
    while t < 200.0 and not ex.progress.finished:
        ref = ex.reference.sample(t)
        offset = 0.0
        if ex.reference.phase.name == "release":
            hold_start = t if hold_start is None else hold_start
            offset = 0.055 if t - hold_start < 0.2 else 0.047
        pos = add(ref.quad_pos[0], (0.0, offset, 0.0))
        action = ex.update(t, rest_state(pos, ref.link_dir[0], mission.vehicle.link_length), (0.0, 0.0, 0.0))
        if action is not None:
            ex.action_finished(t, ActionOutcome(action, True))
        t += dt
    assert hold_start is not None
    pauses = [e for e in events if isinstance(e.payload, GatePaused) and e.phase == "release"]
    resumes = [e for e in events if isinstance(e.payload, GateResumed) and e.phase == "release"]
    assert len(pauses) == 1 and len(resumes) == 1
    assert resumes[0].t == pytest.approx(hold_start + 0.2, abs=2 * dt)
    assert "place_lift" not in _phases(events)
    released = [e.payload for e in events if isinstance(e.payload, Released)]
    assert released[0].placement_error_m == pytest.approx(0.047, abs=0.002)


def test_a_load_resting_outside_the_tolerance_is_lifted_and_placed_again() -> None:
    resets: list[tuple[str, Vec3]] = []
    events = _fly_release([0.06, 0.0], resets)
    phases = _phases(events)
    at = phases.index("release")
    assert phases[at:at + 5] == ["release", "place_lift", "hover", "descend_place", "release"]
    pauses = [e for e in events if isinstance(e.payload, GatePaused) and e.phase == "release"]
    resumes = [e for e in events if isinstance(e.payload, GateResumed) and e.phase == "release"]
    assert len(pauses) == 1 and len(resumes) == 1
    assert resumes[0].t - pauses[0].t == pytest.approx(PLACE_GATE_WAIT, abs=0.03)
    released = [e.payload for e in events if isinstance(e.payload, Released)]
    assert len(released) == 1 and released[0].success and released[0].placement_error_m < 0.01
    assert not any(isinstance(e.payload, Aborted) for e in events)
    # the lift starts from the estimate in the air with the load (not what resting taught it), the
    # release hands back the one without it (the same values here)
    assert resets[0] == ("place_lift", (0.2, -0.1, 0.5)) and [v for _, v in resets] == [(0.2, -0.1, 0.5)] * 2


def test_a_load_that_stays_outside_is_released_after_the_retries_and_counted_not_placed() -> None:
    events = _fly_release([0.06])
    phases = _phases(events)
    assert phases.count("place_lift") == PLACE_RETRIES and phases.count("release") == PLACE_RETRIES + 1
    released = [e.payload for e in events if isinstance(e.payload, Released)]
    assert len(released) == 1 and released[0].placement_error_m == pytest.approx(0.06, abs=0.005)
    notices = [e.payload.message for e in events if isinstance(e.payload, Notice)]
    assert len(notices) == PLACE_RETRIES + 1 and "released where it is" in notices[-1]
    assert not any(isinstance(e.payload, Aborted) for e in events)  # the mission flies home and lands
    assert phases[-1] == "land"


def test_the_release_switches_the_mass_at_the_command_not_at_a_late_acknowledgement() -> None:
    """PX4 acknowledges a gripper command 1 s after its output moved: the executor must not wait
    for it to drop the load's weight from the controller."""
    events: list[MissionEvent] = []
    mission = load_example("pick-and-place")
    ex = MissionExecutor(mission, mission_controller(mission), 0.0, events.append)
    dt = 1.0 / mission.control.rate_hz
    t, pending, sent_at, mass_at_command = 0.0, None, None, None
    while t < 200.0 and not ex.progress.finished:
        ref = ex.reference.sample(t)
        state = rest_state(ref.quad_pos[0], ref.link_dir[0], mission.vehicle.link_length)
        if pending is not None and t >= pending[1]:
            action = ex.action_finished(t, ActionOutcome(pending[0], True))
            pending = None if action is None else (action, t)
        action = ex.update(t, state, (0.0, 0.0, 0.0))
        if action is not None:
            late = 1.0 if action == RELEASE else 0.0
            if action == RELEASE and sent_at is None:
                sent_at, mass_at_command = t, ex.controller.vehicle.load_mass
            pending = (action, t + late)
        t += dt
    switches = [e for e in events if isinstance(e.payload, MassSwitched) and e.payload.cause == "release"]
    assert sent_at is not None and len(switches) == 1
    assert switches[0].t == sent_at
    assert mass_at_command == pytest.approx(mission.vehicle.tip_mass(0.0))
    released = [e for e in events if isinstance(e.payload, Released)]
    assert released[0].t == pytest.approx(sent_at + 1.0, abs=dt)


def _fly_placing_descent(offset_y: float, settle_after_s: float | None = None,
                         heights: dict[float, float] | None = None) -> list[MissionEvent]:
    """The shipped example's executor on its reference, the vehicle ``offset_y`` [m] beside it
    through the placing descent (quadrotor and link tip alike), back on it ``settle_after_s`` after
    the descent's first gate pause (None: never); ``heights`` gets, per tick of the descent, the
    reference's height above the descent's end [m]."""
    events: list[MissionEvent] = []
    mission = load_example("pick-and-place")
    ex = MissionExecutor(mission, mission_controller(mission), 0.0, events.append)
    dt = 1.0 / mission.control.rate_hz
    t, released = 0.0, False
    while t < 200.0 and not released:
        ref = ex.reference.sample(t)
        paused = [e.t for e in events if isinstance(e.payload, GatePaused) and e.phase == "descend_place"]
        settled = settle_after_s is not None and paused and t >= paused[0] + settle_after_s
        descending = ex.reference.phase.name == "descend_place"
        if descending and heights is not None:
            heights[t] = ref.quad_pos[0][2] - ex.reference.phase.end_pos[2]
        off = offset_y if descending and not settled else 0.0
        pos = add(ref.quad_pos[0], (0.0, off, 0.0))
        action = ex.update(t, rest_state(pos, ref.link_dir[0], mission.vehicle.link_length), (0.0, 0.0, 0.0))
        if action is not None:
            ex.action_finished(t, ActionOutcome(action, True))
        released = any(isinstance(e.payload, Released) for e in events)
        t += dt
    assert released, "no release"
    return events


def _descent_pauses(events: list[MissionEvent]) -> list[MissionEvent]:
    return [e for e in events if isinstance(e.payload, GatePaused) and e.phase == "descend_place"]


def test_the_last_centimetres_of_a_placing_descent_are_gated_on_the_tips_horizontal_error() -> None:
    """2.6 cm beside the reference: inside the 3 cm position gate all the way down, outside half the
    target's 5 cm placement tolerance: the descent pauses, and only in its last
    PLACE_APPROACH_HEIGHT; back on the reference, it resumes and the load is released there."""
    mission = load_example("pick-and-place")
    target = mission.world.targets[0]
    heights: dict[float, float] = {}
    events = _fly_placing_descent(0.026, settle_after_s=1.0, heights=heights)
    pauses = _descent_pauses(events)
    assert len(pauses) == 1, pauses
    paused = pauses[0].payload
    assert isinstance(paused, GatePaused)
    assert paused.tolerance == pytest.approx(PLACE_APPROACH_FRACTION * target.placement_tolerance)
    assert paused.error == pytest.approx(0.026, abs=1e-6)
    # at the first tick of the approach: the reference PLACE_APPROACH_HEIGHT above the descent's end
    before = [h for t, h in heights.items() if t < pauses[0].t]
    assert min(before) > PLACE_APPROACH_HEIGHT >= heights[pauses[0].t] > PLACE_APPROACH_HEIGHT - 0.002
    resumed = [e for e in events if isinstance(e.payload, GateResumed) and e.phase == "descend_place"]
    assert len(resumed) == 1 and resumed[0].t - pauses[0].t == pytest.approx(1.0, abs=0.05)
    released = next(e.payload for e in events if isinstance(e.payload, Released))
    assert isinstance(released, Released) and released.placement_error_m < 1e-6


def test_within_half_the_placement_tolerance_the_approach_does_not_pause() -> None:
    assert _descent_pauses(_fly_placing_descent(0.02)) == []


def test_a_tip_that_never_settles_holds_the_approach_no_longer_than_its_wait() -> None:
    """2.6 cm beside the reference for good: the approach's gate lets go PLACE_APPROACH_WAIT after the
    descent's nominal end (the position gate, 2.6 < 0.9 x 3 cm, resumes it), and the release hold's
    placement test (2.6 cm within 5 cm) releases the load."""
    events = _fly_placing_descent(0.026)
    start = next(e for e in events if isinstance(e.payload, PhaseStarted) and e.phase == "descend_place")
    assert isinstance(start.payload, PhaseStarted)
    resumed = [e for e in events if isinstance(e.payload, GateResumed) and e.phase == "descend_place"]
    assert len(_descent_pauses(events)) == 1 and len(resumed) == 1
    assert resumed[0].t - start.t == pytest.approx(start.payload.duration_s + PLACE_APPROACH_WAIT, abs=0.05)
    assert not any(isinstance(e.payload, Aborted) for e in events)
