"""Mission events: what happened during a run, typed.

The executor, the loop and the MAVLink flight emit :class:`MissionEvent` values through an
:data:`EventSink`; the terminal printer, the MCAP log and the tests consume them. In the log an
event is the record ``{"kind", "phase", "task", "data"}`` on ``/mission/events``
(:meth:`MissionEvent.record`); :meth:`MissionEvent.from_record` reads it back. The payload of each
kind is a frozen dataclass whose fields are the record's ``data`` keys, in order.
"""

from __future__ import annotations

import enum
from collections.abc import Callable, Mapping
from dataclasses import dataclass, fields
from typing import Any, ClassVar

from aeromanip.controller.vec3 import Vec3


class EventKind(enum.Enum):
    """The kinds of mission event (the ``kind`` field of ``/mission/events``)."""

    PHASE = "phase"
    GATE_PAUSE = "gate_pause"
    GATE_RESUME = "gate_resume"
    GRASP_ATTEMPT = "grasp_attempt"
    GRASP_RESULT = "grasp_result"
    GRASP_CHECK = "grasp_check"
    RELEASE = "release"
    MASS_SWITCH = "mass_switch"
    ABORT = "abort"
    LANDED = "landed"
    LIFTOFF = "liftoff"
    FAILSAFE = "failsafe"
    NOTICE = "notice"


class Payload:
    """Base of the event payloads: a frozen dataclass per kind; ``None`` fields declared
    ``optional`` are left out of the record (a scenario's mass switch has no cause)."""

    kind: ClassVar[EventKind]
    optional: ClassVar[tuple[str, ...]] = ()

    def data(self) -> dict[str, Any]:
        """The payload as the record's ``data`` (JSON-ready: vectors as lists)."""
        out: dict[str, Any] = {}
        for f in fields(self):  # type: ignore[arg-type]
            value = getattr(self, f.name)
            if value is None and f.name in self.optional:
                continue
            out[f.name] = list(value) if isinstance(value, tuple) else value
        return out


@dataclass(frozen=True)
class PhaseStarted(Payload):
    """A phase began: its nominal duration [s], whether the tolerance gate applies, and the
    quadrotor position [m] it ends at."""

    kind: ClassVar[EventKind] = EventKind.PHASE
    duration_s: float
    gated: bool
    end_pos: Vec3


@dataclass(frozen=True)
class GatePaused(Payload):
    """A gated phase paused: the position error [m] left the gate's ``tolerance`` [m] (in the release hold:
    the link tip's distance from where the reference puts it, against the target's placement tolerance)."""

    kind: ClassVar[EventKind] = EventKind.GATE_PAUSE
    error: float
    tolerance: float


@dataclass(frozen=True)
class GateResumed(Payload):
    """A paused phase resumed: pause ``start`` and ``end`` [s], the ``peak_error`` [m] meanwhile."""

    kind: ClassVar[EventKind] = EventKind.GATE_RESUME
    start: float
    end: float
    peak_error: float


@dataclass(frozen=True)
class GraspAttempted(Payload):
    """The gripper is told to close on ``object`` (``attempt`` counts from 1)."""

    kind: ClassVar[EventKind] = EventKind.GRASP_ATTEMPT
    object: str
    attempt: int


@dataclass(frozen=True)
class GraspFinished(Payload):
    """The grasp of ``object`` ended: ``success`` as the vehicle reports it."""

    kind: ClassVar[EventKind] = EventKind.GRASP_RESULT
    object: str
    success: bool
    attempt: int


@dataclass(frozen=True)
class GraspChecked(Payload):
    """The lift check's verdict on a grasp the gripper could not confirm: ``held``, with the
    disturbance estimate's vertical component before and after the lift [N], the ``bound`` its
    change had to stay within (half the object's weight), the estimate's ``noise`` before the
    grasp (its standard deviation [N]) and whether the bound stood out of that noise
    (``confirmable``: when not, the grasp counts as missed: use ``grasp_confirmation: ack``)."""

    kind: ClassVar[EventKind] = EventKind.GRASP_CHECK
    optional: ClassVar[tuple[str, ...]] = ("noise", "confirmable")
    object: str
    held: bool
    dist_est: float
    dist_est_before: float
    bound: float
    noise: float | None = None
    confirmable: bool | None = None


@dataclass(frozen=True)
class Released(Payload):
    """``object`` released over ``target``: ``success`` as the vehicle reports it, the horizontal
    placement error [m] of the link tip ``tip_pos`` [m]."""

    kind: ClassVar[EventKind] = EventKind.RELEASE
    object: str
    target: str
    success: bool
    placement_error_m: float
    tip_pos: Vec3


@dataclass(frozen=True)
class MassSwitched(Payload):
    """The controller's load mass went from ``old`` to ``new`` [kg]: in a mission with its
    ``cause`` (grasp, release, grasp_check) and the new centre-of-mass offset [m]; in a scenario
    with the ``controller`` load mass [kg] (which may differ from the plant's ``new``). A mission's
    switch back to the gripper's mass also gives the disturbance estimate's vertical component
    [N] before and after it was handed back its value without the object
    (``vertical_dist_est``) and the object's mass that the estimate's change implies
    (``object_mass_est_kg``)."""

    kind: ClassVar[EventKind] = EventKind.MASS_SWITCH
    optional: ClassVar[tuple[str, ...]] = ("cause", "cm_offset_m", "controller", "vertical_dist_est",
                                           "object_mass_est_kg")
    old: float
    new: float
    cause: str | None = None
    cm_offset_m: float | None = None
    controller: float | None = None
    vertical_dist_est: tuple[float, float] | None = None
    object_mass_est_kg: float | None = None

    def data(self) -> dict[str, Any]:
        # the record's key order: cause, old, new, cm_offset_m (mission); old, new, controller (scenario)
        out: dict[str, Any] = {} if self.cause is None else {"cause": self.cause}
        out["old"], out["new"] = self.old, self.new
        if self.cm_offset_m is not None:
            out["cm_offset_m"] = self.cm_offset_m
        if self.controller is not None:
            out["controller"] = self.controller
        if self.vertical_dist_est is not None:
            out["vertical_dist_est"] = list(self.vertical_dist_est)
        if self.object_mass_est_kg is not None:
            out["object_mass_est_kg"] = self.object_mass_est_kg
        return out


@dataclass(frozen=True)
class Aborted(Payload):
    """A safety abort (or a grasp given up) with its one-line ``reason``."""

    kind: ClassVar[EventKind] = EventKind.ABORT
    reason: str


@dataclass(frozen=True)
class Landed(Payload):
    """The vehicle is down."""

    kind: ClassVar[EventKind] = EventKind.LANDED


@dataclass(frozen=True)
class LiftedOff(Payload):
    """The vehicle's ground phase ended (lift-off detected) after ``ground_s`` [s] on the ground,
    at ``position`` [m] moving at ``velocity`` [m/s], where the take-off starts."""

    kind: ClassVar[EventKind] = EventKind.LIFTOFF
    ground_s: float
    position: Vec3
    velocity: Vec3


@dataclass(frozen=True)
class FailsafeFired(Payload):
    """A failsafe of the MAVLink flight fired: its ``cause``, ``reason``, the ``action`` taken and
    its ``result`` (one line each), and measured figures (``details``: (name, value) pairs, e.g. the
    state's age)."""

    kind: ClassVar[EventKind] = EventKind.FAILSAFE
    cause: str
    reason: str
    action: str
    result: str
    details: tuple[tuple[str, Any], ...] = ()

    def data(self) -> dict[str, Any]:
        return {"cause": self.cause, "reason": self.reason, "action": self.action, "result": self.result,
                **dict(self.details)}


@dataclass(frozen=True)
class Notice(Payload):
    """A line of a MAVLink flight's progress outside the state machine: the connection, the
    parameters set, the pre-flight findings, arming, the loop's figures. ``level`` is ``info``,
    ``warning`` or ``error`` (an error is what the flight did after an interrupt or in the air)."""

    kind: ClassVar[EventKind] = EventKind.NOTICE
    level: str
    message: str


PAYLOADS: dict[EventKind, type[Payload]] = {
    p.kind: p
    for p in (PhaseStarted, GatePaused, GateResumed, GraspAttempted, GraspFinished, GraspChecked, Released,
              MassSwitched, Aborted, Landed, LiftedOff, FailsafeFired, Notice)
}


@dataclass(frozen=True)
class MissionEvent:
    """One event: run time ``t`` [s], the ``phase`` and 0-based ``task`` it belongs to (None when
    it belongs to none), and its typed ``payload`` (whose class gives the kind)."""

    t: float
    phase: str | None
    task: int | None
    payload: Payload

    @property
    def kind(self) -> EventKind:
        return self.payload.kind

    def record(self) -> dict[str, Any]:
        """The ``/mission/events`` record (without ``t``, which the log adds)."""
        return {"kind": self.kind.value, "phase": self.phase, "task": self.task, "data": self.payload.data()}

    @classmethod
    def from_record(cls, t: float, record: Mapping[str, Any]) -> MissionEvent:
        """The event of a logged record; ValueError naming what is wrong with it."""
        try:
            kind = EventKind(record.get("kind"))
        except ValueError:
            raise ValueError(f"unknown event kind {record.get('kind')!r}") from None
        data = record.get("data") or {}
        if not isinstance(data, Mapping):
            raise ValueError(f"{kind.value} event: data must be an object, got {data!r}")
        payload_cls = PAYLOADS[kind]
        if payload_cls is FailsafeFired:
            known = ("cause", "reason", "action", "result")
            values: dict[str, Any] = {k: data.get(k, "") for k in known}
            values["details"] = tuple((k, v) for k, v in data.items() if k not in known)
        else:
            names = [f.name for f in fields(payload_cls)]  # type: ignore[arg-type]
            missing = [n for n in names if n not in data and n not in payload_cls.optional]
            if missing:
                raise ValueError(f"{kind.value} event: missing {', '.join(missing)}")
            values = {n: _tuple(data[n]) for n in names if n in data}
        phase, task = record.get("phase"), record.get("task")
        return cls(float(t), None if phase is None else str(phase), None if task is None else int(task),
                   payload_cls(**values))


def _tuple(value: Any) -> Any:
    return tuple(value) if isinstance(value, list) else value


EventSink = Callable[[MissionEvent], None]
"""Receives every mission event as it happens."""


def no_events(_event: MissionEvent) -> None:
    """An event sink that drops everything."""
