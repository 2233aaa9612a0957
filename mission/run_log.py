"""Writes a run to MCAP through :class:`logs.writer.LogWriter`: every controller evaluation the
loop applies (state, reference, command, applied command, internals) and every mission event.

The log's records are plain dicts built here from the controller's data classes (their vectors
the controller's own tuples: the writer reads any sequence); ``logs/`` knows nothing of them
beyond the field names of ``logs/channels.py``.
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


def state_record(t: float, s: VehicleState) -> dict[str, Any]:
    """The ``/vehicle/state`` record (its derived fields, r, n and w, the reader computes)."""
    a = s.attitude
    return {
        "t": t, "quad_pos": s.quad_pos, "quad_vel": s.quad_vel, "load_pos": s.load_pos,
        "load_vel": s.load_vel, "attitude": (*a[0], *a[1], *a[2]),
    }


def truth_record(t: float, truth: Truth) -> dict[str, Any]:
    """The ``/vehicle/truth`` record of a simulated vehicle flown by an autopilot, at ``t``."""
    s = truth.state
    a = s.attitude
    return {
        "t": t, "quad_pos": s.quad_pos, "quad_vel": s.quad_vel, "load_pos": s.load_pos, "load_vel": s.load_vel,
        "attitude": (*a[0], *a[1], *a[2]), "body_rate": truth.body_rate, "specific_force": truth.specific_force,
        "thrust": sum(truth.rotor_thrusts), "load_mass": truth.load_mass, "resting": 1.0 if truth.resting else 0.0,
    }


def reference_record(t: float, r: RefSample) -> dict[str, Any]:
    q, n = r.quad_pos, r.link_dir
    return {
        "t": t, "quad_pos": q[0], "quad_vel": q[1], "quad_acc": q[2], "quad_jerk": q[3],
        "link_dir": n[0], "link_dir_d": n[1], "link_dir_dd": n[2], "link_dir_ddd": n[3],
        "heading": r.heading,
    }


def command_record(t: float, tick: str, c: Command) -> dict[str, Any]:
    return {"t": t, "tick": tick, "thrust": c.thrust, "quad_rate": c.quad_rate, "link_torque": c.link_torque}


def internals_record(t: float, state: VehicleState, out: ControlOutput, dist_est: DistEst, load_mass: float,
                     pos_err: float) -> dict[str, Any]:
    """The ``/controller/internals`` record; the disturbance estimate both as its thrust-axis
    component (``dist_est``: b_hat, or r . d_hat) and as a force (``dist_est_vec``); n* (derived)
    the reader computes."""
    i = out.internals
    r = state.thrust_dir
    rate = out.dist_est_rate
    y = i.est_input
    return {
        "t": t, "cm_pos_err": i.cm_pos_err, "cm_vel_err": i.cm_vel_err, "acc_cmd": i.acc_cmd,
        "thrust_dir_err": i.thrust_dir_err, "link_err": i.link_err,
        "link_rate_err": i.link_rate_err, "lyap_cm": i.lyap_cm, "lyap_rate_cm": i.lyap_rate_cm,
        "lyap_link": i.lyap_link, "lyap_rate_link": i.lyap_rate_link, "est_input": dist_est_along_thrust(y, r),
        "thrust_acc": i.thrust_acc, "dist_est": dist_est_along_thrust(dist_est, r),
        "dist_est_rate": dist_est_along_thrust(rate, r), "dist_est_vec": dist_est_force(dist_est, r),
        "dist_est_rate_vec": dist_est_force(rate, r), "load_mass_ctrl": load_mass, "pos_err": pos_err,
    }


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
        w = self.writer
        w.write(ch.STATE, t, state_record(t, state))
        w.write(ch.REFERENCE, t, reference_record(t, ref))
        w.write(ch.COMMAND, t, command_record(t, tick, out.command))
        if applied is not None:
            w.write(ch.COMMAND_APPLIED, t, command_record(t, tick, applied))
        q, p = state.quad_pos, ref.quad_pos[0]
        err = ((q[0] - p[0]) ** 2 + (q[1] - p[1]) ** 2 + (q[2] - p[2]) ** 2) ** 0.5
        w.write(ch.INTERNALS, t, internals_record(t, state, out, dist_est, controller_load_mass, err))

    def on_truth(self, t: float, truth: Truth, estimate: VehicleState | None = None) -> None:
        """The true state on ``/vehicle/truth`` and, when given, the estimate of the same instant on
        ``/vehicle/state`` (an autopilot flying the simulator: the bridge's log), at ``t``."""
        if estimate is not None:
            self.writer.write(ch.STATE, t, state_record(t, estimate))
        self.writer.write(ch.TRUTH, t, truth_record(t, truth))

    def on_event(self, event: MissionEvent) -> None:
        """An :data:`aeromanip.mission.events.EventSink`: the event on ``/mission/events``."""
        self.writer.event(event.t, event.record())

    def close(self, summary: dict[str, Any] | None) -> None:
        if not self._closed:
            self._closed = True
            self.writer.close(summary)
