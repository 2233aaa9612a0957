"""Missions over MAVLink, end to end through the command line: ``aeromanip sim-vehicle`` in one
process and ``aeromanip run --backend mavlink|mavsdk`` in another, over loopback UDP (127.0.0.1,
free ports), as the README's dry run pairs them. The sim vehicle runs faster than real time; the
runner paces on the vehicle's clock.

The flown mission is the pick-and-place example shortened (lower cruise, faster legs) and
without ground turbulence, so that a run takes ~10 s of wall time."""

from __future__ import annotations

import re
import time
from collections.abc import Callable
from pathlib import Path

import pytest
from aeromanip.logs.reader import LogReader
from aeromanip.mission.app.cli import main
from aeromanip.mission.events import MissionEvent, Notice
from aeromanip.mission.mavlink_run import MavlinkRun, fly_mission
from aeromanip.mission.mission_file import example_path, load_mission
from aeromanip.vehicles.mavlink.link import MavlinkLink, mavlink, parse_signing_key
from mavlink_sim import free_port
from processes import Proc

SPEED = 4.0
PROGRESS = re.compile(r"^\[\s*([0-9.]+) s\] (.*)$")


def short_mission(tmp_path: Path) -> Path:
    """The pick-and-place example, shortened and without turbulence."""
    text = example_path("pick-and-place").read_text(encoding="utf-8")
    for old, new in (("force_std: 0.3", "force_std: 0.0"), ("cruise_altitude: 1.0", "cruise_altitude: 0.8"),
                     ("cruise_speed: 0.5", "cruise_speed: 0.8"), ("descent_speed: 0.15", "descent_speed: 0.25"),
                     ("hover_time: 1.0", "hover_time: 0.5")):  # fmt: skip
        assert old in text
        text = text.replace(old, new)
    path = tmp_path / "short.yaml"
    path.write_text(text, encoding="utf-8")
    load_mission(path)
    return path


def sim_vehicle(procs: Callable[[list[str]], Proc], autopilot: str, mission: Path | None, *extra: str
                ) -> tuple[Proc, int]:
    port = free_port()
    args = ["sim-vehicle", "--listen", f"udpin:127.0.0.1:{port}", "--autopilot", autopilot, "--speed", str(SPEED)]
    if mission is not None:
        args += ["--mission", str(mission)]
    sv = procs([*args, *extra])
    assert sv.wait_line(r"^sim vehicle: ", 20.0) is not None, sv.err
    return sv, port


def connect_args(backend: str, port: int) -> list[str]:
    url = f"udpout://127.0.0.1:{port}" if backend == "mavsdk" else f"udpout:127.0.0.1:{port}"
    return ["--backend", backend, "--connect", url]


def one_line_error(text: str) -> str:
    lines = [line for line in text.splitlines() if line.strip()]
    assert len(lines) == 1 and "Traceback" not in text, text
    return lines[0]


# -- refusals before connecting -------------------------------------------------------------------
def test_an_actuated_mission_is_refused_over_mavlink(capsys) -> None:
    code = main(["run", "--example", "two-objects", "--backend", "mavlink", "--connect", "udpout:127.0.0.1:9",
                 "--arm", "--no-log"])  # fmt: skip
    err = capsys.readouterr().err
    assert code == 2
    assert "joint must be locked" in one_line_error(err)


def test_mavsdk_refuses_a_signing_key(capsys) -> None:
    code = main(["run", "--example", "pick-and-place", "--backend", "mavsdk", "--connect", "udpout://127.0.0.1:9",
                 "--signing-key", "secret", "--arm", "--no-log"])  # fmt: skip
    err = capsys.readouterr().err
    assert code == 2
    assert "cannot sign" in one_line_error(err)


@pytest.mark.parametrize(("backend", "fault", "expected"), [
    ("mavsdk", "gcs-heartbeat-loss@transport", "MAVSDK sends its own heartbeats"),
    ("sim", "gcs-heartbeat-loss@transport", "the built-in simulator has none"),
    ("mavlink", "gcs-heartbeat-loss", "expected KIND@PHASE"),
    ("mavlink", "battery-fire@transport", "unknown fault 'battery-fire' (known: gcs-heartbeat-loss)"),
    ("mavlink", "gcs-heartbeat-loss@cruise", "unknown phase 'cruise' (known: abort_hold,"),
])
def test_a_fault_that_cannot_be_injected_is_a_one_line_error(capsys, backend: str, fault: str, expected: str) -> None:
    connect = [] if backend == "sim" else ["--connect", "udpout:127.0.0.1:9"]
    code = main(["run", "--example", "pick-and-place", "--backend", backend, *connect, "--inject-fault", fault,
                 "--arm", "--no-log"])  # fmt: skip
    assert code == 2
    assert expected in one_line_error(capsys.readouterr().err)


def test_no_vehicle_is_a_one_line_error(capsys) -> None:
    code = main(["run", "--example", "pick-and-place", "--backend", "mavlink", "--connect",
                 f"udpout:127.0.0.1:{free_port()}", "--no-log"])  # fmt: skip
    assert code == 2
    assert "no heartbeat" in one_line_error(capsys.readouterr().err)


# -- pre-flight ---------------------------------------------------------------------------------------
def test_stock_guid_options_refuse_arming_with_the_reason(procs) -> None:
    sv, port = sim_vehicle(procs, "ardupilot", None, "--stock-params")
    run = procs(["run", "--example", "pick-and-place", *connect_args("mavlink", port), "--arm", "--no-log"])
    assert run.wait(60.0) == 2
    err = "\n".join(run.err)
    assert "arming refused" in one_line_error(err) and "GUID_OPTIONS" in err
    assert any(line.startswith("pre-flight: ") and "GUID_OPTIONS" in line for line in run.out)
    assert not any(kind == "armed" for _, kind, _ in sv.events())


def test_without_arm_the_checks_run_and_nothing_flies(procs) -> None:
    sv, port = sim_vehicle(procs, "ardupilot", None)
    run = procs(["run", "--example", "pick-and-place", *connect_args("mavlink", port), "--no-log"])
    assert run.wait(60.0) == 0
    assert any("not arming without --arm" in line for line in run.out)
    assert not any(kind == "armed" for _, kind, _ in sv.events())


def test_the_flight_is_a_function_of_a_typed_config_reporting_through_a_sink(procs, capsys) -> None:
    """``fly_mission`` without argparse: the pre-flight notices arrive on the sink as typed events
    (connection first, the no-arm notice last), nothing is printed, no log is opened."""
    _sv, port = sim_vehicle(procs, "ardupilot", None)
    received: list[MissionEvent] = []
    opened: list[dict[str, object]] = []

    def open_log(settings: dict[str, object]) -> None:
        opened.append(settings)

    run = MavlinkRun(backend="mavlink", url=f"udpout:127.0.0.1:{port}", rate_hz=50.0)
    code, summary = fly_mission(load_mission(example_path("pick-and-place")), run, received.append, open_log)
    assert (code, summary, opened) == (0, None, [])
    notices = [e.payload for e in received if isinstance(e.payload, Notice)]
    assert len(notices) == len(received) >= 2
    assert notices[0].message.startswith("connected: ardupilot on udpout:127.0.0.1:")
    assert "not arming without --arm" in notices[-1].message
    assert capsys.readouterr().out == ""


def test_a_bad_run_config_is_refused_with_the_field() -> None:
    with pytest.raises(ValueError, match="backend: expected mavlink or mavsdk"):
        MavlinkRun(backend="serial", url="udpout:127.0.0.1:14550")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="rate"):
        MavlinkRun(backend="mavlink", url="udpout:127.0.0.1:14550", rate_hz=0.0)


def test_a_signed_link_rejects_an_unsigned_command(procs) -> None:
    key = "correct horse battery staple"
    sv, port = sim_vehicle(procs, "ardupilot", None, "--signing-key", key)
    run = procs(["run", "--example", "pick-and-place", *connect_args("mavlink", port), "--signing-key", key,
                 "--no-log"])  # fmt: skip
    assert run.wait(60.0) == 0, run.err  # the signed pre-flight passes
    intruder = MavlinkLink(f"udpout:127.0.0.1:{port}")
    try:
        arm = intruder.mav.command_long_encode(1, 1, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 21196, 0, 0, 0, 0, 0)
        acks = []
        deadline = time.monotonic() + 1.0
        while time.monotonic() < deadline:
            intruder.send(arm)
            m = intruder.recv(0.1)
            if m is not None and m.get_type() == "COMMAND_ACK":
                acks.append(m)
        assert not acks
    finally:
        intruder.close()
    assert not any(kind == "armed" for _, kind, _ in sv.events())
    parse_signing_key(key)  # the same key spelling both sides accept


# -- flying the mission -------------------------------------------------------------------------------
def sim_channels(mission: Path, tmp_path: Path) -> tuple[str, ...]:
    log = tmp_path / "sim.mcap"
    assert main(["run", str(mission), "--log", str(log)]) == 0
    with LogReader(log) as r:
        return tuple(sorted(r.topics))


@pytest.mark.slow
@pytest.mark.parametrize(("autopilot", "backend"), [("ardupilot", "mavlink"), ("px4", "mavsdk")])
def test_the_mission_completes_over_mavlink(procs, tmp_path: Path, autopilot: str, backend: str) -> None:
    mission = short_mission(tmp_path)
    m = load_mission(mission)
    sv, port = sim_vehicle(procs, autopilot, mission)
    log = tmp_path / f"{backend}.mcap"
    run = procs(["run", str(mission), *connect_args(backend, port), "--arm", "--calibrate-level", "--log", str(log)])
    code = run.wait(150.0)
    out = "\n".join(run.out)
    assert code == 0, out + "\n".join(run.err)
    assert "outcome: success" in out and "FAILSAFE" not in out
    # the level calibration ran before arming, through each autopilot's protocol, and read its offsets back
    names = ("AHRS_TRIM_X", "AHRS_TRIM_Y") if autopilot == "ardupilot" else ("SENS_BOARD_X_OFF", "SENS_BOARD_Y_OFF")
    assert any(line.count("level horizon calibrated") and all(n in line for n in names) for line in run.out), out
    # every object released within 5 cm of its target, where the sim vehicle put it
    released = [d for _, kind, d in sv.events() if kind == "release" and d.startswith("released ")]
    assert len(released) == len(m.tasks)
    for task, detail in zip(m.tasks, released, strict=True):
        name, x, y, _z = re.match(r"released (\S+) at \(([-0-9.]+), ([-0-9.]+), ([-0-9.]+)\)", detail).groups()
        target = m.target(task.place).position
        assert name == task.pick
        assert ((float(x) - target[0]) ** 2 + (float(y) - target[1]) ** 2) ** 0.5 <= 0.05
    assert any(kind == "disarmed" and "landed" in d for _, kind, d in sv.events())
    with LogReader(log) as r:
        topics = tuple(sorted(r.topics))
        info = r.run_info
        summary = r.summary
        lifted = [e["t"] for e in r.records("/mission/events") if e["kind"] == "liftoff"]
        applied = [c for c in r.records("/command/applied") if c["tick"] == "control"]
    # nothing but the ground phase's own setpoints went out before the take-off, not even at the
    # tick that detected the lift-off (its command came from a law wound up on the ground: on
    # ArduPilot over the bridge 2.8 rad/s went out for that tick)
    assert len(lifted) == 1 and applied[0]["t"] < lifted[0]
    assert all(c["quad_rate"] == [0.0, 0.0, 0.0] for c in applied if c["t"] < lifted[0])
    assert any(c["quad_rate"] != [0.0, 0.0, 0.0] for c in applied if c["t"] >= lifted[0])
    assert topics == sim_channels(mission, tmp_path)
    assert backend in str(info)
    assert summary["outcome"] == "success" and summary["link"]["loop_rate_hz"] > 0.0
    # the take-off went through the backend's ground phase: a "liftoff" wait, then the take-off
    # from where the sim vehicle lifted off, tracked within 5 cm (0.3-0.6 cm on an idle host; one
    # CI run on a loaded host measured 3.02 cm: this real-time loop's states arrive late there)
    assert [p["name"] for p in summary["phases"][:2]] == ["liftoff", "takeoff"]
    assert summary["phases"][1]["peak_pos_err_m"] <= 0.05, summary["phases"][:2]
    assert any(kind == "liftoff" for _, kind, _ in sv.events())


@pytest.mark.slow
@pytest.mark.parametrize(("autopilot", "backend", "timeout_s"), [("ardupilot", "mavlink", 3.0), ("px4", "mavsdk", 1.0)])
def test_killing_the_runner_mid_flight_hands_over_to_the_autopilot_timeout(
    procs, tmp_path: Path, autopilot: str, backend: str, timeout_s: float
) -> None:
    mission = short_mission(tmp_path)
    sv, port = sim_vehicle(procs, autopilot, mission)
    run = procs(["run", str(mission), *connect_args(backend, port), "--arm", "--no-log"])
    line = run.wait_line(r"goto_pick", 60.0)
    assert line is not None, run.out
    t_line = float(PROGRESS.match(line).group(1))
    run.popen.kill()  # SIGKILL: no failsafe of the runner's own can run
    run.wait(10.0)
    fallback = r"setpoint_timeout|gcs_failsafe"
    assert sv.wait_line(fallback, 10.0 + 2 * timeout_s / SPEED, stream="err") is not None, sv.err
    t_fired, kind, detail = next(e for e in sv.events() if re.match(fallback, e[1]))
    if kind == "setpoint_timeout":
        last = float(re.search(r"last setpoint at ([0-9.]+) s", detail).group(1))
        # the runner streamed until it died: its printed time is its estimate of the vehicle clock,
        # which runs ahead of the vehicle under host load by up to the stall watchdog's 0.5 s of host
        # time (closing note, stop 24: the clock hold), so the last setpoint is compared within that
        assert last >= t_line - 0.5 * SPEED
        # ... and the vehicle fell back on time
        assert timeout_s - 0.005 <= t_fired - last <= timeout_s + 0.05
    else:
        # ArduPilot's GCS-heartbeat failsafe (FS_GCS_TIMEOUT of vehicle time, heartbeats at 1 Hz of
        # host time: at 4x it can come first): LAND, and no later than the setpoint timeout
        assert t_fired - t_line <= timeout_s + 1.0
    modes = [d for t, kind, d in sv.events() if kind == "mode" and t >= t_fired]
    if autopilot == "px4":
        assert any("AUTO_LAND" in d for d in modes)  # COM_OBL_RC_ACT = 4: land
    assert not any(kind == "crash" for _, kind, _ in sv.events())


@pytest.mark.slow
@pytest.mark.parametrize(("autopilot", "fired_kind", "first_mode", "timeout_s"), [
    ("ardupilot", "gcs_failsafe", "LAND", 5.0),  # FS_GCS_TIMEOUT, FS_GCS_ENABLE 5
    ("px4", "datalink_lost", "AUTO_LOITER", 10.0),  # COM_DL_LOSS_T; Hold for COM_FAIL_ACT_T, then NAV_DLL_ACT 3
])
def test_a_lost_gcs_heartbeat_alone_is_the_autopilots_failsafe_and_the_runner_watches_it_land(
    procs, tmp_path: Path, autopilot: str, fired_kind: str, first_mode: str, timeout_s: float
) -> None:
    """``--inject-fault gcs-heartbeat-loss@goto_pick``: the runner's heartbeats stop, its setpoints
    do not; the sim vehicle's failsafe switches mode (ArduPilot: LAND; PX4: Hold first, with its
    HEARTBEAT's system_status CRITICAL, then AUTO_LAND); the runner reads that as the autopilot's
    failsafe (not a pilot's take-over), stops streaming, commands nothing and watches the landing to
    the disarm."""
    mission = short_mission(tmp_path)
    sv, port = sim_vehicle(procs, autopilot, mission)
    log = tmp_path / "hb.mcap"
    run = procs(["run", str(mission), *connect_args("mavlink", port), "--arm", "--log", str(log),
                 "--inject-fault", "gcs-heartbeat-loss@goto_pick"])  # fmt: skip
    assert run.wait(120.0) == 1, run.out
    events = sv.events()
    t_fired = next(t for t, kind, _ in events if kind == fired_kind)
    assert not any(kind == "setpoint_timeout" for _, kind, _ in events)  # the stream went on to the end
    assert any(kind == "mode" and f"-> {first_mode}" in d for t, kind, d in events if t >= t_fired)
    assert not any(kind == "mode" and "(commanded)" in d for t, kind, d in events if t > t_fired)
    with LogReader(log) as r:
        records = list(r.records("/mission/events"))
        summary = r.summary
    injected = next(e for e in records if e["kind"] == "notice" and "fault injected" in e["data"]["message"])
    fired = [e for e in records if e["kind"] == "failsafe"]
    assert injected["phase"] == "goto_pick"
    assert len(fired) == 1 and fired[0]["data"]["cause"] == "autopilot_failsafe"
    assert fired[0]["data"]["action"] == "none" and fired[0]["data"]["mode"] == first_mode
    # the autopilot's timeout, counted from the last heartbeat (up to 1 s of host time before the
    # injection: SPEED s of vehicle time here), then one state update
    waited = fired[0]["t"] - injected["t"]
    assert timeout_s - SPEED * 1.0 - 0.1 <= waited <= timeout_s + 0.5, waited
    assert summary is not None and summary["outcome"] == "aborted" and summary["landed"] is True
    assert summary["link"]["failsafe"]["cause"] == "autopilot_failsafe"
    kinds = [e["kind"] for e in records]
    assert kinds.index("landed") > kinds.index("failsafe")
    assert sv.wait_line(r"disarmed: landed", 30.0, stream="err") is not None, sv.err


@pytest.mark.slow
def test_stalled_telemetry_fires_the_failsafe_and_lands(procs, tmp_path: Path) -> None:
    mission = short_mission(tmp_path)
    sv, port = sim_vehicle(procs, "ardupilot", mission, "--stall-telemetry", "6:20")
    log = tmp_path / "stall.mcap"
    run = procs(["run", str(mission), *connect_args("mavlink", port), "--arm", "--log", str(log)])
    assert run.wait(120.0) == 1
    assert any("FAILSAFE (stale_state)" in line for line in run.out), run.out
    assert sv.wait_line(r"disarmed: landed", 30.0, stream="err") is not None, sv.err
    events = sv.events()
    t_stall = next(t for t, kind, _ in events if kind == "stall")
    t_land = next(t for t, kind, d in events if kind == "mode" and "LAND" in d)
    with LogReader(log) as r:
        fired = [e for e in r.records("/mission/events") if e["kind"] == "failsafe"]
        kinds = [e["kind"] for e in r.records("/mission/events")]
        summary = r.summary
    assert len(fired) == 1 and fired[0]["data"]["cause"] == "stale_state" and fired[0]["data"]["action"] == "land"
    limit = 0.25  # the mission's safety.max_state_age (default), host seconds
    assert limit < fired[0]["data"]["age_s"] < limit + 0.25
    assert 0.0 < t_land - t_stall < (limit + 0.25) * SPEED + 0.5  # vehicle seconds
    # the runner watched the autopilot's landing to the disarm: the summary says so, as an event
    assert summary is not None and summary["landed"] is True and summary["outcome"] == "aborted"
    assert kinds.index("landed") > kinds.index("failsafe")
    assert any("landed and disarmed" in line for line in run.out), run.out


@pytest.mark.slow
# the missed-grasp case (three lift checks, 18 s) is `long`: the built-in simulator's missed-grasp test
# and the SITL lift-check tests (-m sitl) cover it; the held case stays in the default run
@pytest.mark.parametrize("moved", [False, pytest.param(True, marks=pytest.mark.long)])
def test_without_a_gripper_state_the_grasp_is_confirmed_by_lifting(procs, tmp_path: Path, moved: bool) -> None:
    """The sim vehicle only acknowledges DO_GRIPPER; the runner opens the gripper before the pick
    and lifts slowly after the mass switch.
    With the box 20 cm away from where the mission says, every grasp misses: each is detected,
    switched back and retried, and the mission aborts after the retries instead of flying away."""
    mission = short_mission(tmp_path)
    world = mission
    if moved:
        world = tmp_path / "moved.yaml"
        text = mission.read_text(encoding="utf-8")
        assert "position: [1.0, 0.5, 0.10]" in text
        world.write_text(text.replace("position: [1.0, 0.5, 0.10]", "position: [1.2, 0.5, 0.10]"), encoding="utf-8")
    sv, port = sim_vehicle(procs, "ardupilot", world, "--no-gripper-state")
    run = procs(["run", str(mission), *connect_args("mavlink", port), "--arm", "--no-log"])
    code = run.wait(150.0)
    checks = [line for line in run.out if "grasp check by lifting" in line]
    if moved:
        assert code == 1 and any("failed after 3 attempts" in line for line in run.out), run.out
        assert len(checks) == 3 and all("missed" in line for line in checks)
        assert not any(kind == "grasp" for _, kind, _ in sv.events())
    else:
        assert code == 0, run.out
        assert len(checks) == 1 and checks[0].endswith("held")
    # a gripper that reports nothing is opened before the pick (PX4 closes its gripper at arming)
    gripper = [(kind, d) for _, kind, d in sv.events() if kind in ("gripper", "release")]
    assert gripper[0] == ("release", "released (empty)") and gripper[1] == ("gripper", "grab"), gripper
    assert any(kind == "disarmed" and "landed" in d for _, kind, d in sv.events())
    assert not any(kind == "crash" for _, kind, _ in sv.events())


def test_the_thrust_margin_limit_comes_from_the_mission_file(tmp_path: Path) -> None:
    from aeromanip.mission.mavlink_run import preflight_limits

    text = example_path("pick-and-place").read_text(encoding="utf-8")
    assert "max_hover_fraction: 0.7 " in text
    path = tmp_path / "tight.yaml"
    path.write_text(text.replace("max_hover_fraction: 0.7 ", "max_hover_fraction: 0.4 "), encoding="utf-8")
    assert preflight_limits(load_mission(example_path("pick-and-place"))).max_hover_fraction == 0.7
    assert preflight_limits(load_mission(path)).max_hover_fraction == 0.4
