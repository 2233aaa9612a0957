"""The Foxglove 3D view of a run, derived from the logged state and reference records.

At a decimated rate of log time (default 20 Hz) a :class:`SceneDeriver` turns the
``/vehicle/state`` and ``/reference`` records of that instant into

- ``/tf`` (``foxglove.FrameTransforms``), with the state: world -> quad (with the attitude) and
  world -> load;
- ``/scene`` (``foxglove.SceneUpdate``), with the reference that follows the state: the link as a
  line from the quadrotor to the load and the reference set-point P*.

Once a second of log time, at every grasp or release and at the end, ``/scene/world`` carries
what changes slowly or not at all, each time complete (so that a viewer that seeks, or connects
late, has all of it with the next message): the quadrotor body and the load, locked to their
``/tf`` frames; the geofence as a wire box; the mission's objects (boxes) and targets (discs)
with their names; a marker where each grasp and release happened; the reference path and the
flown path so far (thinned to a bounded number of points). Everything is a function of the
records and their timestamps, so two identical runs give identical messages.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

from aeromanip.logs import foxglove as fg
from aeromanip.logs.channels import SCENE, SCENE_WORLD, TF

Vec3 = tuple[float, float, float]
Derived = tuple[str, int, bytes]
"""(topic, log time [ns], encoded message) of a derived Foxglove message."""

QUAD_SIZE: Vec3 = (0.35, 0.35, 0.08)
LOAD_DIAMETER = 0.10
SETPOINT_DIAMETER = 0.06
MARKER_DIAMETER = 0.08
OBJECT_SIZE = 0.08
TARGET_DIAMETER = 0.10
PATH_QUANTUM = 2.0 ** -10
"""Path points are rounded to multiples of this (~1 mm): a binary fraction leaves the low bytes
of each double zero, so the repeated paths compress well."""
_FAR = 1e6  # m: a point this far out (or not finite) is not drawn
_QUAD_RGBA = (0.15, 0.35, 0.85, 0.9)
_LINK_RGBA = (0.3, 0.3, 0.3, 1.0)
_LOAD_RGBA = (0.95, 0.55, 0.1, 1.0)
_REF_RGBA = (0.1, 0.7, 0.3, 0.8)
_PATH_RGBA = (0.15, 0.35, 0.85, 0.6)
_FENCE_RGBA = (0.85, 0.15, 0.15, 0.8)
_KIND_RGBA = {"pick": (0.8, 0.1, 0.7, 1.0), "drop": (0.1, 0.7, 0.8, 1.0)}
_OTHER_RGBA = (0.5, 0.5, 0.5, 1.0)


@dataclass(frozen=True)
class SceneMarker:
    """A labelled point in the 3D view: an object to pick (``kind`` pick) or a target to drop at
    (``kind`` drop) from the mission file."""

    label: str
    position: Vec3
    kind: str = "pick"

    def as_json(self) -> dict[str, Any]:
        return {"label": self.label, "position": list(self.position), "kind": self.kind}


@dataclass(frozen=True)
class Geofence:
    """The axis-aligned box [m] the vehicle must stay in, drawn as a wire box."""

    min: Vec3
    max: Vec3


@dataclass
class PathTrail:
    """Points at least ``spacing`` apart, rounded to :data:`PATH_QUANTUM` (they are only drawn);
    when more than ``max_points`` accumulate, every other one is dropped and the spacing doubles,
    so a long run keeps a bounded, evenly thinned path."""

    spacing: float = 0.02
    max_points: int = 500
    points: list[Vec3] = field(default_factory=list)
    _drawn: list[bytes] = field(default_factory=list, repr=False)

    def add(self, p: Sequence[float]) -> None:
        if not all(abs(c) < _FAR for c in p):  # also False for NaN: such points are not drawn
            return
        if self.points and math.dist(self.points[-1], p) < self.spacing:
            return
        q = PATH_QUANTUM
        point = (round(p[0] / q) * q, round(p[1] / q) * q, round(p[2] / q) * q)
        self.points.append(point)
        self._drawn.append(fg.point3_field(point))
        if len(self.points) > self.max_points:
            self.points = self.points[::2]
            self._drawn = self._drawn[::2]
            self.spacing *= 2.0

    @property
    def drawn(self) -> list[bytes]:
        """The points as encoded ``LinePrimitive.points`` (:func:`logs.foxglove.point3_field`, each
        encoded once)."""
        return self._drawn


class SceneDeriver:
    """Derives the ``/tf``, ``/scene`` and ``/scene/world`` messages from the records a sink receives."""

    def __init__(self, rate_hz: float = 20.0, static_period_s: float = 1.0,
                 markers: Sequence[SceneMarker] = (), geofence: Geofence | None = None) -> None:
        if not rate_hz > 0:
            raise ValueError(f"scene rate must be positive, got {rate_hz!r}")
        self._period_ns = round(1e9 / rate_hz)
        self._static_period_ns = round(static_period_s * 1e9)
        self._next_ns = 0
        self._next_static_ns = 0
        self._due_ns: int | None = None
        self._static_dirty = True
        self._reference: Sequence[float] | None = None  # the latest reference position P*
        self._state: tuple[Sequence[float], Sequence[float]] | None = None  # the latest (P, p)
        self._ref_path = PathTrail()
        self._quad_path = PathTrail()
        self.markers: list[SceneMarker] = list(markers)
        self.event_markers: list[SceneMarker] = []
        self.geofence = geofence
        self._world = self._fixed_entities()
        self._world_rest = [fg.entity_rest(frame, eid, frame_locked=frame != "world", **prims)
                            for eid, frame, prims in self._world]  # encoded once: they never change
        self._markers_rest: tuple[int, bytes] = (0, b"")  # (markers, the entity) of the grasps and releases

    def on_state(self, ns: int, quad: Sequence[float], load: Sequence[float],
                 attitude: Sequence[float]) -> list[Derived]:
        """The derived messages due at ``ns`` of a state record (quadrotor and load positions, the
        attitude row-major): ``/tf`` at a decimation instant (the scene of the instant follows with
        the reference record of the same time; see :meth:`on_reference`)."""
        out = self._pending_scene()
        self._state = (quad, load)
        if ns < self._next_ns:
            return out
        self._next_ns = (ns // self._period_ns + 1) * self._period_ns
        self._quad_path.add(quad)
        try:
            q = fg.quaternion_from_matrix(attitude)
        except (ValueError, ZeroDivisionError, TypeError):
            q = fg.IDENTITY_Q
        tf = fg.tf_bytes(ns, quad, q, load)
        if tf is None:
            tf = fg.FrameTransforms(transforms=[fg.frame_transform(ns, "world", "quad", quad, q),
                                                fg.frame_transform(ns, "world", "load", load)]).encode()
        out.append((TF, ns, tf))
        self._due_ns = ns
        return out

    def on_reference(self, ns: int, quad: Sequence[float]) -> list[Derived]:
        """The scene of a decimation instant, once its reference (its position P*, logged after the
        state) is in."""
        self._reference = quad
        if self._due_ns is None or ns != self._due_ns:
            return []
        self._ref_path.add(quad)
        return self._pending_scene()

    def _pending_scene(self) -> list[Derived]:
        """``/scene`` (and ``/scene/world`` when due) of the pending instant, with the latest
        reference; none pending: []."""
        ns = self._due_ns
        if ns is None or self._state is None:
            return []
        self._due_ns = None
        quad, load = self._state
        scene = fg.scene_bytes(ns, "world", "link", (quad, load), 0.01, _LINK_RGBA, "setpoint", self._reference,
                               SETPOINT_DIAMETER, _REF_RGBA)
        if scene is None:
            stamp = fg.timestamp(ns)
            entities = [fg.SceneEntity(timestamp=stamp, frame_id="world", id="link",
                                       lines=[fg.lines([fg.point3(quad), fg.point3(load)], 0.01, _LINK_RGBA)])]
            if self._reference is not None:
                entities.append(fg.SceneEntity(timestamp=stamp, frame_id="world", id="setpoint",
                                               spheres=[fg.sphere(self._reference, SETPOINT_DIAMETER, _REF_RGBA)]))
            scene = fg.SceneUpdate(entities=entities).encode()
        out: list[Derived] = [(SCENE, ns, scene)]
        if self._static_dirty or ns >= self._next_static_ns:
            out.append((SCENE_WORLD, ns, self._world_update(ns)))
            self._static_dirty = False
            self._next_static_ns = (ns // self._static_period_ns + 1) * self._static_period_ns
        return out

    def on_event(self, record: Mapping[str, Any]) -> None:
        """Adds a pick marker at a grasp and a drop marker at a release (at the load's position)."""
        kind = record.get("kind")
        if kind not in ("grasp_result", "release") or self._state is None:
            return
        data = record.get("data") or {}
        if kind == "grasp_result" and data.get("success") is False:
            return
        task = record.get("task")
        name = "pick" if kind == "grasp_result" else "drop"
        label = name if task is None else f"{name} {task}"
        p = self._state[1]
        self.event_markers.append(SceneMarker(label, (p[0], p[1], p[2]), name))
        self._static_dirty = True

    def final(self, ns: int) -> list[Derived]:
        """The scene still pending and the last ``/scene/world`` (the whole paths), at close."""
        if self._state is None:
            return []
        return [*self._pending_scene(), (SCENE_WORLD, ns, self._world_update(ns))]

    # -- /scene/world ---------------------------------------------------------------------------

    def _fixed_entities(self) -> list[tuple[str, str, dict[str, Any]]]:
        """(id, frame, primitives) of the entities that never change: the bodies, the geofence, the
        mission's objects and targets."""
        out: list[tuple[str, str, dict[str, Any]]] = [
            ("quad", "quad", {"cubes": [fg.cube((0.0, 0.0, 0.0), QUAD_SIZE, _QUAD_RGBA)]}),
            ("load", "load", {"spheres": [fg.sphere((0.0, 0.0, 0.0), LOAD_DIAMETER, _LOAD_RGBA)]}),
        ]
        if self.geofence is not None:
            edges = fg.box_edges(self.geofence.min, self.geofence.max)
            out.append(("geofence", "world", {"lines": [fg.lines(edges, 0.01, _FENCE_RGBA, strip=False)]}))
        objects = [m for m in self.markers if m.kind == "pick"]
        targets = [m for m in self.markers if m.kind == "drop"]
        others = [m for m in self.markers if m.kind not in ("pick", "drop")]
        half = OBJECT_SIZE / 2
        if objects:
            out.append(("objects", "world", {
                "cubes": [fg.cube((m.position[0], m.position[1], m.position[2] - half), (OBJECT_SIZE,) * 3,
                                  _KIND_RGBA["pick"]) for m in objects],
                "texts": [self._label(m) for m in objects]}))
        if targets:
            out.append(("targets", "world", {
                "cylinders": [fg.disc(m.position, TARGET_DIAMETER, 0.005, _KIND_RGBA["drop"]) for m in targets],
                "texts": [self._label(m) for m in targets]}))
        if others:
            out.append(("markers", "world", self._marker_primitives(others)))
        return out

    @staticmethod
    def _label(m: SceneMarker) -> Any:
        rgba = _KIND_RGBA.get(m.kind, _OTHER_RGBA)
        return fg.text((m.position[0], m.position[1], m.position[2] + 0.12), m.label, 14.0, rgba)

    def _marker_primitives(self, markers: Sequence[SceneMarker]) -> dict[str, Any]:
        return {"spheres": [fg.sphere(m.position, MARKER_DIAMETER, _KIND_RGBA.get(m.kind, _OTHER_RGBA))
                            for m in markers],
                "texts": [self._label(m) for m in markers]}

    def _world_update(self, ns: int) -> bytes:
        """The ``/scene/world`` message at ``ns``: the entities encoded once (the fixed ones, the
        markers since the last grasp or release, each path point), each with the timestamp."""
        rests = list(self._world_rest)
        if self.event_markers:
            count, rest = self._markers_rest
            if count != len(self.event_markers):
                rest = fg.entity_rest("world", "grasps_releases", **self._marker_primitives(self.event_markers))
                self._markers_rest = (len(self.event_markers), rest)
            rests.append(rest)
        for eid, trail, rgba in (("reference_path", self._ref_path, _REF_RGBA),
                                 ("flown_path", self._quad_path, _PATH_RGBA)):
            if len(trail.points) >= 2:
                line = fg.line_strip_bytes(b"".join(trail.drawn), 0.01, rgba)
                rests.append(fg.entity_rest_of_line("world", eid, line))
        return b"".join(fg.entity_field(ns, rest) for rest in rests)
