"""``profile.grasp_confirmation``: ``auto`` confirms by the gripper's reported state where the
vehicle has one and by lifting where not; ``lift`` always lifts; ``ack`` trusts the gripper's
acknowledgement alone."""

from __future__ import annotations

import dataclasses

import pytest
from aeromanip.mission.events import EventKind, GraspChecked
from aeromanip.mission.executor import LIFT_CHECK_MAX_ERROR, lift_mismatch
from aeromanip.mission.mission_file import load_example
from aeromanip.mission.mission_model import Mission
from aeromanip.mission.runner import confirms_by_lifting
from aeromanip.mission.sim_setup import mission_simulator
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
