"""The protobuf encoding of the channels: the fast packer writes exactly what the protobuf library
serializes for the same record (any float64, NaN and -0.0 included), the schema follows the channel
table field for field, and a log decodes with the mcap package's own protobuf decoder
(``mcap-protobuf-support``) to the records that were written."""

from __future__ import annotations

import struct
from pathlib import Path
from typing import Any

import pytest
from aeromanip.logs import channels as ch
from aeromanip.logs import schemas, wire
from aeromanip.logs.reader import LogReader
from aeromanip.logs.synthetic import write_synthetic_log
from hypothesis import given, settings
from hypothesis import strategies as st
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory

any_float = st.one_of(st.floats(allow_nan=True, allow_infinity=True, allow_subnormal=True),
                      st.sampled_from([0.0, -0.0, 5e-324, -1.7976931348623157e308]))


def records(spec: ch.Channel) -> st.SearchStrategy[dict[str, Any]]:
    fields: dict[str, st.SearchStrategy[Any]] = {}
    for f in spec.wire_fields:
        if f.length is not None:
            fields[f.name] = st.lists(any_float, min_size=f.length, max_size=f.length)
        elif f.choices:
            fields[f.name] = st.sampled_from(f.choices)
        else:
            fields[f.name] = any_float
    return st.fixed_dictionaries(fields)


@pytest.mark.parametrize("topic", list(wire.PACKERS))
@settings(max_examples=200, deadline=None)
@given(data=st.data())
def test_packer_writes_what_the_protobuf_library_serializes(topic: str, data: st.DataObject) -> None:
    spec = ch.CHANNELS[topic]
    record = data.draw(records(spec))
    values = tuple(record[f.name] for f in spec.wire_fields)
    message = schemas.message_class(spec.schema_name)(**record)
    assert wire.PACKERS[topic](values) == message.SerializeToString()
    back = schemas.message_class(spec.schema_name).FromString(wire.PACKERS[topic](values))
    for f in spec.wire_fields:
        if f.is_float:
            got = list(getattr(back, f.name)) if f.length else [getattr(back, f.name)]
            sent = record[f.name] if f.length else [record[f.name]]
            assert [struct.pack("<d", x) for x in got] == [struct.pack("<d", x) for x in sent]


def test_fixed_channels_are_packed_and_the_others_are_not() -> None:
    assert set(wire.PACKERS) == {ch.STATE, ch.REFERENCE, ch.COMMAND, ch.COMMAND_APPLIED, ch.INTERNALS, ch.TRUTH}
    with pytest.raises(ValueError, match="not a fixed-layout channel"):
        wire.packer(ch.CHANNELS[ch.EVENTS])


def test_schema_follows_the_channel_table() -> None:
    fd = schemas.file_descriptor()
    messages = {m.name: m for m in fd.message_type}
    assert fd.syntax == "proto3" and fd.package == "aeromanip" and not fd.dependency
    for spec in ch.CHANNELS.values():
        m = messages[spec.message_name]
        if spec.free_form:
            assert [f.name for f in m.field] == ["json"]
            continue
        assert [(f.name, f.number) for f in m.field] == [(f.name, i) for i, f in enumerate(spec.wire_fields, 1)]


def test_a_log_decodes_with_mcap_protobuf_support(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    write_synthetic_log(path, duration_s=2.0, rate_hz=50.0)
    with LogReader(path) as log:
        expected = {topic: log.records(topic) for topic in (ch.STATE, ch.COMMAND, ch.EVENTS)}
    got: dict[str, list[Any]] = {}
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for _, channel, _, message in reader.iter_decoded_messages(topics=list(expected), log_time_order=True):
            got.setdefault(channel.topic, []).append(message)
    assert [list(m.quad_pos) for m in got[ch.STATE]] == [r["quad_pos"] for r in expected[ch.STATE]]
    assert [m.thrust for m in got[ch.COMMAND]] == [r["thrust"] for r in expected[ch.COMMAND]]
    tick = schemas.message_class("aeromanip.Command").DESCRIPTOR.fields_by_name["tick"].enum_type
    assert [tick.values_by_number[m.tick].name for m in got[ch.COMMAND]] == [r["tick"] for r in expected[ch.COMMAND]]
    assert [(m.kind, m.phase if m.HasField("phase") else None) for m in got[ch.EVENTS]] == [
        (r["kind"], r["phase"]) for r in expected[ch.EVENTS]]
