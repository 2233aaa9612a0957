"""Missions flown end to end in the built-in simulator (issue 3, "What must hold"): both shipped
examples succeed, deterministically; a missed grasp retries and then aborts; a geofence breach
aborts; the tolerance gate pauses a descent on a disturbance and resumes it smoothly; and the
`aeromanip run/check/example` command line."""

from __future__ import annotations

import dataclasses
import json
import math
import re
import subprocess
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest
from aeromanip.controller.vec3 import Vec3, norm
from aeromanip.mission.events import EventKind, GatePaused, GateResumed, PhaseStarted
from aeromanip.mission.executor import PLACE_TIGHT_FRACTION
from aeromanip.mission.mission_file import example_names, example_text, load_example, parse_mission
from aeromanip.mission.mission_model import Geofence
from aeromanip.mission.sim_setup import mission_simulator, sim_world
from aeromanip.vehicles.sim_world import SimObject
from flights import Flight, Pulse, fly, simulator_with_force, without_turbulence
from installed import AEROMANIP, cli_env

EXAMPLES = ("pick-and-place", "two-objects")
ROOT = Path(__file__).resolve().parents[1]
CLI_TIMEOUT = 600.0

pytestmark = pytest.mark.slow


# -- helpers -----------------------------------------------------------------------------------


def strings_in(value: Any) -> Iterator[str]:
    if isinstance(value, str):
        yield value
    elif isinstance(value, dict):
        for k, v in value.items():
            yield str(k)
            yield from strings_in(v)
    elif isinstance(value, list):
        for v in value:
            yield from strings_in(v)


def expected_phases(n_tasks: int) -> list[tuple[str, int | None]]:
    out: list[tuple[str, int | None]] = [("takeoff", None)]
    for i in range(n_tasks):
        out += [(p, i) for p in ("goto_pick", "hover", "descend_pick", "grasp", "recompute_cm", "ascend",
                                 "transport", "hover", "descend_place", "release", "recompute_cm", "ascend")]
    return out + [("return_home", None), ("hover", None), ("land", None)]


def aeromanip(*args: str, cwd: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run([*AEROMANIP, *args], cwd=cwd, env=cli_env(),
                          capture_output=True, text=True, timeout=CLI_TIMEOUT)


def one_line_error(stderr: str) -> str:
    lines = stderr.strip().splitlines()
    assert len(lines) == 1, stderr
    assert "Traceback" not in stderr
    assert lines[0].startswith("aeromanip: error: ")
    return lines[0]


# -- the shipped examples ----------------------------------------------------------------------


@dataclass
class CliRun:
    returncode: int
    stdout: str
    stderr: str
    summary: dict[str, Any] | None


@pytest.fixture(scope="module")
def examples(tmp_path_factory: pytest.TempPathFactory) -> dict[str, tuple[Flight, CliRun]]:
    """Each example flown in this process, and once more by `aeromanip run --example NAME --no-log
    --json` in a subprocess (started first, so that the two run side by side)."""
    work = tmp_path_factory.mktemp("examples")
    procs = {}
    for name in EXAMPLES:
        cmd = [*AEROMANIP, "run", "--example", name, "--no-log",
               "--json", str(work / f"{name}.json")]
        procs[name] = subprocess.Popen(cmd, cwd=work, env=cli_env(), stdout=subprocess.PIPE,
                                       stderr=subprocess.PIPE, text=True)
    try:
        flights = {name: fly(load_example(name)) for name in EXAMPLES}
        out = {}
        for name, p in procs.items():
            stdout, stderr = p.communicate(timeout=CLI_TIMEOUT)
            path = work / f"{name}.json"
            summary = json.loads(path.read_text(encoding="utf-8")) if path.exists() else None
            out[name] = (flights[name], CliRun(p.returncode, stdout, stderr, summary))
    finally:
        for p in procs.values():
            if p.poll() is None:
                p.kill()
                p.wait()
    assert not list(work.glob("logs-out")), "--no-log wrote a log"
    return out


@pytest.mark.parametrize("name", EXAMPLES)
def test_example_completes_with_every_object_placed(examples: dict[str, tuple[Flight, CliRun]], name: str) -> None:
    f, _ = examples[name]
    s = f.summary
    assert s["outcome"] == "success", s["reason"]
    assert s["reason"] is None
    assert f.result.exit_code == 0
    assert s["landed"] is True and f.vehicle.resting
    assert [o["name"] for o in s["objects"]] == [t.pick for t in f.mission.tasks]
    for o in s["objects"]:
        target = f.mission.target(o["target"])
        assert o["placed"] is True
        assert o["grasp_attempts"] >= 1
        assert 0.0 <= o["placement_error_m"] <= 0.05
        # where the simulator put the object: on the target's surface, within 5 cm, as reported
        where = f.vehicle.object_position(o["name"])
        horizontal = math.hypot(where[0] - target.position[0], where[1] - target.position[1])
        assert horizontal == pytest.approx(o["placement_error_m"], abs=1e-9)
        assert where[2] == pytest.approx(target.position[2], abs=1e-9)
    assert f.vehicle.held_object is None
    # back on the launch stand at home
    assert math.dist(f.vehicle.state().quad_pos, f.mission.world.home) < 0.05
    # every gate pause the turbulence near the ground triggered is closed again (force3 absorbs
    # part of the gusts: the shipped seed may pass with none; the gate itself is tested below)
    assert len(f.of(EventKind.GATE_PAUSE)) == s["gate_pauses"] == len(f.of(EventKind.GATE_RESUME))
    for g, paused in zip(s["gate_pause_events"], f.of(EventKind.GATE_PAUSE), strict=True):
        assert g["phase"] in ("descend_pick", "grasp", "descend_place", "release")
        assert g["end_s"] is not None and g["end_s"] > g["start_s"]
        # past the gate's tolerance: the profile's, or in the release hold the placement tolerance
        # (its tight share at first)
        assert isinstance(paused.payload, GatePaused)
        tolerance = paused.payload.tolerance
        if g["phase"] == "release":
            placement = f.mission.target(f.mission.tasks[g["task"]].place).placement_tolerance
            assert tolerance in (pytest.approx(PLACE_TIGHT_FRACTION * placement), placement)
        else:
            assert tolerance == f.mission.profile.gate_tolerance
        assert g["peak_error_m"] > tolerance
    assert s["peak_pos_err_m"] < f.mission.safety.max_pos_err


@pytest.mark.parametrize("name", EXAMPLES)
def test_example_flies_the_phase_script_with_mass_switches(
        examples: dict[str, tuple[Flight, CliRun]], name: str) -> None:
    f, _ = examples[name]
    s = f.summary
    phases = s["phases"]
    assert [(p["name"], p["task"]) for p in phases] == expected_phases(len(f.mission.tasks))
    assert phases[0]["start_s"] == 0.0
    for a, b in zip(phases, phases[1:], strict=False):
        assert a["end_s"] == b["start_s"]
    assert phases[-1]["end_s"] <= s["sim_time_s"]
    # the controller's load mass switches at every grasp (+ object) and release (- object)
    switches = f.of(EventKind.MASS_SWITCH)
    v = f.mission.vehicle
    expected = []
    for t in f.mission.tasks:
        m = f.mission.object(t.pick).mass
        expected += [("grasp", v.tip_mass(0.0), v.tip_mass(m)), ("release", v.tip_mass(m), v.tip_mass(0.0))]
    assert [(e.payload.cause, e.payload.old, e.payload.new) for e in switches] == expected
    # each switch happens at the boundary into recompute_cm, right after the grasp or the release
    starts = {p["start_s"] for p in phases if p["name"] == "recompute_cm"}
    assert {e.t for e in switches} == starts


@pytest.mark.parametrize("name", EXAMPLES)
def test_same_seed_gives_the_same_summary(examples: dict[str, tuple[Flight, CliRun]], name: str) -> None:
    """The run in this process and the `aeromanip run` subprocess: identical summaries but for the
    wall time, which is the only machine-dependent value; no paths or clock times in it."""
    f, cli = examples[name]
    assert cli.returncode == 0, cli.stderr
    assert cli.summary is not None
    a = dict(f.summary)
    b = dict(cli.summary)
    assert isinstance(a.pop("wall_time_s"), float) and isinstance(b.pop("wall_time_s"), float)
    assert json.loads(json.dumps(a)) == b
    assert a["seed"] == f.mission.simulator.seed
    for text in strings_in(f.summary):
        assert "/" not in text and "\\" not in text, text
        assert not re.search(r"\d{4}-\d\d-\d\d|\d\d:\d\d", text), text
    assert "examples" not in json.dumps(f.summary)


def test_cli_run_writes_the_json_summary(examples: dict[str, tuple[Flight, CliRun]]) -> None:
    _, cli = examples["pick-and-place"]
    assert cli.returncode == 0, cli.stderr
    s = cli.summary
    assert s is not None
    assert s["outcome"] == "success" and s["reason"] is None
    for o in s["objects"]:
        assert {"name", "target", "placed", "placement_error_m", "grasp_attempts"} <= set(o)
        assert isinstance(o["name"], str) and isinstance(o["target"], str) and isinstance(o["placed"], bool)
        assert isinstance(o["placement_error_m"], float) and isinstance(o["grasp_attempts"], int)
    assert isinstance(s["gate_pauses"], int) and not isinstance(s["gate_pauses"], bool)
    assert s["phases"]
    for p in s["phases"]:
        assert {"name", "task", "start_s", "end_s"} <= set(p)
    for key in ("peak_pos_err_m", "sim_time_s", "wall_time_s"):
        assert isinstance(s[key], float) and s[key] > 0.0
    # progress on the terminal: the phases with task k of n and the sim time, then the summary
    out = cli.stdout
    assert re.search(r"\[\s*\d+\.\d\d s\] task 1/1\s+descend_pick", out), out
    assert "outcome: success" in out
    assert "released box at drop-zone" in out


# -- aborts ------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def missed_grasp() -> Flight:
    """The box is 0.2 m from where the mission file says (beyond the 5 cm capture radius)."""
    m = load_example("pick-and-place")
    world = sim_world(m)
    box = world.objects[0]
    moved = SimObject(box.name, box.mass, (box.position[0] + 0.2, box.position[1], box.position[2]))
    return fly(m, mission_simulator(m, world=dataclasses.replace(world, objects=(moved,))))


def test_missed_grasp_retries_then_aborts_and_lands_at_home(missed_grasp: Flight) -> None:
    f = missed_grasp
    s = f.summary
    retries = f.mission.profile.grasp_retries
    assert retries >= 1
    assert s["objects"][0]["grasp_attempts"] == retries + 1
    assert [e.payload.success for e in f.of(EventKind.GRASP_RESULT)] == [False] * (retries + 1)
    assert s["outcome"] == "aborted"
    reason = s["reason"]
    assert isinstance(reason, str) and "\n" not in reason and "grasp" in reason and "box" in reason
    assert f.result.exit_code != 0
    assert s["landed"] is True and f.vehicle.resting
    assert not f.of(EventKind.MASS_SWITCH) and not f.of(EventKind.RELEASE)
    assert f.vehicle.held_object is None
    names = [p["name"] for p in s["phases"]]
    assert names.count("retry_ascend") == retries
    assert names.count("grasp") == retries + 1
    # after the last try: ascend, return home and land there (on the launch stand)
    abort = f.of(EventKind.ABORT)
    assert len(abort) == 1 and abort[0].payload.reason == reason
    after = [p["name"] for p in s["phases"] if p["start_s"] >= abort[0].t]
    assert after == ["ascend", "return_home", "hover", "land"]
    assert math.dist(f.vehicle.state().quad_pos, f.mission.world.home) < 0.05
    assert f.events[-1].kind is EventKind.LANDED


@pytest.fixture(scope="module")
def geofence_breach() -> tuple[Flight, Pulse]:
    """A geofence 0.2 m past the pick point in x, and a 3 N gust in +x for 1.5 s while the vehicle
    hovers above the box."""
    m = without_turbulence(load_example("pick-and-place"))
    fence = Geofence((-1.0, -0.2, 0.0), (1.2, 1.0, 1.3))
    m = dataclasses.replace(m, world=dataclasses.replace(m.world, geofence=fence))
    pulse = Pulse((3.0, 0.0, 0.0), 0.2, 1.5, lambda e: e.kind is EventKind.PHASE and e.phase == "hover" and e.task == 0)
    return fly(m, simulator_with_force(m, pulse), pulse.arm), pulse


def test_geofence_breach_aborts_and_lands(geofence_breach: tuple[Flight, Pulse]) -> None:
    f, pulse = geofence_breach
    s = f.summary
    fence = f.mission.world.geofence
    assert s["outcome"] == "aborted"
    reason = s["reason"]
    assert isinstance(reason, str) and "\n" not in reason and reason.startswith("geofence")
    assert f.result.exit_code != 0
    assert s["landed"] is True and f.vehicle.resting
    abort = f.of(EventKind.ABORT)
    assert len(abort) == 1
    assert pulse.start is not None and pulse.start < abort[0].t < pulse.end
    # the abort comes at the first tick that saw the quadrotor or the link tip outside the box
    outside = [k.t for k in f.ticks if not (fence.contains(k.quad_pos) and fence.contains(k.load_pos))]
    assert outside and outside[0] == abort[0].t
    # it stopped, then landed where it was, without trying to grasp
    assert s["phases"][-1]["name"] == "abort_land"
    assert s["objects"][0]["grasp_attempts"] == 0
    final = f.vehicle.state()
    assert final.load_pos[2] < 0.15  # the tip down on the surface under it
    assert math.hypot(final.quad_pos[0] - 1.0, final.quad_pos[1] - 0.5) < 0.1


# -- the tolerance gate ------------------------------------------------------------------------


@pytest.fixture(scope="module")
def gated() -> tuple[Flight, Pulse]:
    """No turbulence; a 0.8 N sideways push for 0.4 s, 3 s into the first descent. The paper's
    thrust model: the gate's mechanics alone (force3 would learn the push and, once it ends,
    overshoot into a second pause)."""
    m = without_turbulence(load_example("pick-and-place"))
    m = dataclasses.replace(m, controller=dataclasses.replace(m.controller, disturbance_model="thrust", dist_bound=0.3))
    pulse = Pulse((0.8, 0.0, 0.0), 3.0, 0.4, lambda e: e.kind is EventKind.PHASE and e.phase == "descend_pick")
    return fly(m, simulator_with_force(m, pulse), pulse.arm), pulse


def jump_ok(before: Vec3, after: Vec3, d_before: Vec3, d_after: Vec3, dd: float, dt: float) -> bool:
    """|after - before| within what one tick of the next derivative explains (with its change)."""
    step = max(norm(d_before), norm(d_after)) * dt + dd * dt * dt
    return math.dist(before, after) <= step * 1.01 + 1e-12


def test_gate_pauses_a_descent_on_a_disturbance_and_resumes_it(gated: tuple[Flight, Pulse]) -> None:
    f, pulse = gated
    s = f.summary
    tol = f.mission.profile.gate_tolerance
    assert s["outcome"] == "success", s["reason"]
    pauses = f.of(EventKind.GATE_PAUSE)
    resumes = f.of(EventKind.GATE_RESUME)
    # only the push pauses the gate: without turbulence the mission tracks within the tolerance
    assert len(pauses) == len(resumes) == s["gate_pauses"] == 1
    pause, resume = pauses[0], resumes[0]
    assert pause.phase == "descend_pick" and resume.phase == "descend_pick"
    assert pulse.start is not None and pulse.start <= pause.t <= pulse.end + 0.5
    assert resume.t > pulse.end

    ticks = f.ticks
    err = {k.t: math.dist(k.quad_pos, k.ref.quad_pos[0]) for k in ticks}
    descent = next(e for e in f.of(EventKind.PHASE) if e.phase == "descend_pick")
    grasp = next(e for e in f.of(EventKind.PHASE) if e.phase == "grasp")
    # paused at the first tick of the descent whose error exceeded the tolerance ...
    first_out = next(k.t for k in ticks if descent.t <= k.t and err[k.t] > tol)
    assert pause.t == first_out
    assert isinstance(pause.payload, GatePaused) and isinstance(resume.payload, GateResumed)
    assert pause.payload.error == pytest.approx(err[pause.t], abs=1e-12)
    # ... until the error was back inside it (90 % of it), then resumed at once
    during = [k for k in ticks if pause.t <= k.t < resume.t]
    assert all(err[k.t] > 0.9 * tol for k in during)
    assert err[resume.t] <= 0.9 * tol
    assert max(err[k.t] for k in during) == pytest.approx(resume.payload.peak_error, abs=1e-12)
    # while paused the descent's progress stops smoothly: the reference comes to rest, never climbs
    assert isinstance(descent.payload, PhaseStarted)
    nominal = descent.payload.duration_s
    speeds = [norm(k.ref.quad_pos[1]) for k in during]
    assert min(speeds) < 1e-3
    in_descent = [k for k in ticks if descent.t <= k.t < grasp.t]
    assert all(k.ref.quad_pos[1][2] <= 1e-12 for k in in_descent)
    assert grasp.t - descent.t > nominal + 1.0
    # the descent resumed and finished: the reference ends at the grasp point and the grasp held
    last = in_descent[-1].ref.quad_pos[0]
    assert math.dist(last, f.mission.grasp_point("box")) < 1e-6
    assert f.of(EventKind.GRASP_RESULT)[0].payload.success is True
    assert s["objects"][0]["placement_error_m"] < 0.01

    # the reference velocity (and acceleration) has no jump at the pause or at the resume
    dt = f.mission.control.period
    index = {k.t: i for i, k in enumerate(ticks)}
    for at in (pause.t, resume.t):
        i = index[at]
        for a, b in ((ticks[i - 1], ticks[i]), (ticks[i], ticks[i + 1])):
            ra, rb = a.ref.quad_pos, b.ref.quad_pos
            jerk = max(norm(ra[3]), norm(rb[3]))
            assert jump_ok(ra[1], rb[1], ra[2], rb[2], jerk, dt), (at, ra[1], rb[1])
            assert jump_ok(ra[0], rb[0], ra[1], rb[1], max(norm(ra[2]), norm(rb[2])), dt)


# -- the command line --------------------------------------------------------------------------


BROKEN = {
    "negative-mass": ("quad_mass: 1.442", "quad_mass: -1.442", "vehicle.quad_mass"),
    "unknown-key": ("  cruise_speed: 0.5 ", "  cruise_sped: 0.5 ", "profile.cruise_sped"),
    "unknown-object": ("pick: box", "pick: crate", "tasks[0].pick"),
}


@pytest.mark.parametrize("case", sorted(BROKEN))
def test_check_refuses_a_broken_mission_with_one_line(tmp_path: Path, case: str) -> None:
    old, new, key = BROKEN[case]
    text = example_text("pick-and-place")
    assert text.count(old) == 1
    path = tmp_path / "broken.yaml"
    path.write_text(text.replace(old, new), encoding="utf-8")
    r = aeromanip("check", str(path), cwd=tmp_path)
    assert r.returncode == 2
    line = one_line_error(r.stderr)
    lineno = 1 + text[: text.index(old)].count("\n")
    assert f"broken.yaml:{lineno}: {key}" in line, line
    assert r.stdout == ""


def test_check_accepts_the_examples(tmp_path: Path) -> None:
    for name in EXAMPLES:
        path = tmp_path / f"{name}.yaml"
        path.write_text(example_text(name), encoding="utf-8")
        r = aeromanip("check", str(path), cwd=tmp_path)
        assert r.returncode == 0, r.stderr
        assert "ok" in r.stdout


def test_example_lists_and_prints_the_shipped_missions(tmp_path: Path) -> None:
    r = aeromanip("example", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    listed = r.stdout.split()
    assert set(EXAMPLES) <= set(listed)
    assert listed == example_names()
    r = aeromanip("example", "pick-and-place", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    m = parse_mission(r.stdout, "printed.yaml")
    assert m.name == "pick-and-place" and m.vehicle.joint == "locked" and len(m.tasks) == 1
    assert r.stdout == example_text("pick-and-place")
    r = aeromanip("example", "no-such-mission", cwd=tmp_path)
    assert r.returncode == 2
    assert "pick-and-place" in one_line_error(r.stderr)


def test_a_closed_standard_output_stops_the_printing_not_the_mission(tmp_path: Path) -> None:
    """`aeromanip run ... | head -2`: the reader goes away mid-mission; the mission flies on, its
    JSON summary is written, the exit code is the mission's, and no traceback."""
    summary = tmp_path / "s.json"
    p = subprocess.Popen([*AEROMANIP, "run", "--example", "pick-and-place", "--no-log", "--json", str(summary)],
                         cwd=tmp_path, env=cli_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    assert p.stdout is not None and p.stderr is not None
    first = [p.stdout.readline() for _ in range(2)]
    p.stdout.close()
    err = p.stderr.read()
    code = p.wait(timeout=CLI_TIMEOUT)
    assert first[0].startswith("mission pick-and-place"), first
    assert "Traceback" not in err, err
    assert code == 0, err
    assert json.loads(summary.read_text(encoding="utf-8"))["outcome"] == "success"
