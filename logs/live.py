"""The live view: a run's channels served over the Foxglove WebSocket protocol while it flies.

:class:`LiveView` is a sink of the same records as :class:`~logs.writer.LogWriter` (``write``,
``event``, ``close``), encoded the same way (:class:`~logs.encoder.RecordEncoder`) and sent on
the same channels, through the WebSocket server of Foxglove's own SDK (``foxglove-sdk``): open
``ws://HOST:PORT`` in the Foxglove app (Open connection -> Foxglove WebSocket) and it shows the
run as the log will. :class:`LogTee` feeds one record to a log writer and a live view.

Sending never waits for a viewer: the SDK queues each client's messages (``message_backlog_size``
of them) and drops the oldest for a client that falls behind, and a channel nobody subscribed to
costs a check. A failure of the live view (its server, a client) is reported once through
``on_error`` and switches the live view off; it never reaches the run, and the log goes on.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Iterable, Mapping, Sequence
from typing import Any

import foxglove
from aeromanip.logs import channels as ch
from aeromanip.logs import foxglove as fg
from aeromanip.logs.encoder import Encoded, RecordEncoder
from aeromanip.logs.scene import Geofence, SceneMarker
from aeromanip.logs.writer import LogWriter
from foxglove.websocket import Capability

DEFAULT_HOST = "127.0.0.1"
DEFAULT_PORT = 8765
BACKLOG = 1024
"""Messages queued per client before the oldest are dropped (about 1 s of a 200 Hz run)."""

ErrorHook = Callable[[str], None]
_SKIPPABLE = (ch.COMMAND, ch.COMMAND_APPLIED, ch.INTERNALS)

_log = logging.getLogger(__name__)


class LiveViewError(Exception):
    """The live view cannot start (a bad address, a port in use); one line, naming the address."""


def parse_address(address: str) -> tuple[str, int]:
    """``[HOST:]PORT`` -> (host, port); host defaults to 127.0.0.1. ValueError naming what is wrong."""
    host, sep, port_text = address.rpartition(":")
    if not sep:
        host, port_text = DEFAULT_HOST, address
    host = host.strip("[]") or DEFAULT_HOST
    try:
        port = int(port_text)
    except ValueError:
        raise ValueError(f"expected [HOST:]PORT with a port number, got {address!r}") from None
    if not 0 <= port <= 65535:
        raise ValueError(f"port must be in 0..65535, got {port} in {address!r}")
    return host, port


class LiveView:
    """Serves the records it is given on ``HOST:PORT`` (port 0: any free port, see :attr:`port`).

    ``markers``, ``geofence``, ``scene_rate_hz``: as for :class:`~logs.writer.LogWriter`;
    ``on_error``: told once, in one line, when the live view fails and switches itself off
    (default: a warning on this module's logger). LiveViewError when the server cannot start.
    A record that breaks the channel contract is a ValueError, as for the writer (when it is sent:
    see :meth:`write`)."""

    def __init__(self, host: str = DEFAULT_HOST, port: int = DEFAULT_PORT, *, markers: Sequence[SceneMarker] = (),
                 geofence: Geofence | None = None, scene_rate_hz: float = 20.0, on_error: ErrorHook | None = None,
                 message_backlog_size: int = BACKLOG, name: str = "aeromanip") -> None:
        self._encoder = RecordEncoder(markers=markers, geofence=geofence, scene_rate_hz=scene_rate_hz)
        self._on_error = on_error
        self._context = foxglove.Context()
        channels = fg.log_channels(self._context)
        self._log = {topic: c.log for topic, c in channels.items()}
        # channels no scene is derived from are not even encoded while nobody watches them
        self._watched = {topic: c.has_sinks for topic, c in channels.items() if topic in _SKIPPABLE}
        try:
            self._server = foxglove.start_server(name=name, host=host, port=port, context=self._context,
                                                 capabilities=[Capability.Time],
                                                 message_backlog_size=message_backlog_size)
        except RuntimeError as exc:
            raise LiveViewError(f"cannot serve the live view on {host}:{port}: {_reason(exc)}") from None
        self.host = host
        self.port: int = self._server.port
        self._failed = False
        self._closed = False
        self._last_time_ns = -1

    @property
    def url(self) -> str:
        """The address to open in the Foxglove app."""
        return f"ws://{self.host}:{self.port}"

    @property
    def active(self) -> bool:
        """False once closed or switched off by a failure."""
        return not (self._failed or self._closed)

    def write(self, topic: str, t: float, record: Mapping[str, Any]) -> None:
        """Sends ``record`` (see :meth:`LogWriter.write`); never waits for a viewer. A record on a
        channel nobody subscribed to, and that the scene does not use, is dropped unchecked."""
        if self.active:
            watched = self._watched.get(topic)
            if watched is not None and not watched():
                return
            self._send(self._encoder.record(topic, t, record))

    def write_tick(self, t: float, records: Iterable[tuple[str, Sequence[Any]]]) -> None:
        """Sends the records of one instant (see :meth:`LogWriter.write_tick`); the records of
        channels nobody watches are dropped unchecked, as by :meth:`write`."""
        if self.active:
            watched = self._watched
            wanted = [(topic, values) for topic, values in records
                      if (w := watched.get(topic)) is None or w()]
            if wanted:
                messages: list[Encoded] = []
                try:
                    self._encoder.tick(t, wanted, messages)
                finally:
                    self._send(messages)

    def event(self, t: float, record: Mapping[str, Any]) -> None:
        """Sends a mission event (see :meth:`LogWriter.event`)."""
        if self.active:
            self._send(self._encoder.event(t, record))

    def flush(self) -> None:
        """Nothing to do: messages go out as they are sent."""

    def close(self, summary: Mapping[str, Any] | None = None, *, t: float | None = None) -> None:
        """Sends the summary and the final scene, and stops the server. Closing twice does nothing."""
        if self._closed:
            return
        try:
            if not self._failed:
                self._send(self._encoder.final(summary, t))
        finally:
            self._closed = True
            try:
                self._server.stop()
            except Exception as exc:  # the run is over; say so and go on
                self._report(f"live view: stopping the server failed: {_reason(exc)}")

    def _send(self, messages: list[Encoded]) -> None:
        try:
            log = self._log
            for topic, ns, data in messages:
                log[topic](data, ns)
                if topic == ch.TF and ns > self._last_time_ns:  # the viewer's clock: the run's
                    self._server.broadcast_time(ns)
                    self._last_time_ns = ns
        except Exception as exc:  # a live view failure must never reach the run
            self._failed = True
            self._report(f"live view switched off: {_reason(exc)}")

    def _report(self, message: str) -> None:
        if self._on_error is not None:
            self._on_error(message)
        else:
            _log.warning("%s", message)


def open_live_view(address: str, *, markers: Sequence[SceneMarker] = (), geofence: Geofence | None = None,
                   on_error: ErrorHook | None = None) -> LiveView:
    """The live view on ``[HOST:]PORT`` (the CLI's ``--live``); LiveViewError (one line) when the
    address is malformed or cannot be served."""
    try:
        host, port = parse_address(address)
    except ValueError as exc:
        raise LiveViewError(f"--live: {exc}") from None
    return LiveView(host, port, markers=markers, geofence=geofence, on_error=on_error)


class LogTee:
    """One run's records to a log writer and a live view: the interface of :class:`LogWriter`
    (``write``, ``write_tick``, ``event``, ``flush``, ``close``, ``path``, ``closed``).

    The writer comes first and its errors (:class:`~logs.errors.LogError`, ValueError) are the
    caller's, as without the live view; the live view cannot raise into the run (see
    :class:`LiveView`). Closing closes both, the live view even when the writer fails."""

    def __init__(self, writer: LogWriter, live: LiveView) -> None:
        self.writer = writer
        self.live = live

    @property
    def path(self) -> Any:
        return self.writer.path

    @property
    def closed(self) -> bool:
        return self.writer.closed

    def write(self, topic: str, t: float, record: Mapping[str, Any]) -> None:
        self.writer.write(topic, t, record)
        self.live.write(topic, t, record)

    def write_tick(self, t: float, records: Sequence[tuple[str, Sequence[Any]]]) -> None:
        self.writer.write_tick(t, records)
        self.live.write_tick(t, records)

    def event(self, t: float, record: Mapping[str, Any]) -> None:
        self.writer.event(t, record)
        self.live.event(t, record)

    def flush(self) -> None:
        self.writer.flush()

    def close(self, summary: Mapping[str, Any] | None = None, *, t: float | None = None) -> None:
        try:
            self.writer.close(summary, t=t)
        finally:
            self.live.close(summary, t=t)

    def __enter__(self) -> LogTee:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _reason(exc: BaseException) -> str:
    text = " ".join(str(exc).split()) or type(exc).__name__
    return text.removeprefix("FoxgloveError: ")


__all__ = ["DEFAULT_HOST", "DEFAULT_PORT", "LiveView", "LiveViewError", "LogTee", "open_live_view", "parse_address"]
