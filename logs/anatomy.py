"""Where a log's bytes and its compression time go: ``python -m aeromanip.logs.anatomy LOG [--channels]``.

For a complete log: the file's size and its parts (the chunks, compressed and not; the MCAP
message indexes, 16 bytes a message, which Foxglove's indexed reader needs; the rest: schemas,
metadata, attachments, summary), per minute of the log's own time (simulated minutes for a
simulated run); per channel the messages, their bytes, and (``channels=True``) the channel's share
of the compressed chunks: how much smaller the chunks compress without it, which counts what zstd
finds again in the other channels once only (``/command/applied`` equal to ``/command``, the time
every record of a tick repeats). ``compress_cpu_s`` is the CPU time zstd (the ``zstandard``
package, the same libzstd as the writer's) takes to compress the log's chunks again one by one at
the writer's level: the work of the writer's background compression thread, which the loop's
thread does not pay for but a 2-core machine does.
"""

from __future__ import annotations

import argparse
import os
import struct
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import zstandard
from aeromanip.logs.errors import LogError
from aeromanip.logs.reader import check_mcap_file
from mcap.records import Channel, Chunk, Message, MessageIndex
from mcap.stream_reader import StreamReader, breakup_chunk

_HEAD = struct.Struct("<BQHIQQ")
"""A message record's bytes besides its data: opcode, length, channel, sequence, log and publish time."""
_MESSAGE_HEADER = _HEAD.size


@dataclass(frozen=True)
class ChannelBytes:
    topic: str
    messages: int
    data_bytes: int
    """The messages' encoded bytes (protobuf), as sent."""
    compressed_share: int | None
    """How many bytes the compressed chunks lose without this channel (None: not measured)."""


@dataclass(frozen=True)
class LogAnatomy:
    file_bytes: int
    duration_s: float
    """From the first to the last message's log time."""
    chunks: int
    chunk_bytes: int
    """The chunk records' compressed data."""
    uncompressed_bytes: int
    """The chunks' content before compression (message records with their headers)."""
    message_index_bytes: int
    compress_cpu_s: float
    """CPU time of compressing the chunks' content again, chunk by chunk, at ``level``."""
    recompressed_bytes: int
    level: int
    channels: tuple[ChannelBytes, ...]

    def per_minute(self, n_bytes: float) -> float:
        """``n_bytes`` as MB per minute of the log's time."""
        return n_bytes / 1e6 * 60.0 / self.duration_s


def anatomy(path: str | os.PathLike[str], *, level: int = 3, channels: bool = False) -> LogAnatomy:
    """The anatomy of the complete log at ``path`` (LogError for a file that is not MCAP)."""
    size = check_mcap_file(path)
    topics: dict[int, str] = {}
    contents: list[list[tuple[int, bytes]]] = []  # per chunk: (channel id, message record bytes)
    chunk_bytes = uncompressed = index_bytes = 0
    first = last = None
    try:
        with open(path, "rb") as f:
            for rec in StreamReader(f, skip_magic=False, emit_chunks=True).records:
                if isinstance(rec, Chunk):
                    chunk_bytes += len(rec.data)
                    uncompressed += rec.uncompressed_size
                    records: list[tuple[int, bytes]] = []
                    for inner in breakup_chunk(rec):
                        if isinstance(inner, Channel):
                            topics[inner.id] = inner.topic
                        elif isinstance(inner, Message):
                            records.append((inner.channel_id, _message_record(inner)))
                            first = inner.log_time if first is None else min(first, inner.log_time)
                            last = inner.log_time if last is None else max(last, inner.log_time)
                    contents.append(records)
                elif isinstance(rec, MessageIndex):
                    index_bytes += 1 + 8 + 2 + 4 + 16 * len(rec.records)
                elif isinstance(rec, Channel):
                    topics[rec.id] = rec.topic
    except Exception as exc:  # the mcap package's errors for a broken file
        raise LogError(path, f"cannot read it whole ({exc}); recover it first: aeromanip replay recover") from None
    compressor = zstandard.ZstdCompressor(level=level)
    t0 = time.process_time()
    recompressed = _compressed(compressor, contents)
    cpu = time.process_time() - t0
    per_channel = []
    for cid, topic in sorted(topics.items(), key=lambda kv: kv[1]):
        mine = [r for chunk in contents for c, r in chunk if c == cid]
        share = None
        if channels:
            share = recompressed - _compressed(compressor, contents, without=cid)
        per_channel.append(ChannelBytes(topic, len(mine), sum(len(r) - _MESSAGE_HEADER for r in mine), share))
    duration = (last - first) / 1e9 if first is not None and last is not None and last > first else float("nan")
    return LogAnatomy(size, duration, len(contents), chunk_bytes, uncompressed, index_bytes, cpu, recompressed,
                      level, tuple(per_channel))


def _message_record(m: Message) -> bytes:
    length = _MESSAGE_HEADER - 9 + len(m.data)
    return _HEAD.pack(5, length, m.channel_id, m.sequence, m.log_time, m.publish_time) + m.data


def _compressed(compressor: zstandard.ZstdCompressor, contents: Sequence[Sequence[tuple[int, bytes]]],
                without: int | None = None) -> int:
    return sum(len(compressor.compress(b"".join(r for c, r in chunk if c != without))) for chunk in contents)


def report(a: LogAnatomy, ticks: int | None = None) -> str:
    """The anatomy as a table, in MB per minute of the log's time."""
    mb = a.per_minute
    other = a.file_bytes - a.chunk_bytes - a.message_index_bytes
    lines = [
        f"file: {mb(a.file_bytes):.3f} MB/min ({a.file_bytes / 1e6:.2f} MB, {a.duration_s:.1f} s of log time)",
        f"  chunks: {mb(a.chunk_bytes):.3f} MB/min compressed ({a.chunks} chunks), {mb(a.uncompressed_bytes):.3f} "
        "before compression",
        f"  message indexes: {mb(a.message_index_bytes):.3f} MB/min",
        f"  schemas, metadata, attachments, summary: {mb(other):.3f} MB/min",
        f"zstd level {a.level} again, chunk by chunk: {mb(a.recompressed_bytes):.3f} MB/min in "
        f"{a.compress_cpu_s:.3f} s of CPU" + (f" ({a.compress_cpu_s / ticks * 1e6:.1f} us per tick)" if ticks else ""),
        f"{'channel':24s} {'messages':>9s} {'B/msg':>7s} {'MB/min':>8s} {'compressed share':>17s}",
    ]
    for c in sorted(a.channels, key=lambda c: -c.data_bytes):
        share = "" if c.compressed_share is None else f"{mb(c.compressed_share):.3f}"
        per_msg = c.data_bytes / c.messages if c.messages else 0.0
        lines.append(f"{c.topic:24s} {c.messages:9d} {per_msg:7.1f} {mb(c.data_bytes):8.3f} {share:>17s}")
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m aeromanip.logs.anatomy", description=__doc__.split("\n\n")[0])
    p.add_argument("log", type=Path)
    p.add_argument("--level", type=int, default=3, help="zstd level to compress the chunks again at (default 3, "
                   "the writer's)")
    p.add_argument("--channels", action="store_true", help="also each channel's share of the compressed chunks "
                   "(compresses the log once more per channel)")
    args = p.parse_args(argv)
    try:
        print(report(anatomy(args.log, level=args.level, channels=args.channels)))
    except LogError as exc:
        print(f"anatomy: error: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    raise SystemExit(main())


__all__ = ["ChannelBytes", "LogAnatomy", "anatomy", "main", "report"]
