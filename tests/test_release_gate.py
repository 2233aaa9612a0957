"""The release hold's gate (mission/executor.py): the load rests on the target there, so the gate
reads the mission's own placement test (the link tip's horizontal distance from the target against
its placement tolerance), not the tracking error the vehicle cannot close while friction holds
the load."""

from __future__ import annotations

from collections.abc import Callable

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
    PHASE_NAMES,
    PLACE_GATE_WAIT,
    PLACE_RETRIES,
    PLACE_TIGHT_FRACTION,
    PLACE_TIGHT_WAIT,
    MissionExecutor,
)
from aeromanip.mission.mission_file import load_example
from aeromanip.mission.runner import mission_controller
from aeromanip.vehicles.simulator import rest_state
from aeromanip.vehicles.vehicle import RELEASE, ActionOutcome


def _release_pauses(offset_y: float | Callable[[float], float]) -> list[MissionEvent]:
    """Fly the shipped example's executor on its reference (every action succeeding at once) and,
    from the release hold on, ``offset_y`` [m] beside it (or ``offset_y(s)``, s the time since the
    hold began): every event."""
    events: list[MissionEvent] = []
    mission = load_example("pick-and-place")
    ex = MissionExecutor(mission, mission_controller(mission), 0.0, events.append)
    dt = 1.0 / mission.control.rate_hz
    t, released_at = 0.0, None
    while t < 200.0 and (released_at is None or t < released_at + TIGHT_END_S + 2.0):
        ref = ex.reference.sample(t)
        in_release = ex.reference.phase.name == "release"
        if in_release and released_at is None:
            released_at = t
        off = offset_y(t - released_at) if callable(offset_y) and released_at is not None else offset_y
        pos = add(ref.quad_pos[0], (0.0, float(off), 0.0)) if in_release else ref.quad_pos[0]
        action = ex.update(t, rest_state(pos, ref.link_dir[0], mission.vehicle.link_length), (0.0, 0.0, 0.0))
        if action is not None:
            ex.action_finished(t, ActionOutcome(action, True))
        t += dt
    assert released_at is not None, "no release hold"
    return events


def _gate(events: list[MissionEvent], kind: type) -> list[MissionEvent]:
    return [e for e in events if isinstance(e.payload, kind) and e.phase == "release"]


def _hold_start(events: list[MissionEvent]) -> float:
    return next(e.t for e in events if isinstance(e.payload, PhaseStarted) and e.phase == "release")


def _released(events: list[MissionEvent]) -> Released:
    found = [e.payload for e in events if isinstance(e.payload, Released)]
    assert len(found) == 1 and isinstance(found[0], Released)
    return found[0]


HOLD_S = load_example("pick-and-place").profile.dwell_time
TIGHT_END_S = HOLD_S + PLACE_TIGHT_WAIT
"""When the release hold's tight tolerance gives way to the whole one [s after the hold began]."""


def test_a_load_over_the_target_is_released_at_once() -> None:
    """1 cm off: within PLACE_TIGHT_FRACTION of the target's 5 cm: no pause."""
    events = _release_pauses(0.01)
    assert _gate(events, GatePaused) == []
    assert _released(events).placement_error_m == pytest.approx(0.01, abs=1e-6)


def test_the_release_waits_for_the_tip_over_the_target() -> None:
    """3 cm off for 1 s (within the 5 cm, outside the tight 2 cm), then 1 cm: the hold pauses and is
    released at 1 cm, not at 3 (over the bridge a box resting on the pad moved 1 -> 4.7 cm in the
    second before a release at the tolerance's edge)."""
    events = _release_pauses(lambda s: 0.03 if s < 1.0 else 0.01)
    pauses, resumes = _gate(events, GatePaused), _gate(events, GateResumed)
    assert len(pauses) == 1 and len(resumes) == 1
    paused = pauses[0].payload
    assert isinstance(paused, GatePaused)
    assert paused.tolerance == pytest.approx(PLACE_TIGHT_FRACTION * 0.05)
    assert resumes[0].t - _hold_start(events) == pytest.approx(1.0, abs=0.05)
    assert _released(events).placement_error_m == pytest.approx(0.01, abs=1e-6)


def test_a_load_resting_within_the_placement_tolerance_is_released_after_the_tight_wait() -> None:
    """3.7 cm off for good: beyond the 3 cm gate tolerance and the tight 2 cm, within the target's
    5 cm: held until the tight tolerance gives way, then released there (no re-placement)."""
    events = _release_pauses(0.037)
    resumes = _gate(events, GateResumed)
    assert len(_gate(events, GatePaused)) == 1 and len(resumes) == 1
    assert resumes[0].t - _hold_start(events) == pytest.approx(TIGHT_END_S, abs=0.05)
    assert "place_lift" not in _phases(events)
    assert _released(events).placement_error_m == pytest.approx(0.037, abs=1e-6)


def test_a_load_outside_the_placement_tolerance_keeps_the_gate_shut() -> None:
    pauses = [e.payload for e in _gate(_release_pauses(0.06), GatePaused)]
    assert pauses and isinstance(pauses[0], GatePaused)
    assert pauses[0].error == pytest.approx(0.06, abs=0.005)
    assert pauses[0].tolerance == pytest.approx(PLACE_TIGHT_FRACTION * 0.05)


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
    resumes it as soon as the tight tolerance gives way and is released there."""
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
    assert resumes[0].t == pytest.approx(hold_start + TIGHT_END_S, abs=2 * dt)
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



def test_every_phase_the_script_starts_is_a_known_phase_name() -> None:
    """PHASE_NAMES (what ``run --inject-fault KIND@PHASE`` accepts) covers the phases a mission with
    a re-placement starts."""
    names = set(_phases(_fly_release([0.06, 0.0])))
    assert {"takeoff", "descend_place", "release", "place_lift", "land"} <= names <= PHASE_NAMES
