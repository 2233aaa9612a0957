"""Foxglove's well-known schemas (JSON encoding) and the messages built on them.

Foxglove recognises a channel by its schema *name* (``foxglove.FrameTransform``,
``foxglove.SceneUpdate``) with schema encoding ``jsonschema`` and message encoding ``json``. The
JSON Schemas below are generated here and describe the subset of fields this package writes, with
Foxglove's field names and types; the messages carry every field Foxglove's 3D panel reads.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

FRAME_TRANSFORM = "foxglove.FrameTransform"
SCENE_UPDATE = "foxglove.SceneUpdate"

Vec = Sequence[float]
Color = tuple[float, float, float, float]

# -- JSON Schemas -------------------------------------------------------------------------------


def _object(title: str, properties: dict[str, Any], description: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {"title": title, "type": "object", "properties": properties}
    if description:
        out["description"] = description
    out["required"] = list(properties)
    return out


def _numbers(title: str, names: str) -> dict[str, Any]:
    return _object(title, {n: {"type": "number"} for n in names})


def _array(items: dict[str, Any]) -> dict[str, Any]:
    return {"type": "array", "items": items}


_TIME = {
    "type": "object",
    "title": "time",
    "properties": {"sec": {"type": "integer", "minimum": 0}, "nsec": {"type": "integer", "minimum": 0,
                                                                      "maximum": 999_999_999}},
}
_DURATION = {
    "type": "object",
    "title": "duration",
    "properties": {"sec": {"type": "integer"}, "nsec": {"type": "integer", "minimum": 0, "maximum": 999_999_999}},
}
_VECTOR3 = _numbers("foxglove.Vector3", "xyz")
_POINT3 = _numbers("foxglove.Point3", "xyz")
_QUATERNION = _numbers("foxglove.Quaternion", "xyzw")
_COLOR = _numbers("foxglove.Color", "rgba")
_POSE = _object("foxglove.Pose", {"position": _VECTOR3, "orientation": _QUATERNION})
_KEY_VALUE = _object("foxglove.KeyValuePair", {"key": {"type": "string"}, "value": {"type": "string"}})
_LINE_TYPE = {
    "title": "foxglove.LineType",
    "oneOf": [{"title": "LINE_STRIP", "const": 0}, {"title": "LINE_LOOP", "const": 1},
              {"title": "LINE_LIST", "const": 2}],
}
_BOOL = {"type": "boolean"}
_NUMBER = {"type": "number"}
_STRING = {"type": "string"}


def frame_transform_schema() -> dict[str, Any]:
    """JSON Schema of ``foxglove.FrameTransform``."""
    return _object(FRAME_TRANSFORM, {
        "timestamp": _TIME,
        "parent_frame_id": _STRING,
        "child_frame_id": _STRING,
        "translation": _VECTOR3,
        "rotation": _QUATERNION,
    }, "A transform between two reference frames in 3D space")


def scene_update_schema() -> dict[str, Any]:
    """JSON Schema of ``foxglove.SceneUpdate`` (the primitives this package writes, plus the empty
    arrays of the others)."""
    pose_size_color = {"pose": _POSE, "size": _VECTOR3, "color": _COLOR}
    entity = _object("foxglove.SceneEntity", {
        "timestamp": _TIME,
        "frame_id": _STRING,
        "id": _STRING,
        "lifetime": _DURATION,
        "frame_locked": _BOOL,
        "metadata": _array(_KEY_VALUE),
        "arrows": _array(_object("foxglove.ArrowPrimitive", {
            "pose": _POSE, "shaft_length": _NUMBER, "shaft_diameter": _NUMBER, "head_length": _NUMBER,
            "head_diameter": _NUMBER, "color": _COLOR})),
        "cubes": _array(_object("foxglove.CubePrimitive", pose_size_color)),
        "spheres": _array(_object("foxglove.SpherePrimitive", pose_size_color)),
        "cylinders": _array(_object("foxglove.CylinderPrimitive", {
            "pose": _POSE, "size": _VECTOR3, "bottom_scale": _NUMBER, "top_scale": _NUMBER, "color": _COLOR})),
        "lines": _array(_object("foxglove.LinePrimitive", {
            "type": _LINE_TYPE, "pose": _POSE, "thickness": _NUMBER, "scale_invariant": _BOOL,
            "points": _array(_POINT3), "color": _COLOR, "colors": _array(_COLOR),
            "indices": _array({"type": "integer", "minimum": 0})})),
        "triangles": _array(_object("foxglove.TriangleListPrimitive", {
            "pose": _POSE, "points": _array(_POINT3), "color": _COLOR, "colors": _array(_COLOR),
            "indices": _array({"type": "integer", "minimum": 0})})),
        "texts": _array(_object("foxglove.TextPrimitive", {
            "pose": _POSE, "billboard": _BOOL, "font_size": _NUMBER, "scale_invariant": _BOOL, "color": _COLOR,
            "text": _STRING})),
        "models": _array({"type": "object"}),
    }, "A visual element in a 3D scene")
    deletion = _object("foxglove.SceneEntityDeletion", {
        "timestamp": _TIME,
        "type": {"title": "foxglove.SceneEntityDeletionType",
                 "oneOf": [{"title": "MATCHING_ID", "const": 0}, {"title": "ALL", "const": 1}]},
        "id": _STRING,
    })
    return _object(SCENE_UPDATE, {"deletions": _array(deletion), "entities": _array(entity)},
                   "An update to the entities displayed in a 3D scene")


# -- messages -----------------------------------------------------------------------------------


def timestamp(ns: int) -> dict[str, int]:
    """Foxglove ``time`` of a nanosecond timestamp."""
    sec, nsec = divmod(ns, 1_000_000_000)
    return {"sec": sec, "nsec": nsec}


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


def vector3(v: Vec) -> dict[str, float]:
    return {"x": v[0], "y": v[1], "z": v[2]}


def quaternion(q: Sequence[float]) -> dict[str, float]:
    return {"x": q[0], "y": q[1], "z": q[2], "w": q[3]}


def color(c: Color) -> dict[str, float]:
    return {"r": c[0], "g": c[1], "b": c[2], "a": c[3]}


IDENTITY_Q = (0.0, 0.0, 0.0, 1.0)


def pose(position: Vec, orientation: Sequence[float] = IDENTITY_Q) -> dict[str, Any]:
    return {"position": vector3(position), "orientation": quaternion(orientation)}


def frame_transform(ns: int, parent: str, child: str, translation: Vec,
                    rotation: Sequence[float] = IDENTITY_Q) -> dict[str, Any]:
    """A ``foxglove.FrameTransform`` message: ``child`` placed in ``parent``."""
    return {
        "timestamp": timestamp(ns),
        "parent_frame_id": parent,
        "child_frame_id": child,
        "translation": vector3(translation),
        "rotation": quaternion(rotation),
    }


def cube(position: Vec, orientation: Sequence[float], size: Vec, rgba: Color) -> dict[str, Any]:
    return {"pose": pose(position, orientation), "size": vector3(size), "color": color(rgba)}


def sphere(position: Vec, diameter: float, rgba: Color) -> dict[str, Any]:
    return {"pose": pose(position), "size": vector3((diameter, diameter, diameter)), "color": color(rgba)}


def line_strip(points: Sequence[Vec], thickness: float, rgba: Color) -> dict[str, Any]:
    """A LINE_STRIP through ``points`` (world coordinates), ``thickness`` in metres."""
    return {
        "type": 0,
        "pose": pose((0.0, 0.0, 0.0)),
        "thickness": thickness,
        "scale_invariant": False,
        "points": [{"x": p[0], "y": p[1], "z": p[2]} for p in points],
        "color": color(rgba),
        "colors": [],
        "indices": [],
    }


def text(position: Vec, label: str, font_size: float, rgba: Color) -> dict[str, Any]:
    return {"pose": pose(position), "billboard": True, "font_size": font_size, "scale_invariant": True,
            "color": color(rgba), "text": label}


def entity(ns: int, entity_id: str, frame_id: str = "world", **primitives: list[dict[str, Any]]) -> dict[str, Any]:
    """A ``foxglove.SceneEntity`` with the given primitive lists (the others empty), no lifetime."""
    out: dict[str, Any] = {
        "timestamp": timestamp(ns),
        "frame_id": frame_id,
        "id": entity_id,
        "lifetime": {"sec": 0, "nsec": 0},
        "frame_locked": False,
        "metadata": [],
    }
    for kind in ("arrows", "cubes", "spheres", "cylinders", "lines", "triangles", "texts", "models"):
        out[kind] = primitives.pop(kind, [])
    if primitives:
        raise ValueError(f"unknown primitive kinds: {sorted(primitives)}")
    return out


def scene_update(entities: list[dict[str, Any]]) -> dict[str, Any]:
    """A ``foxglove.SceneUpdate`` adding or replacing ``entities`` (no deletions)."""
    return {"deletions": [], "entities": entities}
