"""The short missions and sweep files the sweep tests fly: the shipped pick-and-place example
with its object and target near home, short holds, no grasp retry and a 100 Hz loop (about 21 s
of simulated time, under a second of wall time on a quiet machine)."""

from __future__ import annotations

from pathlib import Path

import yaml
from aeromanip.mission.mission_file import example_text

SPLIT_SWEEP = """\
sweep:
  seed: 5
  runs: 4
  objects:
    box:
      object_offset_y: {dist: uniform, low: -0.15, high: 0.15}
"""
"""The box up to 15 cm off sideways: a grasp more than the capture radius (5 cm) off misses and
the mission aborts (no retry). Runs 0 and 3 of seed 5 draw it under 2 cm off, runs 1 and 2 over
13 cm."""


def short_mission_text(name: str = "short") -> str:
    """The YAML of the short mission."""
    d = yaml.safe_load(example_text("pick-and-place"))
    d["name"] = name
    d["world"]["objects"][0]["position"] = [0.4, 0.0, 0.10]
    d["world"]["targets"][0]["position"] = [-0.4, 0.0, 0.10]
    d["profile"].update(cruise_altitude=0.6, cruise_speed=0.8, descent_speed=0.3, hover_time=0.2, dwell_time=0.2,
                        grasp_retries=0, gate_tolerance=0.04)
    d["control"]["rate_hz"] = 100
    d["simulator"]["physics_step"] = 0.002
    return yaml.safe_dump(d, sort_keys=False)


def write_file(path: Path, text: str) -> Path:
    path.write_text(text, encoding="utf-8")
    return path
