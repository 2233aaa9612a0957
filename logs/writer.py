"""``LogWriter``: one run's records to a chunked, compressed, crash-tolerant MCAP file.

The records are checked and encoded by a :class:`~logs.encoder.RecordEncoder` (protobuf: our
schemas for our channels, Foxglove's for ``/tf`` and the scene) and written by Foxglove's SDK
(``foxglove-sdk``), whose MCAP writer runs in Rust: about a microsecond per message, where the
pure-Python ``mcap`` writer takes five. The open chunk is written out at least every
``flush_interval_s`` of wall time (checked at each write) and at every mission event, so a process
killed at any moment leaves a file whose data up to the last flush :func:`logs.recover.recover`
restores. A failed write (a full disk) raises :class:`~logs.errors.LogError` from the call that
finds it, within a flush interval, and leaves the bytes already on disk as they were.

A channel appears in the file with its first message; the file says what it is from the start
with its :data:`~logs.channels.FORMAT_RECORD` metadata record.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, BinaryIO

import foxglove
from aeromanip.logs import channels as ch
from aeromanip.logs import foxglove as fg
from aeromanip.logs.encoder import Encoded, RecordEncoder
from aeromanip.logs.encoding import encode_json
from aeromanip.logs.errors import LogError
from aeromanip.logs.scene import Geofence, SceneMarker
from foxglove.mcap import MCAPCompression, MCAPWriteOptions

_COMPRESSION = {"zstd": MCAPCompression.Zstd, "lz4": MCAPCompression.Lz4, "none": None}
_MEDIA_TYPES = {".yaml": "application/yaml", ".yml": "application/yaml", ".json": "application/json"}


@dataclass(frozen=True)
class LogAttachment:
    """A file stored verbatim in the log (the mission file, for instance)."""

    name: str
    data: bytes
    media_type: str = "application/yaml"

    @classmethod
    def from_file(cls, path: str | os.PathLike[str], media_type: str | None = None) -> LogAttachment:
        """The file at ``path`` as read, named by its file name; the media type from its suffix."""
        p = Path(path)
        if media_type is None:
            media_type = _MEDIA_TYPES.get(p.suffix.lower(), "application/octet-stream")
        return cls(p.name, p.read_bytes(), media_type)


def run_metadata(
    *, version: str, backend: str, seed: int | None, mission: str, parameters: Mapping[str, Any],
    backend_settings: Mapping[str, Any] | None = None, **extra: Any,
) -> dict[str, dict[str, str]]:
    """The standard metadata records of a run: ``aeromanip`` {version, backend, seed, mission,
    backend_settings (JSON), extras} and ``parameters`` {json: the resolved parameters as JSON}.
    Non-string values become their canonical JSON text (``None`` -> ``null``)."""
    info: dict[str, Any] = {"version": version, "backend": backend, "seed": seed, "mission": mission}
    if backend_settings is not None:
        info["backend_settings"] = dict(backend_settings)
    info.update(extra)
    return {
        "aeromanip": {k: v if isinstance(v, str) else encode_json(v, sort_keys=True) for k, v in info.items()},
        "parameters": {"json": encode_json(parameters, sort_keys=True)},
    }


def _check_metadata(metadata: Mapping[str, Mapping[str, str]]) -> None:
    for name, record in metadata.items():
        if not isinstance(name, str) or not isinstance(record, Mapping):
            raise TypeError(f"metadata must map names to dicts of strings, got {name!r}: {record!r}")
        for k, v in record.items():
            if not isinstance(k, str) or not isinstance(v, str):
                raise TypeError(f"metadata {name!r}: keys and values must be strings (MCAP), got {k!r}: {v!r}")


class _DiskFile:
    """The log file as the SDK's writer sees it. The SDK does not report write errors to its caller,
    so the first ``OSError`` is kept here for :class:`LogWriter` to raise; every write or seek
    after it is refused, so the bytes already on disk stay as they are."""

    def __init__(self, file: BinaryIO) -> None:
        self.file = file  # unbuffered: nothing is written but what the SDK writes
        self.error: OSError | None = None

    def _guard(self) -> None:
        if self.error is not None:
            raise self.error

    def write(self, data: bytes | bytearray) -> int:
        self._guard()
        try:
            return self.file.write(data)
        except OSError as exc:
            self.error = exc
            raise

    def seek(self, offset: int, whence: int = os.SEEK_SET) -> int:
        self._guard()
        return self.file.seek(offset, whence)

    def flush(self) -> None:
        self._guard()
        try:
            self.file.flush()
        except OSError as exc:
            self.error = exc
            raise


class LogWriter:
    """Writes one run's log. Use as a context manager or call :meth:`close`.

    ``metadata``: MCAP metadata records (``{name: {key: value}}``, strings only; see
    :func:`run_metadata`); ``attachments``: written once at the start; ``markers``: the mission's
    objects (kind pick) and targets (kind drop) shown in the 3D view (grasps and releases add their
    own); ``geofence``: the box drawn in the 3D view; ``flush_interval_s``: the longest wall time
    between flushes; ``scene_rate_hz``: the rate of log time of ``/tf`` and ``/scene``;
    ``compression``, ``compression_level`` (0: zstd's default) and ``chunk_size``: of the MCAP
    chunks; ``compression_threads``: zstd compresses in this many background threads (0: in the
    caller's, which then pays for it: ~2/3 of the writer's time per tick); ``clock``: the wall
    clock for the flush interval (injectable for tests). One writer
    belongs to one thread (no locking).

    After a :class:`LogError` from a write, every later write, event and flush raises it again
    (the run goes on without its log: land it); :meth:`close` then closes the file.
    """

    def __init__(
        self,
        path: str | os.PathLike[str],
        *,
        metadata: Mapping[str, Mapping[str, str]] | None = None,
        attachments: Sequence[LogAttachment] = (),
        markers: Sequence[SceneMarker] = (),
        geofence: Geofence | None = None,
        flush_interval_s: float = 1.0,
        scene_rate_hz: float = 20.0,
        compression: str = "zstd",
        compression_level: int = 0,
        compression_threads: int = 1,
        chunk_size: int = 1024 * 1024,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        if compression not in _COMPRESSION:
            raise ValueError(f"compression must be one of {sorted(_COMPRESSION)}, got {compression!r}")
        if not flush_interval_s > 0:
            raise ValueError(f"flush_interval_s must be positive, got {flush_interval_s!r}")
        metadata = dict(metadata or {})
        if markers:
            metadata["scene_markers"] = {"json": encode_json([m.as_json() for m in markers])}
        _check_metadata(metadata)
        self._encoder = RecordEncoder(markers=markers, geofence=geofence, scene_rate_hz=scene_rate_hz)
        self.path = Path(path)
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._disk = _DiskFile(open(self.path, "wb", buffering=0))  # the SDK buffers
        except OSError as exc:
            raise LogError(path, f"cannot write: {exc.strerror or exc}") from None
        self._closed = False
        self._failure: LogError | None = None
        self._reported = False
        self._clock = clock
        self._flush_interval = flush_interval_s
        try:
            self._context = foxglove.Context()
            options = MCAPWriteOptions(compression=_COMPRESSION[compression], chunk_size=chunk_size,
                                       compression_level=compression_level,
                                       compression_threads=compression_threads)
            self._mcap = foxglove.open_mcap(self._disk, context=self._context, writer_options=options)
            self._mcap.write_metadata(ch.FORMAT_RECORD, {"format": ch.FORMAT_VERSION, "encoding": ch.MESSAGE_ENCODING})
            for name, record in metadata.items():
                self._mcap.write_metadata(name, dict(record))
            for a in attachments:
                self._mcap.attach(log_time=0, create_time=0, name=a.name, media_type=a.media_type, data=a.data)
            self._log = {topic: c.log for topic, c in fg.log_channels(self._context).items()}
            self.flush()
        except BaseException:
            self._mcap_close()
            self._disk.file.close()
            self._closed = True
            raise

    # -- writing --------------------------------------------------------------------------------

    def write(self, topic: str, t: float, record: Mapping[str, Any]) -> None:
        """Logs ``record`` on ``topic`` at run time ``t`` [s]; the record's fields must be exactly
        the channel's (:data:`logs.channels.CHANNELS`), with ``record["t"] == t`` (ValueError
        otherwise). Events are passed on to :meth:`event`. LogError when the file cannot be written."""
        self._log_messages(self._encoder.record(topic, t, record))

    def write_tick(self, t: float, records: Iterable[tuple[str, Sequence[Any]]]) -> None:
        """Logs the records of one instant ``t`` (a control tick), each ``(topic, values)`` on a
        fixed-layout channel with the record's values in the order of the channel's wire fields
        (``Channel.wire_fields``, ``t`` first): what :meth:`write` does for each, in one call and
        without a dict per record (the control loop's path). ValueError for a bad record, after
        logging the records before it. LogError when the file cannot be written."""
        if self._closed or self._failure is not None:
            self._send([])  # raises
        messages: list[Encoded] = []
        try:
            self._encoder.tick(t, records, messages)
        finally:
            log = self._log
            for topic, ns, data in messages:
                log[topic](data, ns)
        if self._clock() - self._last_flush >= self._flush_interval:
            self.flush()
        elif self._disk.error is not None:
            raise self._failed()

    def event(self, t: float, record: Mapping[str, Any]) -> None:
        """Logs a mission event (``kind`` required; ``phase``, ``task`` default to None, ``data`` to
        {}) and flushes, so that every event is on disk when this returns."""
        self._send(self._encoder.event(t, record))
        self.flush()

    def flush(self) -> None:
        """Writes the open chunk and everything buffered to the file (no fsync: the data survives a
        killed process, not a power loss). LogError when the file cannot be written."""
        if self._failure is None and not self._closed:
            try:
                self._mcap.flush()
            except RuntimeError as exc:  # the SDK's error after a failed write (kept in _disk)
                if self._disk.error is None:
                    self._disk.error = OSError(" ".join(str(exc).split()))
        self._last_flush = self._clock()
        if self._disk.error is not None:
            raise self._failed()

    def close(self, summary: Mapping[str, Any] | None = None, *, t: float | None = None) -> None:
        """Writes ``summary`` on ``/mission/summary`` (at ``t``, default the last logged time), the
        final scene and the index, and closes the file. Closing twice does nothing."""
        if self._closed:
            return
        try:
            final = self._encoder.final(summary, t)
            if self._failure is None:
                self._send(final)
        finally:
            self._closed = True
            self._mcap_close()
            self._disk.file.close()
        if self._disk.error is not None and not self._reported:
            raise self._failed()

    def __enter__(self) -> LogWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    @property
    def closed(self) -> bool:
        return self._closed

    # -- internals ------------------------------------------------------------------------------

    def _log_messages(self, messages: list[Encoded]) -> None:
        if self._closed or self._failure is not None:
            self._send(messages)  # raises
        log = self._log
        for topic, ns, data in messages:
            log[topic](data, ns)
        if self._clock() - self._last_flush >= self._flush_interval:
            self.flush()
        elif self._disk.error is not None:
            raise self._failed()

    def _send(self, messages: list[Encoded]) -> None:
        if self._closed:
            raise ValueError(f"{self.path}: the log is closed")
        if self._failure is not None:
            raise self._failed()
        log = self._log
        for topic, ns, data in messages:
            log[topic](data, ns)

    def _mcap_close(self) -> None:
        mcap = getattr(self, "_mcap", None)
        if mcap is not None:
            try:
                mcap.close()
            except Exception:  # the SDK logs its own errors; a write error is raised from _disk
                pass

    def _failed(self) -> LogError:
        if self._failure is None:
            exc = self._disk.error
            what = (exc.strerror or str(exc)) if exc is not None else "unknown error"
            self._failure = LogError(self.path, f"cannot write the log: {what}; everything up to the last flush "
                                                f"is on disk, restore it with: aeromanip replay recover "
                                                f"{self.path} FIXED.mcap")
        self._reported = True
        return self._failure
