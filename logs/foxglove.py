"""Foxglove's SDK (``foxglove-sdk``): the channels of a log in an SDK context, and Foxglove's
well-known messages.

The 3D channels use Foxglove's official protobuf schemas as the SDK ships them
(``foxglove.FrameTransforms``, ``foxglove.SceneUpdate``): the SDK's message classes build and
encode the messages, and give the schema records (a ``FileDescriptorSet`` each). The helpers here
only shorten the construction of the primitives this package draws, except that ``/tf`` and
``/scene`` of each 20 Hz instant are packed directly (:func:`tf_bytes`, :func:`scene_bytes`: the
SDK's bytes, without its objects). The log writer and the live view both send through
:func:`log_channels`.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Callable, Sequence
from functools import cache
from typing import Any

import foxglove
from aeromanip.logs import channels as ch
from aeromanip.logs import schemas
from aeromanip.logs.wire import varint
from foxglove.messages import (
    Color,
    CubePrimitive,
    CylinderPrimitive,
    FrameTransform,
    FrameTransforms,
    LinePrimitive,
    LinePrimitiveLineType,
    Point3,
    Pose,
    Quaternion,
    SceneEntity,
    SceneUpdate,
    SpherePrimitive,
    TextPrimitive,
    Timestamp,
    Vector3,
)

FRAME_TRANSFORMS = "foxglove.FrameTransforms"
SCENE_UPDATE = "foxglove.SceneUpdate"

Vec = Sequence[float]
Rgba = tuple[float, float, float, float]

IDENTITY_Q = (0.0, 0.0, 0.0, 1.0)


def frame_transforms_schema() -> foxglove.Schema:
    """The SDK's schema record of ``foxglove.FrameTransforms`` (protobuf)."""
    return FrameTransforms.get_schema()


def scene_update_schema() -> foxglove.Schema:
    """The SDK's schema record of ``foxglove.SceneUpdate`` (protobuf)."""
    return SceneUpdate.get_schema()


def log_channels(context: foxglove.Context) -> dict[str, Any]:
    """The SDK channels (``BaseChannel``: ``log(data, log_time)``, ``has_sinks()``) of every topic
    of a log in ``context``: the aeromanip channels with the schemas of :mod:`logs.schemas`, ``/tf``
    and the scene with Foxglove's."""
    channels = {}
    for spec in ch.CHANNELS.values():
        schema = foxglove.Schema(name=spec.schema_name, encoding=ch.SCHEMA_ENCODING, data=schemas.schema_data())
        channels[spec.topic] = foxglove.Channel(spec.topic, schema=schema, message_encoding=ch.MESSAGE_ENCODING,
                                                context=context)
    for topic, schema in ((ch.TF, frame_transforms_schema()), (ch.SCENE, scene_update_schema()),
                          (ch.SCENE_WORLD, scene_update_schema())):
        channels[topic] = foxglove.Channel(topic, schema=schema, message_encoding=ch.MESSAGE_ENCODING,
                                           context=context)
    return {topic: c.base for topic, c in channels.items()}


def timestamp(ns: int) -> Timestamp:
    """Foxglove ``time`` of a nanosecond timestamp."""
    sec, nsec = divmod(ns, 1_000_000_000)
    return Timestamp(sec, nsec)


def quaternion_from_matrix(m: Sequence[float]) -> tuple[float, float, float, float]:
    """Unit quaternion (x, y, z, w), w >= 0, of a row-major 3x3 rotation matrix (Shepperd's method)."""
    m00, m01, m02, m10, m11, m12, m20, m21, m22 = m
    tr = m00 + m11 + m22
    if tr > 0.0:
        s = 2.0 * math.sqrt(tr + 1.0)
        x, y, z, w = (m21 - m12) / s, (m02 - m20) / s, (m10 - m01) / s, 0.25 * s
    elif m00 > m11 and m00 > m22:
        s = 2.0 * math.sqrt(1.0 + m00 - m11 - m22)
        x, y, z, w = 0.25 * s, (m01 + m10) / s, (m02 + m20) / s, (m21 - m12) / s
    elif m11 > m22:
        s = 2.0 * math.sqrt(1.0 + m11 - m00 - m22)
        x, y, z, w = (m01 + m10) / s, 0.25 * s, (m12 + m21) / s, (m02 - m20) / s
    else:
        s = 2.0 * math.sqrt(1.0 + m22 - m00 - m11)
        x, y, z, w = (m02 + m20) / s, (m12 + m21) / s, 0.25 * s, (m10 - m01) / s
    if w < 0.0:
        x, y, z, w = -x, -y, -z, -w
    n = math.sqrt(x * x + y * y + z * z + w * w)
    return (x / n, y / n, z / n, w / n)


def vector3(v: Vec) -> Vector3:
    return Vector3(x=v[0], y=v[1], z=v[2])


def point3(v: Vec) -> Point3:
    return Point3(x=v[0], y=v[1], z=v[2])


@cache
def color(c: Rgba) -> Color:
    """The ``Color`` of ``c`` (one object per colour: the scene's few colours are built once)."""
    return Color(r=c[0], g=c[1], b=c[2], a=c[3])


@cache
def _size(diameter: float) -> Vector3:
    return Vector3(x=diameter, y=diameter, z=diameter)


@cache
def _quaternion(q: tuple[float, ...]) -> Quaternion:
    return Quaternion(x=q[0], y=q[1], z=q[2], w=q[3])


def pose(position: Vec, orientation: Sequence[float] = IDENTITY_Q) -> Pose:
    q = orientation
    rotation = _quaternion(IDENTITY_Q) if q is IDENTITY_Q else Quaternion(x=q[0], y=q[1], z=q[2], w=q[3])
    return Pose(position=vector3(position), orientation=rotation)


_ORIGIN = pose((0.0, 0.0, 0.0))


def frame_transform(ns: int, parent: str, child: str, translation: Vec,
                    rotation: Sequence[float] = IDENTITY_Q) -> FrameTransform:
    """``child`` placed in ``parent`` at ``ns``."""
    q = rotation
    rotation_ = _quaternion(IDENTITY_Q) if q is IDENTITY_Q else Quaternion(x=q[0], y=q[1], z=q[2], w=q[3])
    return FrameTransform(timestamp=timestamp(ns), parent_frame_id=parent, child_frame_id=child,
                          translation=vector3(translation), rotation=rotation_)


def cube(position: Vec, size: Vec, rgba: Rgba, orientation: Sequence[float] = IDENTITY_Q) -> CubePrimitive:
    return CubePrimitive(pose=pose(position, orientation), size=vector3(size), color=color(rgba))


def sphere(position: Vec, diameter: float, rgba: Rgba) -> SpherePrimitive:
    return SpherePrimitive(pose=pose(position), size=_size(diameter), color=color(rgba))


def disc(position: Vec, diameter: float, height: float, rgba: Rgba) -> CylinderPrimitive:
    """A flat cylinder (axis z) centred at ``position``."""
    return CylinderPrimitive(pose=pose(position), size=vector3((diameter, diameter, height)), bottom_scale=1.0,
                             top_scale=1.0, color=color(rgba))


def lines(points: Sequence[Point3], thickness: float, rgba: Rgba, *, strip: bool = True) -> LinePrimitive:
    """A LINE_STRIP through ``points`` (``strip=False``: a LINE_LIST, one segment per pair), in the
    entity's frame, ``thickness`` in metres."""
    kind = LinePrimitiveLineType.LineStrip if strip else LinePrimitiveLineType.LineList
    return LinePrimitive(type=kind, pose=_ORIGIN, thickness=thickness, scale_invariant=False,
                         points=list(points), color=color(rgba))


def text(position: Vec, label: str, font_size: float, rgba: Rgba) -> TextPrimitive:
    return TextPrimitive(pose=pose(position), billboard=True, font_size=font_size, scale_invariant=True,
                         color=color(rgba), text=label)


def box_edges(lo: Vec, hi: Vec) -> list[Point3]:
    """The 12 edges of the axis-aligned box [lo, hi] as a LINE_LIST (24 points)."""
    corners = [(x, y, z) for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])]
    out = []
    for i, a in enumerate(corners):
        for b in corners[i + 1:]:
            if sum(p != q for p, q in zip(a, b, strict=True)) == 1:
                out += [point3(a), point3(b)]
    return out


# -- the 20 Hz messages without message objects ------------------------------------------------
#
# /tf and /scene take ~20 SDK objects an instant, which on the control loop's thread (caches cold
# from the controller's work) cost ~60 us an instant, a fifth of the writer's time. When none of
# their numbers is 0.0 (proto3 leaves a 0.0 out, so then the layout is fixed) their bytes are
# packed here, one struct call per point, exactly as the SDK's encode() writes them (fields in
# number order; the tests compare the bytes); otherwise (None) the caller builds them with the SDK.

_POINT = struct.Struct("<BdBdBd")  # Vector3 / Point3: x, y, z (fields 1-3, 64-bit)
_QUAT = struct.Struct("<BdBdBdBd")  # Quaternion: x, y, z, w


def _point(v: Vec) -> bytes:
    return _POINT.pack(0x09, v[0], 0x11, v[1], 0x19, v[2])


def _field(key: int, body: bytes) -> bytes:
    """A length-delimited field: its key (one byte), the body's length, the body."""
    n = len(body)
    return bytes((key, n)) + body if n < 0x80 else bytes((key,)) + varint(n) + body


def _stamp(ns: int) -> bytes:
    """The ``timestamp`` field (1) of a FrameTransform or a SceneEntity."""
    sec, nsec = divmod(ns, 1_000_000_000)
    return _field(0x0A, (b"\x08" + varint(sec) if sec else b"") + (b"\x10" + varint(nsec) if nsec else b""))


def _sdk_bytes(build: Callable[[], Any]) -> bytes:
    return bytes(build().encode())


_WORLD = _field(0x12, b"world")
_QUAD_CHILD, _LOAD_CHILD = _field(0x1A, b"quad"), _field(0x1A, b"load")
_IDENTITY_ROTATION = _field(0x2A, b"\x21" + struct.pack("<d", 1.0))
_IDENTITY_ORIENTATION = _field(0x12, b"\x21" + struct.pack("<d", 1.0))


def tf_bytes(ns: int, quad: Vec, rotation: Sequence[float], load: Vec) -> bytes | None:
    """``/tf`` (``FrameTransforms``: world -> quad at ``quad`` with ``rotation``, world -> load at
    ``load``, both at ``ns``, as :func:`frame_transform` builds them); None when a number is 0.0."""
    if 0.0 in quad or 0.0 in rotation or 0.0 in load:
        return None
    stamp = _stamp(ns)
    q = rotation
    to_quad = (stamp + _WORLD + _QUAD_CHILD + _field(0x22, _point(quad))
               + _field(0x2A, _QUAT.pack(0x09, q[0], 0x11, q[1], 0x19, q[2], 0x21, q[3])))
    to_load = stamp + _WORLD + _LOAD_CHILD + _field(0x22, _point(load)) + _IDENTITY_ROTATION
    return _field(0x0A, to_quad) + _field(0x0A, to_load)


@cache
def _line_parts(thickness: float, rgba: Rgba) -> tuple[bytes, bytes]:
    """What a LINE_STRIP of :func:`lines` writes before its points, and after them (the colour)."""
    head = _sdk_bytes(lambda: LinePrimitive(type=LinePrimitiveLineType.LineStrip, pose=_ORIGIN, thickness=thickness,
                                            scale_invariant=False, points=[]))
    return head, _field(0x32, _sdk_bytes(lambda: color(rgba)))


@cache
def _sphere_tail(diameter: float, rgba: Rgba) -> bytes:
    """What a sphere of :func:`sphere` writes after its pose: its size and colour."""
    return _field(0x12, _sdk_bytes(lambda: _size(diameter))) + _field(0x1A, _sdk_bytes(lambda: color(rgba)))


def scene_bytes(ns: int, frame_id: str, line_id: str, line: Sequence[Vec], thickness: float, line_rgba: Rgba,
                sphere_id: str, sphere_at: Vec | None, diameter: float, sphere_rgba: Rgba) -> bytes | None:
    """A ``SceneUpdate`` of two entities at ``ns`` in ``frame_id``, as the SDK encodes them: a
    LINE_STRIP through ``line`` (as :func:`lines`) and, unless ``sphere_at`` is None, a sphere there
    (as :func:`sphere`); None when a number is 0.0."""
    if any(0.0 in p for p in line) or (sphere_at is not None and 0.0 in sphere_at):
        return None
    stamp = _stamp(ns)
    frame = _field(0x12, frame_id.encode())
    head, tail = _line_parts(thickness, line_rgba)
    body = head + b"".join(_field(0x2A, _point(p)) for p in line) + tail
    out = _field(0x12, stamp + frame + _field(0x1A, line_id.encode()) + _field(0x5A, body))
    if sphere_at is not None:
        sphere_pose = _field(0x0A, _field(0x0A, _point(sphere_at)) + _IDENTITY_ORIENTATION)
        body = sphere_pose + _sphere_tail(diameter, sphere_rgba)
        out += _field(0x12, stamp + frame + _field(0x1A, sphere_id.encode()) + _field(0x4A, body))
    return out


_POINT_KEYS = (b"\x09", b"\x11", b"\x19")
_pack_double = struct.Struct("<d").pack


def point3_field(v: Vec) -> bytes:
    """A ``Point3`` as an element of ``LinePrimitive.points`` (field 5), as the SDK writes it (a
    coordinate equal to 0.0 left out)."""
    return _field(0x2A, b"".join(k + _pack_double(c) for k, c in zip(_POINT_KEYS, v, strict=True) if c != 0.0))


def line_strip_bytes(point_fields: bytes, thickness: float, rgba: Rgba) -> bytes:
    """The ``LinePrimitive`` of :func:`lines` (a LINE_STRIP) through the points ``point_fields``
    (:func:`point3_field` each, concatenated)."""
    head, tail = _line_parts(thickness, rgba)
    return head + point_fields + tail


def entity_rest(frame_id: str, entity_id: str, *, frame_locked: bool = False, **primitives: Any) -> bytes:
    """A ``SceneEntity`` without its timestamp, encoded by the SDK (see :func:`entity_field`)."""
    return _sdk_bytes(lambda: SceneEntity(frame_id=frame_id, id=entity_id, frame_locked=frame_locked, **primitives))


def entity_field(ns: int, rest: bytes) -> bytes:
    """An element of ``SceneUpdate.entities`` (field 2): the entity ``rest`` (:func:`entity_rest`, or
    the same fields packed) with its timestamp ``ns``. The timestamp is field 1, so it comes first
    and the bytes are the SDK's for the whole entity. A ``SceneUpdate`` without deletions is its
    entities' fields concatenated."""
    return _field(0x12, _stamp(ns) + rest)


def entity_rest_of_line(frame_id: str, entity_id: str, line: bytes) -> bytes:
    """:func:`entity_rest` of an entity holding one line (:func:`line_strip_bytes`)."""
    return _field(0x12, frame_id.encode()) + _field(0x1A, entity_id.encode()) + _field(0x5A, line)


__all__ = [
    "FRAME_TRANSFORMS", "IDENTITY_Q", "SCENE_UPDATE", "FrameTransforms", "SceneEntity", "SceneUpdate", "box_edges",
    "color", "entity_field", "entity_rest", "entity_rest_of_line", "log_channels", "cube", "disc", "frame_transform",
    "frame_transforms_schema", "line_strip_bytes", "lines", "point3", "point3_field", "pose",
    "quaternion_from_matrix", "scene_bytes", "scene_update_schema", "sphere", "text", "tf_bytes", "timestamp",
    "vector3",
]
