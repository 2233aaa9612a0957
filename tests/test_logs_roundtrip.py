"""Records written with LogWriter come back from LogReader exactly (floats bit for bit), with the
metadata and the attachment; the same records give the same bytes; bad records are refused."""

from __future__ import annotations

import math
import struct
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from aeromanip.logs import channels as ch
from aeromanip.logs.derived import complete
from aeromanip.logs.reader import LogReader
from aeromanip.logs.synthetic import tick_records, write_synthetic_log
from aeromanip.logs.writer import LogAttachment, LogWriter, run_metadata
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

TOPICS = (ch.STATE, ch.REFERENCE, ch.COMMAND, ch.COMMAND_APPLIED, ch.INTERNALS, ch.TRUTH)


def bits(x: Any) -> Any:
    """A value with every float replaced by its IEEE-754 bit pattern (so -0.0 != 0.0)."""
    if isinstance(x, float):
        return ("f", struct.pack("<d", x))
    if isinstance(x, dict):
        return {k: bits(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [bits(v) for v in x]
    return x


finite = st.floats(allow_nan=False, allow_infinity=False)
vec3 = st.lists(finite, min_size=3, max_size=3)


@st.composite
def state_records(draw: st.DrawFn) -> list[dict[str, Any]]:
    n = draw(st.integers(1, 5))
    times = sorted(draw(st.lists(st.floats(0.0, 1e6), min_size=n, max_size=n)))
    out = []
    for t in times:
        rec: dict[str, Any] = {"t": t}
        for f in ch.CHANNELS[ch.STATE].wire_fields[1:]:
            rec[f.name] = draw(st.lists(finite, min_size=f.length, max_size=f.length))
        out.append(rec)
    return out


@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(records=state_records())
def test_state_records_round_trip_bit_exact(tmp_path: Path, records: list[dict[str, Any]]) -> None:
    path = tmp_path / "rt.mcap"
    with LogWriter(path) as log:
        for r in records:
            log.write(ch.STATE, r["t"], r)
    with LogReader(path) as log:
        back = log.records(ch.STATE)
    # the stored fields come back to the bit; r, n and w are derived from them by the reader
    assert [bits(r) for r in back] == [bits(complete(ch.STATE, dict(r))) for r in records]


def test_every_channel_round_trips_with_metadata_and_attachment(tmp_path: Path) -> None:
    path = tmp_path / "all.mcap"
    mission = tmp_path / "mission.yaml"
    mission.write_bytes(b"name: demo\n# comment kept verbatim\ntasks: []\n")
    params = {"gains": {"est_gain_cm": 1.0, "dist_bound": 0.3}, "control_rate": 200.0}
    meta = run_metadata(version="0.1.0", backend="sim", seed=7, mission="demo", parameters=params,
                        backend_settings={"physics_step": 0.001})
    written: dict[str, list[dict[str, Any]]] = {t: [] for t in TOPICS}
    events = []
    with LogWriter(path, metadata=meta, attachments=[LogAttachment.from_file(mission)]) as log:
        for i in range(50):
            t = i * 0.005
            recs = tick_records(t, 0.1, "torque" if i % 2 else "control")
            for topic in TOPICS:
                log.write(topic, t, recs[topic])
                written[topic].append(recs[topic])
            if i % 10 == 0:
                ev = {"t": t, "kind": "gate_pause", "phase": "grasp", "task": 0, "data": {"error": 0.1 + i}}
                log.event(t, ev)
                events.append(ev)
        summary = {"outcome": "success", "placement_errors": [0.01, 0.02], "nested": {"x": -0.0}}
        log.close(summary)
    with LogReader(path) as log:
        for topic in TOPICS:
            assert bits(log.records(topic)) == bits(written[topic]), topic
        assert log.records(ch.EVENTS) == events
        assert bits(log.summary) == bits(summary)
        assert log.run_info == {"version": "0.1.0", "backend": "sim", "seed": "7", "mission": "demo",
                                "backend_settings": '{"physics_step":0.001}'}
        assert log.parameters == params
        (att,) = log.attachments
        assert (att.name, att.media_type, att.data) == ("mission.yaml", "application/yaml", mission.read_bytes())
        for topic in ch.REPLAY_TOPICS:
            name, encoding, data = log.schema_of(topic)
            assert encoding == "protobuf" and name == ch.CHANNELS[topic].schema_name


def test_messages_yield_topic_time_record_in_time_order(tmp_path: Path) -> None:
    path = tmp_path / "order.mcap"
    with LogWriter(path) as log:
        for i in range(20):
            recs = tick_records(i * 0.01)
            log.write(ch.STATE, i * 0.01, recs[ch.STATE])
            log.write(ch.COMMAND, i * 0.01, recs[ch.COMMAND])
    with LogReader(path) as log:
        msgs = list(log.messages([ch.STATE, ch.COMMAND]))
    assert [m.topic for m in msgs] == [ch.STATE, ch.COMMAND] * 20
    assert [m.t for m in msgs] == [i * 0.01 for i in range(20) for _ in range(2)]
    topic, t, record = msgs[3]
    assert (topic, t) == (ch.COMMAND, 0.01) and record["t"] == 0.01


def test_same_records_give_byte_identical_messages(tmp_path: Path) -> None:
    a, b = tmp_path / "a.mcap", tmp_path / "b.mcap"
    write_synthetic_log(a, duration_s=6.0, rate_hz=100.0)
    write_synthetic_log(b, duration_s=6.0, rate_hz=100.0, flush_interval_s=0.001)  # other chunking
    with LogReader(a) as la, LogReader(b) as lb:
        ra, rb = list(la.raw_messages()), list(lb.raw_messages())
        topics = {m.topic for m in ra}
    assert ra == rb
    assert (set(ch.REPLAY_TOPICS) - set(ch.OPTIONAL_TOPICS)) | set(ch.FOXGLOVE_TOPICS) == topics


def test_numpy_values_are_written_as_plain_numbers(tmp_path: Path) -> None:
    path = tmp_path / "np.mcap"
    rec = tick_records(0.5)[ch.STATE]
    as_np = {k: (np.array(v) if isinstance(v, list) else np.float64(v)) for k, v in rec.items()}
    with LogWriter(path) as log:
        log.write(ch.STATE, 0.5, as_np)
    with LogReader(path) as log:
        assert bits(log.records(ch.STATE)) == bits([rec])


def test_non_finite_floats_are_kept(tmp_path: Path) -> None:
    """float64 on the wire: NaN (its bits too) and the infinities come back as written."""
    path = tmp_path / "nan.mcap"
    rec = tick_records(0.5)[ch.INTERNALS]
    quiet_nan_with_payload = struct.unpack("<d", struct.pack("<Q", 0x7FF8_0000_0000_0123))[0]
    rec["dist_est"] = quiet_nan_with_payload
    rec["acc_cmd"] = [-0.0, math.inf, -math.inf]
    with LogWriter(path) as log:
        log.write(ch.INTERNALS, 0.5, rec)
    with LogReader(path) as log:
        (back,) = log.records(ch.INTERNALS)
    wire = {f.name for f in ch.CHANNELS[ch.INTERNALS].wire_fields}
    assert bits({k: back[k] for k in wire}) == bits({k: rec[k] for k in wire})
    # the derived n* = T*/|T*| is recomputed from what was written (here: from the non-finite T*)
    assert bits(back) == bits(complete(ch.INTERNALS, {k: rec[k] for k in wire}))


@pytest.mark.parametrize(("change", "message"), [
    (lambda r: r.pop("quad_vel"), "missing: ['quad_vel']"),
    (lambda r: r.update(extra=1.0), "unexpected: ['extra']"),
    (lambda r: r.update(t=9.0), "differs from the write time"),
    (lambda r: r.update(quad_pos=[1.0, 2.0]), "flat list of 3 numbers"),
    (lambda r: r.update(attitude=[[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]), "flat list of 9 numbers"),
])
def test_records_that_break_the_contract_are_refused(tmp_path: Path, change: Any, message: str) -> None:
    rec = dict(tick_records(0.5)[ch.STATE])
    change(rec)
    with LogWriter(tmp_path / "bad.mcap") as log, pytest.raises(ValueError, match=message.replace("[", r"\[")):
        log.write(ch.STATE, 0.5, rec)


def test_unknown_topic_and_bad_tick_are_refused(tmp_path: Path) -> None:
    with LogWriter(tmp_path / "bad.mcap") as log:
        with pytest.raises(ValueError, match="cannot write topic '/nope'"):
            log.write("/nope", 0.0, {"t": 0.0})
        with pytest.raises(ValueError, match="cannot write topic '/mission/summary'"):
            log.write(ch.SUMMARY, 0.0, {"t": 0.0})
        cmd = dict(tick_records(0.0)[ch.COMMAND], tick="sometimes")
        with pytest.raises(ValueError, match="one of control, torque"):
            log.write(ch.COMMAND, 0.0, cmd)
        with pytest.raises(ValueError, match="negative"):
            log.write(ch.COMMAND, -1.0, dict(tick_records(0.0)[ch.COMMAND], t=-1.0))


def test_metadata_values_must_be_strings(tmp_path: Path) -> None:
    with pytest.raises(TypeError, match="must be strings"):
        LogWriter(tmp_path / "m.mcap", metadata={"aeromanip": {"seed": 7}})  # type: ignore[dict-item]


def test_events_get_defaults_and_writes_after_close_fail(tmp_path: Path) -> None:
    path = tmp_path / "ev.mcap"
    log = LogWriter(path)
    log.event(1.5, {"kind": "abort"})
    log.write(ch.EVENTS, 2.0, {"t": 2.0, "kind": "failsafe", "phase": "land", "task": None, "data": {"why": "x"}})
    log.close()
    log.close()  # closing twice does nothing
    with pytest.raises(ValueError, match="closed"):
        log.event(3.0, {"kind": "abort"})
    with LogReader(path) as r:
        assert r.records(ch.EVENTS) == [
            {"t": 1.5, "kind": "abort", "phase": None, "task": None, "data": {}},
            {"t": 2.0, "kind": "failsafe", "phase": "land", "task": None, "data": {"why": "x"}},
        ]
        assert r.summary is None


def test_a_tick_is_written_up_to_its_bad_record(tmp_path: Path) -> None:
    """``write_tick`` logs what ``write`` would for each record, and on a bad record raises after
    logging the ones before it."""
    path = tmp_path / "tick.mcap"
    recs = tick_records(0.5)
    state = tuple(recs[ch.STATE][f.name] for f in ch.CHANNELS[ch.STATE].wire_fields)
    command = tuple(recs[ch.COMMAND][f.name] for f in ch.CHANNELS[ch.COMMAND].wire_fields)
    with LogWriter(path) as log:
        log.write_tick(0.5, [(ch.STATE, state), (ch.COMMAND, command)])
        with pytest.raises(ValueError, match="/command"):
            log.write_tick(0.6, [(ch.STATE, (0.6, *state[1:])), (ch.COMMAND, (0.6, *command[1:-1]))])
    with LogReader(path) as back:
        assert [r["t"] for r in back.records(ch.STATE)] == [0.5, 0.6]
        assert back.records(ch.COMMAND) == [recs[ch.COMMAND]]
