"""``aeromanip replay identify LOG``: the vehicle's rate lag, thrust lag and state delay estimated
from a flight's log, with their uncertainty, and the mission-file snippet that compensates them
(the ``control`` keys of controller/compensation.md).

The model (what ``control.rate_lag``, ``thrust_lag`` and ``state_delay`` mean): the vehicle
applies each logged command (``/command/applied``, held until the next control tick) through a
first-order lag, the thrust with ``thrust_lag``, the angular velocity with ``rate_lag``, and the
state it reports (``/vehicle/state``) is ``state_delay`` old. Two kinds of windows of the flight,
each a few control ticks long and not overlapping, compare what the model says with what the
log shows:

- the rotation: the attitude change between the window's ends, against the integral of the
  lagged rate over the same window moved back by the delay (``R(t+W) R(t)^T = exp(S(theta))``);
- the centre of mass's velocity change, against the integral of the lagged thrust along the
  logged thrust direction plus gravity (and an unknown constant thrust disturbance, fitted too).

Nonlinear least squares (scipy) over (rate_lag, thrust_lag, state_delay, disturbance), each kind
of residual weighted by its own scatter (two passes); the uncertainty is one standard deviation
from the Jacobian at the optimum. Windows with the vehicle at rest on its stand (a mission's
take-off and landing) are left out: the ground, not the thrust, holds it there.

At low frequencies a lag and a delay look alike (both a phase lag ``omega (tau + d)``); the
flight's own transients tell them apart, and their correlation is printed. A rate loop that is
not a first-order lag (an integrator in it, a dead time) shows as an effective lag.
"""

from __future__ import annotations

import argparse
import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from aeromanip.logs import channels as ch
from aeromanip.logs.errors import LogError
from aeromanip.logs.reader import LogReader
from aeromanip.mission.errors import UserError
from scipy.optimize import least_squares
from scipy.signal import lfilter
from scipy.spatial.transform import Rotation

GRID = 0.001
"""s: the time grid the commands are resampled on (held) and the lags integrated on."""
WINDOW_TICKS = 8
"""Control ticks per window."""
MAX_DELAY = 0.1
"""s: the largest delay considered."""
MAX_LAG = 1.0
"""s: the largest lag considered."""
PARAMETERS = ("rate_lag", "thrust_lag", "state_delay", "thrust_disturbance")
UNITS = ("s", "s", "s", "N")


@dataclass(frozen=True)
class FlightSignals:
    """What the fit needs from a log: the control ticks' times [s], the applied thrust [N] and world
    rate [rad/s] from each, the reported attitudes and centre-of-mass velocities at the ticks, the
    total mass [kg] and gravity, and which ticks are in flight."""

    t: np.ndarray
    thrust: np.ndarray
    rate: np.ndarray
    attitude: np.ndarray
    cm_vel: np.ndarray
    total_mass: float
    gravity: float
    flying: np.ndarray


@dataclass(frozen=True)
class LagEstimate:
    """The estimates (:data:`PARAMETERS` order) with one standard deviation, their correlation
    matrix, the windows used and each kind's residual scatter (rad, m/s)."""

    values: tuple[float, float, float, float]
    sigmas: tuple[float, float, float, float]
    correlation: np.ndarray
    rotation_windows: int
    velocity_windows: int
    rotation_scatter: float
    velocity_scatter: float

    def get(self, name: str) -> tuple[float, float]:
        i = PARAMETERS.index(name)
        return self.values[i], self.sigmas[i]

    def undetermined(self) -> list[str]:
        """The lags and the delay this flight does not pin down: at a bound of the search, or with
        a one-sigma uncertainty larger than half the value."""
        out = []
        for name, upper in (("rate_lag", MAX_LAG), ("thrust_lag", MAX_LAG), ("state_delay", MAX_DELAY)):
            v, s = self.get(name)
            if v >= upper * (1.0 - 1e-6):
                out.append(f"{name} is at the search's bound ({upper:g} s)")
            elif s > 0.5 * v and s > 1e-4:
                out.append(f"{name} is not pinned down by this flight (+- {1e3 * s:.1f} ms at 1 sigma)")
        return out

    def snippet(self, source: str) -> str:
        """The ``control`` keys to paste into a mission file."""
        rows = [("rate_lag", "s"), ("thrust_lag", "s"), ("state_delay", "s")]
        lines = [f"control:                    # identified from {source} (aeromanip replay identify)"]
        for name, unit in rows:
            v, s = self.get(name)
            lines.append(f"  {name + ':':<13} {v:.4f}    # {unit}, +- {s:.4f} (1 sigma)")
        lines.append("  predict_hold: true         # also predict over the hold interval")
        return "\n".join(lines) + "\n"


def _v(rec: dict[str, Any], key: str) -> list[float]:
    return [float(x) for x in rec[key]]


def flight_signals(path: str) -> FlightSignals:
    """The signals of the log at ``path`` (LogError, one line, when it lacks what is needed)."""
    with LogReader(path) as log:
        params = log.parameters
        states = log.records(ch.STATE)
        applied = log.records(ch.COMMAND_APPLIED) if ch.COMMAND_APPLIED in log.topics else []
        commands = log.records(ch.COMMAND)
        internals = log.records(ch.INTERNALS)
    if not isinstance(params, dict) or "vehicle" not in params:
        raise LogError(path, "the log's parameters record has no vehicle: not an aeromanip run log")
    source = applied if applied else commands
    ticks = [i for i, c in enumerate(source) if c["tick"] == "control"]
    by_t = {float(s["t"]): s for s in states}
    mass_by_t = {float(r["t"]): float(r["load_mass_ctrl"]) for r in internals}
    rows = [source[i] for i in ticks if float(source[i]["t"]) in by_t]
    if len(rows) < 4 * WINDOW_TICKS:
        raise LogError(path, f"too short to identify: {len(rows)} control ticks with a state (at least "
                             f"{4 * WINDOW_TICKS} needed)")
    v = params["vehicle"]
    try:
        big = float(v["quad_mass"])
        gravity = float(v.get("gravity", 9.81))
    except (KeyError, TypeError, ValueError) as exc:
        raise LogError(path, f"the log's parameters do not give the vehicle's mass: {exc}") from None
    t = np.array([float(r["t"]) for r in rows])
    st = [by_t[float(r["t"])] for r in rows]
    load = np.array([mass_by_t.get(float(r["t"]), float(v.get("load_mass", 0.0))) for r in rows])
    att = np.array([_v(s, "attitude") for s in st]).reshape(-1, 3, 3)
    quad_v = np.array([_v(s, "quad_vel") for s in st])
    load_v = np.array([_v(s, "load_vel") for s in st])
    tot = big + load
    cm_vel = (big * quad_v + load[:, None] * load_v) / tot[:, None]
    z = np.array([_v(s, "quad_pos")[2] for s in st])
    speed = np.linalg.norm(quad_v, axis=1)
    flying = ~((z < z.min() + 0.02) & (speed < 0.05))
    return FlightSignals(t, np.array([float(r["thrust"]) for r in rows]), np.array([_v(r, "quad_rate") for r in rows]),
                         att, cm_vel, float(np.median(big + load)), gravity, flying)


def _lagged(held: np.ndarray, tau: float) -> np.ndarray:
    """The first-order lag ``tau`` [s] of the held signal on the grid (columns), exact for a signal
    held over each grid step: ``y_{i+1} = a y_i + (1 - a) u_i``, ``a = e^{-GRID/tau}``, settled at the
    first value."""
    if tau <= 1e-6:
        return held.copy()
    a = math.exp(-GRID / tau)
    u0 = held[:1]
    return u0 + lfilter([0.0, 1.0 - a], [1.0, -a], held - u0, axis=0)


def _lagged_integral(held: np.ndarray, tau: float) -> np.ndarray:
    """The running integral of :func:`_lagged` from the grid's start, exact per step:
    ``int y = u h + (y_i - u_i) tau (1 - a)``."""
    y = _lagged(held, tau)
    if tau <= 1e-6:
        step = held[:-1] * GRID
    else:
        a = math.exp(-GRID / tau)
        step = held[:-1] * GRID + (y[:-1] - held[:-1]) * tau * (1.0 - a)
    return np.vstack((np.zeros((1, held.shape[1])), np.cumsum(step, axis=0)))


class _Model:
    """The windows and the model's predictions for given parameters."""

    def __init__(self, sig: FlightSignals) -> None:
        self.sig = sig
        start, end = sig.t[0], sig.t[-1]
        self.grid = np.arange(start, end + 0.5 * GRID, GRID)
        idx = np.clip(np.searchsorted(sig.t, self.grid, side="right") - 1, 0, len(sig.t) - 1)
        self.held_rate = sig.rate[idx]
        self.held_thrust = sig.thrust[idx][:, None]
        # the thrust direction at each grid time from the logged attitudes (linear between ticks)
        r = sig.attitude[:, :, 2]
        self.r_grid = np.column_stack([np.interp(self.grid, sig.t, r[:, j]) for j in range(3)])
        k = WINDOW_TICKS
        a = np.arange(0, len(sig.t) - k, k)
        b = a + k
        margin = (sig.t >= start + MAX_DELAY + 0.05)
        ok = margin[a] & sig.flying[a] & sig.flying[b]
        self.a, self.b = a[ok], b[ok]
        rel = sig.attitude[self.b] @ np.transpose(sig.attitude[self.a], (0, 2, 1))
        self.rotation = Rotation.from_matrix(rel).as_rotvec()
        self.dv = sig.cm_vel[self.b] - sig.cm_vel[self.a]


    def _at(self, integral: np.ndarray, times: np.ndarray) -> np.ndarray:
        return np.column_stack([np.interp(times, self.grid, integral[:, j]) for j in range(integral.shape[1])])

    def residuals(self, p: np.ndarray, w_rot: float, w_vel: float) -> np.ndarray:
        tau_r, tau_u, d, b = (float(x) for x in p)
        sig = self.sig
        ta, tb = sig.t[self.a] - d, sig.t[self.b] - d
        rate_int = _lagged_integral(self.held_rate, tau_r)
        theta = self._at(rate_int, tb) - self._at(rate_int, ta)
        # the velocity change: the lagged thrust along the true thrust direction, which at time s is
        # the logged one at s + d; integrated on the grid
        thrust_lag = _lagged(self.held_thrust, tau_u)[:, 0]
        r_true = np.column_stack([np.interp(self.grid + d, self.grid, self.r_grid[:, j]) for j in range(3)])
        acc = (thrust_lag + b)[:, None] * r_true / sig.total_mass
        acc_int = np.vstack((np.zeros((1, 3)), np.cumsum(acc[:-1] * GRID, axis=0)))
        dv = self._at(acc_int, tb) - self._at(acc_int, ta)
        dv[:, 2] -= sig.gravity * (tb - ta)
        return np.concatenate((((theta - self.rotation) / w_rot).ravel(), ((dv - self.dv) / w_vel).ravel()))


def identify_lags(sig: FlightSignals) -> LagEstimate:
    """The least-squares estimate (see the module docstring)."""
    model = _Model(sig)
    n = len(model.a)
    if n < 8:
        raise UserError(f"too few windows in flight to identify ({n}; at least 8)")
    lower = np.array([0.0, 0.0, 0.0, -np.inf])
    upper = np.array([MAX_LAG, MAX_LAG, MAX_DELAY, np.inf])
    w_rot, w_vel = 0.005, 0.01
    best: tuple[float, np.ndarray] | None = None
    for d0 in (0.0, 0.01, 0.03):  # a few starts: the cost is not convex in the delay
        for tau0 in (0.02, 0.08):
            sol = least_squares(model.residuals, np.array([tau0, tau0 / 2, d0, 0.0]), args=(w_rot, w_vel),
                                bounds=(lower, upper), x_scale=np.array([0.01, 0.01, 0.01, 0.1]), diff_step=1e-3)
            if best is None or sol.cost < best[0]:
                best = (sol.cost, sol.x)
    assert best is not None
    x = best[1]
    for _ in range(2):  # weigh each kind by its own scatter
        r = model.residuals(x, w_rot, w_vel)
        k = 3 * n
        w_rot *= float(np.sqrt(np.mean(r[:k] ** 2)))
        w_vel *= float(np.sqrt(np.mean(r[k:] ** 2)))
        sol = least_squares(model.residuals, x, args=(w_rot, w_vel), bounds=(lower, upper),
                            x_scale=np.array([0.01, 0.01, 0.01, 0.1]), diff_step=1e-3)
        x = sol.x
    jac = sol.jac
    dof = max(1, jac.shape[0] - jac.shape[1])
    s2 = 2.0 * sol.cost / dof
    cov = np.linalg.pinv(jac.T @ jac) * s2
    sigmas = np.sqrt(np.maximum(np.diag(cov), 0.0))
    with np.errstate(invalid="ignore", divide="ignore"):
        corr = cov / np.outer(sigmas, sigmas)
    vals = (float(x[0]), float(x[1]), float(x[2]), float(x[3]))
    sds = (float(sigmas[0]), float(sigmas[1]), float(sigmas[2]), float(sigmas[3]))
    return LagEstimate(vals, sds, np.nan_to_num(corr), n, n, w_rot, w_vel)


def cmd_replay_identify(args: argparse.Namespace) -> int:
    """Estimate the lags and the delay of the vehicle of a log; print them and the snippet."""
    est = identify_lags(flight_signals(args.log))
    print(f"identified from {args.log}: {est.rotation_windows} windows of {WINDOW_TICKS} control ticks in flight "
          f"(residual scatter {1e3 * est.rotation_scatter:.2f} mrad, {1e3 * est.velocity_scatter:.2f} mm/s)")
    for name, unit in zip(PARAMETERS, UNITS, strict=True):
        v, s = est.get(name)
        scale, shown = (1e3, "ms") if unit == "s" else (1.0, unit)
        print(f"  {name:<19} {scale * v:9.2f} +- {scale * s:.2f} {shown} (1 sigma)")
    c = est.correlation
    print(f"  correlation: rate_lag/state_delay {c[0, 2]:+.2f}, thrust_lag/state_delay {c[1, 2]:+.2f}")
    for problem in est.undetermined():
        print(f"  warning: {problem}: check the snippet's value before flying it (a rate loop that is not a "
              "first-order lag, measurement noise, or too little excitation)")
    snippet = est.snippet(args.log)
    print("\nmission-file snippet:\n")
    print(snippet, end="")
    if args.snippet:
        try:
            with open(args.snippet, "w", encoding="utf-8") as f:
                f.write(snippet)
        except OSError as exc:
            raise UserError(f"--snippet: {args.snippet}: {exc.strerror or exc}") from None
        print(f"\nsnippet written to {args.snippet}")
    return 0


def add_identify_parser(replay_sub: Any) -> None:
    p = replay_sub.add_parser("identify", help="estimate the vehicle's rate lag, thrust lag and state delay from a log")
    p.add_argument("log", metavar="LOG", help="an aeromanip MCAP log")
    p.add_argument("--snippet", metavar="FILE", help="also write the mission-file snippet to FILE")
    p.set_defaults(func=cmd_replay_identify)
