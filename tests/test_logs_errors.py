"""Files that are not MCAP, are truncated or corrupt, or lack the aeromanip channels give a
LogError whose message is one line naming the file and what is wrong."""

from __future__ import annotations

import io
import os
from pathlib import Path

import pytest
from aeromanip.logs import channels as ch
from aeromanip.logs.errors import LogError
from aeromanip.logs.reader import LogReader
from aeromanip.logs.schemas import schema_data
from aeromanip.logs.synthetic import write_synthetic_log
from mcap.reader import make_reader
from mcap.writer import Writer


@pytest.fixture(scope="module")
def good(tmp_path_factory: pytest.TempPathFactory) -> bytes:
    path = tmp_path_factory.mktemp("err") / "good.mcap"
    write_synthetic_log(path, duration_s=4.0, rate_hz=100.0, flush_interval_s=1e-6)
    return path.read_bytes()


def read_all(path: Path) -> None:
    with LogReader(path) as log:
        for _ in log.messages():
            pass


def expect_error(path: Path, *words: str) -> str:
    with pytest.raises(LogError) as info:
        read_all(path)
    text = str(info.value)
    assert "\n" not in text
    assert text.startswith(f"{path}: ")
    for w in words:
        assert w in text, text
    return text


def test_missing_file_and_directory(tmp_path: Path) -> None:
    expect_error(tmp_path / "nope.mcap", "no such file")
    expect_error(tmp_path, "directory")


@pytest.mark.parametrize(("content", "words"), [
    (b"", ("empty",)),
    (b"name: mission\ntasks: []\n", ("not an MCAP file",)),
    (os.urandom(4096), ("not an MCAP file",)),
    (b"\x89MCAP0\r\n", ("truncated",)),
    (b"\x89MCAP0\r\n" + b"\x00" * 100, ("truncated",)),
    (b"\x89MCAP0\r\n" + os.urandom(300) + b"\x89MCAP0\r\n", ("corrupt",)),
])
def test_not_mcap_or_garbage(tmp_path: Path, content: bytes, words: tuple[str, ...]) -> None:
    path = tmp_path / "bad.mcap"
    path.write_bytes(content)
    expect_error(path, *words)


@pytest.mark.parametrize("fraction", [0.001, 0.1, 0.5, 0.9, 0.999])
def test_truncated_file_points_to_recover(tmp_path: Path, good: bytes, fraction: float) -> None:
    path = tmp_path / "cut.mcap"
    path.write_bytes(good[: int(len(good) * fraction)])
    text = expect_error(path, "truncated", "replay recover")
    assert len(text.replace(str(path), "FILE")) < 300  # short, whatever the temporary directory's name


def test_corrupt_chunk_inside_a_complete_file(tmp_path: Path, good: bytes) -> None:
    summary = make_reader(io.BytesIO(good)).get_summary()
    assert summary is not None
    chunk = summary.chunk_indexes[len(summary.chunk_indexes) // 2]
    data = bytearray(good)
    start = chunk.chunk_start_offset + chunk.chunk_length - 40  # inside the compressed records
    data[start: start + 32] = bytes(32)
    path = tmp_path / "corrupt.mcap"
    path.write_bytes(bytes(data))
    expect_error(path, "corrupt")


def test_mcap_without_the_aeromanip_channels(tmp_path: Path) -> None:
    path = tmp_path / "other.mcap"
    with open(path, "wb") as f:
        w = Writer(f)
        w.start()
        sid = w.register_schema("x", "jsonschema", b"{}")
        cid = w.register_channel("/camera", "json", sid)
        w.add_message(cid, 1, b"{}", 1)
        w.finish()
    text = expect_error(path, "not an aeromanip log", "missing channels", ch.STATE, ch.EVENTS)
    assert "/camera" not in text


def test_wrong_message_encoding_on_a_replay_channel(tmp_path: Path) -> None:
    path = tmp_path / "cbor.mcap"
    with open(path, "wb") as f:
        w = Writer(f)
        w.start()
        for topic in ch.REQUIRED_TOPICS:
            w.register_channel(topic, "cbor" if topic == ch.STATE else "json", 0)
        w.finish()
    expect_error(path, ch.STATE, "message encoding 'cbor'")


def test_message_that_is_not_json(tmp_path: Path) -> None:
    path = tmp_path / "notjson.mcap"
    with open(path, "wb") as f:
        w = Writer(f)
        w.start()
        ids = {t: w.register_channel(t, "json", 0) for t in ch.REQUIRED_TOPICS}
        w.add_message(ids[ch.STATE], 5, b"{not json", 5)
        w.finish()
    expect_error(path, "not valid JSON", ch.STATE)


def protobuf_log(path: Path, data: bytes, fmt: str = ch.FORMAT_VERSION) -> None:
    """A log of this version's layout with one /vehicle/state message ``data``."""
    with open(path, "wb") as f:
        w = Writer(f)
        w.start()
        w.add_metadata(ch.FORMAT_RECORD, {"format": fmt, "encoding": ch.MESSAGE_ENCODING})
        sid = w.register_schema(ch.CHANNELS[ch.STATE].schema_name, "protobuf", schema_data())
        cid = w.register_channel(ch.STATE, "protobuf", sid)
        w.add_message(cid, 5, data, 5)
        w.finish()


def test_message_that_is_not_protobuf(tmp_path: Path) -> None:
    path = tmp_path / "notpb.mcap"
    protobuf_log(path, b"\xff\xff\xff\xff")
    expect_error(path, "not a valid protobuf message", ch.STATE)


def test_a_log_of_a_newer_format_is_refused(tmp_path: Path) -> None:
    path = tmp_path / "newer.mcap"
    protobuf_log(path, b"", fmt="99")
    expect_error(path, "format '99'", "update aeromanip")
