"""A log written by aeromanip 0.1.0 (JSON messages, JSON Schemas: tests/data/json-log-0.1.0.mcap)
is still read: its records are exactly the JSON the file holds (decoded here with the mcap
package and json alone), and `replay info`, `plot`, `export`, `rerun` and `recover` work on it."""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import pytest
from aeromanip.logs import channels as ch
from aeromanip.logs.reader import LogReader
from aeromanip.logs.recover import recover
from aeromanip.mission.app.cli import main
from aeromanip.mission.app.rerun import rerun
from mcap.reader import make_reader

LEGACY = Path(__file__).parent / "data" / "json-log-0.1.0.mcap"
PNGS = ["path_3d.png", "position_error.png", "link_error.png", "commands.png", "disturbance.png", "mass.png"]


def stored_json() -> dict[str, list[dict]]:
    """Every message of the fixture, decoded with the mcap package and json alone."""
    out: dict[str, list[dict]] = {}
    with open(LEGACY, "rb") as f:
        for _, channel, message in make_reader(f).iter_messages(log_time_order=True):
            assert channel.message_encoding == "json"
            out.setdefault(channel.topic, []).append(json.loads(message.data))
    return out


def test_the_fixture_is_a_json_log_of_0_1_0() -> None:
    assert LEGACY.stat().st_size < 1_000_000
    with LogReader(LEGACY) as log:
        assert log.format_version == "1"
        assert log.run_info["version"] == "0.1.0" and log.run_info["mission"] == "tiny"
        assert [a.name for a in log.attachments] == ["tiny.yaml"]


def test_records_are_the_stored_json() -> None:
    """Every stored field reads back as stored; a field this version added reads as NaN."""
    stored = stored_json()
    assert {t for t in ch.REPLAY_TOPICS if t not in stored} == set(ch.OPTIONAL_TOPICS)
    with LogReader(LEGACY) as log:
        for topic in (*ch.REPLAY_TOPICS, ch.TF, ch.SCENE):
            if topic in ch.OPTIONAL_TOPICS:
                assert log.records(topic) == [], topic
                continue
            records = log.records(topic)
            assert [{k: r[k] for k in s} for r, s in zip(records, stored[topic], strict=True)] == stored[topic], topic
            spec = ch.CHANNELS.get(topic)
            if spec is None or spec.free_form:
                continue
            added = [f for f in spec.fields if f.name not in stored[topic][0]]
            for r in records:
                assert list(r) == list(stored[topic][0]) + [f.name for f in added]
                for f in added:
                    assert all(math.isnan(x) for x in (r[f.name] if f.length else [r[f.name]])), f.name
        assert log.summary == stored[ch.SUMMARY][-1]
        assert log.summary["outcome"] == "success"


def test_replay_info(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["replay", "info", str(LEGACY), "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    summary = stored_json()[ch.SUMMARY][-1]
    assert report["summary"] == summary and report["outcome"] == "success"
    phases = [(p["name"], p["start_s"]) for p in summary["phases"]]
    assert [(p["phase"], p["start"]) for p in report["phases"]] == phases


def test_replay_plot(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["replay", "plot", str(LEGACY), "--out", str(tmp_path / "p")]) == 0
    assert sorted(p.name for p in (tmp_path / "p").iterdir()) == sorted(PNGS)


def test_replay_export_gives_the_stored_values(tmp_path: Path) -> None:
    assert main(["replay", "export", str(LEGACY), "--out", str(tmp_path / "csv")]) == 0
    with open(tmp_path / "csv" / "vehicle_state.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    states = stored_json()[ch.STATE]
    assert len(rows) == len(states)
    assert [[float(r[f"quad_pos_{a}"]) for a in "xyz"] for r in rows] == [s["quad_pos"] for s in states]


def test_replay_rerun_agrees_to_the_bit() -> None:
    result = rerun(str(LEGACY))
    assert result.ticks == len(stored_json()[ch.STATE])
    assert all(d == 0.0 for d in result.max_diff.values()), result.max_diff


def test_replay_recover_of_a_cut_copy(tmp_path: Path) -> None:
    data = LEGACY.read_bytes()
    broken, fixed = tmp_path / "broken.mcap", tmp_path / "fixed.mcap"
    broken.write_bytes(data[: len(data) * 3 // 5])
    assert main(["replay", "recover", str(broken), str(fixed)]) == 0
    report = recover(broken, tmp_path / "again.mcap")
    assert not report.complete
    stored = stored_json()
    with LogReader(fixed) as log:
        states = log.records(ch.STATE)
        assert 0 < len(states) < len(stored[ch.STATE])
        assert states == stored[ch.STATE][: len(states)]
        assert log.summary is None and log.metadata["recovery"]["complete"] == "false"
