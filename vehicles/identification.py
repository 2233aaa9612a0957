"""Identification of a simulated vehicle's response: the values ``--compensate`` gives the
controller's compensation stage (controller/compensation.md), measured on the vehicle itself.

Each experiment flies the preset's own vehicle (its mass, hovering in free air) in the built-in
simulator and excites one input with a multisine (tones at whole multiples of
:data:`BASE_FREQUENCY`, after :data:`SETTLE` seconds of it, one full period recorded):

- ``roll_rate``, ``pitch_rate``, ``yaw_rate``: the commanded body rate about one axis (the world
  rate ``R e_axis u`` with the current attitude, so the rate loop sees exactly ``u``) against the
  true body rate: rate loop, filters, mixer, motors and inertia;
- ``thrust``: the commanded total thrust against the sum of the motors' thrusts;
- ``roll_torque``, ``pitch_torque``: a joint torque about one body axis (actuated joint, a load
  hanging) against the true body rate it causes (its reaction, until the on-board feed-forward
  through the motors catches up);
- the sensing delay: the reported position against the true one, the whole number of physics
  steps that matches them best (the mean delay with jitter; noise does not bias it).

From the frequency response at the tones (input and output fitted with sines, the input's
zero-order hold accounted for) each channel gets the lowest-order rational model with a dead time
(unit DC gain; zero for the torque reactions) whose error over the tones up to
:data:`BAND_EDGE` stays within :data:`FIT_TOLERANCE` of the response's size (else the best of the
orders tried), fitted by iterated linear least squares over a grid of dead times and then by
nonlinear least squares. ``ideal`` dynamics apply their commands at once by construction
(vehicles/simulator.py): only their sensing delay is measured; only a rigid body's rate feels the
joint torque's reaction.

Identification takes a few seconds of simulation per vehicle, so the shipped presets' results are
kept next to them (``presets/<name>.identified.yaml``, written by ``python -m
aeromanip.vehicles.identification --write``, each with the digest of the dynamics and of this
module's method it came from); :func:`identified_response` uses a stored result only when both
still match, else identifies (and keeps the result for the process).
"""

from __future__ import annotations

import argparse
import hashlib
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import yaml
from aeromanip.controller.compensation import CHANNELS, VehicleResponse
from aeromanip.controller.linear_response import LinearResponse
from aeromanip.controller.params import ParameterError, VehicleParams
from aeromanip.controller.types import Command
from aeromanip.controller.vec3 import E3, ZERO, column
from aeromanip.vehicles.dynamics import PRESET_DIR, PRESETS, VehicleDynamics, load_preset
from aeromanip.vehicles.simulator import PlantParams, SimulatedVehicle, rest_state
from aeromanip.vehicles.state_sensing import SensingParams
from scipy.optimize import least_squares

METHOD_VERSION = "1"
"""Bumped whenever the experiments or the fit change (stored results then no longer match)."""
BASE_FREQUENCY = 0.4
"""rad/s: the multisine's fundamental; its period is the recorded window."""
TONES = (1, 2, 3, 5, 7, 10, 15, 20, 30, 40, 60)
"""The excited frequencies as multiples of :data:`BASE_FREQUENCY`: 0.4 to 24 rad/s."""
SETTLE = 6.0
"""s of excitation before the recorded period (the slowest modes, ~1 s, have died out)."""
BAND_EDGE = 5.0
"""rad/s: the tones up to here are the ones a mission's or Fig. 2's motion lives in."""
FIT_TOLERANCE = 2e-3
"""The largest error of an accepted fit over the band, relative to the response's size."""
PHYSICS_STEP = 0.001
NEGLIGIBLE_REACTION = 2e-3
"""rad/s per N m: a joint-torque reaction below this over the band is not modelled (0.9 N m, Fig. 2's
torque, then disturbs the body rate by less than 2 mrad/s)."""
REACTION_TOLERANCE = 0.1
"""The largest band error of an accepted torque-reaction model (relative to its size)."""
LINK_LENGTH = 0.35
TORQUE_LOAD_MASS = 0.35
"""kg hanging on the link in the torque-reaction experiments (the paper's load)."""
RATE_AMPLITUDE = 0.02
"""rad/s per tone of the rate experiments."""
THRUST_AMPLITUDE = 0.015
"""Fraction of the hover thrust per tone of the thrust experiment."""
DEAD_TIMES = tuple(0.0005 * k for k in range(41))
"""s: the dead times tried (0 to 20 ms)."""
AXES = ("roll", "pitch", "yaw")


@dataclass(frozen=True)
class ChannelFit:
    """One channel's identified model (None: the vehicle applies it at once), the order chosen,
    its largest error over the band relative to the response's size, and the first-order
    equivalent ``(lag, dead time)`` [s] of a rate or thrust channel (how far a plain lag gets)."""

    channel: str
    model: LinearResponse | None
    order: int
    band_error: float
    first_order: tuple[float, float] | None = None

    def summary(self) -> str:
        if self.model is None:
            if self.channel.endswith("_torque"):
                return f"{self.channel}: none (no reaction on the body rate to model)"
            return f"{self.channel}: at once (within two physics steps)"
        slow = sorted(-1.0 / p.real for p in self.model.poles)
        line = (f"{self.channel}: order {self.order}, dead time {1e3 * self.model.dead_time:.2f} ms, time constants "
                f"{', '.join(f'{1e3 * s:.1f}' for s in slow)} ms, band error {100 * self.band_error:.3f} %")
        if self.first_order is not None:
            line += f" (first order: lag {1e3 * self.first_order[0]:.1f} ms + {1e3 * self.first_order[1]:.1f} ms)"
        return line


@dataclass(frozen=True)
class Identification:
    """The identified response and the fits behind it."""

    response: VehicleResponse
    fits: tuple[ChannelFit, ...]

    def summary_lines(self) -> list[str]:
        lines = [f.summary() for f in self.fits]
        lines.append(f"state delay: {1e3 * self.response.state_delay:.1f} ms")
        return lines

    def fit(self, channel: str) -> ChannelFit:
        for f in self.fits:
            if f.channel == channel:
                return f
        raise KeyError(channel)


# -- experiments ------------------------------------------------------------------------------------
def _multisine(amplitudes: Sequence[float], phases: Sequence[float]) -> Callable[[float], float]:
    omegas = [BASE_FREQUENCY * k for k in TONES]

    def u(t: float) -> float:
        return sum(a * math.sin(w * t + p) for a, w, p in zip(amplitudes, omegas, phases, strict=True))

    return u


def _phases(seed: int) -> list[float]:
    """Schroeder-like phases (low crest factor), different per experiment."""
    n = len(TONES)
    return [(math.pi * k * (k + 1) / n + seed) % (2.0 * math.pi) for k in range(n)]


@dataclass(frozen=True)
class Record:
    """An experiment's samples: the held input ``u`` from ``t_u`` on, the output ``y`` at ``t_y``."""

    t_u: tuple[float, ...]
    u: tuple[float, ...]
    t_y: tuple[float, ...]
    y: tuple[float, ...]
    reported: tuple[tuple[float, float, float], ...] = ()
    true: tuple[tuple[float, float, float], ...] = ()


def _hovering(dynamics: VehicleDynamics, load_mass: float, joint: str) -> tuple[SimulatedVehicle, float]:
    mass = dynamics.body.mass if dynamics.body is not None else 1.5
    vehicle = VehicleParams(quad_mass=mass, load_mass=load_mass, link_length=LINK_LENGTH)
    sim = SimulatedVehicle(PlantParams(vehicle), rest_state((0.0, 0.0, 50.0), E3, LINK_LENGTH), PHYSICS_STEP,
                           joint=joint, dynamics=dynamics, seed=1)
    weight = vehicle.total_mass * vehicle.gravity
    sim.apply(Command(weight, ZERO, ZERO))
    sim.advance(1.0)
    return sim, weight


def _run(sim: SimulatedVehicle, command: Callable[[float, SimulatedVehicle], tuple[float, Command]],
         output: Callable[[SimulatedVehicle], float]) -> Record:
    """Drive ``sim`` with ``command(t) -> (u, Command)`` every physics step for the settle time and
    one period, recording the last period (and the reported and true positions)."""
    period = 2.0 * math.pi / BASE_FREQUENCY
    n_settle = round(SETTLE / PHYSICS_STEP)
    n = n_settle + round(period / PHYSICS_STEP)
    t0 = sim.time
    tu, us, ty, ys, rep, tru = [], [], [], [], [], []
    for k in range(n):
        t = sim.time - t0
        u, cmd = command(t, sim)
        sim.apply(cmd)
        sim.advance(PHYSICS_STEP)
        if k >= n_settle:
            tu.append(t)
            us.append(u)
            ty.append(sim.time - t0)
            ys.append(output(sim))
            rep.append(sim.state().quad_pos)
            tru.append(sim.true_state().quad_pos)
    return Record(tuple(tu), tuple(us), tuple(ty), tuple(ys), tuple(rep), tuple(tru))


def rate_experiment(dynamics: VehicleDynamics, axis: int) -> Record:
    """A multisine body-rate command about ``axis`` (0 roll, 1 pitch, 2 yaw); output: the true body
    rate about it [rad/s]."""
    sim, weight = _hovering(replace(dynamics, sensing=SensingParams()), 0.0, "locked")
    u_of = _multisine([RATE_AMPLITUDE] * len(TONES), _phases(axis))

    def command(t: float, s: SimulatedVehicle) -> tuple[float, Command]:
        u = u_of(t)
        att = s.true_state().attitude
        axis_dir = column(att, axis)
        return u, Command(weight, (u * axis_dir[0], u * axis_dir[1], u * axis_dir[2]))

    return _run(sim, command, lambda s: s.body_rate[axis])


def thrust_experiment(dynamics: VehicleDynamics) -> Record:
    """A multisine total-thrust command around the hover thrust; output: the motors' thrust [N]
    (with the dynamics' own sensing, for the state delay)."""
    sim, weight = _hovering(dynamics, 0.0, "locked")
    u_of = _multisine([THRUST_AMPLITUDE * weight] * len(TONES), _phases(3))

    def command(t: float, s: SimulatedVehicle) -> tuple[float, Command]:
        u = weight + u_of(t)
        return u, Command(u, ZERO)

    return _run(sim, command, lambda s: s.produced_thrust)


def torque_experiment(dynamics: VehicleDynamics, axis: int) -> Record:
    """A multisine joint torque about body ``axis`` (0 x, 1 y), the rate command zero, a load
    hanging; output: the true body rate about it [rad/s]. The torque per tone falls with the
    square of the frequency below 2 rad/s so that the load swings little."""
    sim, weight = _hovering(replace(dynamics, sensing=SensingParams()), TORQUE_LOAD_MASS, "actuated")
    amps = [0.02 * min(1.0, (BASE_FREQUENCY * k / 2.0) ** 2) for k in TONES]
    u_of = _multisine(amps, _phases(4 + axis))

    def command(t: float, s: SimulatedVehicle) -> tuple[float, Command]:
        u = u_of(t)
        d = column(s.true_state().attitude, axis)
        return u, Command(weight, ZERO, (u * d[0], u * d[1], u * d[2]))

    return _run(sim, command, lambda s: s.body_rate[axis])


def frequency_response(record: Record) -> tuple[np.ndarray, np.ndarray]:
    """(omega [rad/s], G(j omega)) at the tones: output over input, both fitted with sines at their
    own sample times, the held input's half-step lag and sinc factor removed (the response to the
    held signal, which is what the compensation stage feeds its models)."""
    omegas = np.array([BASE_FREQUENCY * k for k in TONES])

    def phasors(t: Sequence[float], x: Sequence[float]) -> np.ndarray:
        tt = np.asarray(t)
        cols = [np.ones_like(tt)]
        for w in omegas:
            cols += [np.cos(w * tt), np.sin(w * tt)]
        coef = np.linalg.lstsq(np.column_stack(cols), np.asarray(x), rcond=None)[0]
        return coef[1::2] - 1j * coef[2::2]

    h = PHYSICS_STEP
    held = np.exp(-0.5j * omegas * h) * np.sinc(omegas * h / (2.0 * np.pi))
    return omegas, phasors(record.t_y, record.y) / (phasors(record.t_u, record.u) * held)


def state_delay_of(record: Record, max_steps: int = 200) -> float:
    """The sensing delay [s]: the whole number of physics steps by which the reported positions
    best match the true ones (least squares)."""
    rep = np.asarray(record.reported)
    tru = np.asarray(record.true)
    if rep.size == 0 or np.array_equal(rep, tru):
        return 0.0
    best, best_err = 0, math.inf
    for m in range(0, min(max_steps, len(rep) // 2)):
        err = float(np.mean(np.sum((rep[m:] - tru[: len(tru) - m]) ** 2, axis=1)))
        if err < best_err:
            best, best_err = m, err
    return best * PHYSICS_STEP


# -- the fits ---------------------------------------------------------------------------------------
def _coefficients(params: np.ndarray, order: int, dc: str) -> tuple[np.ndarray, np.ndarray]:
    """(num, den) highest power first from the fitted parameters (den monic; num's constant term
    set by the DC gain)."""
    a = params[:order]  # a_0 .. a_{n-1}
    b = params[order:]  # b_1 .. b_{n-1}
    den = np.concatenate(([1.0], a[::-1]))
    b0 = a[0] if dc == "unit" else 0.0
    num = np.concatenate((b[::-1], [b0])) if order > 1 else np.array([b0])
    return num, den


def _model_values(num: np.ndarray, den: np.ndarray, dead: float, omegas: np.ndarray) -> np.ndarray:
    s = 1j * omegas
    return np.polyval(num, s) / np.polyval(den, s) * np.exp(-s * dead)


def _linear_fit(omegas: np.ndarray, g: np.ndarray, order: int, dc: str, dead: float,
                weights: np.ndarray) -> np.ndarray:
    """Sanathanan-Koerner iterations of Levy's linearised fit of ``g e^{s dead} = N/D``; frequency
    scaled to 1 for conditioning. Returns the parameters in unscaled units."""
    scale = float(np.max(omegas))
    s = 1j * omegas / scale
    h = g * np.exp(1j * omegas * dead)
    denom = np.ones_like(s)
    params = np.zeros(2 * order - 1)
    for _ in range(12):
        cols = []
        # a_k, k = 0..n-1
        for k in range(order):
            col = -h * s**k
            if dc == "unit" and k == 0:
                col = col + 1.0
            cols.append(col)
        for k in range(1, order):  # b_k
            cols.append(s**k)
        m = np.column_stack(cols) * (weights / np.abs(denom))[:, None]
        rhs = h * s**order * weights / np.abs(denom)
        sol = np.linalg.lstsq(np.vstack((m.real, m.imag)), np.concatenate((rhs.real, rhs.imag)), rcond=None)[0]
        params = sol
        a = sol[:order]
        denom = s**order + sum(a[k] * s**k for k in range(order))
    # unscale: in s_hat = s/scale, den_hat = s_hat^n + sum a_hat_k s_hat^k  ->  den = s^n + sum a_hat_k scale^(n-k) s^k
    a_hat, b_hat = params[:order], params[order:]
    a = np.array([a_hat[k] * scale ** (order - k) for k in range(order)])
    b = np.array([b_hat[k - 1] * scale ** (order - k) for k in range(1, order)])
    return np.concatenate((a, b))


def fit_response(omegas: np.ndarray, g: np.ndarray, order: int, dc: str = "unit") -> tuple[LinearResponse, float]:
    """The rational model of ``order`` (relative degree 1) with a dead time that best fits the
    frequency response ``g``, and its largest error over the band relative to max |g| there."""
    band = omegas <= BAND_EDGE + 1e-9
    weights = np.where(band, 1.0, 0.3)
    size = float(np.max(np.abs(g[band])))
    best: tuple[float, np.ndarray, float] | None = None
    for dead in DEAD_TIMES:
        p = _linear_fit(omegas, g, order, dc, dead, weights)
        num, den = _coefficients(p, order, dc)
        if np.any(np.roots(den).real >= 0.0):
            continue
        err = float(np.sum(weights * np.abs(_model_values(num, den, dead, omegas) - g) ** 2))
        if best is None or err < best[0]:
            best = (err, p, dead)
    if best is None:
        raise ParameterError("order", f"no stable fit of order {order}")
    _, p0, d0 = best

    def residuals(x: np.ndarray) -> np.ndarray:
        num, den = _coefficients(x[:-1], order, dc)
        r = (_model_values(num, den, x[-1], omegas) - g) * weights / size
        return np.concatenate((r.real, r.imag))

    x0 = np.concatenate((p0, [d0]))
    lower = np.full(x0.size, -np.inf)
    lower[-1] = 0.0
    sol = least_squares(residuals, x0, bounds=(lower, np.full(x0.size, np.inf)), x_scale="jac")
    x = sol.x if sol.cost <= 0.5 * float(np.sum(residuals(x0) ** 2)) else x0
    num, den = _coefficients(x[:-1], order, dc)
    if np.any(np.roots(den).real >= 0.0):
        num, den = _coefficients(p0, order, dc)
        x = x0
    model = LinearResponse.from_transfer_function([float(v) for v in num], [float(v) for v in den], float(x[-1]))
    err = float(np.max(np.abs(_model_values(num, den, float(x[-1]), omegas[band]) - g[band]))) / size
    return model, err


def fit_channel(name: str, omegas: np.ndarray, g: np.ndarray, orders: Sequence[int], dc: str = "unit") -> ChannelFit:
    """The lowest order of ``orders`` within :data:`FIT_TOLERANCE` over the band (else the best).

    No model (the vehicle applies it at once) for a rate or thrust channel whose first-order
    equivalent (lag plus dead time) is within two physics steps, the experiment's resolution (its
    input changes every step; a response within the step is sampled at the step's end);
    none for a torque reaction smaller than :data:`NEGLIGIBLE_REACTION` over the band or that no
    model fits within :data:`REACTION_TOLERANCE` (an on-board feed-forward that cancels it)."""
    first = None
    if dc == "unit":
        lag, _ = fit_response(omegas, g, 1, dc)
        first = (-1.0 / lag.poles[0].real, lag.dead_time)
        if first[0] + first[1] <= 2.0 * PHYSICS_STEP:
            return ChannelFit(name, None, 0, 0.0, first)
    elif float(np.max(np.abs(g[omegas <= BAND_EDGE + 1e-9]))) < NEGLIGIBLE_REACTION:
        return ChannelFit(name, None, 0, 0.0)
    tried: list[tuple[float, int, LinearResponse]] = []
    for order in orders:
        try:
            model, err = fit_response(omegas, g, order, dc)
        except ParameterError:
            continue
        tried.append((err, order, model))
        if err <= FIT_TOLERANCE:
            break
    if not tried:
        raise ParameterError(name, "no stable model fits the measured response")
    ok = [t for t in tried if t[0] <= FIT_TOLERANCE]
    err, order, model = ok[0] if ok else min(tried, key=lambda t: t[0])
    if dc == "zero" and err > REACTION_TOLERANCE:
        return ChannelFit(name, None, 0, err)
    return ChannelFit(name, model, order, err, first)


def identify(dynamics: VehicleDynamics) -> Identification:
    """Identify ``dynamics`` (see the module docstring)."""
    thrust_record = thrust_experiment(dynamics)
    delay = state_delay_of(thrust_record)
    if not (dynamics.rigid or dynamics.lagged):
        fits = tuple(ChannelFit(c, None, 0, 0.0) for c in CHANNELS)
        return Identification(VehicleResponse(state_delay=delay), fits)
    fits_list = []
    for axis, name in enumerate(AXES):
        omegas, g = frequency_response(rate_experiment(dynamics, axis))
        fits_list.append(fit_channel(f"{name}_rate", omegas, g, (1, 2, 3)))
    omegas, g = frequency_response(thrust_record)
    fits_list.append(fit_channel("thrust", omegas, g, (1, 2, 3)))
    for axis, name in enumerate(AXES[:2]):
        if not dynamics.rigid:  # the joint torque reacts on a rigid airframe only
            fits_list.append(ChannelFit(f"{name}_torque", None, 0, 0.0))
            continue
        omegas, g = frequency_response(torque_experiment(dynamics, axis))
        fits_list.append(fit_channel(f"{name}_torque", omegas, g, (2, 3, 4), dc="zero"))
    fits = tuple(fits_list)
    return Identification(_response(fits, delay), fits)


def _response(fits: Sequence[ChannelFit], state_delay: float) -> VehicleResponse:
    """The response of the channel fits (in :data:`CHANNELS` order) and the state delay [s]."""
    m = [f.model for f in fits]
    return VehicleResponse(m[0], m[1], m[2], m[3], m[4], m[5], state_delay=state_delay)


# -- stored results -----------------------------------------------------------------------------------
def dynamics_digest(dynamics: VehicleDynamics) -> str:
    """The digest of the dynamics (its name aside) and of the identification method."""
    text = repr(replace(dynamics, name="")) + f"|identification {METHOD_VERSION}"
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def _model_mapping(model: LinearResponse | None) -> dict[str, object] | None:
    if model is None:
        return None
    return {"poles": [[p.real, p.imag] for p in model.poles],
            "residues": [[c.real, c.imag] for c in model.residues], "dead_time": model.dead_time}


def _model_of(data: object) -> LinearResponse | None:
    if data is None:
        return None
    assert isinstance(data, dict)
    return LinearResponse(tuple(complex(*p) for p in data["poles"]), tuple(complex(*c) for c in data["residues"]),
                          float(data["dead_time"]))


def identification_mapping(dynamics: VehicleDynamics, ident: Identification) -> dict[str, object]:
    """The stored form of an identification (plain YAML data)."""
    return {
        "digest": dynamics_digest(dynamics),
        "state_delay": ident.response.state_delay,
        "channels": {f.channel: {"model": _model_mapping(f.model), "order": f.order, "band_error": f.band_error,
                                 "first_order": None if f.first_order is None else list(f.first_order)}
                     for f in ident.fits},
    }


def identification_from_mapping(data: dict[str, object]) -> Identification:
    channels = data["channels"]
    assert isinstance(channels, dict)
    fits = []
    for name in CHANNELS:
        c = channels[name]
        first = c["first_order"]
        fits.append(ChannelFit(name, _model_of(c["model"]), int(c["order"]), float(c["band_error"]),
                               None if first is None else (float(first[0]), float(first[1]))))
    delay = data["state_delay"]
    assert isinstance(delay, float | int)
    return Identification(_response(fits, float(delay)), tuple(fits))


def stored_path(name: str, *, source: bool = False) -> Path:
    """Where the identification of preset ``name`` is kept: next to the preset as installed, or,
    ``source``, next to the preset's own file (through an editable install's links)."""
    folder = (PRESET_DIR / f"{name}.yaml").resolve().parent if source else PRESET_DIR
    return folder / f"{name}.identified.yaml"


def _stored(dynamics: VehicleDynamics) -> Identification | None:
    """The stored identification of a shipped preset, if it still matches ``dynamics``."""
    if dynamics.name not in PRESETS:
        return None
    path = stored_path(dynamics.name)
    if not path.exists():
        return None
    data = yaml.safe_load(path.read_text(encoding="utf-8"))
    if not isinstance(data, dict) or data.get("digest") != dynamics_digest(dynamics):
        return None
    return identification_from_mapping(data)


_IDENTIFIED: dict[str, Identification] = {}
"""Identifications made in this process, by digest (identification is deterministic)."""


def identified(dynamics: VehicleDynamics) -> Identification:
    """The identification of ``dynamics``: the stored one of a shipped preset when it matches,
    else identified now (once per process)."""
    stored = _stored(dynamics)
    if stored is not None:
        return stored
    key = dynamics_digest(dynamics)
    if key not in _IDENTIFIED:
        _IDENTIFIED[key] = identify(dynamics)
    return _IDENTIFIED[key]


def identified_response(dynamics: VehicleDynamics) -> VehicleResponse:
    """What ``--compensate`` compensates for a vehicle with ``dynamics`` (:func:`identified`)."""
    return identified(dynamics).response


def write_stored(names: Sequence[str] = PRESETS) -> list[Path]:
    """Identify the shipped presets and store the results next to them."""
    out = []
    for name in names:
        dyn = load_preset(name)
        ident = identify(dyn)
        path = stored_path(name, source=True)
        header = (f"# {name}: its response as identified by aeromanip.vehicles.identification (generated by\n"
                  "# `python -m aeromanip.vehicles.identification --write`; do not edit: the digest ties it to the\n"
                  "# preset and the method, and a stale file is ignored)\n")
        path.write_text(header + yaml.safe_dump(identification_mapping(dyn, ident), sort_keys=False), encoding="utf-8")
        out.append(path)
    return out


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("presets", nargs="*", default=list(PRESETS), help=f"presets ({', '.join(PRESETS)})")
    ap.add_argument("--write", action="store_true", help="store the results next to the presets")
    args = ap.parse_args(argv)
    if args.write:
        for path in write_stored(args.presets):
            print(f"written {path.name}")
    for name in args.presets:
        print(f"{name}:")
        for line in identified(load_preset(name)).summary_lines():
            print(f"  {line}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())


__all__ = [
    "ChannelFit", "Identification", "Record", "fit_channel", "fit_response", "frequency_response", "identified",
    "identified_response", "identify", "rate_experiment", "state_delay_of", "thrust_experiment", "torque_experiment",
]
