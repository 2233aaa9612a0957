"""The sweep: section and sweep files: what they build, and the one-line errors (file, line, key
path, what was expected) of the command line for every kind of mistake."""

from __future__ import annotations

import subprocess
from pathlib import Path

import pytest
import yaml
from aeromanip.mission.app.cli import main
from aeromanip.mission.mission_file import example_names, example_path, example_text
from aeromanip.mission.perturbations import PERTURBATIONS, START_OFFSET_LIMIT, VEHICLE_DYNAMICS_PERTURBATIONS
from aeromanip.mission.sweep_file import load_mission_and_sweep, shipped_sweeps
from aeromanip.mission.sweep_spec import DEFAULT_RUNS, Fixed, TruncatedNormal, Uniform, Varied
from installed import AEROMANIP, cli_env
from sweep_missions import short_mission_text, write_file


@pytest.fixture
def mission(tmp_path: Path) -> Path:
    return write_file(tmp_path / "short.yaml", short_mission_text())


def test_a_sweep_section_builds_the_varied_parameters_in_the_order_of_the_table(mission: Path) -> None:
    sweep = write_file(mission.parent / "s.yaml", """\
sweep:
  seed: 9
  runs: 12
  vary:
    thrust_disturbance: {dist: normal, mean: 0.1, std: 0.05, low: 0.0, high: 0.25}
    load_mass_factor: {dist: uniform, low: 0.9, high: 1.1}
    gust_force_std_factor: 1.5
  objects:
    box:
      load_mass_factor: 1.2
      object_offset_x: {dist: uniform, low: -0.02, high: 0.02}
""")
    m, spec = load_mission_and_sweep(mission, sweep)
    assert (spec.seed, spec.runs) == (9, 12)
    assert spec.varied == (
        Varied("load_mass_factor", "box", Fixed(1.2)),  # the object's own entry replaces vary's
        Varied("object_offset_x", "box", Uniform(-0.02, 0.02)),
        Varied("thrust_disturbance", None, TruncatedNormal(0.1, 0.05, 0.0, 0.25)),
        Varied("gust_force_std_factor", None, Fixed(1.5)),
    )
    # the same section inside the mission file is the same sweep
    inline = write_file(mission.parent / "inline.yaml", mission.read_text(encoding="utf-8") + sweep.read_text())
    m2, spec2 = load_mission_and_sweep(inline, None)
    assert spec2 == spec and m2.world == m.world


def test_without_a_sweep_the_seeds_alone_vary_from_the_missions_seed(mission: Path) -> None:
    m, spec = load_mission_and_sweep(mission, None)
    assert (spec.seed, spec.runs, spec.varied) == (m.simulator.seed, DEFAULT_RUNS, ())


def test_the_shipped_examples_have_no_sweep_section_and_ci_mild_fits_them() -> None:
    assert "ci-mild" in shipped_sweeps()
    for name in example_names():
        assert "sweep" not in yaml.safe_load(example_text(name))
        m, spec = load_mission_and_sweep(example_path(name), "ci-mild")
        objects = [o.name for o in m.world.objects]
        assert spec.runs == 200 and spec.seed == m.simulator.seed
        assert spec.varied == (*(Varied("load_mass_factor", o, Uniform(0.9, 1.1)) for o in objects),
                               Varied("gust_force_std_factor", None, Fixed(1.5)))


def test_the_table_has_every_kind_of_perturbation_the_issue_names() -> None:
    assert set(PERTURBATIONS) >= {"load_mass_factor", "load_mass_offset", "object_offset_x", "object_offset_y",
                                  "object_offset_z", "thrust_disturbance", "gust_force_std", "gust_force_std_factor",
                                  "gust_correlation_time", "start_offset_x", "start_offset_y", "start_heading_offset"}
    assert {p.name for p in VEHICLE_DYNAMICS_PERTURBATIONS} == {
        "motor_time_constant_factor", "rate_gain_factor", "sensing_delay", "position_noise", "velocity_noise",
        "attitude_noise", "velocity_bias_x", "velocity_bias_y", "velocity_bias_z"}
    assert {p.name for p in PERTURBATIONS.values() if p.per_object} == {
        "load_mass_factor", "load_mass_offset", "object_offset_x", "object_offset_y", "object_offset_z"}


# -- one-line errors -----------------------------------------------------------------------------

V = "sweep:\n  vary:\n    "
"""The start of a sweep file up to its first varied parameter."""

BAD = {
    # name: (sweep file, the line's text, key path, what the message says)
    "unknown-parameter": ("sweep:\n  vary:\n    load_mass_factr: 1.1\n", "load_mass_factr",
                          "sweep.vary.load_mass_factr", "unknown key (did you mean 'load_mass_factor'?)"),
    "unknown-section-key": ("sweep:\n  sead: 3\n", "sead", "sweep.sead", "unknown key (did you mean 'seed'?)"),
    "not-a-sweep-file": ("vary:\n  thrust_disturbance: 0.1\n", "vary", "vary", "unknown key (expected one of: sweep)"),
    "runs-zero": ("sweep:\n  runs: 0\n", "runs", "sweep.runs", "expected a positive integer, got 0"),
    "seed-negative": ("sweep:\n  seed: -1\n", "seed", "sweep.seed", "expected an integer >= 0, got -1"),
    "uniform-empty": (V + "thrust_disturbance: {dist: uniform, low: 0.2, high: 0.1}\n", "thrust_disturbance",
                      "sweep.vary.thrust_disturbance.high", "expected more than low (0.2), got 0.1"),
    "normal-no-std": ("sweep:\n  vary:\n    thrust_disturbance: {dist: normal, mean: 0, low: -1, high: 1}\n",
                      "thrust_disturbance", "sweep.vary.thrust_disturbance", "missing required key 'std'"),
    "normal-negative-std": ("sweep:\n  vary:\n    gust_force_std:\n      dist: normal\n      mean: 0.3\n"
                            "      std: -0.1\n      low: 0\n      high: 1\n", "std: -0.1",
                            "sweep.vary.gust_force_std.std", "expected a positive number, got -0.1"),
    "normal-far-bounds": (V + "thrust_disturbance: {dist: normal, mean: 0, std: 0.01, low: 1, high: 2}\n",
                          "thrust_disturbance", "sweep.vary.thrust_disturbance.mean",
                          "expected bounds that hold some of the normal distribution"),
    "unknown-dist": ("sweep:\n  vary:\n    thrust_disturbance: {dist: gaussian, low: 0, high: 1}\n",
                     "thrust_disturbance", "sweep.vary.thrust_disturbance.dist",
                     "expected one of uniform, normal, got 'gaussian'"),
    "misspelled-bound": (V + "thrust_disturbance: {dist: uniform, low: 0, hgih: 1}\n", "thrust_disturbance",
                         "sweep.vary.thrust_disturbance.hgih", "unknown key (did you mean 'high'?)"),
    "not-a-distribution": ("sweep:\n  vary:\n    thrust_disturbance: lots\n", "thrust_disturbance",
                           "sweep.vary.thrust_disturbance", "expected a number (the same value in every run) or a "
                           "distribution"),
    "factor-not-positive": ("sweep:\n  vary:\n    load_mass_factor: {dist: uniform, low: 0, high: 1.2}\n",
                            "load_mass_factor", "sweep.vary.load_mass_factor",
                            "expected values > 0, got a lower bound of 0 for 'box'"),
    "mass-offset-too-low": ("sweep:\n  objects:\n    box:\n"
                            "      load_mass_offset: {dist: uniform, low: -0.4, high: 0}\n",
                            "load_mass_offset", "sweep.objects.box.load_mass_offset",
                            "expected a lower bound above -0.3 kg (the true mass of 'box' must stay positive), "
                            "got -0.4"),
    "mass-factor-and-offset": ("sweep:\n  vary:\n    load_mass_factor: {dist: uniform, low: 0.5, high: 1}\n"
                               "    load_mass_offset: {dist: uniform, low: -0.2, high: 0}\n",
                               "load_mass_offset", "sweep.vary.load_mass_offset",
                               "expected a lower bound above -0.15 kg with load_mass_factor down to 0.5"),
    "object-below-ground": ("sweep:\n  objects:\n    box:\n      object_offset_z: -0.2\n", "object_offset_z",
                            "sweep.objects.box.object_offset_z", "on or above the ground), got -0.2"),
    "unknown-object": ("sweep:\n  objects:\n    boxx:\n      load_mass_factor: 1.1\n", "boxx",
                       "sweep.objects.boxx", "unknown key (did you mean 'box'?)"),
    "global-under-object": ("sweep:\n  objects:\n    box:\n      thrust_disturbance: 0.1\n", "thrust_disturbance",
                            "sweep.objects.box.thrust_disturbance",
                            "not a per-object parameter: put it under sweep.vary"),
    "start-off-the-stand": ("sweep:\n  vary:\n    start_offset_x: {dist: uniform, low: -0.3, high: 0.3}\n",
                            "start_offset_x", "sweep.vary.start_offset_x",
                            f"expected bounds within +-{START_OFFSET_LIMIT:.3g} m (the vehicle must start on its "
                            "launch stand)"),
    "rigid-row-on-ideal": (V + "motor_time_constant_factor: {dist: uniform, low: 0.8, high: 1.5}\n",
                           "motor_time_constant_factor", "sweep.vary.motor_time_constant_factor",
                           "expected a mission with rigid_body dynamics (its dynamics: section; the motors and the "
                           "rate controller exist only there), got ideal"),
    "negative-noise": (V + "position_noise: {dist: uniform, low: -0.01, high: 0.01}\n", "position_noise",
                       "sweep.vary.position_noise", "expected values >= 0, got a lower bound of -0.01"),
    "bad-yaml": ("sweep:\n  vary: [1, 2\n", None, "", "invalid YAML"),
}


def _line_of(text: str, fragment: str | None) -> int | None:
    if fragment is None:
        return None
    return 1 + text[: text.index(fragment)].count("\n")


@pytest.mark.parametrize("case", sorted(BAD))
def test_a_bad_sweep_file_is_one_line_naming_file_line_and_key(
    mission: Path, case: str, capsys: pytest.CaptureFixture[str]
) -> None:
    text, at, key, message = BAD[case]
    sweep = write_file(mission.parent / "bad.yaml", text)
    assert main(["sweep", str(mission), "--sweep", str(sweep), "--workers", "1"]) == 2
    out, err = capsys.readouterr()
    assert out == ""
    assert err.count("\n") == 1, err
    line = _line_of(text, at)
    where = f"{sweep}:{line}" if line is not None else f"{sweep}:"
    assert err.startswith(f"aeromanip: error: {where}"), err
    if key:
        assert f": {key}: " in err, err
    assert message in err, err


def test_a_bad_sweep_section_in_a_mission_file_is_refused_by_check_and_sweep(
    mission: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    base = mission.read_text(encoding="utf-8")
    inline = write_file(mission.parent / "inline.yaml", base + "sweep:\n  vary:\n    gust_force_std: -1\n")
    line = base.count("\n") + 3
    for argv in (["check", str(inline)], ["sweep", str(inline), "--workers", "1"]):
        assert main(argv) == 2
        _, err = capsys.readouterr()
        assert err == (f"aeromanip: error: {inline}:{line}: sweep.vary.gust_force_std: expected values >= 0, "
                       "got a lower bound of -1\n")


def test_a_sweep_section_and_a_sweep_file_together_are_refused(
    mission: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    inline = write_file(mission.parent / "inline.yaml", mission.read_text(encoding="utf-8") + "sweep:\n  runs: 3\n")
    other = write_file(mission.parent / "other.yaml", "sweep:\n  runs: 4\n")
    assert main(["sweep", str(inline), "--sweep", str(other)]) == 2
    _, err = capsys.readouterr()
    assert err.count("\n") == 1 and "give one of them" in err


@pytest.mark.parametrize(("argv", "message"), [
    (["--runs", "0"], "--runs: expected a positive integer, got 0"),
    (["--workers", "0"], "--workers: expected a positive integer, got 0"),
    (["--max-wall", "-1"], "--max-wall: expected a positive number of seconds, got -1"),
    (["--min-success", "1.5"], "--min-success: expected a fraction in [0, 1], got 1.5"),
    (["--json", "no/such/dir/r.json"], "--json no/such/dir/r.json: no directory no/such/dir"),
    (["--sweep", "no-such-sweep"], "no-such-sweep: no such file, and not a shipped sweep (ci-mild)"),
])
def test_bad_sweep_options_are_one_line(mission: Path, argv: list[str], message: str,
                                        capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["sweep", str(mission), *argv]) == 2
    _, err = capsys.readouterr()
    assert err == f"aeromanip: error: {message}\n"


@pytest.mark.parametrize(("argv", "message"), [
    (["--sweep", "ci-mild"], "--sweep: give --sweep-run K too (the run of the sweep to fly)"),
    (["--sweep-run", "-1"], "--sweep-run: expected a run number >= 0, got -1"),
    (["--sweep-run", "2", "--seed", "3"], "--seed: not with --sweep-run (the run has its own seed)"),
    (["--sweep-run", "2", "--dynamics", "iris"],
     "--dynamics: not with --sweep-run (the run flies the mission file's dynamics, as the sweep did)"),
])
def test_bad_sweep_run_options_are_one_line(mission: Path, argv: list[str], message: str,
                                            capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["run", str(mission), "--no-log", *argv]) == 2
    _, err = capsys.readouterr()
    assert err == f"aeromanip: error: {message}\n"


def test_the_installed_command_refuses_a_bad_sweep_file_without_a_traceback(mission: Path) -> None:
    sweep = write_file(mission.parent / "bad.yaml", "sweep:\n  vary:\n    load_mass_factr: 1.1\n")
    r = subprocess.run([*AEROMANIP, "sweep", str(mission), "--sweep", str(sweep)], cwd=mission.parent,
                       env=cli_env(), capture_output=True, text=True, timeout=120)
    assert r.returncode == 2
    assert r.stderr == (f"aeromanip: error: {sweep}:3: sweep.vary.load_mass_factr: unknown key "
                        "(did you mean 'load_mass_factor'?)\n")
