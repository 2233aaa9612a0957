"""A simulated mission's MCAP log (issue 4, "What must hold"): `replay export` gives back what the
run computed, `replay info` reproduces the run's own summary, two runs with the same seed write
the same messages, a real `aeromanip run` killed with SIGKILL leaves a log that `replay recover`
restores up to the last second, and the Foxglove channels carry Foxglove's schema names."""

from __future__ import annotations

import csv
import json
import math
import signal
import subprocess
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pytest
from aeromanip.controller.decoupled import ControlOutput, dist_est_along_thrust, dist_est_force
from aeromanip.controller.types import Command, RefSample, VehicleState
from aeromanip.logs import channels as ch
from aeromanip.logs.errors import LogError
from aeromanip.logs.reader import LogReader
from aeromanip.logs.writer import LogWriter
from aeromanip.mission.app.cli import main as aeromanip_main
from aeromanip.mission.events import MissionEvent
from aeromanip.mission.mission_file import example_path, load_example
from aeromanip.mission.mission_model import Mission
from aeromanip.mission.run_log import RunLog
from aeromanip.mission.runner import MissionResult, run_mission
from aeromanip.vehicles.bridge.physics import Truth
from flights import Tick, TickLog
from foxglove_schemas_protobuf.FrameTransforms_pb2 import FrameTransforms
from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate
from installed import AEROMANIP, cli_env
from mcap.reader import make_reader

pytestmark = pytest.mark.slow

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = "pick-and-place"
REPLAY_CHANNELS = (ch.STATE, ch.REFERENCE, ch.COMMAND, ch.COMMAND_APPLIED, ch.INTERNALS, ch.EVENTS)
FLUSH_INTERVAL = 1.0  # the writer's longest wall time between flushes [s]
KILL_AFTER = 3.5  # wall seconds of realtime flight before the SIGKILL


def cli_command(*args: str) -> list[str]:
    return [*AEROMANIP, *args]


@dataclass
class Tee:
    """Writes the run to its log and keeps, in memory, what the run computed."""

    log: RunLog
    kept: TickLog = field(default_factory=lambda: TickLog(all_ticks=True))
    events: list[dict[str, Any]] = field(default_factory=list)

    @property
    def ticks(self) -> list[Tick]:
        return self.kept.ticks

    def on_tick(self, t: float, tick: str, state: VehicleState, ref: RefSample, out: ControlOutput,
                dist_est: float, controller_load_mass: float, applied: Command | None = None) -> None:
        self.kept.on_tick(t, tick, state, ref, out, dist_est, controller_load_mass, applied)
        self.log.on_tick(t, tick, state, ref, out, dist_est, controller_load_mass, applied)

    def on_event(self, event: MissionEvent) -> None:
        self.events.append({"t": event.t, **event.record()})
        self.log.on_event(event)


Raw = dict[str, list[tuple[int, bytes]]]
"""Messages per topic: (log time [ns], data) in log-time order."""


def read_raw(path: Path) -> Raw:
    """Every message of the file in one pass, with the `mcap` package alone."""
    out: Raw = {}
    with open(path, "rb") as f:
        for _, channel, message in make_reader(f).iter_messages(log_time_order=True):
            out.setdefault(channel.topic, []).append((message.log_time, bytes(message.data)))
    return out


class KilledRun(threading.Thread):
    """`aeromanip run --speed realtime --log BROKEN` killed with SIGKILL ``after`` wall seconds
    after it printed its first phase (the mission clock starts then)."""

    def __init__(self, broken: Path, after: float) -> None:
        super().__init__(daemon=True)
        self.broken, self.after = broken, after
        self.killed_at: float | None = None  # wall seconds from the first phase to the kill
        self.returncode: int | None = None
        self.stderr = ""
        self.proc = subprocess.Popen(
            cli_command("run", "--example", EXAMPLE, "--speed", "realtime", "--log", str(broken)),
            cwd=broken.parent, env=cli_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)

    def run(self) -> None:
        proc = self.proc
        try:
            assert proc.stdout is not None
            started = None
            for line in proc.stdout:
                if "takeoff" in line:
                    started = time.monotonic()
                    break
            if started is None or proc.poll() is not None:
                return
            time.sleep(self.after)
            if proc.poll() is not None:
                return
            proc.send_signal(signal.SIGKILL)
            self.killed_at = time.monotonic() - started  # >= the sim time at the kill (realtime pacing)
        finally:
            if proc.poll() is None and self.killed_at is None:
                proc.kill()
            proc.wait()
            self.returncode = proc.returncode
            if proc.stderr is not None:
                self.stderr = proc.stderr.read()
            for pipe in (proc.stdout, proc.stderr):
                if pipe is not None:
                    pipe.close()


@dataclass
class Logged:
    mission: Mission
    path: Path
    result: MissionResult
    tee: Tee
    cli_path: Path
    cli_summary: dict[str, Any]
    raw: Raw
    cli_raw: Raw
    killed: KilledRun


@pytest.fixture(scope="module")
def logged(tmp_path_factory: pytest.TempPathFactory) -> Logged:
    """The example flown twice with the same seed, side by side: by `aeromanip run --log` in a
    subprocess, and in this process with the log written through :class:`Tee`."""
    work = tmp_path_factory.mktemp("log")
    killed = KilledRun(work / "killed.mcap", KILL_AFTER)  # mostly asleep: it runs alongside
    killed.start()
    cli_path, cli_json = work / "cli.mcap", work / "cli.json"
    proc = subprocess.Popen(cli_command("run", "--example", EXAMPLE, "--log", str(cli_path), "--json", str(cli_json)),
                            cwd=work, env=cli_env(), stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:
        m = load_example(EXAMPLE)
        path = work / "run.mcap"
        log = RunLog.for_mission(path, m, example_path(EXAMPLE), backend="sim", seed=m.simulator.seed,
                                 backend_settings={"speed": "max"})
        tee = Tee(log)
        result: MissionResult | None = None
        try:
            result = run_mission(m, seed=m.simulator.seed, recorder=tee, events=tee.on_event)
        finally:
            log.close(result.summary if result is not None else None)
        _, stderr = proc.communicate(timeout=600)
        killed.join(timeout=600)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        if killed.proc.poll() is None:
            killed.proc.kill()
    assert proc.returncode == 0, stderr
    assert result is not None
    return Logged(m, path, result, tee, cli_path, json.loads(cli_json.read_text(encoding="utf-8")),
                  read_raw(path), read_raw(cli_path), killed)


def read_csv(path: Path) -> list[dict[str, str]]:
    with open(path, newline="", encoding="utf-8") as f:
        return list(csv.DictReader(f))


def num(cell: str) -> float | None:
    return None if cell == "" else float(cell)


def cells(row: dict[str, str], name: str, n: int = 3) -> list[float | None]:
    return [num(row[f"{name}_{a}"]) for a in "xyz"[:n]]


def as_json(value: Any) -> Any:
    return json.loads(json.dumps(value))


# -- round trip --------------------------------------------------------------------------------


def test_replay_export_gives_back_what_the_run_computed(logged: Logged, tmp_path: Path) -> None:
    out = tmp_path / "csv"
    assert aeromanip_main(["replay", "export", str(logged.path), "--format", "csv", "--out", str(out)]) == 0
    ticks = logged.tee.ticks
    assert ticks and all(k.tick == "control" for k in ticks)  # locked joint: no torque sub-ticks

    states = read_csv(out / "vehicle_state.csv")
    assert len(states) == len(ticks)
    for row, k in zip(states, ticks, strict=True):
        s = k.state
        assert num(row["t"]) == k.t
        assert cells(row, "quad_pos") == list(s.quad_pos) and cells(row, "quad_vel") == list(s.quad_vel)
        assert cells(row, "load_pos") == list(s.load_pos) and cells(row, "load_vel") == list(s.load_vel)
        assert [num(row[f"attitude_{i}{j}"]) for i in range(3) for j in range(3)] == [x for r in s.attitude for x in r]
        assert cells(row, "thrust_dir") == list(s.thrust_dir) and cells(row, "link_dir") == list(s.link_dir)
        assert cells(row, "link_rate") == list(s.link_rate)

    refs = read_csv(out / "reference.csv")
    assert len(refs) == len(ticks)
    for row, k in zip(refs, ticks, strict=True):
        q, n = k.ref.quad_pos, k.ref.link_dir
        assert num(row["t"]) == k.t and num(row["heading"]) == k.ref.heading
        for name, v in zip(("quad_pos", "quad_vel", "quad_acc", "quad_jerk"), q, strict=True):
            assert cells(row, name) == list(v), name
        for name, v in zip(("link_dir", "link_dir_d", "link_dir_dd", "link_dir_ddd"), n, strict=True):
            assert cells(row, name) == list(v), name

    for file, attr in (("command.csv", "out"), ("command_applied.csv", "applied")):
        rows = read_csv(out / file)
        assert len(rows) == len(ticks)
        for row, k in zip(rows, ticks, strict=True):
            c = k.out.command if attr == "out" else k.applied
            assert c is not None
            assert num(row["t"]) == k.t and row["tick"] == k.tick
            assert num(row["thrust"]) == c.thrust
            assert cells(row, "quad_rate") == list(c.quad_rate) and cells(row, "link_torque") == list(c.link_torque)

    internals = read_csv(out / "controller_internals.csv")
    assert len(internals) == len(ticks)
    for row, k in zip(internals, ticks, strict=True):
        i = k.out.internals
        assert cells(row, "cm_pos_err") == list(i.cm_pos_err) and cells(row, "acc_cmd") == list(i.acc_cmd)
        assert cells(row, "thrust_dir_cmd") == list(i.thrust_dir_cmd)  # derived by the reader, to the bit
        assert num(row["link_err"]) == i.link_err and num(row["lyap_cm"]) == i.lyap_cm
        assert cells(row, "cm_vel_err") == list(i.cm_vel_err) and cells(row, "link_rate_err") == list(i.link_rate_err)
        assert num(row["thrust_dir_err"]) == i.thrust_dir_err and num(row["thrust_acc"]) == i.thrust_acc
        assert [num(row[n]) for n in ("lyap_rate_cm", "lyap_link", "lyap_rate_link")] == [
            i.lyap_rate_cm, i.lyap_link, i.lyap_rate_link]
        r = k.state.thrust_dir
        assert num(row["est_input"]) == dist_est_along_thrust(i.est_input, r)
        assert num(row["dist_est"]) == dist_est_along_thrust(k.dist_est, r)
        assert num(row["dist_est_rate"]) == dist_est_along_thrust(k.out.dist_est_rate, r)
        assert cells(row, "dist_est_vec") == list(dist_est_force(k.dist_est, r))
        assert cells(row, "dist_est_rate_vec") == list(dist_est_force(k.out.dist_est_rate, r))
        assert num(row["load_mass_ctrl"]) == k.load_mass
        err = num(row["pos_err"])
        assert err is not None and err == pytest.approx(math.dist(k.state.quad_pos, k.ref.quad_pos[0]), rel=1e-12)
    masses = {num(r["load_mass_ctrl"]) for r in internals}
    assert masses == {0.055, 0.355}

    events = read_csv(out / "mission_events.csv")
    assert len(events) == len(logged.tee.events)
    for row, e in zip(events, logged.tee.events, strict=True):
        assert num(row["t"]) == e["t"] and row["kind"] == e["kind"]
        assert row["phase"] == (e["phase"] or "") and row["task"] == ("" if e["task"] is None else str(e["task"]))
        assert json.loads(row["data"]) == as_json(e["data"])

    (summary,) = read_csv(out / "mission_summary.csv")
    s = logged.result.summary
    assert summary["outcome"] == s["outcome"] == "success"
    assert num(summary["sim_time_s"]) == s["sim_time_s"] and num(summary["gate_pauses"]) == s["gate_pauses"]


def test_replay_info_reproduces_the_runs_summary(logged: Logged, capsys: pytest.CaptureFixture[str]) -> None:
    s = as_json(logged.result.summary)
    with LogReader(logged.path) as log:
        assert log.summary == s  # the logged /mission/summary is the returned summary, bit for bit
    assert aeromanip_main(["replay", "info", str(logged.path), "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["summary"] == s
    assert report["outcome"] == "success"
    # ... and what the report rebuilds from the log's events and internals agrees with it
    assert [(p["phase"], p["task"], p["start"]) for p in report["phases"]] == [
        (p["name"], p["task"], p["start_s"]) for p in s["phases"]]
    for p, q in zip(report["phases"], s["phases"], strict=True):
        assert p["peak_pos_err"] == pytest.approx(q["peak_pos_err_m"], abs=1e-3)
        assert p["rms_pos_err"] == pytest.approx(q["rms_pos_err_m"], abs=1e-3)
    assert [(g["start"], g["end"], g["peak_error"]) for g in report["gate_pauses"]] == [
        (g["start_s"], g["end_s"], g["peak_error_m"]) for g in s["gate_pause_events"]]
    assert [r["data"]["placement_error_m"] for r in report["releases"]] == [
        o["placement_error_m"] for o in s["objects"]]
    assert [(m["data"]["old"], m["data"]["new"]) for m in report["mass_switches"]] == [(0.055, 0.355), (0.355, 0.055)]
    n = len(logged.tee.ticks)
    counts = report["message_counts"]
    assert counts[ch.STATE] == counts[ch.REFERENCE] == counts[ch.COMMAND] == counts[ch.INTERNALS] == n
    assert counts[ch.EVENTS] == len(logged.tee.events) and counts[ch.SUMMARY] == 1
    assert report["duration"] == pytest.approx(s["sim_time_s"], abs=logged.mission.control.period + 1e-9)
    # the run's identity, once at the start
    info = report["run_info"]
    assert (info["backend"], info["seed"], info["mission"]) == ("sim", str(logged.mission.simulator.seed), EXAMPLE)
    assert report["attachments"] == [f"{EXAMPLE}.yaml"]
    with LogReader(logged.path) as log:
        (att,) = log.attachments
        assert att.data == example_path(EXAMPLE).read_bytes()
        params = log.parameters
        assert params["name"] == EXAMPLE and params["vehicle"]["joint"] == "locked"
        assert params["simulator"]["seed"] == logged.mission.simulator.seed


def test_cli_log_summary_is_the_cli_json_summary(logged: Logged) -> None:
    with LogReader(logged.cli_path) as log:
        assert log.summary == logged.cli_summary


def test_same_seed_writes_the_same_messages(logged: Logged) -> None:
    """The run in this process and the `aeromanip run` subprocess: byte-identical messages (and log
    times) on every replay channel, and on the Foxglove ones; the summaries differ only in wall time."""
    a, b = logged.raw, logged.cli_raw
    for topic in (*REPLAY_CHANNELS, ch.TF, ch.SCENE):
        assert a.get(topic), topic
        assert len(a[topic]) == len(b.get(topic, ())) and a[topic] == b[topic], topic
    with LogReader(logged.path) as la, LogReader(logged.cli_path) as lb:
        sa, sb = la.summary, lb.summary
        assert sa is not None and sb is not None
        assert isinstance(sa.pop("wall_time_s"), float) and isinstance(sb.pop("wall_time_s"), float)
        assert sa == sb
        assert la.parameters == lb.parameters
        assert la.attachments == lb.attachments
        assert la.run_info == lb.run_info


# -- Foxglove ----------------------------------------------------------------------------------

FOXGLOVE = {ch.TF: FrameTransforms, ch.SCENE: SceneUpdate, ch.SCENE_WORLD: SceneUpdate}


def test_foxglove_channels_carry_foxglove_schemas(logged: Logged) -> None:
    """Checked with the `mcap` package and Foxglove's published protobuf classes alone: /tf and the
    scene have Foxglove's well-known schema names in protobuf, their messages parse with those
    classes, and every replay channel is protobuf with its aeromanip schema."""
    with open(logged.path, "rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None
    channels = {c.topic: c for c in summary.channels.values()}
    schemas = {topic: summary.schemas[c.schema_id] for topic, c in channels.items()}
    for topic, cls in FOXGLOVE.items():
        schema = schemas[topic]
        assert (schema.name, schema.encoding, channels[topic].message_encoding) == (
            cls.DESCRIPTOR.full_name, "protobuf", "protobuf")
        assert all(cls.FromString(data).ByteSize() == len(data) for _, data in logged.raw[topic]), topic
    for topic in (*REPLAY_CHANNELS, ch.SUMMARY):
        schema = schemas[topic]
        assert schema.name == ch.CHANNELS[topic].schema_name and schema.name.startswith("aeromanip.")
        assert (schema.encoding, channels[topic].message_encoding) == ("protobuf", "protobuf")
    tf = [FrameTransforms.FromString(data) for _, data in logged.raw[ch.TF]]
    frames = {(t.parent_frame_id, t.child_frame_id) for m in tf for t in m.transforms}
    assert frames == {("world", "quad"), ("world", "load")}
    # /tf at the scene rate (20 Hz of sim time)
    rate = len(tf) / logged.result.summary["sim_time_s"]
    assert 19.0 < rate < 21.0
    world = [SceneUpdate.FromString(data) for _, data in logged.raw[ch.SCENE_WORLD]]
    ids = {e.id for e in world[-1].entities}
    assert {"quad", "load", "geofence", "objects", "targets", "grasps_releases"} <= ids
    assert len(logged.raw[ch.STATE]) == len(logged.tee.ticks)


# -- nothing lost ------------------------------------------------------------------------------


def test_sigkilled_run_is_recovered_up_to_the_last_second(logged: Logged, tmp_path: Path,
                                                          capsys: pytest.CaptureFixture[str]) -> None:
    """`aeromanip run --speed realtime --log` killed with SIGKILL a few seconds into the flight:
    `replay recover` rewrites the file, which then holds every tick up to at most ~1 s before the
    kill, exactly as an unkilled run with the same seed writes them."""
    killed = logged.killed
    assert killed.killed_at is not None, killed.stderr
    assert killed.returncode == -signal.SIGKILL
    broken, fixed = killed.broken, tmp_path / "fixed.mcap"

    with pytest.raises(LogError, match="truncated"):
        LogReader(broken)
    assert aeromanip_main(["replay", "info", str(broken)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "recover" in err

    assert aeromanip_main(["replay", "recover", str(broken), str(fixed)]) == 0
    capsys.readouterr()
    with LogReader(fixed) as log:
        assert log.summary is None
        assert log.metadata.get("recovery") is not None
        assert [a.name for a in log.attachments] == [f"{EXAMPLE}.yaml"]
        events = log.records(ch.EVENTS)
    got = read_raw(fixed)
    for topic in (ch.STATE, ch.REFERENCE, ch.COMMAND, ch.COMMAND_APPLIED, ch.INTERNALS, ch.EVENTS):
        assert got.get(topic) and got[topic] == logged.raw[topic][: len(got[topic])], topic
    with LogReader(fixed) as log:
        times = [r["t"] for r in log.records(ch.STATE)]
    dt = logged.mission.control.period
    assert times[0] == 0.0 and len(times) == round(times[-1] / dt) + 1  # no gap
    last = times[-1]
    assert last <= killed.killed_at + 0.2
    assert last >= killed.killed_at - FLUSH_INTERVAL - 0.5, (last, killed.killed_at)
    assert events[0]["kind"] == "phase" and events[0]["phase"] == "takeoff"


def test_the_bridge_logs_the_truth_with_the_estimate_of_the_same_instant(tmp_path: Path) -> None:
    """``RunLog.on_truth`` (the autopilot-in-the-loop bridge): ``/vehicle/truth`` field by field as
    the truth has it, and the estimate of that instant on ``/vehicle/state``."""
    def state(k: int) -> VehicleState:
        c, s = math.cos(0.1 * k), math.sin(0.1 * k)
        return VehicleState((0.1 * k, 0.2, 1.0 + k), (0.3, -0.1 * k, 0.0), (0.1 * k, 0.2, 0.65 + k), (0.3, 0.0, -0.1),
                            ((c, -s, 0.0), (s, c, 0.0), (0.0, 0.0, 1.0)))

    truths = [Truth(0.01 * k, state(k), (0.01, -0.02 * k, 0.03), (0.1, 0.2, 9.8 + k), 0.055 + k, None, k == 0,
                    (3.5, 3.6, 3.7, 3.8 + k)) for k in range(3)]
    log = RunLog(LogWriter(tmp_path / "bridge.mcap"))
    for k, truth in enumerate(truths):
        log.on_truth(truth.t, truth, state(k + 10) if k else None)
    log.close(None)
    with LogReader(tmp_path / "bridge.mcap") as back:
        got = back.records(ch.TRUTH)
        estimates = back.records(ch.STATE)
    assert len(got) == 3 and [e["t"] for e in estimates] == [0.01, 0.02]
    for r, truth in zip(got, truths, strict=True):
        s = truth.state
        assert r["t"] == truth.t and r["quad_pos"] == list(s.quad_pos) and r["load_vel"] == list(s.load_vel)
        assert r["attitude"] == [x for row in s.attitude for x in row]
        assert r["body_rate"] == list(truth.body_rate) and r["specific_force"] == list(truth.specific_force)
        assert r["thrust"] == sum(truth.rotor_thrusts) and r["load_mass"] == truth.load_mass
        assert r["resting"] == (1.0 if truth.resting else 0.0)
    assert estimates[1]["quad_pos"] == list(state(12).quad_pos)
