"""The failsafes against the real ArduPilot Copter SITL, as a user meets them: ``aeromanip run``
flies the short CI mission (``tests/data/sitl-ardupilot-short.yaml``, ``--configure --arm``) in a
child process, and a second MAVLink connection (SITL's SERIAL1, a ground station) watches the
vehicle and plays the outside world: the pilot who switches modes, the battery that runs low. One
SITL instance at ``--speedup 2`` serves the module; every test ends with the vehicle disarmed on
the ground.

- Ctrl-C: the runner stops the stream, commands the landing, waits for the disarm, and the log
  is complete (summary, failsafe and landed events).
- The setpoint stream stops (the runner is frozen with SIGSTOP for twice ``GUID_TIMEOUT``):
  ArduPilot levels the vehicle at its altitude (it coasts: GUIDED_NOGPS holds no position; 2.1 m
  in 6 s from the 0.5 m/s cruise); when the runner runs again its loop-stall failsafe lands.
- A pilot take-over (the ground station selects BRAKE): the runner stops streaming and leaves the
  vehicle to the pilot, who lands it.
- A low battery (``BATT_CAPACITY`` set so that the flight drains it below ``safety.battery_min``):
  the runner's battery failsafe lands.
- A grasp that carries nothing: SITL has no load, so with ``grasp_confirmation: auto`` (ArduPilot
  reports no gripper state: the lift check) or ``lift`` the grasp is reported missed, and the
  mission flies home and lands there.

Marked ``sitl`` and ``sitl_long`` (deselected by default; ``pytest -m sitl`` runs them).
"""

from __future__ import annotations

import json
import math
import signal
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest
import yaml
from aeromanip.logs.reader import LogReader
from aeromanip.vehicles.mavlink.autopilot import ARDUCOPTER_MODES
from aeromanip.vehicles.mavlink.link import MavlinkLink, mavlink
from aeromanip.vehicles.sitl import FirmwareProcess
from processes import Proc
from sitl_support import boot_ardupilot

pytestmark = [pytest.mark.sitl, pytest.mark.sitl_long]

MISSION = Path(__file__).parent / "data" / "sitl-ardupilot-short.yaml"
SPEEDUP = 2.0
AIRBORNE_LINE = r"goto_pick"
"""The runner's progress line once the take-off phase is over (the vehicle at cruise altitude)."""
CRUISE_SPEED_M_S = 0.5
"""The short mission's profile.cruise_speed."""
FS_GCS_TIMEOUT_S = 5.0
"""ArduPilot's stock FS_GCS_TIMEOUT [s of vehicle time]: the GCS failsafe's wait for a heartbeat."""
GUID_TIMEOUT_S = 3.0
"""ArduPilot's stock GUID_TIMEOUT [s of vehicle time]: after it, GUIDED stops following setpoints."""


class GroundStation:
    """A second MAVLink connection to the SITL vehicle (SERIAL1, TCP 5762 + 10 i): heartbeats,
    local position and battery at 10 Hz, mode commands and parameter writes."""

    def __init__(self, fw: FirmwareProcess) -> None:
        self.link = MavlinkLink(f"tcp:127.0.0.1:{5762 + 10 * fw.instance}", system_id=253)
        self.armed: bool | None = None
        self.mode: int | None = None
        self.positions: list[tuple[float, float, float, float]] = []  # (host s, north, east, down) [m]
        self.consumed_mah: float | None = None
        self._last_hb = 0.0
        self.pump(1.0)
        for msg_id in (mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED, mavlink.MAVLINK_MSG_ID_BATTERY_STATUS):
            self.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, 1e5)

    def close(self) -> None:
        self.link.close()

    def command(self, command: int, *params: float) -> None:
        p = [*params, *([0.0] * (7 - len(params)))]
        self.link.send(self.link.mav.command_long_encode(1, 1, command, 0, *p))

    def set_mode(self, name: str) -> None:
        self.command(mavlink.MAV_CMD_DO_SET_MODE, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, ARDUCOPTER_MODES[name])

    def set_param(self, name: str, value: float) -> None:
        self.link.send(self.link.mav.param_set_encode(1, 1, name.encode(), value, mavlink.MAV_PARAM_TYPE_REAL32))

    def pump(self, seconds: float, until: Callable[[], bool] | None = None) -> bool:
        """Read for ``seconds`` (host) or until ``until()`` holds; True if it did."""
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            now = time.monotonic()
            if now - self._last_hb > 1.0:
                self.link.send(self.link.gcs_heartbeat())
                self._last_hb = now
            msg = self.link.recv(0.05)
            if msg is not None:
                kind = msg.get_type()
                if kind == "HEARTBEAT" and msg.get_srcComponent() == 1:
                    self.armed = bool(msg.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
                    self.mode = int(msg.custom_mode)
                elif kind == "LOCAL_POSITION_NED":
                    self.positions.append((now, msg.x, msg.y, msg.z))
                elif kind == "BATTERY_STATUS" and msg.current_consumed >= 0:
                    self.consumed_mah = float(msg.current_consumed)
            if until is not None and until():
                return True
        return until is not None and until()

    def wait_disarmed(self, seconds: float) -> bool:
        return self.pump(seconds, lambda: self.armed is False)

    def positions_between(self, t0: float, t1: float) -> list[tuple[float, float, float, float]]:
        return [p for p in self.positions if t0 <= p[0] <= t1]


@pytest.fixture(scope="module")
def ardupilot_2x(ardupilot_binary: Path, ardupilot_defaults: list[Path]) -> Iterator[FirmwareProcess]:
    with boot_ardupilot(ardupilot_binary, ardupilot_defaults, SPEEDUP) as fw:
        yield fw


@pytest.fixture
def gcs(ardupilot_2x: FirmwareProcess) -> Iterator[GroundStation]:
    station = GroundStation(ardupilot_2x)
    try:
        assert station.wait_disarmed(30.0), "the SITL vehicle is not disarmed at the start of the test"
        yield station
        if station.armed:  # whatever happened, leave the vehicle on the ground for the next test
            station.set_mode("LAND")
            station.wait_disarmed(60.0)
    finally:
        station.close()


def mission_where_it_stands(gcs: GroundStation, tmp_path: Path, profile: dict[str, Any] | None = None) -> Path:
    """The short mission moved horizontally (home, objects, targets, geofence) to where the vehicle
    stands now (a failsafe may have landed it away from home, and the pre-flight check refuses a
    vehicle that is not at ``world.home``), with ``profile`` keys replaced."""
    assert gcs.pump(5.0, lambda: bool(gcs.positions)), "no LOCAL_POSITION_NED from SITL"
    _, north, east, _ = gcs.positions[-1]
    doc = yaml.safe_load(MISSION.read_text(encoding="utf-8"))
    world = doc["world"]
    shift = (east - world["home"][0], north - world["home"][1])

    def moved(p: list[float]) -> list[float]:
        return [p[0] + shift[0], p[1] + shift[1], *p[2:]]

    world["home"] = moved(world["home"])
    world["geofence"] = {k: moved(v) for k, v in world["geofence"].items()}
    for item in (*world["objects"], *world["targets"]):
        item["position"] = moved(item["position"])
    doc["profile"].update(profile or {})
    path = tmp_path / "mission.yaml"
    path.write_text(yaml.safe_dump(doc, sort_keys=False), encoding="utf-8")
    return path


def start_flight(procs: Callable[[list[str]], Proc], fw: FirmwareProcess, gcs: GroundStation, tmp_path: Path,
                 profile: dict[str, Any] | None = None, extra: tuple[str, ...] = ()) -> Proc:  # fmt: skip
    mission = mission_where_it_stands(gcs, tmp_path, profile)
    files = ["--json", str(tmp_path / "summary.json"), "--log", str(tmp_path / "flight.mcap")]
    run = procs(["run", str(mission), "--backend", "mavlink", "--connect", fw.mavlink_url, "--configure", "--arm",
                 "--rate", "50", *files, *extra])  # fmt: skip
    assert run.wait_line(AIRBORNE_LINE, 120.0) is not None, (run.out, run.err)
    return run


def finished(run: Proc, tmp_path: Path, timeout_s: float = 120.0) -> tuple[int, dict[str, Any]]:
    """The runner's exit code and the summary it wrote."""
    code = run.wait(timeout_s)
    summary_path = tmp_path / "summary.json"
    assert summary_path.exists(), (code, run.out, run.err)
    return code, json.loads(summary_path.read_text(encoding="utf-8"))


def log_event_kinds(tmp_path: Path) -> tuple[list[str], dict[str, Any] | None]:
    """The kinds of the log's mission events, in order, and its summary (the log opens as written:
    no recovery needed)."""
    with LogReader(tmp_path / "flight.mcap") as r:
        return [e["kind"] for e in r.records("/mission/events")], r.summary


def test_ctrl_c_lands_waits_for_the_disarm_and_keeps_the_log(
    ardupilot_2x: FirmwareProcess, gcs: GroundStation, procs: Callable[[list[str]], Proc], tmp_path: Path
) -> None:
    run = start_flight(procs, ardupilot_2x, gcs, tmp_path)
    gcs.pump(1.0)
    assert gcs.armed is True
    run.popen.send_signal(signal.SIGINT)
    code, s = finished(run, tmp_path)
    assert code == 1 and s["outcome"] == "aborted" and "interrupted" in s["reason"], s
    assert s["link"]["failsafe"]["cause"] == "interrupt" and s["link"]["failsafe"]["action"] == "land"
    assert s["landed"] is True, (s, run.out)
    assert gcs.pump(5.0, lambda: gcs.armed is False), "the runner said landed, the autopilot is still armed"
    kinds, logged = log_event_kinds(tmp_path)
    assert logged is not None and logged["landed"] is True
    assert kinds.index("failsafe") < kinds.index("landed")


def test_stream_stopped_the_autopilot_holds_then_the_runner_lands(
    ardupilot_2x: FirmwareProcess, gcs: GroundStation, procs: Callable[[list[str]], Proc], tmp_path: Path
) -> None:
    run = start_flight(procs, ardupilot_2x, gcs, tmp_path)
    gcs.pump(1.0)
    frozen_s = 2.0 * GUID_TIMEOUT_S / SPEEDUP  # twice GUID_TIMEOUT of vehicle time
    run.popen.send_signal(signal.SIGSTOP)
    t_stop = time.monotonic()
    try:
        gcs.pump(frozen_s)
    finally:
        run.popen.send_signal(signal.SIGCONT)
    held = gcs.positions_between(t_stop, t_stop + frozen_s)
    assert len(held) > 10, "no position from the autopilot while the stream was stopped"
    _, n0, e0, d0 = held[0]
    drift = max(math.hypot(n - n0, e - e0) for _, n, e, _ in held)
    sink = max(abs(d - d0) for _, _, _, d in held)
    # ArduPilot levels the vehicle with a zero climb rate after GUID_TIMEOUT (GUIDED_NOGPS has no
    # position hold): no climb, no sink, and it coasts at most at the speed it had (cruise, 0.5 m/s)
    coast_m = CRUISE_SPEED_M_S * frozen_s * SPEEDUP + 0.5
    assert gcs.armed is True and sink < 0.3 and drift < coast_m, (sink, drift, coast_m)
    code, s = finished(run, tmp_path)
    assert code == 1 and s["outcome"] == "aborted", s
    assert s["link"]["failsafe"]["cause"] in ("loop_stall", "watchdog", "stale_state"), s["link"]
    assert s["link"]["failsafe"]["action"] == "land" and s["landed"] is True, s
    assert gcs.pump(5.0, lambda: gcs.armed is False)


def test_pilot_take_over_leaves_the_vehicle_to_the_pilot(
    ardupilot_2x: FirmwareProcess, gcs: GroundStation, procs: Callable[[list[str]], Proc], tmp_path: Path
) -> None:
    run = start_flight(procs, ardupilot_2x, gcs, tmp_path)
    gcs.set_mode("BRAKE")
    code, s = finished(run, tmp_path)
    assert code == 1 and s["outcome"] == "aborted" and "take-over" in s["reason"], s
    assert s["link"]["failsafe"]["cause"] == "takeover" and s["link"]["failsafe"]["action"] == "none"
    assert s["landed"] is False  # the pilot has it: the runner commanded nothing
    assert gcs.pump(3.0, lambda: gcs.mode == ARDUCOPTER_MODES["BRAKE"]), gcs.mode  # still the pilot's mode
    gcs.set_mode("LAND")
    assert gcs.wait_disarmed(60.0), "the pilot's landing did not end disarmed"


def test_the_ground_stations_heartbeat_lost_alone_is_arducopters_gcs_failsafe_and_it_lands(
    ardupilot_2x: FirmwareProcess, gcs: GroundStation, procs: Callable[[list[str]], Proc], tmp_path: Path
) -> None:
    """The runner's heartbeats stop at the start of goto_pick while its setpoints go on (the
    runner's fault injection). ArduCopter counts only the heartbeats of SYSID_MYGCS as the ground
    station's (a setpoint does not reset its GCS failsafe): after FS_GCS_TIMEOUT it lands
    (FS_GCS_ENABLE 5, set by --configure). The runner reads the switch to LAND as the autopilot's
    failsafe, stops streaming, commands nothing and watches the landing to the disarm."""
    run = start_flight(procs, ardupilot_2x, gcs, tmp_path, extra=("--inject-fault", "gcs-heartbeat-loss@goto_pick"))
    code, s = finished(run, tmp_path)
    assert code == 1 and s["outcome"] == "aborted", s
    fired = s["link"]["failsafe"]
    assert fired["cause"] == "autopilot_failsafe" and fired["action"] == "none" and fired["mode"] == "LAND", fired
    assert s["landed"] is True, (s, run.out)
    assert gcs.pump(5.0, lambda: gcs.armed is False), "the runner said landed, the autopilot is still armed"
    with LogReader(tmp_path / "flight.mcap") as r:
        records = list(r.records("/mission/events"))
    injected = next(e for e in records if e["kind"] == "notice" and "fault injected" in e["data"]["message"])
    trip = next(e for e in records if e["kind"] == "failsafe")
    # FS_GCS_TIMEOUT (5 s of vehicle time) from the last heartbeat, sent up to 1 s of host time
    # (SPEEDUP s of vehicle time) before the injection
    waited = trip["t"] - injected["t"]
    assert FS_GCS_TIMEOUT_S - SPEEDUP - 0.2 <= waited <= FS_GCS_TIMEOUT_S + 1.0, (waited, run.out)
    # the stream ran to the failsafe: no loop stall, no stale state, and ArduPilot never fell back
    # on its setpoint timeout (GUID_TIMEOUT) before it
    assert s["link"]["late_tick_fraction"] < 0.05, s["link"]


def test_low_battery_lands(
    ardupilot_2x: FirmwareProcess, gcs: GroundStation, procs: Callable[[list[str]], Proc], tmp_path: Path
) -> None:
    assert gcs.pump(5.0, lambda: gcs.consumed_mah is not None), "no BATTERY_STATUS from SITL"
    assert gcs.consumed_mah is not None
    # 30 % left at arming (above the mission's battery_min 0.2); the flight drains the rest
    capacity = max(gcs.consumed_mah / 0.7, 20.0)
    gcs.set_param("BATT_CAPACITY", capacity)
    gcs.pump(1.0)
    run = start_flight(procs, ardupilot_2x, gcs, tmp_path)
    code, s = finished(run, tmp_path, 180.0)
    assert code == 1 and s["link"]["failsafe"] is not None, s
    assert s["link"]["failsafe"]["cause"] == "battery" and s["link"]["failsafe"]["action"] == "land", s["link"]
    assert s["landed"] is True
    gcs.set_param("BATT_CAPACITY", 3300.0)


@pytest.mark.parametrize("confirmation", ["auto", "lift"])
def test_without_a_load_the_lift_check_reports_the_grasp_missed_and_lands_at_home(
    ardupilot_2x: FirmwareProcess, gcs: GroundStation, procs: Callable[[list[str]], Proc], tmp_path: Path,
    confirmation: str,
) -> None:
    run = start_flight(procs, ardupilot_2x, gcs, tmp_path, {"grasp_confirmation": confirmation})
    home = yaml.safe_load((tmp_path / "mission.yaml").read_text(encoding="utf-8"))["world"]["home"]
    code, s = finished(run, tmp_path)
    assert code == 1 and s["outcome"] == "aborted" and "grasp of 'block' failed" in s["reason"], s
    assert s["objects"][0]["placed"] is False and s["objects"][0]["grasp_attempts"] == 1
    assert any("grasp check by lifting" in line and "missed" in line for line in run.out), run.out
    assert s["landed"] is True and s["link"]["failsafe"] is None
    assert gcs.pump(5.0, lambda: gcs.armed is False)
    _, north, east, _ = gcs.positions[-1]
    assert math.hypot(east - home[0], north - home[1]) < 0.3, (east, north, home)
