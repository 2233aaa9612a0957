"""Decoding the messages of a log into plain records, from the schemas stored in the file.

A protobuf channel's message class is built from its schema record (a ``FileDescriptorSet``), as
any MCAP reader does, so a log is read with the schema it was written with. An aeromanip channel's
message becomes its record (the fields of :data:`logs.channels.CHANNELS`, in order: vectors as
lists, an enum as its choice, an unset optional as None, the events' ``data`` and the summary
decoded from their JSON text); any other protobuf message (``/tf``, the scene) a dict of its
fields, with times as ``{"sec", "nsec"}`` like Foxglove's JSON. A JSON message (logs of aeromanip
0.1.0) is its JSON value.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable
from functools import partial
from typing import Any

from aeromanip.logs import channels as ch
from aeromanip.logs.derived import complete
from aeromanip.logs.schemas import SUMMARY_FIELD
from google.protobuf import descriptor_pb2, descriptor_pool, message_factory
from google.protobuf.descriptor import FieldDescriptor
from google.protobuf.message import DecodeError

Decoder = Callable[[bytes], Any]
"""bytes -> record; ValueError for bytes that are not a message of the channel."""

_TIME_TYPES = ("google.protobuf.Timestamp", "google.protobuf.Duration")


def message_class_from_schema(name: str, data: bytes) -> Any:
    """The class of message ``name`` in the serialized ``FileDescriptorSet`` ``data`` (built at
    run time, so typed ``Any``)."""
    files = descriptor_pb2.FileDescriptorSet.FromString(data).file
    pool = descriptor_pool.DescriptorPool()
    added: set[str] = set()
    by_name = {f.name: f for f in files}

    def add(file: descriptor_pb2.FileDescriptorProto) -> None:
        if file.name in added:
            return
        for dep in file.dependency:
            if dep in by_name:
                add(by_name[dep])
        pool.Add(file)
        added.add(file.name)

    for f in files:
        add(f)
    return message_factory.GetMessageClass(pool.FindMessageTypeByName(name))


def plain(message: Any) -> dict[str, Any]:
    """Every field of ``message`` (defaults included) as plain Python values."""
    return {f.name: _value(f, getattr(message, f.name)) for f in message.DESCRIPTOR.fields}


def _value(f: Any, v: Any) -> Any:
    if f.type == FieldDescriptor.TYPE_MESSAGE:
        convert = _time if f.message_type.full_name in _TIME_TYPES else plain
        return [convert(x) for x in v] if _repeated(f) else convert(v)
    return list(v) if _repeated(f) else v


def _repeated(f: Any) -> bool:
    is_repeated = getattr(f, "is_repeated", None)  # protobuf >= 6; `label` before
    return bool(is_repeated) if is_repeated is not None else f.label == FieldDescriptor.LABEL_REPEATED


def _time(v: Any) -> dict[str, int]:
    return {"sec": v.seconds, "nsec": v.nanos}


def _as_list(m: Any, name: str) -> list[Any]:
    return list(getattr(m, name))


def _choice(names: dict[int, str], m: Any, name: str) -> str | None:
    return names.get(getattr(m, name))


def _json_object(m: Any, name: str) -> Any:
    return json.loads(getattr(m, name) or "{}")


def _optional(m: Any, name: str) -> Any:
    return getattr(m, name) if m.HasField(name) else None


def _record_converter(spec: ch.Channel, descriptor: Any) -> Callable[[Any], dict[str, Any]]:
    """message -> record of an aeromanip channel."""
    if spec.free_form:
        return lambda m: json.loads(getattr(m, SUMMARY_FIELD))
    steps: list[tuple[str, Callable[[Any, str], Any]]] = []
    for f in spec.wire_fields:
        if f.length is not None:
            steps.append((f.name, _as_list))
        elif f.choices:
            names = {v.number: v.name for v in descriptor.fields_by_name[f.name].enum_type.values}
            steps.append((f.name, partial(_choice, names)))
        elif f.kind == "object":
            steps.append((f.name, _json_object))
        elif f.kind == "string":
            steps.append((f.name, getattr))
        else:  # numbers, nullable strings and integers: proto3 optional, None when unset
            steps.append((f.name, _optional))
    topic = spec.topic
    return lambda m: complete(topic, {name: step(m, name) for name, step in steps})


def _missing_value(f: ch.Field) -> Any:
    """What a field the log's version did not write reads as: NaN (vectors: NaN components)."""
    n = f.length
    if n is not None:
        return [math.nan] * n
    return math.nan if f.kind == "number" else None


def _legacy_json(spec: ch.Channel | None) -> Decoder:
    """A JSON message of an aeromanip 0.1.0 log, with the fields this version added filled in
    (:func:`_missing_value`), so that every record of a channel has the channel's fields."""
    if spec is None or spec.free_form:
        return json.loads
    fill = [(f.name, f) for f in spec.fields]

    def decode(data: bytes) -> Any:
        record = json.loads(data)
        if isinstance(record, dict):
            for name, f in fill:
                if name not in record:
                    record[name] = _missing_value(f)
        return record

    return decode


def decoder_for(topic: str, message_encoding: str, schema: Any | None) -> Decoder:
    """The decoder of a channel (``schema``: the mcap package's Schema record, or None)."""
    if message_encoding == ch.JSON_MESSAGE_ENCODING:
        return _legacy_json(ch.CHANNELS.get(topic))
    if message_encoding != ch.MESSAGE_ENCODING:
        raise ValueError(f"cannot decode message encoding {message_encoding!r}")
    if schema is None or schema.encoding != ch.SCHEMA_ENCODING:
        raise ValueError("a protobuf channel without a protobuf schema")
    try:
        cls = message_class_from_schema(schema.name, bytes(schema.data))
    except (DecodeError, KeyError, TypeError) as exc:
        raise ValueError(f"its schema {schema.name!r} cannot be loaded ({type(exc).__name__})") from None
    spec = ch.CHANNELS.get(topic)
    convert = _record_converter(spec, cls.DESCRIPTOR) if spec is not None and spec.schema_name == schema.name \
        else plain
    parse = cls.FromString

    def decode(data: bytes) -> Any:
        try:
            message = parse(data)
        except DecodeError:
            raise ValueError("not a protobuf message of its schema") from None
        return convert(message)

    return decode


__all__ = ["Decoder", "decoder_for", "message_class_from_schema", "plain"]
