"""The real ArduPilot and PX4 firmware flying the bridge's physics (``-m sitl``; the firmware from
AEROMANIP_ARDUPILOT_SITL / AEROMANIP_PX4_SITL). Each test launches its own firmware on a free
instance in a temporary directory and stops it by PID.

- what the firmware makes of the synthesised sensors at rest: its IMU reads +g up (specific force
  (0, 0, -g) in body FRD), its attitude is the physics' (a home heading of 35 deg is NED yaw 55 deg),
  its local position is the mission's world;
- a take-off and a hover in the firmware's own position mode, errors against the truth;
- a pick-and-place flown by the firmware's position mode over pymavlink (the box is captured when
  the firmware's gripper output closes, carried, and placed within 3 cm: truth);
- the shipped pick-and-place through ``aeromanip run --backend mavlink`` (our controller through
  the real autopilot): blocked on the MAVLink backend fixes of the real-firmware issue, see the
  marker's reason.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import math
import os
import re
import subprocess
import sys
import threading
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest
from aeromanip.mission.app.sitl_bridge import BridgeConfig, BridgeSession
from aeromanip.mission.mission_file import example_path, load_mission
from aeromanip.mission.mission_model import Mission
from aeromanip.vehicles.bridge.sensors import MOCAP_LAB
from aeromanip.vehicles.bridge.truth import ErrorStats
from aeromanip.vehicles.mavlink.frames import enu_to_ned, heading_enu_to_yaw_ned
from pymavlink.dialects.v20 import all as mavlink

sys.path.insert(0, str(Path(__file__).parent))
from autopilot_pilot import Pilot  # noqa: E402

pytestmark = pytest.mark.sitl
AUTOPILOTS = ("ardupilot", "px4")
FAST = 3.0
"""Times real time for the short tests of the default run (lockstep: the physics is the same at any
speed; only the wall time shrinks, and a host that cannot keep up only makes it longer)."""


@pytest.fixture(params=AUTOPILOTS)
def firmware(request: pytest.FixtureRequest) -> tuple[str, Path]:
    """(autopilot, its SITL build) for each autopilot (skipped, with the reason, without it)."""
    name = request.param
    return name, request.getfixturevalue("ardupilot_binary" if name == "ardupilot" else "px4_root")


def mission_with(**world: object) -> Mission:
    m = load_mission(example_path("pick-and-place"))
    return dataclasses.replace(m, world=dataclasses.replace(m.world, **world)) if world else m


@contextlib.contextmanager
def flying(autopilot: str, build: Path, mission: Mission, log: Path | None = None, speed: float = 1.0,
           turbulence: bool = True) -> Iterator[tuple[BridgeSession, Pilot, int]]:
    """The bridge in this process with its firmware launched at ``speed`` times real time, and a
    pilot on the firmware's link."""
    cfg = BridgeConfig(autopilot, "mocap", MOCAP_LAB, speed, None, build, None, mission.simulator.seed, turbulence,
                       "iris", True)
    session = BridgeSession(mission, example_path("pick-and-place"), cfg, log)
    runner = None
    pilot = None
    try:
        instance = session.start(lambda _line: None)
        runner = threading.Thread(target=session.run, args=(lambda _line: None,), daemon=True)
        runner.start()
        url = (f"tcp:127.0.0.1:{5760 + 10 * instance}" if autopilot == "ardupilot"
               else f"udpin:127.0.0.1:{14540 + instance}")
        pilot = Pilot(url, 1 if autopilot == "ardupilot" else instance + 1, autopilot)
        pilot.pump(2.0)
        for msg_id in (mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED, mavlink.MAVLINK_MSG_ID_ATTITUDE):
            pilot.stream(msg_id, 20.0)
        yield session, pilot, instance
    finally:
        if pilot is not None:
            pilot.close()
        session.close()
        if runner is not None:
            runner.join(5.0)
    assert session.firmware is not None and session.firmware.process.poll() is not None


def wait_estimate(session: BridgeSession, pilot: Pilot, timeout_s: float = 60.0) -> None:
    assert pilot.wait(lambda: session.errors.samples > 100, timeout_s), pilot.texts[-10:]


def hold_for(session: BridgeSession, pilot: Pilot, ned: tuple[float, float, float], yaw_ned: float,
             sim_seconds: float, each: Callable[[], None] | None = None) -> None:
    """Keep the position setpoint for ``sim_seconds`` of simulated time (whatever the host's pace)."""
    end = session.physics.time + sim_seconds

    def keep() -> None:
        pilot.position_target(ned, yaw_ned)
        if each is not None:
            each()

    assert pilot.wait(lambda: session.physics.time >= end, 60.0 + 3.0 * sim_seconds, keep), "the lockstep stalled"


def test_the_firmware_reads_our_imu_and_attitude_and_stands_at_home(firmware: tuple[str, Path]) -> None:
    autopilot, build = firmware
    heading = math.radians(35.0)
    mission = mission_with(home_heading=heading)
    with flying(autopilot, build, mission, speed=FAST) as (session, pilot, _):
        wait_estimate(session, pilot)
        # from here: the settled estimate. Its alignment transient before this depends on the host's
        # pace (a CI run under load: PX4's attitude error over the whole session 4.5 deg rms)
        session.errors = ErrorStats()
        imu_kind = "RAW_IMU" if autopilot == "ardupilot" else "HIGHRES_IMU"
        pilot.stream(getattr(mavlink, f"MAVLINK_MSG_ID_{imu_kind}"), 20.0)
        start = session.physics.time
        pilot.wait(lambda: session.physics.time >= start + 5.0 and imu_kind in pilot.last, 60.0)
        imu, att = pilot.last[imu_kind], pilot.last["ATTITUDE"]
        local = pilot.local_ned()
    if autopilot == "ardupilot":
        accel = (imu.xacc * 9.80665e-3, imu.yacc * 9.80665e-3, imu.zacc * 9.80665e-3)  # mG
    else:
        accel = (imu.xacc, imu.yacc, imu.zacc)
    # +g up: -g along FRD z (PX4's IMUs carry the Gazebo model's turn-on bias, 0.196 m/s^2 per axis)
    assert accel == pytest.approx((0.0, 0.0, -9.81), abs=0.15 if autopilot == "ardupilot" else 0.7)
    # level (PX4's estimator takes part of its accelerometers' turn-on bias for tilt: up to ~4 deg)
    tilt = math.radians(1.0 if autopilot == "ardupilot" else 4.0)
    assert (att.roll, att.pitch) == pytest.approx((0.0, 0.0), abs=tilt)
    assert att.yaw == pytest.approx(heading_enu_to_yaw_ned(heading), abs=math.radians(1.0))  # 55 deg
    assert local == pytest.approx(enu_to_ned(mission.world.home), abs=0.02)
    errors = session.errors.summary()
    assert errors["samples"] > 50
    # the estimate against the truth over those 5 s: PX4's 2.57 deg rms on an idle host; 4.5 deg in a
    # CI run with the other tests beside it (the whole session then): a frame or sign error is tens
    rms_tilt = math.radians(1.0 if autopilot == "ardupilot" else 6.0)
    assert errors["position_norm_m"]["rms"] < 0.01 and errors["attitude_rad"]["rms"] < rms_tilt


@pytest.mark.sitl_long
def test_take_off_and_hover(firmware: tuple[str, Path], tmp_path: Path) -> None:
    """Up to 1 m in the firmware's own position mode (at 3x real time), then 10 s of hover: the
    truth holds the setpoint within 5 cm on average (10 cm at worst), the estimate is within 2 cm
    rms of the truth over the hover, the lockstep never stalls, and it lands."""
    autopilot, build = firmware
    mission = mission_with()
    target = (0.0, 0.0, 1.0)
    yaw = heading_enu_to_yaw_ned(mission.world.home_heading)
    with flying(autopilot, build, mission, tmp_path / "hover.mcap", speed=FAST) as (session, pilot, _):
        wait_estimate(session, pilot)
        assert pilot.take_off(enu_to_ned(target), yaw), pilot.texts[-10:]
        hold_for(session, pilot, enu_to_ned(target), yaw, 5.0)
        samples = []
        session.errors_airborne = ErrorStats()  # from here: the hover alone
        hold_for(session, pilot, enu_to_ned(target), yaw, 10.0, each=lambda: samples.append(session.history.latest))
        hover = session.errors_airborne.summary()
        load = os.getloadavg()[0]
        assert pilot.land(), pilot.texts[-10:]
    report = session.report({})
    truth = [s.state.quad_pos for s in samples if s is not None]
    assert len(truth) > 30
    mean = [sum(p[i] for p in truth) / len(truth) for i in range(3)]
    worst = max(math.dist(p, target) for p in truth)
    estimate = hover["position_norm_m"]
    assert isinstance(estimate, dict)
    print(f"\n{autopilot}: hover mean error {100 * math.dist(mean, target):.1f} cm, worst {100 * worst:.1f} cm, "
          f"estimate rms {100 * estimate['rms']:.2f} cm, timing {report['timing']}, lockstep {report['lockstep']}, "
          f"load {load:.1f}")
    assert math.dist(mean, target) < 0.05 and worst < 0.10
    assert estimate["rms"] < 0.02
    assert report["touchdowns"], "it landed"
    if autopilot == "ardupilot":  # (PX4 sets no pre-arm bit in SYS_STATUS on this link)
        assert report["ready_to_arm_at_s"] is not None, "the bridge saw the firmware's pre-arm checks pass"
        assert report["lockstep"]["repeated"] == 0 and report["lockstep"]["skipped"] == 0
    else:
        assert report["lockstep"]["timeouts"] == 0 and report["lockstep"]["stale_answers"] == 0


@pytest.mark.sitl_long
@pytest.mark.slow
def test_pick_and_place_in_the_firmware_position_mode(firmware: tuple[str, Path]) -> None:
    """The shipped mission's task flown by the firmware's own position control over pymavlink:
    the box is captured when the gripper output closes, the vehicle carries it (heavier for real)
    and the box ends within the target's placement tolerance (5 cm; truth: the firmware's own
    position control, not ours, places it: measured ArduPilot 4.4-4.5 cm in the ground gusts, PX4
    0.8 cm without them); the vehicle lands at home. (The link tip is held 2 cm above the box and the drop
    point, inside the 5 cm capture radius: touching the pad would stop the vehicle where it
    touched. PX4 flies it without the mission's ground-effect gusts: in them its position hold
    near the pad wanders 3-7 cm (measured), to the capture radius's edge and beyond; the test is
    of the capture, the carrying and the release, not of the firmware's hold.)"""
    autopilot, build = firmware
    mission = mission_with()
    box, target = mission.world.objects[0], mission.world.targets[0]
    link = mission.vehicle.link_length
    cruise = mission.profile.cruise_altitude
    yaw = heading_enu_to_yaw_ned(mission.world.home_heading)
    home = mission.world.home
    grasp = (box.position[0], box.position[1], box.position[2] + link + 0.02)
    drop = (target.position[0], target.position[1], target.position[2] + link + 0.02)
    with flying(autopilot, build, mission, turbulence=autopilot != "px4") as (session, pilot, _):
        wait_estimate(session, pilot)
        assert pilot.take_off(enu_to_ned((home[0], home[1], cruise)), yaw), pilot.texts[-10:]
        assert pilot.gripper(False) == 0  # PX4 boots with its gripper closed: open it before the pick
        for point, seconds in (((box.position[0], box.position[1], cruise), 10.0), (grasp, 12.0)):
            pilot.hold(enu_to_ned(point), yaw, seconds)
        assert pilot.gripper(True) == 0
        pilot.hold(enu_to_ned(grasp), yaw, 2.0)
        held = session.history.latest
        for point, seconds in (((box.position[0], box.position[1], cruise), 8.0),
                               ((target.position[0], target.position[1], cruise), 10.0), (drop, 12.0)):
            pilot.hold(enu_to_ned(point), yaw, seconds)
        assert pilot.gripper(False) == 0
        pilot.hold(enu_to_ned(drop), yaw, 1.0)
        for point, seconds in (((target.position[0], target.position[1], cruise), 6.0),
                               ((home[0], home[1], cruise), 10.0), ((home[0], home[1], home[2] + 0.2), 6.0)):
            pilot.hold(enu_to_ned(point), yaw, seconds)
        assert pilot.land(), pilot.texts[-10:]
    report = session.report({})
    assert held is not None and held.held == box.name and held.load_mass > mission.vehicle.gripper_mass + 0.29, \
        (report["gripper"], held and held.state.load_pos, box.position)
    placed = report["objects"][box.name]
    error = math.hypot(placed[0] - target.position[0], placed[1] - target.position[1])
    print(f"\n{autopilot}: placement error {100 * error:.1f} cm (truth), gripper {report['gripper']}")
    assert error <= target.placement_tolerance and placed[2] == pytest.approx(target.position[2], abs=1e-9)
    last = session.history.latest
    assert last is not None and last.resting and math.dist(last.state.quad_pos, home) < 0.1


IDENTIFIED_CONTROL = {
    "ardupilot": "  rate_lag: 0.0604\n  thrust_lag: 0.0\n  state_delay: 0.1\n  predict_hold: true\n",
}
"""The ``control:`` keys ``aeromanip replay identify`` printed for a flight of the shipped example over the
bridge on ArduPilot (rate lag 60.4 +- 12.6 ms, state delay at its 0.1 s bound), as a user pastes them.
Without them the controller and ArduPilot's rate loop oscillate once the box more than doubles the
roll and pitch inertia (65-70 cm in the ascent, out of the geofence, 2 of 2 flights); with them 2 of 2
flights placed the box 2.5 cm from the target by the truth."""


def bridge_and_run(autopilot: str, build: Path, tmp_path: Path, control_keys: str | None = None,
                   extra: tuple[str, ...] = ()) -> tuple[subprocess.CompletedProcess[str], dict[str, Any],
                                                         dict[str, Any]]:
    """``aeromanip sitl-bridge --launch`` and, once the firmware can arm, the ``aeromanip run`` command
    it prints (the shipped example, with ``control_keys`` pasted into its ``control:`` section, and
    ``extra`` arguments) as a user runs them: (the run, its summary, the bridge's report)."""
    bridge_json, run_json = tmp_path / "bridge.json", tmp_path / "run.json"
    bridge = subprocess.Popen(
        [sys.executable, "-m", "aeromanip", "sitl-bridge", "--example", "pick-and-place", "--autopilot", autopilot,
         "--launch", str(build), "--json", str(bridge_json), "--log", str(tmp_path / "bridge.mcap")],
        stdout=subprocess.PIPE, text=True, start_new_session=True)
    try:
        command = None
        assert bridge.stdout is not None
        for line in bridge.stdout:
            if line.startswith("  aeromanip run "):
                command = line.split()
            # as the bridge says: ArduPilot arms from about 25 s (its IMU consistency checks)
            elif command is not None and line.startswith("t = ") and float(line.split()[2]) >= 30.0:
                break
        assert command is not None
        threading.Thread(target=bridge.stdout.read, daemon=True).start()  # keep the pipe drained
        if control_keys is not None:
            text = example_path("pick-and-place").read_text(encoding="utf-8")
            mission = tmp_path / "identified.yaml"
            mission.write_text(text.replace("\ncontrol:\n", "\ncontrol:\n" + control_keys, 1), encoding="utf-8")
            at = command.index("--example")
            command[at:at + 2] = [str(mission)]
        run = subprocess.run([sys.executable, "-m", "aeromanip", *command[1:], "--json", str(run_json),
                              "--log", str(tmp_path / "run.mcap"), *extra], capture_output=True, text=True,
                             timeout=400)  # fmt: skip
    finally:
        os.killpg(bridge.pid, 15)
        bridge.wait(60)
    return run, json.loads(run_json.read_text()), json.loads(bridge_json.read_text())


@pytest.mark.sitl_long
@pytest.mark.slow
def test_shipped_pick_and_place_through_aeromanip_run(firmware: tuple[str, Path], tmp_path: Path) -> None:
    """``aeromanip sitl-bridge --launch`` and ``aeromanip run --backend mavlink`` as a user runs
    them (on ArduPilot with the compensation identified from an earlier flight): the mission
    succeeds, the box rests within the target's placement tolerance by the truth, and the runner's
    placement error (from the autopilot's estimate) agrees with the truth's within 1.5 cm
    (flights: ArduPilot 2.2-2.7 cm and 4.7 cm by the truth, 0.2 cm apart; PX4 4.3 cm and 1.7 cm,
    0.1 and 1.0 cm apart: PX4's hold wanders 3-7 cm in the gusts near the ground)."""
    autopilot, build = firmware
    run, summary, report = bridge_and_run(autopilot, build, tmp_path, IDENTIFIED_CONTROL.get(autopilot))
    assert run.returncode == 0, run.stdout[-3000:] + run.stderr[-2000:]
    # the bridge's command calibrates the firmware's level horizon on its level stand first: the
    # estimate then reads level (PX4 read 1.9 deg of tilt before, from its accelerometer's turn-on bias)
    level = re.search(r"level horizon calibrated .*: the estimate's tilt ([0-9.]+) deg before, ([0-9.]+) deg after",
                      run.stdout)
    assert level is not None and float(level.group(2)) <= 0.3, run.stdout[:3000]
    target = load_mission(example_path("pick-and-place")).world.targets[0].position
    placed = report["objects"]["box"]
    assert summary["outcome"] == "success"
    by_truth = math.hypot(placed[0] - target[0], placed[1] - target[1])
    tolerance = load_mission(example_path("pick-and-place")).world.targets[0].placement_tolerance
    assert by_truth <= tolerance
    assert abs(summary["objects"][0]["placement_error_m"] - by_truth) <= 0.015


@pytest.mark.sitl_long
@pytest.mark.slow
def test_a_lost_ground_station_heartbeat_is_the_autopilots_failsafe_and_it_lands(
    firmware: tuple[str, Path], tmp_path: Path
) -> None:
    """``aeromanip run --inject-fault gcs-heartbeat-loss@goto_pick`` over the bridge: the runner's
    heartbeats stop, its setpoints go on; ArduCopter lands after FS_GCS_TIMEOUT, PX4 after
    COM_DL_LOSS_T (NAV_DLL_ACT 3; with or without a COM_FAIL_ACT_T Hold first); both say so in their HEARTBEAT's
    system_status. The runner reports the autopilot's failsafe, commands nothing, watches the
    landing to the disarm; by the truth the vehicle touched down gently, the box never picked."""
    autopilot, build = firmware
    run, summary, report = bridge_and_run(autopilot, build, tmp_path, IDENTIFIED_CONTROL.get(autopilot),
                                          ("--inject-fault", "gcs-heartbeat-loss@goto_pick"))
    assert run.returncode == 1, run.stdout[-3000:] + run.stderr[-2000:]
    fired = summary["link"]["failsafe"]
    assert summary["outcome"] == "aborted" and fired["cause"] == "autopilot_failsafe", (summary["reason"], fired)
    assert fired["action"] == "none" and summary["landed"] is True, summary
    # PX4's failsafe framework holds for COM_FAIL_ACT_T first or lands at once (SIH by hand: the Hold;
    # over the bridge: AUTO_LAND 12.0 s after the injection); the runner reads both as PX4's failsafe
    assert fired["mode"] in (("LAND",) if autopilot == "ardupilot" else ("AUTO_LOITER", "AUTO_LAND")), fired
    last = report["touchdowns"][-1]
    assert last["speed_m_s"] < 1.0 and last["t"] > 30.0, report["touchdowns"]
    assert report["held_at_end"] is None
