"""``world.ground_z``: the ground need not be at z = 0 of the mission frame (the autopilot's local
frame over MAVLink). The whole world shifted down with its ground flies the same mission; the
checks against the ground follow it."""

from __future__ import annotations

import re

import pytest
from aeromanip.mission.mission_file import example_text, parse_mission
from aeromanip.mission.runner import run_mission
from aeromanip.mission.yaml_source import FileError

SHIFT = -0.4


def shifted(text: str, dz: float) -> str:
    """The pick-and-place example with every height moved by ``dz`` and the ground with them."""
    def move(m: re.Match[str]) -> str:
        x, y, z = (float(v) for v in m.group(2).split(","))
        return f"{m.group(1)}[{x:g}, {y:g}, {z + dz:.10g}]"

    text = re.sub(r"((?:home|position|min|max): )\[([^\]]+)\]", move, text)
    text = re.sub(r"(cruise_altitude: )([0-9.]+)", lambda m: f"{m.group(1)}{float(m.group(2)) + dz:.10g}", text)
    return text.replace("  home_heading: 0.0", f"  home_heading: 0.0\n  ground_z: {dz}")


def test_a_shifted_world_with_its_ground_is_valid_and_flies_the_same() -> None:
    base = parse_mission(example_text("pick-and-place"), "p.yaml")
    low = parse_mission(shifted(example_text("pick-and-place"), SHIFT), "low.yaml")
    assert low.world.ground_z == SHIFT and low.world.home[2] == pytest.approx(base.world.home[2] + SHIFT)
    assert low.world.home[2] < low.vehicle.link_length  # invalid without ground_z
    a, b = run_mission(base).summary, run_mission(low).summary
    assert a["outcome"] == b["outcome"] == "success"
    assert b["objects"][0]["placement_error_m"] == pytest.approx(a["objects"][0]["placement_error_m"], abs=5e-3)
    assert [p["name"] for p in a["phases"]] == [p["name"] for p in b["phases"]]


def test_the_checks_against_the_ground_follow_it() -> None:
    text = shifted(example_text("pick-and-place"), SHIFT)
    with pytest.raises(FileError, match=r"world\.home: .* home z must exceed world\.ground_z \+ the link length "
                                        r"\(0\.05 m\)"):
        parse_mission(text.replace(f"ground_z: {SHIFT}", "ground_z: -0.3"), "low.yaml")
    with pytest.raises(FileError, match=r"position: expected the object's grasp point on or above the ground "
                                        r"\(z >= -0\.25\)"):
        parse_mission(text.replace(f"ground_z: {SHIFT}", "ground_z: -0.25").replace("home: [0, 0, 0.05]",
                                                                                   "home: [0, 0, 0.5]"), "x.yaml")
