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
    watchdog stopped the stream, with the reason); ``autopilot_failsafe``: the autopilot's HEARTBEAT
    says one of its own failsafes is in progress (system_status CRITICAL or EMERGENCY)."""

    heartbeat_age_s: float | None
    state_age_s: float | None
    mode: str
    armed: bool
    takeover: str | None
    battery_fraction: float | None
    battery_volts: float | None
    rejected_signature: int
    watchdog: str | None = None
    autopilot_failsafe: bool = False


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
    """The vehicle's clock seen from the host, from ONE stream's vehicle timestamps (the backends
    feed it the attitude stream's: ATTITUDE_QUATERNION.time_boot_ms, or MAVSDK's attitude stamp).

    Robust to what real links deliver (measured on PX4: ATTITUDE_TARGET re-sent with a frozen
    stamp, SCALED_PRESSURE ~190 ms late; on a loaded host any message can be late):

    - a stamp not newer than the newest one is ignored (a repeat, or a late arrival out of order);
      one more than ``REBOOT_BACKSTEP_S`` older restarts the clock (the vehicle rebooted);
    - the rate (vehicle seconds per host second) is the slope between the least delayed sample of
      each half of the last ``WINDOW_S`` seconds, clamped to [``MIN_SCALE``, ``MAX_SCALE``]: a late
      arrival lies below the line through the timely ones and never decides it;
    - "now" is the newest *least delayed* mapping: the largest ``v_i + (host - h_i) scale`` over
      the last ``FRESH_S`` seconds of samples, so a late sample does not drag the clock back,
      extrapolated (it keeps running when the stream stalls: the stale-state checks then fire);
    - with ``max_lead_s`` set (the autopilot profile's ``clock_max_lead_s``): never more than that
      ahead of the newest sample's own mapping ``v_n + (host - h_n) scale``. The least delayed
      mapping assumes a vehicle clock that keeps its rate or catches up after a stall (a real
      vehicle; ArduPilot's SITL, which runs flat out until it is back on schedule). A clock that
      slows and never makes the time up (PX4 in lockstep with our bridge, whose pacing restarts its
      schedule after a stall; rate 1 -> 0.5 in a test) left it up to 0.53 s ahead of the vehicle,
      which ``now()`` then held while the vehicle caught up: no setpoint for 0.55 s, the stall
      watchdog fired. Off (None) by default and for ArduPilot, whose SITL catches up (flown with
      the bound, its bridge flights' stale-state trips followed the host's load as they do without).

    ``now()`` never decreases. Not thread-safe: the owner locks."""

    WINDOW_S = 4.0
    FRESH_S = 1.0
    MIN_SCALE = 0.05
    MAX_SCALE = 100.0
    REBOOT_BACKSTEP_S = 1.0
    REFIT_S = 0.1
    """Host seconds between two fits of the rate and the freshest mapping (in between a new
    sample can only move the mapping forward)."""

    def __init__(self, max_lead_s: float | None = None) -> None:
        self.max_lead_s = max_lead_s
        """How far [s] the least delayed mapping may run ahead of the newest sample's (None: no bound)."""
        self._samples: deque[tuple[float, float]] = deque(maxlen=4000)
        self._t0 = time.monotonic()
        self._last = 0.0
        self._scale = 1.0
        self._offset: float | None = None
        """Vehicle time at host time 0 of the freshest mapping (``v - h * scale``)."""
        self.ignored = 0
        """Samples ignored as repeated or out of order."""
        self._fitted_at = -1e9

    def observe(self, host: float, vehicle_s: float) -> None:
        if self._samples:
            newest = self._samples[-1][1]
            if vehicle_s <= newest:
                if vehicle_s < newest - self.REBOOT_BACKSTEP_S:
                    self._samples.clear()  # a reboot: a new clock
                    self._offset, self._fitted_at = None, -1e9
                else:
                    self.ignored += 1
                    return
        self._samples.append((host, vehicle_s))
        while self._samples and host - self._samples[0][0] > self.WINDOW_S:
            self._samples.popleft()
        if self._offset is not None and host - self._fitted_at < self.REFIT_S:
            self._offset = max(self._offset, vehicle_s - self._scale * host)
            return
        self._fitted_at = host
        self._fit()

    def _fit(self) -> None:
        samples = self._samples
        h_last = samples[-1][0]
        span = h_last - samples[0][0]
        if span > 0.5 and len(samples) >= 4:
            mid = samples[0][0] + 0.5 * span
            early = [s for s in samples if s[0] <= mid]
            late = [s for s in samples if s[0] > mid]
            scale = self._scale
            ha, va = max(early, key=lambda s: s[1] - scale * s[0])
            hb, vb = max(late, key=lambda s: s[1] - scale * s[0])
            if hb - ha > 0.25:
                self._scale = min(self.MAX_SCALE, max(self.MIN_SCALE, (vb - va) / (hb - ha)))
        scale = self._scale
        fresh = [s for s in samples if h_last - s[0] <= self.FRESH_S]
        self._offset = max(v - scale * h for h, v in fresh)

    @property
    def scale(self) -> float:
        """Vehicle seconds per host second (1 until the stream has run for half a second)."""
        return self._scale

    def at(self, host: float) -> float:
        """Vehicle time at host time ``host`` (host seconds since creation before any sample)."""
        if self._offset is None:
            return host - self._t0
        mapped = self._offset + host * self._scale
        if self.max_lead_s is None:
            return mapped
        h_n, v_n = self._samples[-1]  # the newest never leaves the window; with an offset there is one
        return min(mapped, v_n + (host - h_n) * self._scale + self.max_lead_s)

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
