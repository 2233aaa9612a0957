"""Starting the real firmware: ports of a free instance, PX4's command links, one-line refusals,
and (``-m sitl``) each firmware booting to the point where it talks MAVLink to our link."""

from __future__ import annotations

import os
import socket
import time
from pathlib import Path

import pytest
from aeromanip.vehicles.mavlink.link import MavlinkLink
from aeromanip.vehicles.sitl import SitlError, free_instance, px4_bin_farm, start_ardupilot, start_px4


def test_free_instance_skips_an_instance_whose_port_is_taken() -> None:
    base = 47000
    first = free_instance(((base, socket.SOCK_STREAM),), 10, first=1, last=5)
    with socket.socket() as s:
        s.bind(("127.0.0.1", base + 10 * first))
        s.listen()
        assert free_instance(((base, socket.SOCK_STREAM),), 10, first=1, last=5) > first


def test_px4_bin_farm_links_every_module_command(tmp_path: Path) -> None:
    root = tmp_path / "px4"
    (root / "bin").mkdir(parents=True)
    exe = root / "bin" / "px4"
    exe.write_text("#!/bin/sh\necho px4\n")
    exe.chmod(0o755)
    (root / "bin" / "px4-param").write_text("px4")  # a link flattened to a text file naming px4
    (root / "bin" / "px4-alias.sh").write_text("#!/bin/sh\n# aliases\n")
    farm = px4_bin_farm(root, tmp_path / "farm")
    assert (farm / "px4").resolve() == exe.resolve()
    assert (farm / "px4-param").is_symlink() and (farm / "px4-param").resolve() == exe.resolve()
    assert not (farm / "px4-alias.sh").is_symlink() and "aliases" in (farm / "px4-alias.sh").read_text()


def test_refusals_are_one_line(tmp_path: Path) -> None:
    with pytest.raises(SitlError, match="not an executable ArduPilot SITL binary"):
        start_ardupilot(tmp_path / "nothing")
    with pytest.raises(SitlError, match="not a PX4 SITL folder"):
        start_px4(tmp_path)


def _heartbeat(url: str, timeout_s: float) -> object | None:
    link = MavlinkLink(url)
    try:
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            msg = link.recv(0.5)
            if msg is not None and msg.get_type() == "HEARTBEAT" and msg.type != 6:  # not a GCS
                return msg
        return None
    finally:
        link.close()


@pytest.mark.sitl
def test_ardupilot_sitl_boots_and_talks_mavlink(ardupilot_binary: Path, ardupilot_defaults: list[Path]) -> None:
    with start_ardupilot(ardupilot_binary, defaults=ardupilot_defaults) as fw:
        assert fw.wait_console("Waiting for connection", 30), fw.console_text()[-2000:]
        hb = _heartbeat(fw.mavlink_url, 30.0)
        assert hb is not None, fw.console_text()[-2000:]
        assert hb.autopilot == 3  # MAV_AUTOPILOT_ARDUPILOTMEGA
        pid = fw.pid
    assert fw.process.poll() is not None and not fw.workdir.exists()
    with pytest.raises(ProcessLookupError):
        os.kill(pid, 0)


@pytest.mark.sitl
def test_px4_sitl_boots_and_talks_mavlink(px4_root: Path) -> None:
    with start_px4(px4_root) as fw:
        assert fw.wait_console("Ready for takeoff", 90), fw.console_text()[-2000:]
        hb = _heartbeat(fw.mavlink_url, 30.0)
        assert hb is not None, fw.console_text()[-2000:]
        assert hb.autopilot == 12  # MAV_AUTOPILOT_PX4
        assert hb.get_srcSystem() == fw.instance + 1  # PX4 SITL: MAV_SYS_ID = instance + 1
    assert fw.process.poll() is not None and not fw.workdir.exists()
