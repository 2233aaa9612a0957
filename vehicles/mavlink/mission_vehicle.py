"""A MAVLink backend as a :class:`aeromanip.vehicles.vehicle.Vehicle`: what the mission loop flies.

- ``time`` is the vehicle's clock; ``advance(dt)`` waits until ``dt`` of it has passed since the
  previous tick's deadline (re-anchored when more than three periods behind), so a sim vehicle
  running faster than real time paces the loop.
- ``apply`` sends the setpoint; ``applied_command`` is what went over the wire (the thrust after
  the normalised clamp, no joint torque), None once the stream is stopped.
- Actions never block: ``start_action`` sends the command and returns, the loop goes on
  streaming, and ``action_outcome()`` (polled every tick; it also retransmits a command whose
  ACK is late) reports completion:

  - GRASP: the DO_GRIPPER grab ACK accepted and, where the vehicle reports a gripper state,
    that state HOLDING (CLOSED_EMPTY is a miss); without a reported state the accepted ACK is
    the success (the mission confirms by lifting).
  - RELEASE: the ACK accepted and, with a reported state, OPEN.
  - LAND: the stream handed over to the autopilot, MAV_CMD_NAV_LAND (else the land mode)
    accepted, then the vehicle disarmed (touched down). A refused landing fails at once.

  A reported state that does not settle within ``GRIPPER_SETTLE_S`` of the ACK decides with
  what it says then. SET_LOAD_MASS is the simulator's alone (a ValueError here).
"""

from __future__ import annotations

import math
import statistics
import time
from collections import deque

from aeromanip.controller.types import Command, VehicleState
from aeromanip.controller.vec3 import ZERO
from aeromanip.vehicles.mavlink.backend import GRIPPER_SETTLE_S, LandingCommand, MavlinkBackend, VehicleError
from aeromanip.vehicles.mavlink.commands import result_text
from aeromanip.vehicles.mavlink.link import LinkError, mavlink
from aeromanip.vehicles.mavlink.telemetry import GripperState, StateSample
from aeromanip.vehicles.vehicle import ActionKind, ActionOutcome, VehicleAction

REANCHOR_PERIODS = 3.0
"""A tick this many periods late restarts the pacing from now (rather than racing to catch up)."""


class GripperOperation:
    """DO_GRIPPER grab or release, polled to its outcome (see the module docstring)."""

    def __init__(self, backend: MavlinkBackend, grab: bool) -> None:
        self.backend = backend
        self.grab = grab
        self.started = time.monotonic()
        action = mavlink.GRIPPER_ACTION_GRAB if grab else mavlink.GRIPPER_ACTION_RELEASE
        self._handle = backend.send_command(mavlink.MAV_CMD_DO_GRIPPER, (1.0, float(action)))
        self._accepted_at: float | None = None

    def poll(self) -> tuple[bool, str] | None:
        """None while it runs; then (success, one-line detail)."""
        b = self.backend
        verb = "grab" if self.grab else "release"
        if self._accepted_at is None:
            st = b.poll_command(self._handle)
            if not st.final:
                return None
            if not st.accepted:
                why = "no COMMAND_ACK" if st.result is None else result_text(st.result)
                return False, f"gripper {verb}: {why}"
            self._accepted_at = time.monotonic()
        if b.gripper_state is None:
            return True, f"gripper {verb} accepted (the vehicle reports no gripper state)"
        final = (GripperState.HOLDING, GripperState.CLOSED_EMPTY) if self.grab else (GripperState.OPEN,)
        reported = b.gripper_state_since(self.started)
        if reported not in final:
            if time.monotonic() - self._accepted_at < GRIPPER_SETTLE_S:
                return None
            reported = b.gripper_state
        wanted = GripperState.HOLDING if self.grab else GripperState.OPEN
        name = "none" if reported is None else reported.name.lower()
        return reported == wanted, f"gripper {verb}: {name}"


class LandingOperation:
    """The autopilot's landing, polled until the vehicle disarms (see the module docstring)."""

    def __init__(self, backend: MavlinkBackend) -> None:
        self.backend = backend
        self._command = LandingCommand(backend)

    def poll(self) -> tuple[bool, str] | None:
        accepted = self._command.poll()
        if accepted is None:
            return None
        if not accepted:
            return False, f"landing refused ({self._command.detail})"
        if self.backend.health().armed:
            return None
        return True, "landed and disarmed"


Operation = GripperOperation | LandingOperation


class MissionVehicle:
    """A MAVLink backend behind the Vehicle interface (see the module docstring)."""

    def __init__(self, backend: MavlinkBackend) -> None:
        self.backend = backend
        self.last_sample: StateSample | None = None
        """The sample the latest :meth:`state` returned (its age is a failsafe check)."""
        self._applied: Command | None = None
        self._next_t: float | None = None
        self._action: VehicleAction | None = None
        self._operation: Operation | None = None
        self._landing = False
        self._land_z: float | None = None
        self._max_z_after_land = -math.inf
        self.ticks: deque[tuple[float, float]] = deque(maxlen=200000)
        """(host monotonic, vehicle) time of every setpoint sent (for the loop rate and jitter)."""
        self.reanchors = 0

    # -- Vehicle -------------------------------------------------------------------------------
    @property
    def time(self) -> float:
        return self.backend.time

    def sample(self) -> StateSample:
        """The latest state with its timing (kept as :attr:`last_sample`); after the land command,
        the highest altitude seen since (:attr:`climb_after_land_m`)."""
        self.last_sample = self.backend.sample()
        if self._land_z is not None:
            z = self.last_sample.state.quad_pos[2]
            self._max_z_after_land = max(self._max_z_after_land, z)
        return self.last_sample

    @property
    def climb_after_land_m(self) -> float | None:
        """How far [m] the vehicle rose above its altitude at the land command (None: no landing)."""
        if self._land_z is None:
            return None
        return max(0.0, self._max_z_after_land - self._land_z)

    def state(self) -> VehicleState:
        return self.sample().state

    @property
    def applied_command(self) -> Command | None:
        return self._applied

    @property
    def reports_gripper_state(self) -> bool:
        return self.backend.gripper_state is not None

    def apply(self, command: Command) -> None:
        b = self.backend
        b.apply(command)
        if not b.streaming:
            self._applied = None
            return
        cal = b.calibration
        sent = b.sent_thrust_norm
        thrust = cal.to_newtons(sent if sent is not None else cal.to_normalised(command.thrust))
        # the ground phase sends its own thrust with the attitude the vehicle stands at, not the command
        self._applied = Command(thrust, command.quad_rate if b.sent_command_rates else ZERO, ZERO)
        self.ticks.append((time.monotonic(), b.time))

    def advance(self, duration: float) -> None:
        """Wait until ``duration`` of vehicle time has passed since the previous tick's deadline."""
        b = self.backend
        now = b.time
        if self._next_t is None or now - self._next_t > REANCHOR_PERIODS * duration:
            if self._next_t is not None:
                self.reanchors += 1
            self._next_t = now
        self._next_t += duration
        while (left := self._next_t - b.time) > 0.0:
            # never more than one period per sleep: a clock rate that is briefly wrong must not
            # stall the stream (the autopilot drops a stream that pauses for COM_OF_LOSS_T)
            time.sleep(min(left / max(b.time_scale, 1e-3), duration))

    def start_action(self, action: VehicleAction) -> None:
        if self._action is not None:
            raise RuntimeError(f"{action.kind.value}: the {self._action.kind.value} action has not finished")
        if action.kind is ActionKind.GRASP or action.kind is ActionKind.RELEASE:
            self._operation = GripperOperation(self.backend, action.kind is ActionKind.GRASP)
        elif action.kind is ActionKind.LAND:
            self._landing = True
            if self.last_sample is not None:
                self._land_z = self._max_z_after_land = self.last_sample.state.quad_pos[2]
            self._operation = LandingOperation(self.backend)
        else:
            raise ValueError(f"{action.kind.value}: a MAVLink vehicle changes its mass only through its gripper")
        self._action = action

    def action_outcome(self) -> ActionOutcome | None:
        action, operation = self._action, self._operation
        if action is None or operation is None:
            return None
        found = operation.poll()
        if found is None:
            return None
        self._action = self._operation = None
        return ActionOutcome(action, found[0], found[1])

    def close(self) -> None:
        self.backend.close()

    # -- for the failsafes and the summary -----------------------------------------------------
    def await_autopilot_landing(self, timeout_s: float, poll_s: float = 0.1) -> float | None:
        """After a failsafe has handed the vehicle to the autopilot's landing: watch it (state
        samples, for :attr:`climb_after_land_m` from the altitude now) until it disarms. Returns the
        host seconds waited when it disarmed, None when it is still armed after ``timeout_s`` or the
        link failed (the autopilot keeps the vehicle either way)."""
        start = time.monotonic()
        self._landing = True
        if self._land_z is None and self.last_sample is not None:
            self._land_z = self._max_z_after_land = self.last_sample.state.quad_pos[2]
        while time.monotonic() - start < timeout_s:
            try:
                self.sample()
                if not self.backend.health().armed:
                    return time.monotonic() - start
            except (VehicleError, LinkError):
                return None
            time.sleep(poll_s)
        return None

    @property
    def landing(self) -> bool:
        """A landing was started: the autopilot has the vehicle (the loop only waits for the disarm)."""
        return self._landing

    def loop_figures(self) -> dict[str, float]:
        """The control loop as flown: rate [Hz of vehicle time], median and jitter (std) of the
        tick interval [ms of vehicle time], share of ticks later than 1.5 periods."""
        ticks = list(self.ticks)
        if len(ticks) < 3:
            return {}
        vt = [v for _, v in ticks]
        gaps = [b - a for a, b in zip(vt, vt[1:], strict=False)]
        median = statistics.median(gaps)
        figures = {"loop_rate_hz": (len(vt) - 1) / (vt[-1] - vt[0]), "tick_interval_median_ms": 1e3 * median,
                   "tick_interval_jitter_ms": 1e3 * statistics.pstdev(gaps),
                   "late_tick_fraction": sum(g > 1.5 * median for g in gaps) / len(gaps)}  # fmt: skip
        climb = self.climb_after_land_m
        if climb is not None:
            figures["climb_after_land_m"] = climb
        return figures
