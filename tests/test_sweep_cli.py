"""``aeromanip sweep`` end to end: the JSON report against the runs it counts, the JUnit XML, the
plots, the printed commands that fly each failure again (and do), the CI gate's exit codes, the
wall-time limit, and the logs (none by default)."""

from __future__ import annotations

import io
import json
import shlex
import subprocess
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from aeromanip.logs.reader import LogReader
from aeromanip.mission.app.cli import main
from aeromanip.mission.app.sweep_report import SweepProgress
from aeromanip.mission.sweep_file import load_mission_and_sweep
from aeromanip.mission.sweep_run import RunOutcome, RunTask, log_name, run_one
from aeromanip.mission.sweep_stats import wilson_interval
from installed import AEROMANIP, cli_env
from sweep_missions import SPLIT_SWEEP, short_mission_text, write_file


@dataclass
class Swept:
    dir: Path
    mission: Path
    sweep: Path
    code: int
    out: str
    err: str
    report: dict[str, Any]
    junit: Path
    plots: Path


@pytest.fixture(scope="module")
def swept(tmp_path_factory: pytest.TempPathFactory) -> Swept:
    d = tmp_path_factory.mktemp("cli")
    mission = write_file(d / "short.yaml", short_mission_text())
    sweep = write_file(d / "split.yaml", SPLIT_SWEEP)
    argv = ["sweep", "short.yaml", "--sweep", "split.yaml", "--workers", "2", "--json", "r.json",
            "--junit", "r.xml", "--plot", "plots"]
    r = subprocess.run([*AEROMANIP, *argv], cwd=d, env=cli_env(), capture_output=True, text=True, timeout=600)
    report = json.loads((d / "r.json").read_text(encoding="utf-8")) if (d / "r.json").exists() else {}
    return Swept(d, mission, sweep, r.returncode, r.stdout, r.stderr, report, d / "r.xml", d / "plots")


@pytest.mark.slow
def test_the_json_report_adds_up_the_runs(swept: Swept) -> None:
    assert swept.code == 0, swept.err
    r = swept.report
    runs = r["per_run"]
    assert [p["run"] for p in runs] == [0, 1, 2, 3]
    assert (r["runs"], r["requested_runs"], r["stopped_early"], r["workers"]) == (4, 4, False, 2)
    ok = [p["outcome"] == "success" for p in runs]
    assert r["successes"] == sum(ok) == 2 and r["success_rate"] == 0.5
    assert r["success_ci95"] == list(wilson_interval(2, 4))
    assert r["failures_by_reason"] == {"aborted: grasp of 'box' failed after # attempts": 2}
    placements = [e for p in runs for e in p["placement_error_m"]]
    peaks = [p["peak_pos_err_m"] for p in runs]
    trues = [p["peak_true_pos_err_m"] for p in runs]
    assert trues == peaks  # the ideal plant reports its true state
    for key, values in (("placement_error_m", placements), ("peak_pos_err_m", peaks), ("peak_true_pos_err_m", trues)):
        assert r[key] == dict(zip(("p50", "p90", "p99"), np.percentile(values, [50, 90, 99]).tolist(), strict=True))
    assert r["gate_pauses"]["total"] == sum(p["gate_pauses"] for p in runs)
    assert r["wall_time_s"] > 0 and r["varied"] == {"object_offset_y[box]": "uniform [-0.15, 0.15]"}
    assert [w["run"] for w in r["worst_runs"]][:2] == [f["run"] for f in sorted(
        r["failures"], key=lambda f: -runs[f["run"]]["peak_pos_err_m"])]


@pytest.mark.slow
def test_the_terminal_shows_the_table_the_failures_commands_and_the_progress(swept: Swept) -> None:
    out = swept.out
    assert "success rate               0.5000 (2/4), 95 % CI (Wilson)" in out
    assert "2  aborted: grasp of 'box' failed after # attempts" in out
    for f in swept.report["failures"]:
        assert f["command"] == f"aeromanip run short.yaml --sweep split.yaml --sweep-run {f['run']}"
        assert f["command"] in out
    # stderr is not a terminal here: plain progress lines, the last with every run
    progress = [line for line in swept.err.splitlines() if line.startswith("sweep: ")]
    assert progress and progress[-1].startswith("sweep: 4/4 runs, 2 ok, 2 failed")
    assert "\r" not in swept.err


@pytest.mark.slow
def test_the_junit_xml_has_a_test_case_per_run_and_the_failures_with_their_reasons(swept: Swept) -> None:
    root = ET.parse(swept.junit).getroot()
    assert root.tag == "testsuites"
    (suite,) = root.findall("testsuite")
    cases = suite.findall("testcase")
    failed = [c for c in cases if c.find("failure") is not None]
    assert (len(cases), len(failed)) == (4, 2)
    assert suite.get("tests") == root.get("tests") == "4"
    assert suite.get("failures") == root.get("failures") == "2" and suite.get("errors") == "0"
    assert len({c.get("name") for c in cases}) == 4
    by_run = {p["run"]: p for p in swept.report["per_run"]}
    for c in failed:
        run = int(str(c.get("name")).split()[1])
        f = c.find("failure")
        assert f is not None
        assert f.get("message") == "aborted: grasp of 'box' failed after # attempts"
        assert f.get("type") == "aborted"
        assert by_run[run]["reason"] in (f.text or "") and by_run[run]["command"] in (f.text or "")


@pytest.mark.slow
def test_the_plots_are_written(swept: Swept) -> None:
    files = sorted(p.name for p in swept.plots.iterdir())
    assert files == ["placement_error.png", "success_vs_object_offset_y-box.png"]
    for name in files:
        assert (swept.plots / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.slow
def test_the_printed_command_flies_the_failure_again(swept: Swept) -> None:
    failure = swept.report["failures"][0]
    run = failure["run"]
    argv = shlex.split(failure["command"])
    assert argv[:2] == ["aeromanip", "run"]
    r = subprocess.run([*AEROMANIP, *argv[1:], "--no-log", "--json", "again.json"], cwd=swept.dir, env=cli_env(),
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 1, r.stderr  # the mission failed again
    again = json.loads((swept.dir / "again.json").read_text(encoding="utf-8"))
    record = swept.report["per_run"][run]
    assert (again["outcome"], again["reason"], again["seed"]) == (record["outcome"], record["reason"], record["seed"])
    assert again["peak_pos_err_m"] == record["peak_pos_err_m"] and again["sim_time_s"] == record["sim_time_s"]
    # ... and its whole summary is that run's, bit for bit but the wall time
    mission, spec = load_mission_and_sweep(swept.mission, swept.sweep)
    summary = run_one(RunTask(mission, spec, run)).summary
    assert summary is not None
    drop = {"wall_time_s"}
    assert {k: v for k, v in again.items() if k not in drop} == \
        json.loads(json.dumps({k: v for k, v in summary.items() if k not in drop}))
    assert f"sweep run {run} (sweep seed 5): object_offset_y[box] = " in r.stdout


@pytest.fixture
def short(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    monkeypatch.chdir(tmp_path)
    return write_file(tmp_path / "short.yaml", short_mission_text())


@pytest.mark.parametrize(("min_success", "code"), [(0.2, 0), (0.21, 1)])
def test_min_success_gates_on_the_lower_end_of_the_interval(
    short: Path, min_success: float, code: int, capsys: pytest.CaptureFixture[str]
) -> None:
    # one run, a success: the Wilson interval is [0.2065, 1]
    low = wilson_interval(1, 1)[0]
    assert 0.2 < low < 0.21
    assert main(["sweep", str(short), "--runs", "1", "--workers", "1", "--min-success", str(min_success)]) == code
    out = capsys.readouterr().out
    verdict = "pass" if code == 0 else "FAIL"
    assert f"CI gate: lower end of the 95 % CI {low:.4f}" in out and out.rstrip().endswith(verdict)


def test_max_wall_stops_early_with_the_runs_that_finished(short: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["sweep", str(short), "--runs", "50", "--workers", "1", "--max-wall", "2", "--json", "r.json"]) == 0
    out = capsys.readouterr().out
    r = json.loads(Path("r.json").read_text(encoding="utf-8"))
    assert r["stopped_early"] is True and r["requested_runs"] == 50
    assert r["runs"] < 50 and [p["run"] for p in r["per_run"]] == list(range(r["runs"]))
    assert f"STOPPED EARLY at the wall-time limit: {r['runs']} of 50 runs counted" in out


def test_a_sweep_writes_no_logs_unless_asked_and_keeps_each_runs_log_with_log_dir(
    short: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    before = set(short.parent.rglob("*"))
    assert main(["sweep", str(short), "--runs", "2", "--workers", "1"]) == 0
    assert set(short.parent.rglob("*")) == before
    assert main(["sweep", str(short), "--runs", "2", "--workers", "1", "--log-dir", "logs", "--json", "r.json"]) == 0
    capsys.readouterr()
    report = json.loads(Path("r.json").read_text(encoding="utf-8"))
    assert sorted(p.name for p in Path("logs").iterdir()) == [log_name(0), log_name(1)]
    for record in report["per_run"]:
        with LogReader(Path("logs") / log_name(record["run"])) as log:
            assert log.summary is not None
            assert (log.summary["seed"], log.summary["outcome"], log.summary["peak_pos_err_m"]) == (
                record["seed"], record["outcome"], record["peak_pos_err_m"])


class _Terminal(io.StringIO):
    def isatty(self) -> bool:
        return True


def _outcome(index: int, result: str) -> RunOutcome:
    return RunOutcome(index, index, (), result, None if result == "success" else "x", None, 0.1)


def test_the_progress_bar_redraws_one_line_on_a_terminal_and_prints_plain_lines_otherwise() -> None:
    tty = _Terminal()
    bar = SweepProgress(4, tty)
    for k, result in enumerate(["success", "aborted", "cut", "success", "success"]):
        bar(_outcome(k, result))
    bar.finish()
    text = tty.getvalue()
    assert text.count("\r") == 4 and text.endswith("\n") and text.count("\n") == 1  # a cut run is not counted
    assert text.rstrip("\n").rsplit("\r", 1)[1].startswith("sweep [" + "#" * SweepProgress.WIDTH + "] 4/4 runs, 3 ok")

    plain = io.StringIO()
    bar = SweepProgress(40, plain)
    for k in range(13):
        bar(_outcome(k, "success"))
    bar.finish()
    lines = plain.getvalue().splitlines()
    assert [line.split(" runs")[0] for line in lines] == ["sweep: 1/40", "sweep: 5/40", "sweep: 9/40", "sweep: 13/40"]
    assert "\r" not in plain.getvalue()
