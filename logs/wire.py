"""Fast protobuf encoding of the fixed-layout channels: every record one ``struct.pack`` call.

A control tick logs five messages; building protobuf message objects in Python costs ~16 us per
tick (measured with the upb backend), about the whole budget of the writer, while the wire format
of these channels is fixed: each field is its tag followed by a little-endian double, a packed run
of 3 or 9 doubles behind its tag and byte length, or an enum's tag and one-byte varint. So each
channel gets one precompiled :class:`struct.Struct` and a packing function generated from the
channel table, which writes exactly the bytes ``SerializeToString`` of the protobuf library gives
for the same record (fields in number order, every field present; the tests check it byte for
byte against :mod:`logs.schemas`). Decoding is left to the protobuf library.

A packer takes the record's values in the order of the channel's wire fields (a tuple: reading
a dict's fields by name cost as much as packing them). A channel is packable when all its fields
are numbers, vectors, matrices or strings with at most 127 choices (the events and the summary are
encoded with the protobuf library instead).
"""

from __future__ import annotations

import struct
from collections.abc import Callable, Sequence
from typing import Any

from aeromanip.logs import channels as ch

Packer = Callable[[Sequence[Any]], bytes]
"""Packs the values of a record, in the order of its channel's wire fields, as its protobuf message."""

_WIRE_FIXED64, _WIRE_LENGTH, _WIRE_VARINT = 1, 2, 0


def _varint(value: int) -> list[int]:
    out = []
    while True:
        byte = value & 0x7F
        value >>= 7
        if value:
            out.append(byte | 0x80)
        else:
            out.append(byte)
            return out


def varint(value: int) -> bytes:
    """The protobuf base-128 varint of a non-negative integer."""
    return bytes(_varint(value))


def packable(spec: ch.Channel) -> bool:
    """Whether :func:`packer` handles ``spec`` (fixed fields only)."""
    return bool(spec.fields) and all(
        f.is_float or (f.kind == "string" and 0 < len(f.choices) < 128) for f in spec.wire_fields)


def packer(spec: ch.Channel) -> Packer:
    """The function encoding a record of ``spec`` (its values in the order of
    ``spec.wire_fields``) as its protobuf message. ``IndexError`` for too few values,
    ``struct.error`` for a wrong length or a value that is not a number, ``KeyError`` for a string
    outside the choices."""
    if not packable(spec):
        raise ValueError(f"{spec.topic}: not a fixed-layout channel")
    fmt = ["<"]
    args: list[str] = []
    enums: dict[str, dict[str, int]] = {}
    for number, f in enumerate(spec.wire_fields, 1):
        value = f"v[{number - 1}]"
        if f.kind == "number":
            tag = _varint(number << 3 | _WIRE_FIXED64)
            fmt.append(f"{len(tag)}Bd")
            args += [*map(str, tag), value]
        elif f.length is not None:
            tag = _varint(number << 3 | _WIRE_LENGTH) + _varint(8 * f.length)
            fmt.append(f"{len(tag)}B{f.length}d")
            args += [*map(str, tag), f"*{value}"]
        else:
            tag = _varint(number << 3 | _WIRE_VARINT)
            fmt.append(f"{len(tag) + 1}B")
            enums[f.name] = {c: i for i, c in enumerate(f.choices, 1)}
            args += [*map(str, tag), f"_enums[{f.name!r}][{value}]"]
    source = f"def pack(v):\n    return _pack({', '.join(args)})\n"
    namespace: dict[str, Any] = {"_pack": struct.Struct("".join(fmt)).pack, "_enums": enums}
    exec(compile(source, f"<aeromanip.logs.wire {spec.topic}>", "exec"), namespace)
    pack: Packer = namespace["pack"]
    pack.__doc__ = f"The protobuf encoding of a {spec.topic} record ({spec.schema_name})."
    return pack


PACKERS: dict[str, Packer] = {topic: packer(spec) for topic, spec in ch.CHANNELS.items() if packable(spec)}
"""The packing function of every fixed-layout channel, by topic."""


__all__ = ["PACKERS", "Packer", "packable", "packer", "varint"]
