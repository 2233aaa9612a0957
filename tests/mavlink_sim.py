"""What the MAVLink tests share: the sim vehicle over loopback UDP (127.0.0.1, free ports) at 4x
real time, the pymavlink backend connected to it, a minimal altitude-hold law to get it into the
air, and a loop that runs a vehicle action to its outcome. The fixtures built on them (``sim``,
``connect``, ``no_leftover_threads``) are in ``conftest.py``."""

from __future__ import annotations

import socket
import time
from collections.abc import Callable

from aeromanip.controller.types import Command, VehicleState
from aeromanip.controller.vec3 import cross
from aeromanip.vehicles.mavlink.backend import MavlinkBackend
from aeromanip.vehicles.mavlink.mission_vehicle import MissionVehicle
from aeromanip.vehicles.vehicle import ActionOutcome, VehicleAction

MASS = 1.442 + 0.35  # quadrotor + empty gripper (the default VehicleParams)
LENGTH = 0.35
G = 9.81
SPEED = 4.0  # the sim vehicle runs at 4x real time; the loop paces on the vehicle's clock
AUTOPILOTS = ["ardupilot", "px4"]


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def wait_for(predicate: Callable[[], bool], timeout: float) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(0.01)
    return predicate()


def altitude_hold(z_target: float) -> Callable[[float, VehicleState], Command]:
    """Level, hold altitude: enough of a controller to get the vehicle into the air."""

    def law(_t: float, s: VehicleState) -> Command:
        r = s.thrust_dir
        acc = 2.5 * (z_target - s.quad_pos[2]) - 2.5 * s.quad_vel[2]
        rate = cross(r, (0.0, 0.0, 1.0))
        return Command(MASS * (G + acc) / max(r[2], 0.5), (4.0 * rate[0], 4.0 * rate[1], 0.0))

    return law


def fly(v: MavlinkBackend, seconds: float, law: Callable[[float, VehicleState], Command], rate_hz: float = 50.0) -> int:
    """Run ``law`` for ``seconds`` of vehicle time at ``rate_hz`` (vehicle clock); returns ticks."""
    end = v.time + seconds
    next_t = v.time
    ticks = 0
    while (now := v.time) < end:
        v.apply(law(now, v.sample().state))
        ticks += 1
        next_t += 1.0 / rate_hz
        pause = (next_t - v.time) / v.time_scale
        if pause > 0:
            time.sleep(pause)
    return ticks


def run_action(v: MavlinkBackend, action: VehicleAction, hold: Command | None = None,
               timeout: float = 10.0) -> tuple[ActionOutcome, int]:
    """Start ``action`` on ``v`` as a Vehicle and poll it to its outcome at 50 Hz (vehicle time),
    applying ``hold`` at every tick meanwhile (the loop goes on); returns the outcome and the
    number of ticks the loop ran while the action was pending."""
    mv = MissionVehicle(v)
    mv.start_action(action)
    ticks = 0
    deadline = time.monotonic() + timeout
    while (outcome := mv.action_outcome()) is None:
        assert time.monotonic() < deadline, f"{action.kind.value}: no outcome within {timeout:g} s"
        if hold is not None:
            mv.apply(hold)
        mv.advance(0.02)
        ticks += 1
    return outcome, ticks


def take_off(v: MavlinkBackend, z: float = 1.0, seconds: float = 4.0, ground_limit_s: float = 20.0) -> None:
    """Arm, fly the backend's ground phase until lift-off (at most ``ground_limit_s``), then
    ``seconds`` of an altitude hold at ``z``."""
    hover = Command(0.0, (0.0, 0.0, 0.0))
    v.enter_control_mode(hover)
    v.arm()
    end = v.time + ground_limit_s
    while v.in_ground_phase and v.time < end:
        fly(v, 0.1, altitude_hold(z))
    assert not v.in_ground_phase, "no lift-off"
    fly(v, seconds, altitude_hold(z))


