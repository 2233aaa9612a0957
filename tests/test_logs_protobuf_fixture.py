"""A log written before the writer took the records of a tick in one call (tests/data/protobuf-log-2.mcap,
format 2, protobuf) is still read, and this version writes its messages with the same bytes: every
record of it, encoded again, gives the stored message, so the log format did not change. `replay
info`, `plot`, `export`, `rerun` and `recover` work on it."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import pytest
from aeromanip.logs import channels as ch
from aeromanip.logs.encoder import RecordEncoder
from aeromanip.logs.reader import LogReader
from aeromanip.logs.recover import recover
from aeromanip.mission.app.cli import main
from aeromanip.mission.app.rerun import rerun

FIXTURE = Path(__file__).parent / "data" / "protobuf-log-2.mcap"
PNGS = ["path_3d.png", "position_error.png", "link_error.png", "commands.png", "disturbance.png", "mass.png"]
PER_TICK = (ch.STATE, ch.REFERENCE, ch.COMMAND, ch.COMMAND_APPLIED, ch.INTERNALS)


def test_the_fixture_is_a_protobuf_log_of_format_2() -> None:
    assert FIXTURE.stat().st_size < 1_000_000
    with LogReader(FIXTURE) as log:
        assert log.format_version == "2"
        assert log.metadata[ch.FORMAT_RECORD]["encoding"] == "protobuf"
        assert log.run_info["mission"] == "tiny" and [a.name for a in log.attachments] == ["tiny.yaml"]


def test_its_records_encode_again_to_the_stored_bytes() -> None:
    """The records read back, encoded by this version's writer (a tick's records in one call, as the
    control loop hands them over), are the stored messages byte for byte, /tf and /scene included."""
    with LogReader(FIXTURE) as log:
        stored: dict[str, list[tuple[int, bytes]]] = {}
        for m in log.raw_messages():
            stored.setdefault(m.topic, []).append((m.log_time, m.data))
        records = {topic: log.records(topic) for topic in PER_TICK}
    fields = {topic: [f.name for f in ch.CHANNELS[topic].wire_fields] for topic in PER_TICK}
    encoder = RecordEncoder(scene_rate_hz=20.0)
    out: list[tuple[str, int, bytes]] = []
    for i in range(len(records[ch.STATE])):
        t = records[ch.STATE][i]["t"]
        encoder.tick(t, [(topic, tuple(records[topic][i][n] for n in fields[topic])) for topic in PER_TICK], out)
    again: dict[str, list[tuple[int, bytes]]] = {}
    for topic, ns, data in out:
        again.setdefault(topic, []).append((ns, data))
    for topic in (*PER_TICK, ch.TF, ch.SCENE):
        assert again[topic] == stored[topic], topic


def test_replay_info(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["replay", "info", str(FIXTURE), "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    with LogReader(FIXTURE) as log:
        summary = log.summary
    assert summary is not None and report["summary"] == summary and report["outcome"] == "success"


def test_replay_plot(tmp_path: Path) -> None:
    assert main(["replay", "plot", str(FIXTURE), "--out", str(tmp_path / "p")]) == 0
    assert sorted(p.name for p in (tmp_path / "p").iterdir()) == sorted(PNGS)


def test_replay_export_gives_the_stored_values(tmp_path: Path) -> None:
    assert main(["replay", "export", str(FIXTURE), "--out", str(tmp_path / "csv")]) == 0
    with open(tmp_path / "csv" / "vehicle_state.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    with LogReader(FIXTURE) as log:
        states = log.records(ch.STATE)
    assert len(rows) == len(states) > 0
    assert [[float(r[f"quad_pos_{a}"]) for a in "xyz"] for r in rows] == [list(s["quad_pos"]) for s in states]


def test_replay_rerun_agrees_to_the_bit() -> None:
    result = rerun(str(FIXTURE))
    assert result.ticks > 0
    assert all(d == 0.0 for d in result.max_diff.values()), result.max_diff


def test_replay_recover_of_a_cut_copy(tmp_path: Path) -> None:
    data = FIXTURE.read_bytes()
    broken, fixed = tmp_path / "broken.mcap", tmp_path / "fixed.mcap"
    broken.write_bytes(data[: len(data) * 3 // 5])
    assert main(["replay", "recover", str(broken), str(fixed)]) == 0
    assert not recover(broken, tmp_path / "again.mcap").complete
    with LogReader(FIXTURE) as log:
        stored = log.records(ch.STATE)
    with LogReader(fixed) as log:
        states = log.records(ch.STATE)
        assert 0 < len(states) < len(stored)
        assert states == stored[: len(states)]
