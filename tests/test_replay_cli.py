"""The ``replay`` handlers on a synthetic log: info, plot, export, recover, and one-line user
errors with a non-zero exit code."""

from __future__ import annotations

import csv
import json
import math
import warnings
from pathlib import Path

import numpy as np
import pytest
from aeromanip.logs import channels as ch
from aeromanip.logs.reader import LogReader
from aeromanip.logs.synthetic import write_synthetic_log
from aeromanip.logs.writer import LogWriter
from aeromanip.mission.app.cli import main
from aeromanip.mission.app.log_plots import estimate_errors, load_series

PNGS = ["path_3d.png", "position_error.png", "link_error.png", "commands.png", "disturbance.png", "mass.png"]


def run(argv: list[str]) -> int:
    return main(["replay", *argv])


@pytest.fixture(scope="module")
def log(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict]:
    path = tmp_path_factory.mktemp("replay") / "run.mcap"
    result = write_synthetic_log(path, duration_s=12.0, rate_hz=100.0)
    return path, result.summary


def test_info_shows_timeline_errors_events_and_the_exact_summary(
        log: tuple[Path, dict], capsys: pytest.CaptureFixture[str]) -> None:
    path, summary = log
    assert run(["info", str(path)]) == 0
    out = capsys.readouterr().out
    for text in ("mission    synthetic", "backend    synthetic", "duration   12.000 s", "outcome    success",
                 "takeoff", "transport", "gate pause", "grasp_result", "load mass 0.0 -> 0.2 kg",
                 "placement_error_m = 0.0123", "summary (as the run wrote it)"):
        assert text in out, text
    assert f"peak_pos_err: {summary['peak_pos_err']!r}" in out


def test_info_json_reproduces_the_summary(log: tuple[Path, dict], capsys: pytest.CaptureFixture[str]) -> None:
    path, summary = log
    assert run(["info", str(path), "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["summary"] == summary
    assert [p["phase"] for p in report["phases"]][:2] == ["takeoff", "approach"]
    assert len(report["gate_pauses"]) == 1


def test_plot_writes_the_pngs(log: tuple[Path, dict], tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path, _ = log
    out = tmp_path / "plots"
    assert run(["plot", str(path), "--out", str(out)]) == 0
    assert sorted(p.name for p in out.iterdir()) == sorted(PNGS)
    for name in PNGS:
        data = (out / name).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 10_000, name
    assert capsys.readouterr().out.split() == [str(out / n) for n in PNGS]


def test_plot_shows_the_estimate_error_against_the_truth_of_the_same_log_or_another(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """A bridge's log has the truth next to the state; a run's log takes it from the bridge's
    (``--truth``): either way estimate_error.png is drawn, from errors that are the state minus the
    truth at the same instants (the synthetic truth is off by known amounts)."""
    both, run_only = tmp_path / "bridge.mcap", tmp_path / "run.mcap"
    write_synthetic_log(both, duration_s=6.0, rate_hz=100.0, truth=True)
    write_synthetic_log(run_only, duration_s=6.0, rate_hz=100.0)
    for argv in (["plot", str(both), "--out", str(tmp_path / "a")],
                 ["plot", str(run_only), "--out", str(tmp_path / "b"), "--truth", str(both)]):
        assert run(argv) == 0
        assert (Path(argv[3]) / "estimate_error.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    capsys.readouterr()
    with LogReader(both) as log:
        s = load_series(log, [ch.STATE, ch.TRUTH])
    found = estimate_errors(s[ch.STATE], s[ch.TRUTH])
    assert found is not None
    t, e = found
    expected = np.stack([0.004 * np.sin(0.3 * t), np.full_like(t, -0.003), np.full_like(t, 0.002)], axis=1)
    assert np.allclose(e["position"], expected, atol=1e-12)
    assert np.allclose(e["velocity"], 0.01 * np.abs(np.cos(0.3 * t)), atol=1e-12)
    assert np.allclose(e["attitude"], 0.0, atol=1e-6) and math.isclose(t[0], 0.0)
    assert run(["plot", str(run_only), "--out", str(tmp_path / "c"), "--truth", str(run_only)]) == 2
    assert "no /vehicle/truth channel" in capsys.readouterr().err


def test_export_writes_csvs(log: tuple[Path, dict], tmp_path: Path) -> None:
    path, _ = log
    out = tmp_path / "csv"
    assert run(["export", str(path), "--format", "csv", "--out", str(out)]) == 0
    assert {p.name for p in out.iterdir()} == {f"{c.file_stem}.csv" for c in ch.CHANNELS.values()}
    with open(out / "command.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    with LogReader(path) as r:
        commands = r.records(ch.COMMAND)
    assert [float(row["thrust"]) for row in rows] == [c["thrust"] for c in commands]
    only = tmp_path / "only"
    assert run(["export", str(path), "--out", str(only), "--topics", "/reference", "controller/internals"]) == 0
    assert sorted(p.name for p in only.iterdir()) == ["controller_internals.csv", "reference.csv"]


def test_recover_and_info_on_a_crashed_log(log: tuple[Path, dict], tmp_path: Path,
                                           capsys: pytest.CaptureFixture[str]) -> None:
    path, _ = log
    broken, fixed = tmp_path / "broken.mcap", tmp_path / "fixed.mcap"
    data = path.read_bytes()
    broken.write_bytes(data[: len(data) * 2 // 3])
    assert run(["info", str(broken)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "truncated" in err and "replay recover" in err
    assert run(["recover", str(broken), str(fixed)]) == 0
    assert "dropped the rest" in capsys.readouterr().out
    assert run(["info", str(fixed)]) == 0
    out = capsys.readouterr().out
    assert "summary: none - the run did not finish" in out
    assert "outcome    unknown" in out and "recovered" in out


@pytest.mark.parametrize("argv", [
    ["info", "{missing}"],
    ["info", "{text}"],
    ["plot", "{text}", "--out", "{tmp}/p"],
    ["export", "{text}", "--out", "{tmp}/e"],
    ["export", "{log}", "--out", "{tmp}/e", "--topics", "/tf"],
    ["export", "{log}", "--out", "{text}/sub"],
    ["recover", "{text}", "{tmp}/fixed.mcap"],
    ["recover", "{missing}", "{tmp}/fixed.mcap"],
])
def test_user_errors_are_one_line_without_traceback(
        argv: list[str], log: tuple[Path, dict], tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    text = tmp_path / "mission.yaml"
    text.write_text("name: x\n")
    values = {"missing": str(tmp_path / "none.mcap"), "text": str(text), "tmp": str(tmp_path), "log": str(log[0])}
    assert run([a.format(**values) for a in argv]) == 2
    captured = capsys.readouterr()
    assert captured.err.startswith("aeromanip: error: ")
    assert captured.err.count("\n") == 1
    assert "Traceback" not in captured.err


def test_a_log_killed_before_its_first_tick_still_works(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path, snap, fixed = tmp_path / "live.mcap", tmp_path / "snap.mcap", tmp_path / "fixed.mcap"
    writer = LogWriter(path)
    snap.write_bytes(path.read_bytes())  # what a kill right after opening leaves
    writer.close()
    assert run(["recover", str(snap), str(fixed)]) == 0
    assert run(["info", str(fixed)]) == 0
    assert "(no phase events)" in capsys.readouterr().out
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert run(["plot", str(fixed), "--out", str(tmp_path / "p")]) == 0
    assert run(["export", str(fixed), "--out", str(tmp_path / "e")]) == 0
    assert (tmp_path / "e" / "vehicle_state.csv").read_text().startswith("t,quad_pos_x,")
