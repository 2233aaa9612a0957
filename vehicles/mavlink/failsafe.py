"""The per-tick failsafe monitor of a MAVLink flight.

:meth:`FailsafeMonitor.check` runs at every control tick, in this order: Ctrl-C
(:meth:`FailsafeMonitor.interrupt`), the backend's watchdog, the autopilot's own failsafe (the
vehicle left the commanded mode while its HEARTBEAT says a failsafe is in progress, or for one of
the modes its failsafes land in: ArduCopter's LAND on a lost ground-station heartbeat, PX4's Hold
for COM_FAIL_ACT_T before its action), a pilot take-over (the vehicle left the commanded mode for any other
mode), a stale state, a stalled loop (host time between two checks), the
quadrotor or the link tip outside the geofence box, the battery below its minimum. Nothing is
checked while a landing runs (the autopilot has the vehicle; Ctrl-C still counts). Before
lift-off (the backend's ground phase) the box has no floor: the vehicle stands on the ground
(arming checked it inside the box), so a position below the floor is the estimate drifting
(PX4 SIH's EKF2 sank 0.6 m on the ground within 3 s of arming); the walls and the ceiling hold.

On the first cause found it stops the setpoint stream and commands the safe action (after a
take-over or the autopilot's failsafe: nothing, the pilot or the autopilot has the vehicle; the
runner then watches the autopilot's landing to the disarm), and returns a :class:`FailsafeTrip`; the trip is
latched: every later check returns it again without commanding anything. The limits are plain
numbers; the mission layer builds them from its mission file and turns a trip into its own event.
"""

from __future__ import annotations

import enum
import math
import time
from collections.abc import Callable
from dataclasses import dataclass

from aeromanip.controller.types import VehicleState
from aeromanip.controller.vec3 import Vec3
from aeromanip.vehicles.mavlink.backend import SafeAction
from aeromanip.vehicles.mavlink.mission_vehicle import MissionVehicle

AUTOPILOT_TEXT_WINDOW_S = 1.0
"""The STATUSTEXTs of the last this many host seconds go into an autopilot failsafe's reason
(ArduCopter says why: "GCS Failsafe" and the like)."""


class FailsafeCause(enum.Enum):
    INTERRUPT = "interrupt"
    WATCHDOG = "watchdog"
    AUTOPILOT = "autopilot_failsafe"
    TAKEOVER = "takeover"
    STALE_STATE = "stale_state"
    LOOP_STALL = "loop_stall"
    GEOFENCE = "geofence"
    BATTERY = "battery"


@dataclass(frozen=True)
class FailsafeLimits:
    """max_state_age_s: host seconds since the older of position and attitude arrived;
    loop_stall_s: host seconds between two checks; battery_min: fraction 0..1; geofence_min /
    geofence_max: the box corners in the world frame [m]; safe_action: what a failsafe commands;
    tip_floor: the link tip's floor [m, world z] (the mission's, a fence floor at the ground less
    an allowance for a gripper resting on it; None: the fence's floor)."""

    max_state_age_s: float
    loop_stall_s: float
    battery_min: float
    geofence_min: Vec3
    geofence_max: Vec3
    safe_action: SafeAction
    tip_floor: float | None = None

    def __post_init__(self) -> None:
        for name in ("max_state_age_s", "loop_stall_s"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"{name}: expected a positive time in seconds, got {value!r}")
        if not 0.0 <= self.battery_min <= 1.0:
            raise ValueError(f"battery_min: expected a fraction in [0, 1], got {self.battery_min!r}")
        if not all(lo <= hi for lo, hi in zip(self.geofence_min, self.geofence_max, strict=True)):
            raise ValueError(f"geofence: min {self.geofence_min} is not below max {self.geofence_max}")

    def inside(self, p: Vec3, floor: bool = True, tip: bool = False) -> bool:
        """Whether ``p`` is inside the geofence box (the faces count as inside); ``floor`` False:
        below the box's floor counts as inside (a vehicle standing on the ground); ``tip``: ``p`` is
        the link tip, whose floor is ``tip_floor`` when one is set."""
        lo_z = -math.inf if not floor else (
            self.tip_floor if tip and self.tip_floor is not None else self.geofence_min[2])
        lows = (self.geofence_min[0], self.geofence_min[1], lo_z)
        return all(lo <= x <= hi for lo, x, hi in zip(lows, p, self.geofence_max, strict=True))


@dataclass(frozen=True)
class FailsafeTrip:
    """A failsafe that fired: the ``cause``, a one-line ``reason``, the ``action`` commanded (None:
    none, the pilot has the vehicle), the one-line ``result`` of commanding it, and measured
    figures as (name, value) pairs (``details``, e.g. ``("age_s", 0.31)``)."""

    cause: FailsafeCause
    reason: str
    action: SafeAction | None
    result: str
    details: tuple[tuple[str, float | str], ...] = ()


class FailsafeMonitor:
    """The per-tick check (see the module docstring). ``clock``: host seconds (monotonic)."""

    def __init__(self, vehicle: MissionVehicle, limits: FailsafeLimits,
                 clock: Callable[[], float] = time.monotonic) -> None:  # fmt: skip
        self.vehicle = vehicle
        self.limits = limits
        self.clock = clock
        self.interrupted = False
        self.tripped: FailsafeTrip | None = None
        self._last_check: float | None = None

    def interrupt(self, _signum: int = 0, _frame: object = None) -> None:
        """SIGINT handler: the next check fails safe (a second Ctrl-C raises KeyboardInterrupt)."""
        if self.interrupted:
            raise KeyboardInterrupt
        self.interrupted = True

    def check(self, state: VehicleState) -> FailsafeTrip | None:
        """None while all is well; else the (latched) trip, the action already commanded."""
        if self.tripped is not None:
            return self.tripped
        found = self._cause(state)
        if found is None:
            return None
        cause, reason, details = found
        backend = self.vehicle.backend
        if cause is FailsafeCause.TAKEOVER:
            backend.stop_stream()  # the pilot has the vehicle: no further command
            action, result = None, "stream stopped; the pilot has control"
        elif cause is FailsafeCause.AUTOPILOT:
            backend.stop_stream()  # the autopilot is landing it: commanding anything would fight it
            action, result = None, "stream stopped; the autopilot has the vehicle"
        else:
            action = self.limits.safe_action
            result = backend.failsafe(action)
        self.tripped = FailsafeTrip(cause, reason, action, result, details)
        return self.tripped

    def _cause(self, state: VehicleState) -> tuple[FailsafeCause, str, tuple[tuple[str, float | str], ...]] | None:
        v, lim = self.vehicle, self.limits
        now = self.clock()
        gap = None if self._last_check is None else now - self._last_check
        self._last_check = now
        if self.interrupted:
            return FailsafeCause.INTERRUPT, "interrupted (Ctrl-C)", ()
        if v.landing:
            return None  # the autopilot lands on its own; the loop only waits for the disarm
        h = v.backend.health()
        if h.watchdog is not None:
            return FailsafeCause.WATCHDOG, h.watchdog, ()
        if h.takeover is not None and (h.autopilot_failsafe or h.mode in v.backend.profile.failsafe_modes):
            texts = "; ".join(v.backend.statustexts_since(time.monotonic() - AUTOPILOT_TEXT_WINDOW_S))
            said = f" (it said: {texts})" if texts else ""
            return FailsafeCause.AUTOPILOT, f"autopilot failsafe: {h.takeover}{said}", (("mode", h.mode),)
        if h.takeover is not None:
            return FailsafeCause.TAKEOVER, f"pilot take-over: {h.takeover}", (("mode", h.mode),)
        s = v.last_sample
        if s is not None and s.age_s > lim.max_state_age_s:
            return (FailsafeCause.STALE_STATE, f"state {s.age_s:.2f} s old (limit {lim.max_state_age_s:g} s)",
                    (("age_s", s.age_s),))  # fmt: skip
        if gap is not None and gap > lim.loop_stall_s:
            return (FailsafeCause.LOOP_STALL, f"control loop stalled for {gap:.2f} s (limit {lim.loop_stall_s:g} s)",
                    (("gap_s", gap),))  # fmt: skip
        standing = v.backend.in_ground_phase
        for what, p, tip in (("quadrotor", state.quad_pos, False), ("link tip", state.load_pos, True)):
            if not lim.inside(p, floor=not standing, tip=tip):
                return FailsafeCause.GEOFENCE, f"{what} at ({p[0]:.2f}, {p[1]:.2f}, {p[2]:.2f}) m left the geofence", ()
        if h.battery_fraction is not None and h.battery_fraction < lim.battery_min:
            return (FailsafeCause.BATTERY, f"battery at {100 * h.battery_fraction:.0f} %, below the minimum "
                    f"{100 * lim.battery_min:.0f} %", (("fraction", h.battery_fraction),))  # fmt: skip
        return None
