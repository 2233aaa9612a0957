"""What the tests against the real ArduPilot SITL share: the vehicle configured as the README tells
a user (the gripper on SERVO9, the hover throttle learned in LOITER: MOT_THST_HOVER 0.369 for the
``+`` frame, copter.parm ships 0.39; stock EKF parameters), booted until its EKF uses GPS."""

from __future__ import annotations

import time
from pathlib import Path

import pytest
from aeromanip.vehicles.mavlink.link import MavlinkLink
from aeromanip.vehicles.sitl import FirmwareProcess, start_ardupilot

GRIPPER = {"GRIP_ENABLE": 1, "GRIP_TYPE": 1, "SERVO9_FUNCTION": 28, "SIM_GRPS_ENABLE": 1, "SIM_GRPS_PIN": 9}
LEARNED_HOVER = {"MOT_THST_HOVER": 0.369}
EKF_READY_TEXT = "is using GPS"
"""ArduPilot's status text once EKF3 fuses GPS (``EKF3 IMU0 is using GPS``): the vehicle can arm."""


def wait_ekf_ready(fw: FirmwareProcess, timeout_s: float) -> bool:
    """Watch SITL's second serial port (5762 + 10 i) for the EKF's "using GPS" text."""
    link = MavlinkLink(f"tcp:127.0.0.1:{5762 + 10 * fw.instance}", system_id=254)
    try:
        end = time.monotonic() + timeout_s
        last_hb = 0.0
        while time.monotonic() < end:
            if time.monotonic() - last_hb > 1.0:
                link.send(link.gcs_heartbeat())
                last_hb = time.monotonic()
            msg = link.recv(0.2)
            if msg is not None and msg.get_type() == "STATUSTEXT" and EKF_READY_TEXT in str(msg.text):
                return True
        return False
    finally:
        link.close()


def boot_ardupilot(binary: Path, defaults: list[Path], speedup: float) -> FirmwareProcess:
    fw = start_ardupilot(binary, defaults=defaults, params={**GRIPPER, **LEARNED_HOVER}, speedup=speedup,
                         wait_for_connection=False)  # fmt: skip
    if not wait_ekf_ready(fw, 120.0 / speedup + 30.0):
        tail = fw.console_text()[-1500:]
        fw.stop()
        pytest.fail(f"ArduPilot SITL: the EKF did not start using GPS; console tail: {tail}")
    return fw
