"""Writes a run to MCAP through :class:`logs.writer.LogWriter`: every controller evaluation the
loop applies (state, reference, command, applied command, internals) and every mission event.

The log's records are built here from the controller's data classes as tuples of their values in
the order of the channel table's fields (the vectors the controller's own tuples: the writer reads
any sequence; no dict per record: this is the loop's hot path); ``logs/`` knows nothing of them
beyond the fields of ``logs/channels.py`` (the tests read every field back by name).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import asdict, is_dataclass
from importlib import metadata as importlib_metadata
from pathlib import Path
from typing import Any

from aeromanip.controller.decoupled import ControlOutput, dist_est_along_thrust, dist_est_force
from aeromanip.controller.types import Command, DistEst, RefSample, VehicleState
from aeromanip.logs import channels as ch
from aeromanip.logs.live import LiveView, LogTee, open_live_view
from aeromanip.logs.scene import Geofence, SceneMarker
from aeromanip.logs.writer import LogAttachment, LogWriter, run_metadata
from aeromanip.mission.events import MissionEvent
from aeromanip.mission.mission_model import Mission
from aeromanip.vehicles.bridge.physics import Truth


def software_version() -> str:
    try:
        return importlib_metadata.version("aeromanip")
    except importlib_metadata.PackageNotFoundError:
        return "unknown"


def state_values(t: float, s: VehicleState) -> tuple[Any, ...]:
    """The ``/vehicle/state`` record's values, in the channel's field order (its derived fields, r,
    n and w, the reader computes)."""
    a = s.attitude
    return (t, s.quad_pos, s.quad_vel, s.load_pos, s.load_vel, (*a[0], *a[1], *a[2]))


def truth_values(t: float, truth: Truth) -> tuple[Any, ...]:
    """The ``/vehicle/truth`` record's values of a simulated vehicle flown by an autopilot, at ``t``."""
    s = truth.state
    a = s.attitude
    return (t, s.quad_pos, s.quad_vel, s.load_pos, s.load_vel, (*a[0], *a[1], *a[2]), truth.body_rate,
            truth.specific_force, sum(truth.rotor_thrusts), truth.load_mass, 1.0 if truth.resting else 0.0)


def reference_values(t: float, r: RefSample) -> tuple[Any, ...]:
    """The ``/reference`` record's values: P* and n_d with their derivatives 0..3, the heading."""
    return (t, *r.quad_pos, *r.link_dir, r.heading)


def command_values(t: float, tick: str, c: Command) -> tuple[Any, ...]:
    """The ``/command`` (or ``/command/applied``) record's values."""
    return (t, tick, c.thrust, c.quad_rate, c.link_torque)


def internals_values(t: float, state: VehicleState, out: ControlOutput, dist_est: DistEst, load_mass: float,
                     pos_err: float) -> tuple[Any, ...]:
    """The ``/controller/internals`` record's values; the disturbance estimate both as its
    thrust-axis component (``dist_est``: b_hat, or r . d_hat) and as a force (``dist_est_vec``);
    n* (derived) the reader computes."""
    i = out.internals
    r = state.thrust_dir
    rate = out.dist_est_rate
    return (t, i.cm_pos_err, i.cm_vel_err, i.acc_cmd, i.thrust_dir_err, i.link_err, i.link_rate_err, i.lyap_cm,
            i.lyap_rate_cm, i.lyap_link, i.lyap_rate_link, dist_est_along_thrust(i.est_input, r), i.thrust_acc,
            dist_est_along_thrust(dist_est, r), dist_est_along_thrust(rate, r), dist_est_force(dist_est, r),
            dist_est_force(rate, r), load_mass, pos_err)


def _plain(value: Any) -> Any:
    """Dataclasses (frozen parameter trees) as JSON-ready dicts."""
    if is_dataclass(value) and not isinstance(value, type):
        return _plain(asdict(value))
    if isinstance(value, dict):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if isinstance(value, complex):  # a response model's poles and residues
        return [value.real, value.imag]
    return value


def mission_geofence(mission: Mission) -> Geofence:
    """The mission's geofence, for the 3-D scene."""
    fence = mission.world.geofence
    return Geofence(fence.min, fence.max)


def open_mission_live_view(address: str, mission: Mission, on_error: Callable[[str], None]) -> LiveView:
    """The live view of a mission's run on ``[HOST:]PORT`` (LiveViewError, one line, when the
    address is malformed or taken); its own failures go to ``on_error`` and never stop the run."""
    return open_live_view(address, markers=mission_markers(mission), geofence=mission_geofence(mission),
                          on_error=on_error)


def mission_markers(mission: Mission) -> list[SceneMarker]:
    """The pick and drop markers of the mission's world, for the log's 3-D scene."""
    markers = [SceneMarker(o.name, o.position, "pick") for o in mission.world.objects]
    return markers + [SceneMarker(t.name, t.position, "drop") for t in mission.world.targets]


RecordSink = LogWriter | LogTee | LiveView
"""Where a run's records go: the MCAP log, the live view, or both (the logs package's writers)."""


class RunLog:
    """A :class:`aeromanip.mission.loop.TickRecorder` and event sink writing one run's records to
    its MCAP log and/or the live view (:meth:`with_live_view`)."""

    def __init__(self, writer: RecordSink) -> None:
        self.writer = writer
        self._closed = False

    def with_live_view(self, live: LiveView) -> RunLog:
        """The same log, its records also served live (the log first: its errors stay the run's)."""
        assert isinstance(self.writer, LogWriter), "one live view per run"
        return RunLog(LogTee(self.writer, live))

    @classmethod
    def live_only(cls, live: LiveView) -> RunLog:
        """A run that serves its records live and writes no log (``--no-log --live``)."""
        return cls(live)

    @classmethod
    def open(
        cls, path: str | Path, *, backend: str, seed: int | None, name: str, parameters: Any,
        source_file: str | Path | None = None, markers: Sequence[SceneMarker] = (),
        backend_settings: dict[str, Any] | None = None, geofence: Geofence | None = None,
    ) -> RunLog:
        attachments = [LogAttachment.from_file(source_file)] if source_file is not None else []
        plain = _plain(parameters)
        if isinstance(plain, dict):
            # where the file was read from is not a parameter: the file itself is attached, and a
            # path would make two identical runs from different checkouts log differently
            plain.pop("source", None)
        meta = run_metadata(version=software_version(), backend=backend, seed=seed, mission=name,
                            parameters=plain, backend_settings=backend_settings)
        return cls(LogWriter(path, metadata=meta, attachments=attachments, markers=markers, geofence=geofence))

    @classmethod
    def for_mission(cls, path: str | Path, mission: Mission, source_file: str | Path, *, backend: str,
                    seed: int | None, backend_settings: dict[str, Any] | None = None) -> RunLog:
        """The log of a mission's run: its parameters, the mission file attached, its markers and
        geofence."""
        return cls.open(path, backend=backend, seed=seed, name=mission.name, parameters=mission,
                        source_file=source_file, markers=mission_markers(mission), backend_settings=backend_settings,
                        geofence=mission_geofence(mission))

    def on_tick(
        self, t: float, tick: str, state: VehicleState, ref: RefSample, out: ControlOutput,
        dist_est: DistEst, controller_load_mass: float, applied: Command | None = None,
    ) -> None:
        q, p = state.quad_pos, ref.quad_pos[0]
        err = ((q[0] - p[0]) ** 2 + (q[1] - p[1]) ** 2 + (q[2] - p[2]) ** 2) ** 0.5
        internals = (ch.INTERNALS, internals_values(t, state, out, dist_est, controller_load_mass, err))
        state_ = (ch.STATE, state_values(t, state))
        reference = (ch.REFERENCE, reference_values(t, ref))
        command = (ch.COMMAND, command_values(t, tick, out.command))
        if applied is None:
            self.writer.write_tick(t, (state_, reference, command, internals))
        else:
            applied_ = (ch.COMMAND_APPLIED, command_values(t, tick, applied))
            self.writer.write_tick(t, (state_, reference, command, applied_, internals))

    def on_truth(self, t: float, truth: Truth, estimate: VehicleState | None = None) -> None:
        """The true state on ``/vehicle/truth`` and, when given, the estimate of the same instant on
        ``/vehicle/state`` (an autopilot flying the simulator: the bridge's log), at ``t``."""
        truth_ = (ch.TRUTH, truth_values(t, truth))
        if estimate is None:
            self.writer.write_tick(t, (truth_,))
        else:
            self.writer.write_tick(t, ((ch.STATE, state_values(t, estimate)), truth_))

    def on_event(self, event: MissionEvent) -> None:
        """An :data:`aeromanip.mission.events.EventSink`: the event on ``/mission/events``."""
        self.writer.event(event.t, event.record())

    def close(self, summary: dict[str, Any] | None) -> None:
        if not self._closed:
            self._closed = True
            self.writer.close(summary)
