"""``RecordEncoder``: one run's records checked against the channel table and encoded, with the
Foxglove messages derived from them.

The log writer and the live view are sinks of the same records; each feeds them through its own
encoder, which returns the messages to send as ``(topic, log time [ns], bytes)``. Fixed-layout
channels are packed by :mod:`logs.wire`, the events and the summary by the protobuf library
(:mod:`logs.schemas`), ``/tf`` and the scene by Foxglove's SDK (:mod:`logs.scene`).
"""

from __future__ import annotations

import struct
from collections.abc import Iterable, Mapping, Sequence
from typing import Any

from aeromanip.logs import channels as ch
from aeromanip.logs import schemas
from aeromanip.logs.encoding import encode_json, to_ns
from aeromanip.logs.scene import Derived, Geofence, SceneDeriver, SceneMarker
from aeromanip.logs.wire import PACKERS

Encoded = Derived
"""(topic, log time [ns], encoded message)."""

_WRITABLE = ", ".join(t for t in ch.CHANNELS if t != ch.SUMMARY)
_STATE, _REFERENCE = ch.STATE, ch.REFERENCE


def _position(topic: str, name: str) -> int:
    return [f.name for f in ch.CHANNELS[topic].wire_fields].index(name)


_QUAD, _LOAD, _ATTITUDE = (_position(_STATE, n) for n in ("quad_pos", "load_pos", "attitude"))
_REF_QUAD = _position(_REFERENCE, "quad_pos")


class RecordEncoder:
    """Checks and encodes the records of one run (one encoder per sink; not thread-safe).

    ``markers`` and ``geofence`` are drawn in the 3D view; ``scene_rate_hz`` is the rate of log
    time of ``/tf`` and ``/scene``."""

    def __init__(self, *, markers: Sequence[SceneMarker] = (), geofence: Geofence | None = None,
                 scene_rate_hz: float = 20.0) -> None:
        self._scene = SceneDeriver(scene_rate_hz, markers=markers, geofence=geofence)
        self._sizes = {topic: len(ch.CHANNELS[topic].wire_fields) for topic in PACKERS}
        self._checked: set[str] = set()
        self._event_class = schemas.message_class(ch.CHANNELS[ch.EVENTS].schema_name)
        self._summary_class = schemas.message_class(ch.CHANNELS[ch.SUMMARY].schema_name)
        self.last_ns = 0
        """The latest log time encoded [ns]."""
        self._t: float | None = None  # the run time of the last record, and its log time
        self._ns = 0

    def record(self, topic: str, t: float, record: Mapping[str, Any]) -> list[Encoded]:
        """The messages of ``record`` on ``topic`` at run time ``t`` [s] (the record, and what the
        scene derives from it). The record's fields must be exactly the channel's, with
        ``record["t"] == t``; ValueError otherwise. Events go to :meth:`event`."""
        if topic not in PACKERS:
            if topic == ch.EVENTS:
                return self.event(t, record)
            raise ValueError(f"cannot write topic {topic!r} (writable: {_WRITABLE}; the summary goes to close())")
        spec = ch.CHANNELS[topic]
        if len(record) != self._sizes[topic] or topic not in self._checked:
            self._check(spec, t, record)
        try:
            values = tuple([record[f.name] for f in spec.wire_fields])
        except KeyError:
            self._check(spec, t, record)
            raise
        return self.values(topic, t, values)

    def values(self, topic: str, t: float, values: Sequence[Any]) -> list[Encoded]:
        """The messages of a record on a fixed-layout ``topic`` given as its values in the order of
        the channel's wire fields (``Channel.wire_fields``: no derived fields), the first one ``t``;
        ValueError otherwise. What :meth:`record` does, without the record's dict."""
        out: list[Encoded] = []
        self.tick(t, ((topic, values),), out)
        return out

    def tick(self, t: float, records: Iterable[tuple[str, Sequence[Any]]], out: list[Encoded]) -> None:
        """Appends to ``out`` the messages of the records of one instant ``t`` (a control tick:
        ``(topic, values)`` pairs, as in :meth:`values`), in order. On a ValueError for a bad
        record, ``out`` holds the messages of the records before it."""
        sizes, checked, scene = self._sizes, self._checked, self._scene
        ns = self._ns if t == self._t else None
        for topic, values in records:
            pack = PACKERS.get(topic)
            if pack is None:
                raise ValueError(f"{topic!r} is not a fixed-layout channel (fixed: {', '.join(PACKERS)})")
            if len(values) != sizes[topic] or values[0] != t or topic not in checked:
                self._check_values(topic, t, values)
            try:
                data = pack(values)
            except (KeyError, TypeError, struct.error):
                self._check_values(topic, t, values)
                raise
            if ns is None:
                ns = self._ns = to_ns(t)
                self._t = t
                if ns > self.last_ns:
                    self.last_ns = ns
            out.append((topic, ns, data))
            if topic == _STATE:
                out += scene.on_state(ns, values[_QUAD], values[_LOAD], values[_ATTITUDE])
            elif topic == _REFERENCE:
                out += scene.on_reference(ns, values[_REF_QUAD])

    def event(self, t: float, record: Mapping[str, Any]) -> list[Encoded]:
        """The message of a mission event (``kind`` required; ``phase``, ``task`` default to None,
        ``data`` to {})."""
        if "kind" not in record:
            raise ValueError(f"an event needs a 'kind', got {dict(record)!r}")
        full: dict[str, Any] = {"t": t, "phase": None, "task": None, "data": {}}
        full.update(record)
        spec = ch.CHANNELS[ch.EVENTS]
        self._check(spec, t, full)
        message = self._event_class(t=t, kind=full["kind"], data=encode_json(full["data"]))
        if full["phase"] is not None:
            message.phase = full["phase"]
        if full["task"] is not None:
            message.task = full["task"]
        ns = to_ns(t)
        self.last_ns = max(self.last_ns, ns)
        self._scene.on_event(full)
        return [(ch.EVENTS, ns, message.SerializeToString())]

    def final(self, summary: Mapping[str, Any] | None, t: float | None = None) -> list[Encoded]:
        """The last messages: ``summary`` on ``/mission/summary`` (at ``t``, default the last logged
        time) and the final scene."""
        if summary is not None and not isinstance(summary, Mapping):
            raise TypeError(f"the summary must be a JSON object (a mapping), got {type(summary).__name__}")
        ns = self.last_ns if t is None else to_ns(t)
        out: list[Encoded] = []
        if summary is not None:
            out.append((ch.SUMMARY, ns, self._summary_class(json=encode_json(summary)).SerializeToString()))
        return out + self._scene.final(ns)

    def _check(self, spec: ch.Channel, t: float, record: Mapping[str, Any]) -> None:
        """ValueError when the record's fields differ from the channel's, ``record["t"] != t``, or
        (checked on a channel's first record and after a failed encoding) a value has the wrong
        shape or kind."""
        names = tuple(f.name for f in spec.wire_fields)
        derived = {f.name for f in spec.fields if f.derived}
        if set(record) - derived != set(names):
            missing = [n for n in names if n not in record]
            extra = [k for k in record if k not in names and k not in derived]
            raise ValueError(f"{spec.topic}: record fields do not match the channel "
                             f"(missing: {missing or 'none'}, unexpected: {extra or 'none'})")
        if record["t"] != t:
            raise ValueError(f"{spec.topic}: record t = {record['t']!r} differs from the write time t = {t!r}")
        _check_shapes(spec, record)
        self._checked.add(spec.topic)

    def _check_values(self, topic: str, t: float, values: Sequence[Any]) -> None:
        """:meth:`_check` of a record given as its values (ValueError for a wrong count)."""
        spec = ch.CHANNELS[topic]
        names = [f.name for f in spec.wire_fields]
        if isinstance(values, (str, bytes)) or not hasattr(values, "__len__") or len(values) != len(names):
            raise ValueError(f"{topic}: a record's values must be a sequence of {len(names)} ({', '.join(names)}), "
                             f"got {values!r}")
        self._check(spec, t, dict(zip(names, values, strict=True)))


def _check_shapes(spec: ch.Channel, record: Mapping[str, Any]) -> None:
    """Checks vector lengths and value kinds of a record."""
    for f in spec.wire_fields:
        v = record[f.name]
        n = f.length
        if n is not None:
            if not hasattr(v, "__len__") or len(v) != n or not all(_is_number(x) for x in v):
                raise ValueError(f"{spec.topic}: field {f.name!r} must be a flat list of {n} numbers, got {v!r}")
        elif f.kind == "number" and not _is_number(v):
            raise ValueError(f"{spec.topic}: field {f.name!r} must be a number, got {v!r}")
        elif f.kind == "string" and (not isinstance(v, str) or (f.choices and v not in f.choices)):
            choices = f" (one of {', '.join(f.choices)})" if f.choices else ""
            raise ValueError(f"{spec.topic}: field {f.name!r} must be a string{choices}, got {v!r}")
        elif f.kind == "string_or_null" and v is not None and not isinstance(v, str):
            raise ValueError(f"{spec.topic}: field {f.name!r} must be a string or null, got {v!r}")
        elif f.kind == "integer_or_null" and v is not None and (isinstance(v, bool) or not isinstance(v, int)):
            raise ValueError(f"{spec.topic}: field {f.name!r} must be an integer or null, got {v!r}")
        elif f.kind == "object" and not isinstance(v, Mapping):
            raise ValueError(f"{spec.topic}: field {f.name!r} must be an object, got {v!r}")


def _is_number(v: Any) -> bool:
    if isinstance(v, bool):
        return False
    return isinstance(v, (int, float)) or (hasattr(v, "dtype") and getattr(v, "ndim", 1) == 0)
