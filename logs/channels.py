"""The channels of an aeromanip log: topics, fields, units, and how each field is encoded.

One table (:data:`CHANNELS`) is the single source for the writer (field order, validation, the
protobuf schemas built from it in :mod:`logs.schemas` and the packing in :mod:`logs.wire`), the
reader (which channels a log has), the CSV export (column names) and the live view. A record is a
flat dict; vectors are lists of 3 numbers, the attitude is the rotation matrix body (FLU) -> world
(z up) as 9 numbers, row-major.

On the wire (protobuf, proto3) a field's number is its position in its channel's tuple, 1-based:
a new field is appended, never inserted, so that logs of every version stay readable. Numbers are
``double`` (a vector or matrix a packed ``repeated double``), a string with choices an enum whose
value names are the choices, a free-form object (the events' ``data``) its canonical JSON text.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

FieldKind = Literal["number", "vec3", "mat3", "string", "string_or_null", "integer_or_null", "object"]

STATE = "/vehicle/state"
TRUTH = "/vehicle/truth"
REFERENCE = "/reference"
COMMAND = "/command"
COMMAND_APPLIED = "/command/applied"
INTERNALS = "/controller/internals"
EVENTS = "/mission/events"
SUMMARY = "/mission/summary"
TF = "/tf"
SCENE = "/scene"
SCENE_WORLD = "/scene/world"
FOXGLOVE_TOPICS: tuple[str, ...] = (TF, SCENE, SCENE_WORLD)
"""The channels of Foxglove's own schemas, derived from the records (:mod:`logs.scene`)."""

MESSAGE_ENCODING = "protobuf"
SCHEMA_ENCODING = "protobuf"
JSON_MESSAGE_ENCODING = "json"
"""The message encoding of every channel in logs of aeromanip 0.1.0 (JSON Schemas), still read."""

_AXES = ("x", "y", "z")


@dataclass(frozen=True)
class Field:
    """One field of a record: its name, shape, unit and meaning."""

    name: str
    kind: FieldKind
    unit: str = ""
    description: str = ""
    choices: tuple[str, ...] = ()
    derived: bool = False
    """Not on the wire: an exact function of the record's other fields, which the reader computes
    (:mod:`logs.derived`); the writer ignores it when given."""

    @property
    def columns(self) -> tuple[str, ...]:
        """The CSV column names of this field (vectors and matrices flattened)."""
        if self.kind == "vec3":
            return tuple(f"{self.name}_{a}" for a in _AXES)
        if self.kind == "mat3":
            return tuple(f"{self.name}_{i}{j}" for i in range(3) for j in range(3))
        return (self.name,)

    @property
    def is_float(self) -> bool:
        """Whether the field holds float64 numbers (a number, a vector or a matrix)."""
        return self.kind in ("number", "vec3", "mat3")

    @property
    def length(self) -> int | None:
        """The array length for vectors and matrices, None for scalars."""
        return {"vec3": 3, "mat3": 9}.get(self.kind)


@dataclass(frozen=True)
class Channel:
    """A replay channel: topic, schema name and fields (``fields`` empty: a free-form object)."""

    topic: str
    schema_name: str
    description: str
    fields: tuple[Field, ...] = ()

    @property
    def free_form(self) -> bool:
        return not self.fields

    @property
    def message_name(self) -> str:
        """The protobuf message name: ``aeromanip.VehicleState`` -> ``VehicleState``."""
        return self.schema_name.rsplit(".", 1)[-1]

    @property
    def field_names(self) -> tuple[str, ...]:
        return tuple(f.name for f in self.fields)

    @property
    def wire_fields(self) -> tuple[Field, ...]:
        """The fields a message carries (the record's fields but the derived ones)."""
        return tuple(f for f in self.fields if not f.derived)

    @property
    def columns(self) -> tuple[str, ...]:
        return tuple(c for f in self.fields for c in f.columns)

    @property
    def file_stem(self) -> str:
        """A file name for this channel: ``/vehicle/state`` -> ``vehicle_state``."""
        return self.topic.strip("/").replace("/", "_")


def _f(name: str, kind: FieldKind, unit: str = "", description: str = "", choices: tuple[str, ...] = (),
       derived: bool = False) -> Field:
    return Field(name, kind, unit, description, choices, derived)


_T = _f("t", "number", "s", "the run's clock: simulated time, or the host's monotonic time on a vehicle")

_RIGID_BODY_FIELDS = (
    _f("quad_pos", "vec3", "m", "P, quadrotor position (world, z up)"),
    _f("quad_vel", "vec3", "m/s", "V, quadrotor velocity"),
    _f("load_pos", "vec3", "m", "p, load position"),
    _f("load_vel", "vec3", "m/s", "v, load velocity"),
    _f("attitude", "mat3", "", "R, rotation body (FLU) -> world, row-major"),
)
"""The state of the quadrotor and its load, as /vehicle/state and /vehicle/truth both carry it."""
_COMMAND_FIELDS = (
    _T,
    _f("tick", "string", "", "which loop issued the command", ("control", "torque")),
    _f("thrust", "number", "N", "U, total thrust along the thrust direction"),
    _f("quad_rate", "vec3", "rad/s", "the quadrotor's angular velocity, world frame"),
    _f("link_torque", "vec3", "N m", "tau, joint torque on the link"),
)

CHANNELS: dict[str, Channel] = {
    c.topic: c
    for c in (
        Channel(STATE, "aeromanip.VehicleState", "The vehicle state as the controller saw it", (
            _T,
            *_RIGID_BODY_FIELDS,
            _f("thrust_dir", "vec3", "", "r = R e3, unit thrust direction", derived=True),
            _f("link_dir", "vec3", "", "n = (P - p)/|P - p|, unit link direction", derived=True),
            _f("link_rate", "vec3", "rad/s", "w = S(n)(V - v)/|P - p|, the link's angular velocity", derived=True),
        )),
        Channel(REFERENCE, "aeromanip.Reference", "References with their time derivatives 0..3", (
            _T,
            _f("quad_pos", "vec3", "m", "P*, reference quadrotor position"),
            _f("quad_vel", "vec3", "m/s", "P*'"),
            _f("quad_acc", "vec3", "m/s^2", "P*''"),
            _f("quad_jerk", "vec3", "m/s^3", "P*'''"),
            _f("link_dir", "vec3", "", "n_d, reference link direction (unit)"),
            _f("link_dir_d", "vec3", "1/s", "n_d'"),
            _f("link_dir_dd", "vec3", "1/s^2", "n_d''"),
            _f("link_dir_ddd", "vec3", "1/s^3", "n_d'''"),
            _f("heading", "number", "rad", "psi*, reference heading (yaw of body x about +z from +x)"),
        )),
        Channel(COMMAND, "aeromanip.Command", "The commands the controller issued", _COMMAND_FIELDS),
        Channel(COMMAND_APPLIED, "aeromanip.Command", "The commands as the vehicle applied them", _COMMAND_FIELDS),
        Channel(INTERNALS, "aeromanip.ControllerInternals", "What the control law computed on the way", (
            _T,
            _f("cm_pos_err", "vec3", "m", "e, centre-of-mass position error"),
            _f("cm_vel_err", "vec3", "m/s", "ve, centre-of-mass velocity error"),
            _f("acc_cmd", "vec3", "m/s^2", "T*, commanded acceleration"),
            _f("thrust_dir_cmd", "vec3", "", "n* = T*/|T*|, commanded thrust direction", derived=True),
            _f("thrust_dir_err", "number", "", "1 - r.n*"),
            _f("link_err", "number", "", "1 - n.n_d"),
            _f("link_rate_err", "vec3", "rad/s", "w_err, link rate error"),
            _f("lyap_cm", "number", "", "V_x1, centre-of-mass Lyapunov value"),
            _f("lyap_rate_cm", "number", "1/s", "W_x1, its decrease-rate bound"),
            _f("lyap_link", "number", "", "V_x2, link Lyapunov value"),
            _f("lyap_rate_link", "number", "1/s", "W_x2, its decrease-rate bound"),
            _f("est_input", "number", "N/s", "y, the estimator input before projection (its thrust-axis component "
               "r . y with force3)"),
            _f("thrust_acc", "number", "m/s^2", "u = r.T*, nominal thrust per total mass"),
            _f("dist_est", "number", "N", "b_hat, thrust disturbance estimate (r . d_hat with force3)"),
            _f("dist_est_rate", "number", "N/s", "b_hat', its rate (r . d_hat' with force3)"),
            _f("dist_est_vec", "vec3", "N", "the estimate as a force on the quadrotor, world: b_hat r, or d_hat"),
            _f("dist_est_rate_vec", "vec3", "N/s", "its rate: b_hat' r, or d_hat'"),
            _f("load_mass_ctrl", "number", "kg", "the load mass the controller uses"),
            _f("pos_err", "number", "m", "|P - P*|, quadrotor position error"),
        )),
        Channel(EVENTS, "aeromanip.MissionEvent", "Mission events (phases, gate, grasp, release, mass switch)", (
            _T,
            _f("kind", "string", "", "phase, gate_pause, gate_resume, grasp_attempt, grasp_result, release, "
               "mass_switch, abort, failsafe, ..."),
            _f("phase", "string_or_null", "", "the mission phase (the phase entered, for kind = phase)"),
            _f("task", "integer_or_null", "", "index of the pick-and-place task"),
            _f("data", "object", "", "event-specific fields (JSON text on the wire)"),
        )),
        Channel(SUMMARY, "aeromanip.MissionSummary", "The run's summary, written once at the end (its JSON text "
                "on the wire)"),
        Channel(TRUTH, "aeromanip.VehicleTruth", "The true state of a simulated vehicle whose state estimate "
                "comes from elsewhere (an autopilot flying the simulator: /vehicle/state is its estimate)", (
            _T,
            *_RIGID_BODY_FIELDS,
            _f("body_rate", "vec3", "rad/s", "the quadrotor's angular velocity, body frame FLU"),
            _f("specific_force", "vec3", "m/s^2", "what an accelerometer at the quadrotor measures, body frame FLU"),
            _f("thrust", "number", "N", "the rotors' total thrust"),
            _f("load_mass", "number", "kg", "the true mass at the link tip (gripper and the object it holds)"),
            _f("resting", "number", "", "1 while the vehicle rests on a surface, else 0"),
        )),
    )
}

REPLAY_TOPICS: tuple[str, ...] = tuple(CHANNELS)
"""The replay-critical channels, in the order they are registered."""

OPTIONAL_TOPICS: tuple[str, ...] = (TRUTH,)
"""Channels only some runs have: the true state of a simulated vehicle when the state on
``/vehicle/state`` is someone else's estimate (the autopilot-in-the-loop bridge's log)."""

REQUIRED_TOPICS: tuple[str, ...] = (STATE, REFERENCE, COMMAND, INTERNALS, EVENTS)
"""Channels every log of aeromanip 0.1.0 has (it registered every channel when opened). A log of
this version names a channel once a message is logged on it, and says what it is with its
:data:`FORMAT_RECORD` metadata record instead."""

FORMAT_RECORD = "aeromanip_log"
"""The metadata record every log of this version starts with: ``{"format": FORMAT_VERSION,
"encoding": MESSAGE_ENCODING}`` (logs of aeromanip 0.1.0, JSON throughout, have none)."""
FORMAT_VERSION = "2"


def channel(topic: str) -> Channel:
    """The channel of ``topic``; ValueError naming the known topics for an unknown one."""
    try:
        return CHANNELS[topic]
    except KeyError:
        raise ValueError(f"unknown topic {topic!r} (known: {', '.join(CHANNELS)})") from None
