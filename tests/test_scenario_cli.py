"""`aeromanip sim`: the scenario format's errors and the CLI's one-line messages and JSON keys."""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

import pytest
from aeromanip.controller.params import Gains, ParameterError, VehicleParams
from aeromanip.controller.references import FixedDirRef
from aeromanip.mission.app.cli import main
from aeromanip.mission.scenario import parse_scenario
from aeromanip.mission.scenario_runner import SUMMARY_KEYS
from aeromanip.mission.yaml_source import FileError
from installed import AEROMANIP

BASE = """\
vehicle: {quad_mass: 1.442, load_mass: 0.35, link_length: 0.35}
duration: 1
control: 200
physics_step: 0.001
"""


@pytest.mark.parametrize(
    ("cls", "kwargs", "name"),
    [
        (VehicleParams, {"quad_mass": 0.0}, "quad_mass"),
        (VehicleParams, {"quad_mass": -1.0}, "quad_mass"),
        (VehicleParams, {"load_mass": -0.1}, "load_mass"),
        (VehicleParams, {"link_length": 0.0}, "link_length"),
        (Gains, {"dist_bound": 0.0}, "dist_bound"),
        (Gains, {"di_lyap_weight": 0.4}, "di_lyap_weight"),
        (Gains, {"projection": "none"}, "projection"),
    ],
)
def test_bad_parameters_name_the_parameter(cls: type, kwargs: dict, name: str) -> None:
    with pytest.raises(ParameterError) as info:
        cls(**kwargs)
    assert info.value.name == name
    assert str(info.value).startswith(name + ":")


def test_non_unit_direction_reference_is_refused() -> None:
    with pytest.raises(ValueError, match="unit vector"):
        FixedDirRef((0.0, 0.0, 2.0))


@pytest.mark.parametrize(
    ("text", "line", "needle"),
    [
        (BASE.replace("quad_mass: 1.442", "quad_mass: -1"), 1, "vehicle.quad_mass"),
        (BASE.replace("load_mass: 0.35", "load_mass: -0.35"), 1, "vehicle.load_mass"),
        (BASE.replace("link_length: 0.35", "link_length: 0"), 1, "vehicle.link_length"),
        (BASE.replace("control: 200", "control: -5"), 3, "control"),
        (BASE.replace("control: 200", "control: fast"), 3, "control"),
        (BASE.replace("physics_step: 0.001", "physics_step: 0"), 4, "physics_step"),
        (BASE.replace("physics_step: 0.001", "physics_step: 0.003"), 4, "physics_step"),
        (BASE + "torque_rate: 300\n", 5, "torque_rate"),
        (BASE + "colour: red\n", 5, "colour: unknown key"),
        (BASE + "reference:\n  link_dir: {fixed: [0, 0, 2]}\n", 6, "unit vector"),
        (BASE + "initial:\n  link_dir: [1, 0, 0]\n  link_rate: [1, 0, 0]\n", 7, "perpendicular"),
        (BASE + "controller: {dist_bound: -1}\n", 5, "controller.dist_bound"),
        (BASE + "events:\n  - {t: 2, load_mass: 0.1}\n  - {t: 1, load_mass: 0.2}\n", 7, "time order"),
        ("vehicle: [1, 2\n", 2, "invalid YAML"),
    ],
)
def test_scenario_errors_are_one_line_with_file_line_and_key(text: str, line: int, needle: str) -> None:
    with pytest.raises(FileError) as info:
        parse_scenario(text, "my.yaml")
    msg = str(info.value)
    assert "\n" not in msg
    assert msg.startswith(f"my.yaml:{line}:"), msg
    assert needle in msg


def test_cli_writes_the_summary_json_with_the_spec_keys(tmp_path: Path) -> None:
    out = tmp_path / "s.json"
    assert main(["sim", "fig2", "--duration", "2", "--control", "200", "--json", str(out)]) == 0
    data = json.loads(out.read_text())
    assert tuple(data) == SUMMARY_KEYS
    assert data["t_pos_err_below_1mm_s"] is None  # not reached in 2 s


def test_cli_writes_the_figure(tmp_path: Path) -> None:
    png = tmp_path / "f.png"
    assert main(["sim", "fig2", "--duration", "1", "--plot", str(png)]) == 0
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (["sim", "nonexistent-scenario"], "not a shipped scenario"),
        (["sim", "fig2", "--control", "300"], "physics_step"),
        (["sim", "fig2", "--control", "200", "--torque-rate", "300"], "--torque-rate"),
        (["sim", "fig2", "--duration", "-1"], "--duration"),
        (["sim", "BAD"], "vehicle.quad_mass"),
        (["sim", "fig2", "--control", "200", "--compensate", "--lead-time-constant", "-0.01"],
         "--lead-time-constant: expected a time >= 0 s"),
        (["sim", "fig2", "--lead-time-constant", "0.01"], "--lead-time-constant: only with --compensate"),
    ],
)
def test_cli_user_errors_are_one_line_without_traceback(tmp_path: Path, args: list[str], needle: str) -> None:
    bad = tmp_path / "bad.yaml"
    bad.write_text("vehicle: {quad_mass: 0}\n")
    args = [str(bad) if a == "BAD" else a for a in args]
    proc = subprocess.run(
        [*AEROMANIP, *args], capture_output=True, text=True, timeout=120, check=False
    )
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    assert "Traceback" not in proc.stderr
    assert needle in lines[0]


def test_torque_rate_in_the_file_must_be_a_multiple() -> None:
    sc = parse_scenario(BASE + "torque_rate: 1000\n", "ok.yaml")
    assert sc.torque_rate == 1000.0 and sc.control_rate == 200.0
