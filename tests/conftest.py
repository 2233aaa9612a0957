"""Fixtures shared by the test modules.

- The real autopilot firmware for ``@pytest.mark.sitl`` tests, found through
  ``AEROMANIP_ARDUPILOT_SITL`` (the ``arducopter`` binary) and ``AEROMANIP_PX4_SITL`` (the PX4
  folder with ``bin/px4`` and ``etc/``).
- ``procs`` starts child processes of the installed CLI (``processes.Proc``) and stops them after
  the test.
- The MAVLink sim vehicle (helpers in ``mavlink_sim.py``): ``sim`` starts sim vehicles,
  ``connect`` connects the pymavlink backend to one, both cleaned up after the test;
  ``no_leftover_threads`` fails a test that leaves a MAVLink thread running (the MAVLink test
  modules use it for every test).
- The parallel runs' groups (pytest-xdist, ``--dist loadgroup``): the tests that fly in real
  time against our sim vehicle (MAVLink links, the live view, wall-clock pacing) share one group
  and so run one after the other on one worker; the flights of the real firmware (SITL, the
  bridge) are a second such group; every other module is a group of its own, so that its
  module-scoped fixtures are computed once.
"""

from __future__ import annotations

import os
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest
from aeromanip.vehicles.mavlink.backend import MavlinkConfig
from aeromanip.vehicles.mavlink.pymavlink_backend import MavlinkVehicle
from aeromanip.vehicles.simvehicle.server import SimVehicleConfig, SimVehicleServer
from aeromanip.vehicles.sitl import ARDUPILOT_ENV, PX4_ENV
from mavlink_sim import LENGTH, MASS, SPEED, free_port
from processes import Proc

REALTIME_PREFIXES = ("test_mavlink_", "test_bridge_protocols", "test_sitl_launch")
REALTIME_MODULES = frozenset({"test_logs_live", "test_logs_sigkill", "test_run_live"})
FIRMWARE_PREFIXES = ("test_sitl_flights", "test_sitl_failsafes", "test_bridge_sitl")
"""Flights of the real firmware: a group of their own, one after the other, beside the other
real-time group (the firmware keeps its own clock or steps in lockstep with the bridge, so a
second real-time test on the other core does not move its results; splitting the two groups
keeps the suite's wall time near half its serial time)."""


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    for item in items:
        module = item.path.stem
        if module.startswith(FIRMWARE_PREFIXES):
            group = "firmware"
        elif module in REALTIME_MODULES or module.startswith(REALTIME_PREFIXES):
            group = "realtime"
        else:
            group = module
        item.add_marker(pytest.mark.xdist_group(group))


def _firmware(env: str, what: str) -> Path:
    value = os.environ.get(env)
    if not value:
        pytest.skip(f"{env} is not set: no {what} SITL firmware to fly against")
    path = Path(value)
    if not path.exists():
        pytest.skip(f"{env}={value}: no such file or folder")
    return path


@pytest.fixture(scope="session")
def ardupilot_binary() -> Path:
    """The ArduPilot Copter SITL binary (``arducopter``)."""
    return _firmware(ARDUPILOT_ENV, "ArduPilot")


@pytest.fixture(scope="session")
def ardupilot_defaults(ardupilot_binary: Path) -> list[Path]:
    """The build's own ``copter.parm`` next to the binary, when there is one (ArduPilot's SITL
    test defaults)."""
    parm = ardupilot_binary.parent / "copter.parm"
    return [parm] if parm.exists() else []


@pytest.fixture(scope="session")
def px4_root() -> Path:
    """The PX4 SITL folder (``bin/px4``, ``etc/``)."""
    return _firmware(PX4_ENV, "PX4")


@pytest.fixture
def no_leftover_threads() -> Iterator[None]:
    yield
    deadline = time.monotonic() + 3.0
    names = ("sim-vehicle", "mavlink-reader", "mavlink-heartbeat", "mavlink-watchdog")
    while time.monotonic() < deadline:
        alive = [t.name for t in threading.enumerate() if t.name in names]
        if not alive:
            return
        time.sleep(0.05)
    pytest.fail(f"threads left running: {alive}")


@pytest.fixture
def sim() -> Iterator[Callable[..., tuple[SimVehicleServer, int]]]:
    servers: list[SimVehicleServer] = []

    def make(autopilot: str = "ardupilot", key: bytes | None = None, **kw: object) -> tuple[SimVehicleServer, int]:
        port = free_port()
        kw.setdefault("speed", SPEED)
        srv = SimVehicleServer(f"udpin:127.0.0.1:{port}", SimVehicleConfig(autopilot=autopilot, **kw), signing_key=key)
        servers.append(srv.start())
        return srv, port

    yield make
    for srv in servers:
        srv.stop()


@pytest.fixture
def connect() -> Iterator[Callable[..., MavlinkVehicle]]:
    vehicles: list[MavlinkVehicle] = []

    def make(port: int, **kw: object) -> MavlinkVehicle:
        kw.setdefault("connect_timeout_s", 5.0)
        v = MavlinkVehicle.connect(MavlinkConfig(f"udpout:127.0.0.1:{port}", mass_cal_kg=MASS, link_length_m=LENGTH,
                                                 **kw))  # fmt: skip
        vehicles.append(v)
        return v

    yield make
    for v in vehicles:
        v.close()


@pytest.fixture
def procs() -> Iterator[Callable[[list[str]], Proc]]:
    started: list[Proc] = []

    def start(args: list[str]) -> Proc:
        p = Proc(args)
        started.append(p)
        return p

    yield start
    for p in reversed(started):
        p.stop()
