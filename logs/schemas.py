"""The protobuf schemas of the aeromanip channels, built at run time from :data:`logs.channels.CHANNELS`.

One ``aeromanip.proto`` file (proto3, package ``aeromanip``) holds a message per schema name of
the table; it imports nothing, so each channel's schema record is a ``FileDescriptorSet`` of that
one file, which Foxglove, the mcap tools and ``mcap-protobuf-support`` decode without any file of
ours. Field numbers are the fields' positions in the table (1-based). A number is an ``optional
double`` (explicit presence: 0.0 and -0.0 are written like any other value), a vector or matrix a
packed ``repeated double``, a string with choices an enum whose value names are the choices (0 is
``<NAME>_UNSPECIFIED``), a nullable string or integer an ``optional`` one, a free-form object a
string of its JSON text; the summary is one string field ``json``.
"""

from __future__ import annotations

from functools import cache
from typing import Any

from aeromanip.logs import channels as ch
from google.protobuf import descriptor_pb2, descriptor_pool, message_factory

FILE_NAME = "aeromanip.proto"
PACKAGE = "aeromanip"
SUMMARY_FIELD = "json"

_F = descriptor_pb2.FieldDescriptorProto
_SCALAR = {"number": _F.TYPE_DOUBLE, "vec3": _F.TYPE_DOUBLE, "mat3": _F.TYPE_DOUBLE, "string": _F.TYPE_STRING,
           "string_or_null": _F.TYPE_STRING, "integer_or_null": _F.TYPE_INT64, "object": _F.TYPE_STRING}
_OPTIONAL = ("number", "string_or_null", "integer_or_null")


def enum_name(field: ch.Field) -> str:
    """The enum type of a field with choices: ``tick`` -> ``Tick``."""
    return "".join(part.capitalize() for part in field.name.split("_"))


def _message(spec: ch.Channel) -> descriptor_pb2.DescriptorProto:
    m = descriptor_pb2.DescriptorProto(name=spec.message_name)
    if spec.free_form:
        m.field.add(name=SUMMARY_FIELD, number=1, type=_F.TYPE_STRING, label=_F.LABEL_OPTIONAL,
                    json_name=SUMMARY_FIELD)
        return m
    for number, f in enumerate(spec.wire_fields, 1):
        field = m.field.add(name=f.name, number=number, json_name=f.name, label=_F.LABEL_OPTIONAL)
        if f.length is not None:
            field.label = _F.LABEL_REPEATED
        if f.choices:
            e = m.enum_type.add(name=enum_name(f))
            e.value.add(name=f"{f.name.upper()}_UNSPECIFIED", number=0)
            for i, choice in enumerate(f.choices, 1):
                e.value.add(name=choice, number=i)
            field.type = _F.TYPE_ENUM
            field.type_name = f".{PACKAGE}.{spec.message_name}.{e.name}"
        else:
            field.type = _SCALAR[f.kind]
        if f.kind in _OPTIONAL:  # proto3 `optional`: a synthetic one-field oneof
            field.proto3_optional = True
            field.oneof_index = len(m.oneof_decl)
            m.oneof_decl.add(name=f"_{f.name}")
    return m


@cache
def file_descriptor() -> descriptor_pb2.FileDescriptorProto:
    """``aeromanip.proto``: one message per schema name of the channel table."""
    fd = descriptor_pb2.FileDescriptorProto(name=FILE_NAME, package=PACKAGE, syntax="proto3")
    seen: set[str] = set()
    for spec in ch.CHANNELS.values():
        if spec.schema_name not in seen:
            seen.add(spec.schema_name)
            fd.message_type.append(_message(spec))
    return fd


@cache
def schema_data() -> bytes:
    """The schema record's data of every aeromanip channel: the serialized ``FileDescriptorSet``."""
    return descriptor_pb2.FileDescriptorSet(file=[file_descriptor()]).SerializeToString(deterministic=True)


@cache
def _pool() -> descriptor_pool.DescriptorPool:
    pool = descriptor_pool.DescriptorPool()
    pool.Add(file_descriptor())
    return pool


def message_class(schema_name: str) -> Any:
    """The protobuf message class of an aeromanip schema name (``aeromanip.VehicleState``), built
    at run time (typed ``Any``: its fields are known only then)."""
    return message_factory.GetMessageClass(_pool().FindMessageTypeByName(schema_name))


__all__ = ["FILE_NAME", "PACKAGE", "SUMMARY_FIELD", "enum_name", "file_descriptor", "message_class", "schema_data"]
