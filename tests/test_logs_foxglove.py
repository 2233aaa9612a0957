"""The Foxglove channels carry Foxglove's official protobuf schemas, their messages parse with
Foxglove's own published classes (``foxglove-schemas-protobuf``, independent of the SDK that wrote
them), and the 3D view shows the vehicle, the link, the load, the geofence, the objects and the
targets where the records put them."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from aeromanip.logs import channels as ch
from aeromanip.logs import foxglove as fg
from aeromanip.logs.reader import LogReader
from aeromanip.logs.scene import Geofence, PathTrail, SceneDeriver, SceneMarker
from aeromanip.logs.synthetic import write_synthetic_log
from foxglove_schemas_protobuf.FrameTransforms_pb2 import FrameTransforms
from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate
from google.protobuf import descriptor_pb2
from hypothesis import given, settings
from hypothesis import strategies as st
from mcap.reader import make_reader
from scipy.spatial.transform import Rotation

DURATION, RATE = 8.0, 100.0
MARKERS = (SceneMarker("box", (1.0, 0.5, 0.1), "pick"), SceneMarker("drop-zone", (-1.0, 1.5, 0.1), "drop"))
FENCE = Geofence((-3.0, -3.0, 0.0), (3.0, 3.0, 3.0))
OFFICIAL = {ch.TF: FrameTransforms, ch.SCENE: SceneUpdate, ch.SCENE_WORLD: SceneUpdate}


@pytest.fixture(scope="module")
def log_path(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("fox") / "run.mcap"
    write_synthetic_log(path, duration_s=DURATION, rate_hz=RATE, markers=MARKERS, geofence=FENCE)
    return path


def parsed(path: Path, topic: str) -> list[tuple[int, object]]:
    """(log time, message) of ``topic``, parsed with Foxglove's published protobuf class."""
    cls = OFFICIAL[topic]
    with open(path, "rb") as f:
        return [(m.log_time, cls.FromString(m.data)) for _, _, m in make_reader(f).iter_messages(topics=[topic])]


def test_schema_records_are_foxglove_protobuf_schemas(log_path: Path) -> None:
    with open(log_path, "rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None
    by_topic = {c.topic: c for c in summary.channels.values()}
    for topic, cls in OFFICIAL.items():
        channel = by_topic[topic]
        schema = summary.schemas[channel.schema_id]
        name = cls.DESCRIPTOR.full_name
        assert (schema.name, schema.encoding, channel.message_encoding) == (name, "protobuf", "protobuf")
        files = descriptor_pb2.FileDescriptorSet.FromString(schema.data).file
        defined = {f"{f.package}.{m.name}" for f in files for m in f.message_type}
        assert name in defined
        # the stored message definition is Foxglove's published one, field for field
        (ours,) = [m for f in files for m in f.message_type if f"{f.package}.{m.name}" == name]
        official = descriptor_pb2.DescriptorProto()
        cls.DESCRIPTOR.CopyToProto(official)
        assert [(x.name, x.number, x.type) for x in ours.field] == [(x.name, x.number, x.type) for x in official.field]


def test_every_foxglove_message_parses_with_foxglove_classes(log_path: Path) -> None:
    for topic in OFFICIAL:
        messages = parsed(log_path, topic)
        assert messages, topic
        for log_time, m in messages:
            stamps = [t.timestamp for t in m.transforms] if topic == ch.TF else [e.timestamp for e in m.entities]
            assert stamps and all(s.seconds * 10**9 + s.nanos == log_time for s in stamps), topic


def test_tf_and_scene_follow_the_state_at_the_decimated_rate(log_path: Path) -> None:
    with LogReader(log_path) as log:
        states = {round(m.t * 1e9): m.record for m in log.messages([ch.STATE])}
        references = {round(m.t * 1e9): m.record for m in log.messages([ch.REFERENCE])}
    tf = parsed(log_path, ch.TF)
    instants = [t for t, _ in tf]
    assert len(instants) == int(DURATION * 20) + 1  # 20 Hz of log time, both ends included
    assert np.allclose(np.diff(instants), 0.05e9)
    assert [t for t, _ in parsed(log_path, ch.SCENE)] == instants
    for log_time, msg in tf:
        s = states[log_time]
        frames = {t.child_frame_id: t for t in msg.transforms}
        assert set(frames) == {"quad", "load"} and {t.parent_frame_id for t in msg.transforms} == {"world"}
        for child, field in (("quad", "quad_pos"), ("load", "load_pos")):
            v = frames[child].translation
            assert [v.x, v.y, v.z] == s[field]
        q = frames["quad"].rotation
        r = Rotation.from_quat([q.x, q.y, q.z, q.w]).as_matrix().reshape(-1)
        assert np.allclose(r, s["attitude"], atol=1e-12)
    for log_time, update in parsed(log_path, ch.SCENE):
        entities = {e.id: e for e in update.entities}
        assert set(entities) == {"link", "setpoint"}
        (link,) = entities["link"].lines
        s = states[log_time]
        assert [[p.x, p.y, p.z] for p in link.points] == [s["quad_pos"], s["load_pos"]]
        (setpoint,) = entities["setpoint"].spheres
        p = setpoint.pose.position
        assert [p.x, p.y, p.z] == references[log_time]["quad_pos"]


def test_the_world_shows_bodies_geofence_objects_targets_and_paths(log_path: Path) -> None:
    world = parsed(log_path, ch.SCENE_WORLD)
    times = [t for t, _ in world]
    assert times[0] == 0 and all(b - a <= 1e9 for a, b in zip(times, times[1:], strict=False))  # at least 1 Hz
    _, last = world[-1]
    entities = {e.id: e for e in last.entities}
    assert {"quad", "load", "geofence", "objects", "targets", "grasps_releases", "reference_path",
            "flown_path"} <= set(entities)
    # the bodies ride on their /tf frames
    for eid in ("quad", "load"):
        assert entities[eid].frame_id == eid and entities[eid].frame_locked
    # the geofence: the 12 edges of its box
    (fence,) = entities["geofence"].lines
    points = [(p.x, p.y, p.z) for p in fence.points]
    corners = {(x, y, z) for x in (-3.0, 3.0) for y in (-3.0, 3.0) for z in (0.0, 3.0)}
    assert len(points) == 24 and set(points) == corners
    assert all(sum(a != b for a, b in zip(points[i], points[i + 1], strict=True)) == 1 for i in range(0, 24, 2))
    # the object where the mission puts it (its top at the grasp point), the target on the ground
    (box,) = entities["objects"].cubes
    assert [box.pose.position.x, box.pose.position.y] == [1.0, 0.5]
    assert box.pose.position.z + box.size.z / 2 == pytest.approx(0.1)
    (zone,) = entities["targets"].cylinders
    assert [zone.pose.position.x, zone.pose.position.y, zone.pose.position.z] == [-1.0, 1.5, 0.1]
    assert [t.text for t in [*entities["objects"].texts, *entities["targets"].texts]] == ["box", "drop-zone"]
    # a marker at the grasp and at the release of the synthetic run
    assert [t.text for t in entities["grasps_releases"].texts] == ["pick 0", "drop 0"]


@pytest.mark.parametrize("seed", range(20))
def test_quaternion_from_matrix_matches_scipy(seed: int) -> None:
    rot = Rotation.random(random_state=seed)
    if seed == 0:
        rot = Rotation.from_rotvec([math.pi, 0.0, 0.0])  # trace -1: the non-trace branches
    q = fg.quaternion_from_matrix(rot.as_matrix().reshape(-1).tolist())
    expected = rot.as_quat()
    expected = expected if expected[3] >= 0 else -expected
    assert np.allclose(q, expected, atol=1e-12) or (np.isclose(q[3], 0.0) and np.allclose(q, -expected))


def test_path_trail_stays_bounded_and_keeps_its_ends() -> None:
    trail = PathTrail(spacing=0.01, max_points=100)
    for i in range(5000):
        trail.add((i * 0.02, 0.0, 0.0))
    trail.add((math.nan, 0.0, 0.0))
    trail.add((1e300, 0.0, 0.0))
    assert len(trail.points) == len(trail.drawn) <= 100
    assert trail.points[0] == (0.0, 0.0, 0.0)
    assert trail.points[-1][0] > 99.0 - 2 * trail.spacing
    assert all(x * 1024 == round(x * 1024) for p in trail.points for x in p)  # binary fractions


_coordinate = st.one_of(st.floats(allow_nan=True, allow_infinity=True, width=64),
                        st.sampled_from([0.0, -0.0, 1.0, 5e-324]))
_vec = st.tuples(_coordinate, _coordinate, _coordinate)
_ns = st.one_of(st.sampled_from([0, 1, 999_999_999, 10**9, 10**9 + 1]), st.integers(0, 2**40))


@settings(max_examples=300, deadline=None)
@given(ns=_ns, quad=_vec, load=_vec, rotation=st.tuples(_coordinate, _coordinate, _coordinate, _coordinate))
def test_tf_packed_directly_is_what_the_sdk_encodes(ns: int, quad: tuple[float, float, float],
                                                    load: tuple[float, float, float],
                                                    rotation: tuple[float, float, float, float]) -> None:
    sdk = fg.FrameTransforms(transforms=[fg.frame_transform(ns, "world", "quad", quad, rotation),
                                         fg.frame_transform(ns, "world", "load", load)]).encode()
    packed = fg.tf_bytes(ns, quad, rotation, load)
    has_zero = 0.0 in (*quad, *rotation, *load)
    assert (packed is None) == has_zero
    assert packed is None or packed == sdk


@settings(max_examples=300, deadline=None)
@given(ns=_ns, a=_vec, b=_vec, at=st.one_of(st.none(), _vec))
def test_scene_packed_directly_is_what_the_sdk_encodes(ns: int, a: tuple[float, float, float],
                                                       b: tuple[float, float, float],
                                                       at: tuple[float, float, float] | None) -> None:
    stamp = fg.timestamp(ns)
    entities = [fg.SceneEntity(timestamp=stamp, frame_id="world", id="link",
                               lines=[fg.lines([fg.point3(a), fg.point3(b)], 0.01, (0.3, 0.3, 0.3, 1.0))])]
    if at is not None:
        entities.append(fg.SceneEntity(timestamp=stamp, frame_id="world", id="setpoint",
                                       spheres=[fg.sphere(at, 0.06, (0.1, 0.7, 0.3, 0.8))]))
    sdk = fg.SceneUpdate(entities=entities).encode()
    packed = fg.scene_bytes(ns, "world", "link", (a, b), 0.01, (0.3, 0.3, 0.3, 1.0), "setpoint", at, 0.06,
                            (0.1, 0.7, 0.3, 0.8))
    assert (packed is None) == (0.0 in (*a, *b, *(at or ())))
    assert packed is None or packed == sdk


def test_the_world_update_is_what_the_sdk_encodes() -> None:
    """``/scene/world`` is assembled from entities encoded once; its bytes are those of the whole
    update built and encoded by the SDK (paths through 0.0 coordinates and grasp markers included)."""
    scene = SceneDeriver(20.0, markers=MARKERS, geofence=FENCE)
    ident = (1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0)
    for k in range(400):
        ns = k * 10_000_000
        quad = (0.0 if k < 50 else 0.01 * k, 0.5 * math.sin(k / 40), 0.45 + 0.002 * k)
        load = (quad[0], quad[1], quad[2] - 0.35)
        scene.on_state(ns, quad, load, ident)
        scene.on_reference(ns, (quad[0], 0.0, quad[2]))
        if k in (150, 300):
            scene.on_event({"kind": "grasp_result" if k == 150 else "release", "task": 0, "data": {"success": True}})
    ns = 4_000_000_001
    stamp = fg.timestamp(ns)
    entities = [fg.SceneEntity(timestamp=stamp, frame_id=frame, id=eid, frame_locked=frame != "world", **prims)
                for eid, frame, prims in scene._world]
    entities.append(fg.SceneEntity(timestamp=stamp, frame_id="world", id="grasps_releases",
                                   **scene._marker_primitives(scene.event_markers)))
    for eid, trail, rgba in (("reference_path", scene._ref_path, (0.1, 0.7, 0.3, 0.8)),
                             ("flown_path", scene._quad_path, (0.15, 0.35, 0.85, 0.6))):
        assert len(trail.points) >= 2
        entities.append(fg.SceneEntity(timestamp=stamp, frame_id="world", id=eid,
                                       lines=[fg.lines([fg.point3(p) for p in trail.points], 0.01, rgba)]))
    assert len(scene.event_markers) == 2
    assert scene._world_update(ns) == fg.SceneUpdate(entities=entities).encode()
