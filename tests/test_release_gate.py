"""The release hold's gate (mission/executor.py): the load rests on the target there, so the gate
reads the mission's own placement test (the link tip's horizontal distance from the target against
its placement tolerance), not the tracking error the vehicle cannot close while friction holds
the load."""

from __future__ import annotations

import pytest
from aeromanip.controller.vec3 import add
from aeromanip.mission.events import GatePaused, MissionEvent
from aeromanip.mission.executor import MissionExecutor
from aeromanip.mission.mission_file import load_example
from aeromanip.mission.runner import mission_controller
from aeromanip.vehicles.simulator import rest_state
from aeromanip.vehicles.vehicle import ActionOutcome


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
