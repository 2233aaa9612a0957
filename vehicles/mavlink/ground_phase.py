"""The ground phase of a take-off over MAVLink: what goes out between arming and lift-off, when
the vehicle counts as lifted off, and the hover thrust it measured on the way. Pure functions of
the vehicle time, the measured height above the rest position and the climb rate; the backend
sends the thrust with an attitude quaternion (type_mask 7), never as body rates: the attitude the
vehicle stands at by its estimate (:func:`standing_attitude`).

Why not the controller's command: on the ground the mission's controller cannot move the
vehicle, so its position error and disturbance estimate wind up; ArduPilot integrates body rates
into its attitude target while the frame is held (it jumps at lift-off); and a thrust-scale error
of the hover calibration (ArduCopter SITL: stock MOT_THST_HOVER 0.39, true ~0.36) is only found
in the air. Instead, with ``h`` the hover calibration (normalised):

1. ``start_frac h`` while the motors spool up (``spool_s`` after arming), then a ramp of
   ``ramp_frac_per_s h`` per second, never above ``cap_frac h`` (a calibration up to that far too
   low still lifts off);
2. the rise onset: ``onset_m`` above the rest height. A rigid body at rest under a thrust ramp
   of ``r`` (normalised per second) rises ``(g r / h) t^3 / 6`` in the time ``t`` after the thrust
   passed its weight, so the thrust that balanced the weight is the thrust at the onset less
   ``r t_onset`` (:func:`onset_lag_s`): the measured hover thrust, whatever the calibration said;
3. from ``rise_sign_m`` on, the ramp slows to ``creep_frac_per_s h`` per second (a rising
   vehicle is already above its weight; a slow ramp goes on in case something still holds it);
4. lift-off: climbing at ``liftoff_speed_m_s`` or more (the thrust is then the measured hover
   thrust: the vehicle flies close to unaccelerated, as the reference it is handed to starts,
   and is not pushed further) once the climb rate
   has changed by less than ``settled_acc_m_s2`` for ``settle_s`` (nothing yanks the vehicle any
   more: neither a ground that held it nor an estimate still catching up with a release), or
   ``liftoff_rise_m`` above the rest height. The
   mission's controller takes over there, its reference starting at the measured position and
   velocity and its disturbance estimate at the measured hover thrust.

Before any of these tests the thrust must reach ``floor_frac h`` (the ground floor): below it the
vehicle counts as standing whatever its estimate says (a calibration up to ``1/floor_frac`` too high
still lifts off above it). Meanwhile the rest height follows the estimate, and the estimate's wander
on the ground is measured: the spread of its height and its largest climb rate (magnitude). Every
test (onset, slow ramp, launch, ``liftoff_rise_m``) then adds ``noise_factor`` times that wander to
its own figure, so that an estimate which moves while the vehicle stands does not fire it, and the
onset measures the hover thrust only on a quiet estimate (``noise_factor`` times the spread within
``rise_sign_m``). PX4 SIH's EKF2 is not quiet: on SIH's ground after arming its accelerometer reads
0.1-0.2 m/s^2 off g and its height runs off by 0.25-1.3 m, up or down, at up to 0.39 m/s over 2-9 s
while the truth stays put (ULogs against the truth). There no hover thrust is claimed (the
calibration stands), the ramp does not slow (the rise it waits for cannot be seen: in a slow ramp
the launch came 4-5 s after the truth lifted off), no height ends the phase (the drift would reach
any), and only the launch, at the drift's climb rate plus margin, ends it, after the vehicle has
really lifted off (a vehicle that never climbs is aborted by the mission's lift-off wait and
landed). ArduCopter SITL's estimate wanders 0.1 mm and 0 m/s on the ground (its tests keep their own
figures), a motion capture over the bridge 3 mm (PX4): both quiet.

ArduCopter SITL's ground holds the frame until its internal climb rate exceeds one millimetre per
physics step (``SIM_Aircraft::update_dynamics``: on the ground the position is clamped while an
upward velocity is kept, and a downward acceleration is zeroed), and its reported state creeps
up to ~0.13 m meanwhile (its sensor smoothing, time constant 0.1 s); then it releases the frame
at 1.1-1.6 m/s. Step 4 hands over once that release has been seen, not during the creep.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

from aeromanip.vehicles.mavlink.frames import (
    Quaternion,
    level_quaternion_ned,
    tilt_from_quaternion,
    yaw_ned_from_quaternion,
)

GRAVITY = 9.80665


STANDING_TILT_LIMIT = math.radians(5.0)
"""Largest estimated tilt [rad] the ground phase holds as the vehicle stands (:func:`standing_attitude`)."""


def standing_attitude(q_ned_frd: Quaternion, tilt_limit: float = STANDING_TILT_LIMIT) -> Quaternion:
    """The attitude target [MAVLink quaternion FRD -> NED] of the ground phase for a vehicle whose
    estimated attitude is ``q_ned_frd`` while it stands: that attitude itself (normalised) when its
    tilt is at most ``tilt_limit``, else level at its yaw.

    Why not level: the estimate of a vehicle standing level is rarely level. PX4's EKF2 over the
    bridge, the accelerometer with its turn-on bias, puts it 1-2 deg off; a level target is then an
    attitude error the rate loop cannot close while the ground holds the frame, and PX4 integrates
    it from arming on (its land detector clears at the first thrust in an attitude-controlled
    mode: PX4's own log showed the rate integrator at 0.08-0.14 after 5.5 s and the motors at 0.34
    against 0.69; released, the vehicle pitched 8-9 deg in 0.25 s). Held at the estimate's own
    attitude there is no error to integrate, and the vehicle lifts off as it stands. A tilt above
    the limit is a slope or a bad estimate: level is the better target there."""
    w, x, y, z = q_ned_frd
    n = math.sqrt(w * w + x * x + y * y + z * z)
    if not n > 0.0:
        raise ValueError(f"attitude: expected a non-zero quaternion, got {q_ned_frd}")
    unit = (w / n, x / n, y / n, z / n)
    if tilt_from_quaternion(unit) > tilt_limit:
        return level_quaternion_ned(yaw_ned_from_quaternion(unit))
    return unit


@dataclass(frozen=True)
class GroundPhaseParams:
    """The ground phase's thrust ramp and its tests (see the module docstring)."""

    spool_s: float = 0.0
    """From arming until the motors follow the setpoint [s] (the autopilot profile's spool_up_s)."""
    start_frac: float = 0.85
    """Thrust during spool-up and at the start of the ramp, as a fraction of the hover calibration."""
    ramp_frac_per_s: float = 0.03
    """Ramp rate, fractions of the hover calibration per second."""
    cap_frac: float = 1.2
    """Highest thrust, as a fraction of the hover calibration."""
    onset_m: float = 0.003
    """Height above the rest position at which the rise counts as begun [m]."""
    rise_sign_m: float = 0.015
    """Height above the rest position from which the ramp slows to ``creep_frac_per_s`` [m]."""
    creep_frac_per_s: float = 0.01
    """Ramp rate once rising, fractions of the hover calibration per second."""
    liftoff_speed_m_s: float = 0.25
    """Climb rate that counts as lift-off once it no longer increases [m/s]."""
    settled_acc_m_s2: float = 1.0
    """Largest change of the climb rate [m/s^2] at which a climbing vehicle counts as flying freely."""
    settle_s: float = 0.1
    """How long the climb rate must have been settled [s]."""
    liftoff_rise_m: float = 0.6
    """Height above the rest position that counts as lift-off whatever the climb rate [m]."""
    floor_frac: float = 0.9
    """Thrust below which the vehicle counts as standing, as a fraction of the hover calibration."""
    noise_factor: float = 1.5
    """The rise and launch tests add this many times the estimate's wander below the floor."""

    def __post_init__(self) -> None:
        if not 0.0 < self.start_frac <= 1.0 <= self.cap_frac or self.spool_s < 0.0 or \
                not 0.0 <= self.creep_frac_per_s <= self.ramp_frac_per_s or self.ramp_frac_per_s <= 0.0:
            raise ValueError(f"ground phase: expected 0 < start_frac <= 1 <= cap_frac, spool_s >= 0 and "
                             f"0 <= creep_frac_per_s <= ramp_frac_per_s > 0, got {self}")  # fmt: skip
        if not 0.0 < self.onset_m <= self.rise_sign_m < self.liftoff_rise_m:
            raise ValueError(f"ground phase: expected 0 < onset_m <= rise_sign_m < liftoff_rise_m, got {self}")
        if not 0.0 <= self.floor_frac <= 1.0 or self.noise_factor < 0.0:
            raise ValueError(f"ground phase: expected 0 <= floor_frac <= 1 and noise_factor >= 0, got {self}")


@dataclass(frozen=True)
class GroundPhase:
    """Where a ground phase stands: armed at vehicle time ``start_s``, last stepped at ``t``;
    ``thrust_norm`` the thrust to send; ``hover_norm``: the measured hover thrust (None before the
    rise onset); ``rising``: past ``rise_sign_m`` (the slow ramp); ``climb_rate``: the previous
    climb rate [m/s]; ``lifted_off``: over; ``settled_since``: since when a launched vehicle's
    climb rate has been settled; ``launched``: it has climbed at ``liftoff_speed_m_s`` (for good);
    ``above_floor``: the thrust has reached the ground floor (for good); ``rest_m``: the rest height
    (the last one measured below the floor, relative to the caller's); ``ground_low_m`` /
    ``ground_high_m``: the lowest and highest height and ``ground_speed_m_s`` the largest climb
    rate (magnitude) the estimate reported below the floor."""

    start_s: float
    t: float | None = None
    thrust_norm: float = 0.0
    hover_norm: float | None = None
    rising: bool = False
    climb_rate: float = 0.0
    lifted_off: bool = False
    settled_since: float | None = None
    launched: bool = False
    above_floor: bool = False
    rest_m: float = 0.0
    ground_low_m: float | None = None
    ground_high_m: float | None = None
    ground_speed_m_s: float = 0.0

    @property
    def ground_spread_m(self) -> float:
        """How far the estimated height wandered while the vehicle stood below the floor [m]."""
        if self.ground_low_m is None or self.ground_high_m is None:
            return 0.0
        return self.ground_high_m - self.ground_low_m


@dataclass(frozen=True)
class RiseTests:
    """The heights [m] and the climb rate [m/s] the rise tests use: the parameters' own figures
    plus ``noise_factor`` times the estimate's wander on the ground; ``quiet``: the wander is
    small enough (``noise_factor`` times its spread within ``rise_sign_m``) for the onset to measure
    the hover thrust, the rise to slow the ramp and ``liftoff_rise_m`` to end the phase (on a
    wandering estimate it is infinite: a height that drifts on could reach any figure)."""

    onset_m: float
    rise_sign_m: float
    liftoff_speed_m_s: float
    liftoff_rise_m: float
    quiet: bool


def rise_tests(params: GroundPhaseParams, phase: GroundPhase) -> RiseTests:
    """The rise tests for an estimate that wandered as ``phase`` measured below the floor."""
    spread = params.noise_factor * phase.ground_spread_m
    quiet = spread <= params.rise_sign_m
    return RiseTests(params.onset_m + spread, params.rise_sign_m + spread,
                     params.liftoff_speed_m_s + params.noise_factor * phase.ground_speed_m_s,
                     params.liftoff_rise_m + spread if quiet else math.inf, quiet)


def onset_lag_s(params: GroundPhaseParams, hover_norm: float, onset_m: float | None = None) -> float:
    """How long after the ramping thrust passed the weight a rigid body at rest has risen
    ``onset_m`` (default: the parameters'): ``(6 onset_m h / (g r))^(1/3)`` with ``r`` the ramp
    (normalised per second) and ``h`` the hover thrust (normalised), whose thrust gives g."""
    rate = params.ramp_frac_per_s * hover_norm
    height = params.onset_m if onset_m is None else onset_m
    return float((6.0 * height * hover_norm / (GRAVITY * rate)) ** (1.0 / 3.0))


def _ramped(params: GroundPhaseParams, phase: GroundPhase, t: float, hover_norm: float, rising: bool) -> float:
    """The ramp's thrust at ``t`` for a vehicle that has not launched (normalised); ``rising``:
    past the rise sign (the slow ramp)."""
    if t < phase.start_s + params.spool_s or phase.t is None:
        return params.start_frac * hover_norm
    rate = params.creep_frac_per_s if rising else params.ramp_frac_per_s
    step = t - max(phase.t, phase.start_s + params.spool_s)
    return phase.thrust_norm + rate * hover_norm * max(0.0, step)


def ground_thrust(params: GroundPhaseParams, phase: GroundPhase, t: float, rise_m: float, climb_rate: float,
                  hover_norm: float) -> GroundPhase:
    """The next state of the ground phase at vehicle time ``t`` with the vehicle ``rise_m`` above
    its rest height (as the caller measured it at arming), climbing at ``climb_rate`` [m/s] (both
    z up), ``hover_norm`` the hover calibration: its ``thrust_norm`` is what to send (normalised
    0..1), ``lifted_off`` whether the phase has ended, ``hover_norm`` the hover thrust measured at
    the rise onset."""
    if phase.lifted_off:
        return phase
    cap = min(params.cap_frac * hover_norm, 1.0)
    if not phase.above_floor and phase.thrust_norm < params.floor_frac * hover_norm:
        low = rise_m if phase.ground_low_m is None else min(phase.ground_low_m, rise_m)
        high = rise_m if phase.ground_high_m is None else max(phase.ground_high_m, rise_m)
        return replace(phase, t=t, thrust_norm=min(_ramped(params, phase, t, hover_norm, False), cap),
                       climb_rate=climb_rate, rest_m=rise_m, ground_low_m=low, ground_high_m=high,
                       ground_speed_m_s=max(phase.ground_speed_m_s, abs(climb_rate)))  # fmt: skip
    tests = rise_tests(params, phase)
    rise = rise_m - phase.rest_m
    measured = phase.hover_norm
    if measured is None and tests.quiet and rise >= tests.onset_m:
        ramping = max(0.0, t - phase.start_s - params.spool_s)
        lag = min(onset_lag_s(params, hover_norm, tests.onset_m), ramping)
        measured = max(0.0, phase.thrust_norm - params.ramp_frac_per_s * hover_norm * lag)
    launched = phase.launched or climb_rate >= tests.liftoff_speed_m_s
    settled = phase.launched and phase.t is not None and t > phase.t and \
        abs(climb_rate - phase.climb_rate) <= params.settled_acc_m_s2 * (t - phase.t)
    since = (t if phase.settled_since is None else phase.settled_since) if settled else None
    lifted = rise >= tests.liftoff_rise_m or (since is not None and t - since >= params.settle_s)
    rising = phase.rising or (tests.quiet and rise >= tests.rise_sign_m)  # a wandering estimate shows no rise
    if lifted:
        thrust = phase.thrust_norm
    elif launched:
        thrust = phase.thrust_norm if measured is None else min(phase.thrust_norm, measured)
    else:
        thrust = _ramped(params, phase, t, hover_norm, rising)
    return replace(phase, t=t, thrust_norm=min(thrust, cap), hover_norm=measured, rising=rising or lifted,
                   climb_rate=climb_rate, lifted_off=lifted, settled_since=since, launched=launched,
                   above_floor=True)  # fmt: skip
