"""What a MAVLink backend keeps of the vehicle's telemetry: values stamped on arrival, the state
sample in the controller's frame with its age, the vehicle's clock seen from the host, the
stream rates, health, and the gripper state the vehicle reports."""

from __future__ import annotations

import enum
import time
from collections import deque
from dataclasses import dataclass
from typing import Generic, TypeVar

from aeromanip.controller.types import VehicleState
from aeromanip.controller.vec3 import Vec3, cross, norm, scale, sub
from aeromanip.vehicles.mavlink.frames import (
    Quaternion,
    attitude_from_quaternion_ned_frd,
    body_frd_rate_to_world,
    ned_to_enu,
)


class GripperState(enum.IntEnum):
    """The gripper state a vehicle reports (NAMED_VALUE_INT "GRIPPER", the value)."""

    OPEN = 0
    CLOSING = 1
    CLOSED_EMPTY = 2
    HOLDING = 3


@dataclass(frozen=True)
class StateSample:
    """A state in the controller's frame with its timing: ``time_s`` the vehicle time at which
    the older of its two messages (position, attitude) arrived; ``age_s`` how long ago (host
    clock) that was; ``stale`` when older than ``MavlinkConfig.max_state_age_s``."""

    state: VehicleState
    time_s: float
    age_s: float
    position_age_s: float
    attitude_age_s: float
    stale: bool


@dataclass(frozen=True)
class Health:
    """The link and vehicle status the runner watches every tick. ``takeover``: the vehicle no
    longer flies our stream (a mode change from outside, or ``watchdog``: the backend's own
    watchdog stopped the stream, with the reason)."""

    heartbeat_age_s: float | None
    state_age_s: float | None
    mode: str
    armed: bool
    takeover: str | None
    battery_fraction: float | None
    battery_volts: float | None
    rejected_signature: int
    watchdog: str | None = None


T = TypeVar("T")


@dataclass(frozen=True)
class Stamped(Generic[T]):
    """A received value and its host arrival time [s, monotonic]."""

    value: T
    host: float


class RateMeter:
    """Arrival rate over the last second (over the arrivals' own span while it is shorter)."""

    def __init__(self) -> None:
        self._times: deque[float] = deque(maxlen=2000)

    def tick(self, t: float) -> None:
        self._times.append(t)

    def rate(self, now: float, window: float = 1.0) -> float:
        recent = [x for x in self._times if now - x <= window]
        if len(recent) < 2:
            return 0.0
        return (len(recent) - 1) / max(recent[-1] - recent[0], 1e-6)


class VehicleClock:
    """The vehicle's clock seen from the host: the latest vehicle timestamp of the attitude stream
    extrapolated at the observed rate (vehicle seconds per host second over the last few
    seconds), never decreasing. Not thread-safe: the owner locks."""

    def __init__(self) -> None:
        self._samples: deque[tuple[float, float]] = deque(maxlen=400)
        self._t0 = time.monotonic()
        self._last = 0.0

    def observe(self, host: float, vehicle_s: float) -> None:
        self._samples.append((host, vehicle_s))

    @property
    def scale(self) -> float:
        if len(self._samples) < 2 or self._samples[-1][0] - self._samples[0][0] <= 0.5:
            return 1.0
        (h0, v0), (h1, v1) = self._samples[0], self._samples[-1]
        return (v1 - v0) / (h1 - h0)

    def at(self, host: float) -> float:
        """Vehicle time at host time ``host`` (host seconds since creation before any sample)."""
        if not self._samples:
            return host - self._t0
        h1, v1 = self._samples[-1]
        return v1 + (host - h1) * self.scale

    def now(self) -> float:
        self._last = max(self._last, self.at(time.monotonic()))
        return self._last


def state_from_mavlink(
    pos_ned: Vec3,
    vel_ned: Vec3,
    q_ned_frd: Quaternion,
    rates_frd: Vec3,
    link_length_m: float,
    link_n_ned: Vec3 | None = None,
    link_w_ned: Vec3 | None = None,
) -> VehicleState:
    """The controller's state from MAVLink telemetry. Locked joint: the link along the thrust axis
    (``n = r``, turning with the body); with ``link_n_ned`` (load -> quadrotor, NED) and its
    angular velocity ``link_w_ned``, the reported link instead."""
    quad_pos, quad_vel = ned_to_enu(pos_ned), ned_to_enu(vel_ned)
    attitude = attitude_from_quaternion_ned_frd(q_ned_frd)
    n: Vec3 = (attitude[0][2], attitude[1][2], attitude[2][2])
    w = body_frd_rate_to_world(rates_frd, attitude)
    if link_n_ned is not None:
        n_raw = ned_to_enu(link_n_ned)
        size = norm(n_raw)
        if size > 0.5:
            n = scale(1.0 / size, n_raw)
            w = ned_to_enu(link_w_ned) if link_w_ned is not None else (0.0, 0.0, 0.0)
    load_pos = sub(quad_pos, scale(link_length_m, n))
    load_vel = sub(quad_vel, scale(link_length_m, cross(w, n)))
    return VehicleState(quad_pos, quad_vel, load_pos, load_vel, attitude)
