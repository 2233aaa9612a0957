"""``profile.grasp_confirmation``: ``auto`` confirms by the gripper's reported state where the
vehicle has one and by lifting where not; ``lift`` always lifts; ``ack`` trusts the gripper's
acknowledgement alone."""

from __future__ import annotations

import dataclasses

import pytest
from aeromanip.mission.events import EventKind, GraspChecked, MassSwitched, MissionEvent
from aeromanip.mission.executor import LIFT_CHECK_GRIPPER_WAIT, LIFT_CHECK_MAX_ERROR, MissionExecutor, lift_mismatch
from aeromanip.mission.mission_file import load_example
from aeromanip.mission.mission_model import Mission
from aeromanip.mission.runner import confirms_by_lifting, mission_controller
from aeromanip.mission.sim_setup import mission_simulator
from aeromanip.vehicles.simulator import rest_state
from aeromanip.vehicles.vehicle import ActionKind, ActionOutcome
from flights import fly, without_turbulence


def with_confirmation(m: Mission, mode: str) -> Mission:
    return dataclasses.replace(m, profile=dataclasses.replace(m.profile, grasp_confirmation=mode))


class _Gripper:
    def __init__(self, reports: bool) -> None:
        self.reports_gripper_state = reports


@pytest.mark.parametrize(("mode", "reports", "lifts"), [
    ("auto", True, False), ("auto", False, True), ("lift", True, True), ("lift", False, True),
    ("ack", True, False), ("ack", False, False),
])
def test_which_grasps_are_confirmed_by_lifting(mode: str, reports: bool, lifts: bool) -> None:
    m = with_confirmation(load_example("pick-and-place"), mode)
    assert confirms_by_lifting(m, _Gripper(reports)) is lifts  # type: ignore[arg-type]


def test_the_default_is_auto_and_the_simulator_reports_its_gripper() -> None:
    m = load_example("pick-and-place")
    assert m.profile.grasp_confirmation == "auto"
    assert mission_simulator(m).reports_gripper_state


@pytest.mark.slow
@pytest.mark.parametrize("mode", ["auto", "lift", "ack"])
def test_each_mode_places_the_box_in_the_simulator(mode: str) -> None:
    m = with_confirmation(without_turbulence(load_example("pick-and-place")), mode)
    f = fly(m)
    assert f.summary["outcome"] == "success", f.summary["reason"]
    checks = [e.payload for e in f.of(EventKind.GRASP_CHECK)]
    if mode == "lift":
        assert len(checks) == 1 and isinstance(checks[0], GraspChecked) and checks[0].held
        assert "lift_check" in [p["name"] for p in f.summary["phases"]]
    else:
        assert checks == []


def test_the_lift_check_reads_a_miss_from_the_vertical_error_not_a_sideways_gust() -> None:
    """A missed grasp with the mass switched up climbs (a vertical error) or moves the vertical
    estimate by more than the bound; a gust that pushes the held load sideways does neither
    (over the bridge on PX4 one moved a held box 10 cm sideways in 0.2 s)."""
    bound = 0.93
    assert not lift_mismatch(0.15, 0.12, bound, vertical_err=0.02)
    assert lift_mismatch(0.15, 0.12, bound, vertical_err=LIFT_CHECK_MAX_ERROR + 0.01)
    assert lift_mismatch(0.12 + bound + 0.01, 0.12, bound, vertical_err=0.0)
    assert lift_mismatch(0.12 - bound - 0.01, 0.12, bound, vertical_err=0.0)


def _fly_to_the_first_grasp_ack(ack_s: float, ack_ok: bool) -> tuple[list[tuple[float, float, float]], float]:
    """The executor of the short mission, lift check on, a gripper that reports no state, the
    vehicle on its reference: the grasp's acknowledgement comes ``ack_s`` after the command with
    ``ack_ok``. Returns the mass switches (t, old, new) up to 0.5 s after the acknowledgement and
    the command's time."""
    events: list[MissionEvent] = []
    mission = load_example("sitl-ardupilot")
    ex = MissionExecutor(mission, mission_controller(mission), 0.0, events.append, lift_check=True,
                         gripper_reports_state=False)  # fmt: skip
    dt = 1.0 / mission.control.rate_hz
    t, sent, pending = 0.0, None, None
    while t < 200.0 and (sent is None or t < sent + ack_s + 0.5):
        ref = ex.reference.sample(t)
        action = ex.update(t, rest_state(ref.quad_pos[0], (0.0, 0.0, 1.0), mission.vehicle.link_length),
                           (0.0, 0.0, 0.0))  # fmt: skip
        if action is not None and action.kind is ActionKind.GRASP and sent is None:
            sent, pending = t, action
        elif action is not None:
            ex.action_finished(t, ActionOutcome(action, True))
        if pending is not None and t >= sent + ack_s:
            ex.action_finished(t, ActionOutcome(pending, ack_ok))
            pending = None
        t += dt
    assert sent is not None, "no grasp"
    switches = [(e.t, e.payload.old, e.payload.new) for e in events if isinstance(e.payload, MassSwitched)]
    return switches, sent


def test_a_late_gripper_acknowledgement_does_not_delay_the_mass_switch() -> None:
    """PX4 acknowledges DO_GRIPPER 1.1 s after its output closed: the controller is told it
    carries the object LIFT_CHECK_GRIPPER_WAIT after the command, not after the acknowledgement."""
    switches, sent = _fly_to_the_first_grasp_ack(1.1, True)
    assert len(switches) == 1 and switches[0][2] > switches[0][1]
    assert sent + LIFT_CHECK_GRIPPER_WAIT <= switches[0][0] <= sent + LIFT_CHECK_GRIPPER_WAIT + 0.05


def test_a_failed_acknowledgement_after_the_switch_switches_back() -> None:
    switches, sent = _fly_to_the_first_grasp_ack(1.1, False)
    assert len(switches) == 2 and switches[1][2] == switches[0][1] and switches[1][0] >= sent + 1.1
