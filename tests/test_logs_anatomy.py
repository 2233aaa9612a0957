"""``logs.anatomy``: the parts it finds add up to the file, it counts the messages the reader
reads, and its zstd at the writer's level compresses the chunks to the size the writer did."""

from __future__ import annotations

from pathlib import Path

from aeromanip.logs import channels as ch
from aeromanip.logs.anatomy import anatomy, main, report
from aeromanip.logs.reader import LogReader
from aeromanip.logs.synthetic import write_synthetic_log
from mcap.reader import make_reader


def test_the_anatomy_of_a_log_adds_up(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    run = write_synthetic_log(path, duration_s=6.0, rate_hz=200.0)
    a = anatomy(path, channels=True)
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None and summary.statistics is not None
    assert a.chunks == len(summary.chunk_indexes)
    assert a.chunk_bytes + a.message_index_bytes < a.file_bytes
    assert a.uncompressed_bytes == sum(c.uncompressed_size for c in summary.chunk_indexes)
    assert a.message_index_bytes == sum(c.message_index_length for c in summary.chunk_indexes)
    with LogReader(path) as log:
        for topic in (ch.STATE, ch.REFERENCE, ch.COMMAND, ch.INTERNALS):
            (mine,) = [c for c in a.channels if c.topic == topic]
            assert mine.messages == run.ticks == len(log.records(topic))
    assert sum(c.messages for c in a.channels) == summary.statistics.message_count
    # the same library and level as the writer's: the same compressed size, within a few per cent
    assert abs(a.recompressed_bytes - a.chunk_bytes) < 0.03 * a.chunk_bytes
    assert a.compress_cpu_s > 0.0
    shares = {c.topic: c.compressed_share for c in a.channels}
    assert all(s is not None and s >= 0 for s in shares.values())
    assert abs(a.duration_s - run.duration_s) < 1e-6
    assert "/controller/internals" in report(a, run.ticks)


def test_the_anatomy_command_refuses_a_file_that_is_not_mcap(tmp_path: Path) -> None:
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(b"not an mcap file at all")
    assert main([str(bad)]) == 2
