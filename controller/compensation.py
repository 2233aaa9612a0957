"""The compensation stage between the state and the law (beyond the paper; controller/compensation.md).

A real vehicle does not apply the commanded thrust and angular velocity at once, and reports its
state late: its rate loop and motors respond with their own dynamics, the joint torque's reaction
disturbs the rate loop, and the state arrives ``state_delay`` seconds old. With a model of those
(:class:`VehicleResponse`) this stage

1. *predicts*: integrates the controller's model of the plant (the centre-of-mass and link fields
   of (13), written in absolute coordinates, with the full attitude) from the moment the reported
   state was true (``t - state_delay``) to the moment the new command is meant for, driven by the
   thrust and rates the vehicle's response models say the commands already sent produce (the
   pending commands), and the command still held over the hold interval;
2. lets the law run on that predicted state, with the reference at that moment;
3. *leads*: turns the law's thrust and rate into the commands that make the modelled response
   follow them as a first-order lag of ``lead_time_constant`` (the inverse of each response over
   one hold interval towards the shaped target ``y + (1 - e^{-T/tau_f}) (y* - y)``; with
   ``tau_f = 0`` the exact inverse, for a first-order lag ``(y* - a y)/(1 - a)``,
   ``a = e^{-T/tau}``), within the vehicle's limits.

With nothing configured (:attr:`CompensationParams.active` False) every function here returns its
input unchanged. The stage is pure: the caller keeps its memory (:class:`CompensationMemory`, the
commands applied and the response models' states) and passes it back at every tick.

Frames: the world frame of the controller (z up); the rate and torque-reaction responses act on
body axes (FLU), as a vehicle's rate loop does (``body_rate = R^T quad_rate``).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from typing import Any, NamedTuple

from aeromanip.controller.linear_response import LinearResponse, Modes, scaled_time
from aeromanip.controller.params import ParameterError, VehicleParams, require_non_negative, require_positive
from aeromanip.controller.predictor import (
    INPUTS,
    MODEL_SIZE,
    OUT_SIZE,
    PITCH,
    PITCH_TORQUE,
    ROLL,
    ROLL_TORQUE,
    ROW_SIZE,
    THRUST,
    YAW,
    ModelConstants,
    ResponseTable,
    last_acting,
    predicted,
)
from aeromanip.controller.transforms import DecoupledCoords, PlantCoords, decoupled_to_plant, plant_to_decoupled
from aeromanip.controller.types import Command, DistEst, VehicleState
from aeromanip.controller.vec3 import ZERO, Mat3, Vec3, matTvec, matvec, norm, scale

DEFAULT_LEAD_TIME_CONSTANT = 0.01
"""The lead's shaped response [s] by default (compensation.md §5). On the iris preset (its
motion-capture noise; the shipped pick-and-place, seed 3, the transport at cruise) the exact
inverse (0) sent commanded rates spread 0.221 rad/s against the uncompensated loop's 0.045 and
tracked worse than no compensation (12.4 against 8.9 mm rms); 10 ms: 0.069 rad/s, 5.8 mm."""

CHANNELS = ("roll_rate", "pitch_rate", "yaw_rate", "thrust", "roll_torque", "pitch_torque")
"""The modelled channels, in the order of :attr:`VehicleResponse.channels` (their indices:
``controller/predictor.py``'s ROLL ... PITCH_TORQUE)."""


@dataclass(frozen=True)
class VehicleResponse:
    """What the controller believes the vehicle does with its commands; None: at once.

    roll_rate, pitch_rate, yaw_rate: the body rate [rad/s, FLU x, y, z] per commanded body rate
    (``R^T quad_rate``), unit DC gain; thrust: the total thrust [N] per commanded thrust, unit DC
    gain; roll_torque, pitch_torque: the body rate disturbance [rad/s] per joint torque seen in the
    body frame (``R^T link_torque`` [N m], x and y), zero DC gain (the reaction that an on-board
    feed-forward cancels only after its motors' lag); state_delay [s]: age of the reported state.
    """

    roll_rate: LinearResponse | None = None
    pitch_rate: LinearResponse | None = None
    yaw_rate: LinearResponse | None = None
    thrust: LinearResponse | None = None
    roll_torque: LinearResponse | None = None
    pitch_torque: LinearResponse | None = None
    state_delay: float = 0.0

    def __post_init__(self) -> None:
        require_non_negative("state_delay", self.state_delay)
        for name in ("roll_rate", "pitch_rate", "yaw_rate", "thrust"):
            model = getattr(self, name)
            if model is not None and abs(model.dc_gain - 1.0) > 1e-3:
                raise ParameterError(name, f"expected a unit DC gain, got {model.dc_gain:.6g}")
        for name in ("roll_torque", "pitch_torque"):
            model = getattr(self, name)
            if model is not None and abs(model.dc_gain) > 1e-3:
                raise ParameterError(name, f"expected a zero DC gain, got {model.dc_gain:.6g}")

    @property
    def channels(self) -> tuple[LinearResponse | None, ...]:
        return (self.roll_rate, self.pitch_rate, self.yaw_rate, self.thrust, self.roll_torque, self.pitch_torque)

    @property
    def empty(self) -> bool:
        return self.state_delay == 0.0 and all(m is None for m in self.channels)

    @property
    def body_rates(self) -> bool:
        """Whether the rates are modelled on body axes (any rate or torque-reaction response)."""
        c = self.channels
        return any(c[i] is not None for i in (ROLL, PITCH, YAW, ROLL_TORQUE, PITCH_TORQUE))

    def with_time_scale(self, factor: float) -> VehicleResponse:
        """Every time constant, dead time and the state delay ``factor`` times longer (a model
        that is wrong by that factor)."""
        c = [scaled_time(m, factor) for m in self.channels]
        return VehicleResponse(c[0], c[1], c[2], c[3], c[4], c[5],
                               state_delay=self.state_delay * require_positive("factor", factor))

    @classmethod
    def first_order(cls, rate_lag: float = 0.0, thrust_lag: float = 0.0, state_delay: float = 0.0) -> VehicleResponse:
        """First-order lags [s] (0: none) on the three body rates and on the thrust, and the state
        delay [s]: the model of a mission file's ``control`` section."""
        rate = LinearResponse.first_order_lag(rate_lag) if require_non_negative("rate_lag", rate_lag) > 0 else None
        thrust = (LinearResponse.first_order_lag(thrust_lag)
                  if require_non_negative("thrust_lag", thrust_lag) > 0 else None)
        return cls(rate, rate, rate, thrust, state_delay=state_delay)


@dataclass(frozen=True)
class CompensationParams:
    """The stage's configuration: the vehicle's response, whether to predict over the hold
    interval (to the instant the held command is meant for, compensation.md §4), the vehicle's
    limits (thrust [N], norm of the rate [rad/s]) the led commands stay within, the predictor's
    largest integration step [s], and ``lead_time_constant`` [s]: the first-order response the
    lead shapes the thrust and the roll/pitch rate into (compensation.md §5; 0: the exact
    one-period inverse, which multiplies the sensing noise by 1/(1 - e^{-T/tau})).
    """

    response: VehicleResponse = field(default_factory=VehicleResponse)
    predict_hold: bool = False
    thrust_min: float = 0.0
    thrust_max: float = math.inf
    max_rate: float = math.inf
    max_step: float = 0.005
    lead_time_constant: float = DEFAULT_LEAD_TIME_CONSTANT

    def __post_init__(self) -> None:
        require_non_negative("thrust_min", self.thrust_min)
        if not self.thrust_max > self.thrust_min:
            raise ParameterError("thrust_max",
                                 f"expected more than thrust_min ({self.thrust_min}), got {self.thrust_max}")
        if not self.max_rate > 0.0:
            raise ParameterError("max_rate", f"expected a positive number, got {self.max_rate}")
        require_positive("max_step", self.max_step)
        require_non_negative("lead_time_constant", self.lead_time_constant)

    @property
    def active(self) -> bool:
        """False: nothing configured, the stage is the identity."""
        return self.predict_hold or not self.response.empty


@dataclass(frozen=True)
class AppliedCommand:
    """A command as the vehicle applied it from ``t`` [s] on: thrust [N], quad_rate [rad/s, world],
    link_torque [N m, world], and their body-frame forms the response models are driven by
    (body_rate = R^T quad_rate, body_torque = R^T link_torque, with the predicted attitude);
    control: a control tick (False: a torque sub-tick, thrust and rate unchanged)."""

    t: float
    thrust: float
    quad_rate: Vec3
    link_torque: Vec3
    body_rate: Vec3
    body_torque: Vec3
    control: bool = True
    row: tuple[float, ...] = field(init=False, repr=False, compare=False)
    """The command as the predictor's kernels read it (``controller/predictor.py``): the time, the
    six channels' inputs, the world rate and the joint torque."""

    def __post_init__(self) -> None:
        b, q, w, tq = self.body_rate, self.body_torque, self.quad_rate, self.link_torque
        object.__setattr__(self, "row", (self.t, b[0], b[1], b[2], self.thrust, q[0], q[1], *w, *tq))

    def channel_input(self, channel: int) -> float:
        return self.row[INPUTS + channel]


@dataclass(frozen=True)
class CompensationMemory:
    """What the stage remembers between ticks: the response models' states at ``anchor`` [s]
    (the moment the last reported state was true; None for a channel without a model) and the
    commands applied since (and the one in effect then)."""

    anchor: float
    modes: tuple[Modes | None, ...]
    history: tuple[AppliedCommand, ...]


@dataclass(frozen=True)
class Prediction:
    """The state the law is to see and what the lead needs.

    t_law: the instant the law is evaluated for [s]; state: the state predicted for it; memory:
    advanced to this tick's reported state; attitude_law: the predicted attitude at ``t_law``;
    attitude_hold: at the middle of the hold interval (the vehicle turns the held world rate into
    body axes with it); effect_modes: per channel, its state when the new command starts to act on
    it (``t + dead time``); t: the tick [s]."""

    t: float
    t_law: float
    state: VehicleState
    memory: CompensationMemory | None
    attitude_law: Mat3
    attitude_hold: Mat3
    effect_modes: tuple[Modes | None, ...] = ()
    t_torque: float | None = None
    torque_state: VehicleState | None = None


def _as_is(x: Any, *_: Any) -> Any:
    """A buffer of the plain path: the Python list itself."""
    return x


class PredictorKernels(NamedTuple):
    """The functions the predictor's inner loops run (``controller/predictor.py``) and how its
    buffers are made: these plain ones on Python lists (:data:`PLAIN_PREDICTOR`), or the same
    functions compiled on numpy arrays (``mission/fast_compile.py``), with the same results.

    floats, ints, complexes: a buffer of a list (of rows of ``width``, when given); zeros: ``rows``
    rows of ``width`` zeros (complex ones with ``complex_``); listed: the nested lists of Python
    numbers of a buffer."""

    predict: Callable[..., None]
    floats: Callable[..., Any]
    ints: Callable[..., Any]
    complexes: Callable[..., Any]
    zeros: Callable[[int, int, bool], Any]
    listed: Callable[[Any], Any]


def _zero_rows(rows: int, width: int, complex_: bool) -> list[list[Any]]:
    """A buffer of the plain path: ``rows`` lists of ``width`` zeros."""
    zero = 0j if complex_ else 0.0
    return [[zero] * width for _ in range(rows)]


PLAIN_PREDICTOR = PredictorKernels(predicted, _as_is, _as_is, _as_is, _zero_rows, _as_is)


@dataclass(frozen=True)
class Compensator:
    """The stage for one loop: ``params`` and the loop's control period [s] and torque period [s]
    (the joint torque's hold; the control period when the torque is held with the rest), and the
    predictor's kernels (plain, or compiled: the same results)."""

    params: CompensationParams
    period: float
    torque_period: float
    kernels: PredictorKernels = PLAIN_PREDICTOR

    def __post_init__(self) -> None:
        require_positive("period", self.period)
        require_positive("torque_period", self.torque_period)
        models = self.params.response.channels
        object.__setattr__(self, "_table", _response_table(models, self.kernels))
        object.__setattr__(self, "_orders", tuple(0 if m is None else m.order for m in models))

    @property
    def active(self) -> bool:
        return self.params.active

    # -- instants -------------------------------------------------------------------------------
    def law_offset(self) -> float:
        """How far past the tick [s] the law is evaluated: the tilt rate's dead time plus, with
        ``predict_hold``, (3/2 - beta) control periods (compensation.md §4: the held command then
        acts, on average over the interval, as the continuous law would at its middle; 1/2 with
        no rate or thrust response)."""
        p = self.params
        if not p.active:
            return 0.0
        response = p.response
        primary = response.roll_rate or response.pitch_rate or response.thrust
        dead = 0.0 if primary is None else primary.dead_time
        if not p.predict_hold:
            return dead
        beta = 1.0 if primary is None else primary.mean_fraction(self.period)
        return dead + (1.5 - beta) * self.period

    def torque_offset(self, hold: float) -> float:
        """How far past a torque update [s] its torque is meant for: half its hold ``hold`` with
        ``predict_hold`` (the joint servo applies it at once), else 0."""
        return 0.5 * hold if self.params.predict_hold else 0.0

    # -- the stage ------------------------------------------------------------------------------
    def predict(self, memory: CompensationMemory | None, state: VehicleState, t: float, vehicle: VehicleParams,
                locked: bool, dist_est: DistEst, offset: float | None = None,
                torque_hold: float | None = None) -> Prediction:
        """The state the law is to see at the tick ``t`` [s] given the reported ``state``; the law
        runs ``offset`` [s] past the tick (default :meth:`law_offset`; a torque sub-tick passes
        :meth:`torque_offset`: only its joint torque is used). ``vehicle``: the masses and link the
        law believes; ``locked``: the link is rigid along the thrust axis; ``dist_est``: b_hat [N]
        or d_hat [N, world]; ``torque_hold``: at a control tick with a free link, the joint torque's
        hold [s] (its state is predicted too, :attr:`Prediction.torque_state`).

        Nothing configured, or no command sent yet (the first tick): ``state`` itself at ``t``."""
        if not self.params.active or memory is None:
            return Prediction(t, t, state, memory, state.attitude, state.attitude)
        response = self.params.response
        control = offset is None
        t_meas = t - response.state_delay
        t_law = t + (self.law_offset() if offset is None else offset)
        t_hold = t + 0.5 * self.period if control and response.body_rates else t_law
        t_torque = None
        if control and not locked and torque_hold is not None and t + self.torque_offset(torque_hold) != t_law:
            t_torque = t + self.torque_offset(torque_hold)
        marks = [t_law, t_hold] if t_torque is None else [t_law, t_hold, t_torque]
        mem, states, effect = _predict(self, memory, state, t_meas, marks, vehicle, locked, dist_est,
                                       t if control else None)
        return Prediction(t, t_law, states[0][0], mem, states[0][0].attitude, states[1][0].attitude, effect,
                          t_torque, None if t_torque is None else states[2][0])

    def lead(self, prediction: Prediction, law: Command, torque: Vec3 | None = None) -> Command:
        """The command to send: the law's thrust and rate led through the inverse of their
        responses over one control period, within the vehicle's limits, with the joint torque
        ``torque`` (the law's at :attr:`Prediction.t_torque`; default the law's own)."""
        p = self.params
        if not p.active or prediction.memory is None:
            return law
        response, T = p.response, self.period
        thrust = law.thrust
        if response.thrust is not None:
            z = prediction.effect_modes[THRUST]
            assert z is not None
            thrust = response.thrust.held_input_for(z, self._shaped(response.thrust, z, thrust), T)
        thrust = min(max(thrust, p.thrust_min), p.thrust_max)
        if torque is None:
            torque = law.link_torque
        rate = law.quad_rate
        if response.body_rates:
            rate = self._led_rate(prediction, rate, torque)
        r = norm(rate)
        if r > p.max_rate:
            rate = scale(p.max_rate / r, rate)
        return Command(thrust, rate, torque)

    def remember(self, memory: CompensationMemory | None, prediction: Prediction, applied: Command,
                 control: bool = True) -> CompensationMemory:
        """The memory after ``applied`` (the command as the vehicle applied it, after its limits)
        went out at the prediction's tick: a control tick (thrust, rate and torque) or a torque
        sub-tick (``control`` False)."""
        response = self.params.response
        t = prediction.t
        hold = prediction.attitude_hold
        entry = AppliedCommand(t, applied.thrust, applied.quad_rate, applied.link_torque,
                               matTvec(hold, applied.quad_rate), matTvec(hold, applied.link_torque), control)
        if memory is None:
            anchor = t - response.state_delay
            modes = tuple(None if m is None else m.at_rest(entry.channel_input(i))
                          for i, m in enumerate(response.channels))
            memory = CompensationMemory(anchor, modes, ())
        mem = prediction.memory if prediction.memory is not None else memory
        return CompensationMemory(mem.anchor, mem.modes, _pruned(response, mem.history + (entry,), mem.anchor))

    # -- helpers --------------------------------------------------------------------------------
    def _led_rate(self, prediction: Prediction, rate: Vec3, torque: Vec3) -> Vec3:
        """The world rate whose body-axis form, held over the control period, brings the roll and
        pitch rate responses (plus the joint torque's reaction) to the law's rate at the end. The
        yaw rate is sent as the law gives it: it does not turn the thrust direction, and a yaw loop
        is far slower than a control period (its one-period inverse would ask for hundreds of
        rad/s); its response still enters the prediction."""
        response, T = self.params.response, self.period
        desired = matTvec(prediction.attitude_law, rate)
        body_torque = matTvec(prediction.attitude_hold, torque)
        channels, modes = response.channels, prediction.effect_modes
        body = []
        for axis in range(3):
            model = channels[axis]
            target = desired[axis]
            if axis < 2:
                reaction = channels[ROLL_TORQUE + axis]
                zr = modes[ROLL_TORQUE + axis]
                if reaction is not None and zr is not None:
                    dead = model.dead_time if model is not None else 0.0
                    ahead = reaction.advance(zr, body_torque[axis], max(0.0, dead + T - reaction.dead_time))
                    target -= reaction.output(ahead)
            z = modes[axis]
            if model is None or z is None or axis == YAW:
                body.append(target)
            else:
                body.append(model.held_input_for(z, self._shaped(model, z, target), T))
        return matvec(prediction.attitude_hold, (body[0], body[1], body[2]))

    def _shaped(self, model: LinearResponse, z: Modes, target: float) -> float:
        """Where the lead brings ``model``'s output by the end of one control period from the state
        ``z``: the law's ``target`` followed as a first-order lag of ``lead_time_constant``,
        ``y + (1 - e^{-T/tau_f}) (target - y)`` (the target itself with ``tau_f = 0``)."""
        tau = self.params.lead_time_constant
        if tau == 0.0:
            return target
        y = model.output(z)
        return y + (1.0 - math.exp(-self.period / tau)) * (target - y)


# -- the history ----------------------------------------------------------------------------------
def _pruned(response: VehicleResponse, history: tuple[AppliedCommand, ...],
            anchor: float) -> tuple[AppliedCommand, ...]:
    """The commands still needed: from the one in effect at ``anchor`` minus the longest dead time."""
    dead = max((m.dead_time for m in response.channels if m is not None), default=0.0)
    return history[last_acting([e.row for e in history], 0.0, anchor - dead):]


def _response_table(models: Sequence[LinearResponse | None], kernels: PredictorKernels) -> ResponseTable:
    """The channels' responses as the kernels' buffers (poles and residues padded with zeros to the
    largest order; dead time 0 for a channel without a model)."""
    width = max((m.order for m in models if m is not None), default=1)

    def padded(values: tuple[complex, ...]) -> list[complex]:
        return [*values, *([0j] * (width - len(values)))]

    return ResponseTable(kernels.complexes([padded(() if m is None else m.poles) for m in models], width),
                         kernels.complexes([padded(() if m is None else m.residues) for m in models], width),
                         kernels.floats([0.0 if m is None else m.dead_time for m in models]))


_NO_COMMAND = (-math.inf,) + (0.0,) * (ROW_SIZE - 1)
"""The kernels' history row standing for an empty history (every input 0, as before a first command)."""


# -- the predictor --------------------------------------------------------------------------------
def _step_times(history: Sequence[AppliedCommand], t0: float, marks: Sequence[float], max_step: float) -> list[float]:
    """The integration grid from ``t0`` to the last mark: every control tick in between (where an
    unmodelled thrust or rate jumps), every mark, steps no longer than ``max_step``."""
    end = max(marks)
    cuts = {t0, end, *(m for m in marks if m > t0)}
    cuts.update(e.t for e in history if e.control and t0 < e.t < end)
    grid = sorted(cuts)
    out = [grid[0]]
    for a, b in zip(grid, grid[1:], strict=False):
        n = max(1, math.ceil((b - a) / max_step - 1e-9))
        out.extend(a + (b - a) * j / n for j in range(1, n))
        out.append(b)
    return out


def _predict(stage: Compensator, memory: CompensationMemory, state: VehicleState, t_meas: float,
             marks: Sequence[float], vehicle: VehicleParams, locked: bool, dist_est: DistEst, t_effect: float | None
             ) -> tuple[CompensationMemory, list[tuple[VehicleState, Vec3]], tuple[Modes | None, ...]]:
    """The prediction at a tick (compensation.md §3; ``controller/predictor.py``'s
    :func:`~aeromanip.controller.predictor.predicted`): the memory with its response states moved
    to ``t_meas`` (never back); the plant model integrated from ``state`` at ``t_meas`` (RK4)
    through ``marks``, per mark the predicted state and world rate there; and, with a control
    tick's ``t_effect``, each channel's state when a command sent then starts to act on it."""
    k = stage.kernels
    table: ResponseTable = stage.__dict__["_table"]
    width = len(table.poles[0])
    moved = t_meas > memory.anchor
    history = _pruned(stage.params.response, memory.history, t_meas) if moved else memory.history
    grid = _step_times(history, t_meas, marks, stage.params.max_step)
    orders = [0 if z is None else o for o, z in zip(stage.__dict__["_orders"], memory.modes, strict=True)]
    padded = [[0j] * width if z is None else [*z, *([0j] * (width - len(z)))] for z in memory.modes]
    modes, effect = k.complexes(padded, width), k.zeros(len(CHANNELS), width, True)
    n = 2 * len(grid) - 1
    out = k.zeros(len(grid), OUT_SIZE, False)
    body = stage.params.response.body_rates
    rows = k.floats([e.row for e in memory.history] or [_NO_COMMAND], ROW_SIZE)
    k.predict(table, k.ints(orders), rows, len(memory.history) - len(history), memory.anchor, t_meas,
              math.nan if t_effect is None else t_effect, k.floats(grid), k.floats(_pack(vehicle, state, locked)),
              _model_constants(vehicle, locked, dist_est, body), modes, effect, k.zeros(len(CHANNELS), width, True),
              k.zeros(len(CHANNELS), n, False), k.zeros(len(CHANNELS), n, False), out)
    states = k.listed(out)
    found: dict[float, tuple[VehicleState, Vec3]] = {}
    for m in marks:
        if m <= t_meas:
            start = (states[0][MODEL_SIZE], states[0][MODEL_SIZE + 1], states[0][MODEL_SIZE + 2])
            found[m] = (state, matvec(state.attitude, start) if body else start)
    for i in range(1, len(grid)):
        for m in marks:
            if m == grid[i]:
                s = states[i]
                found[m] = _unpack(vehicle, s, locked, (s[MODEL_SIZE], s[MODEL_SIZE + 1], s[MODEL_SIZE + 2]), body)
    mem = memory
    if moved:
        mem = replace(memory, anchor=t_meas, modes=_modes_of(k.listed(modes), orders), history=history)
    return mem, [found[m] for m in marks], () if t_effect is None else _modes_of(k.listed(effect), orders)


def _modes_of(buffer: list[list[complex]], orders: Sequence[int]) -> tuple[Modes | None, ...]:
    """Each channel's modal state of a buffer (None without a model)."""
    return tuple(tuple(buffer[c][:o]) if o else None for c, o in enumerate(orders))


def _pack(vehicle: VehicleParams, state: VehicleState, locked: bool) -> list[float]:
    """The integrated state (:data:`~aeromanip.controller.predictor.MODEL_SIZE` floats): p_cm,
    v_cm, R (row-major) and n and w (zeros with a locked link)."""
    z = PlantCoords(state.load_pos, state.load_vel, state.quad_pos, state.quad_vel, state.thrust_dir)
    x = plant_to_decoupled(vehicle, ZERO, ZERO, z)
    a = state.attitude
    link = (0.0,) * 6 if locked else (*x.link_dir, *x.link_rate)
    return [*x.cm_pos_err, *x.cm_vel_err, *a[0], *a[1], *a[2], *link]


def _unpack(vehicle: VehicleParams, s: Sequence[float], locked: bool, rate: Vec3, body: bool
            ) -> tuple[VehicleState, Vec3]:
    """The state of the integrated ``s`` (locked: the link along r, turning with the rate), and
    the world rate."""
    att: Mat3 = ((s[6], s[7], s[8]), (s[9], s[10], s[11]), (s[12], s[13], s[14]))
    world = matvec(att, rate) if body else rate
    r = (s[8], s[11], s[14])
    if locked:
        n = r
        k = world[0] * r[0] + world[1] * r[1] + world[2] * r[2]
        w = (world[0] - k * r[0], world[1] - k * r[1], world[2] - k * r[2])
    else:
        n, w = (s[15], s[16], s[17]), (s[18], s[19], s[20])
    z = decoupled_to_plant(vehicle, ZERO, ZERO, DecoupledCoords((s[0], s[1], s[2]), (s[3], s[4], s[5]), r, n, w))
    return VehicleState(z.quad_pos, z.quad_vel, z.load_pos, z.load_vel, att), world


def _model_constants(vehicle: VehicleParams, locked: bool, dist_est: DistEst, body: bool) -> ModelConstants:
    """The constants of the predictor's field (``controller/predictor.py``'s
    :func:`~aeromanip.controller.predictor.model_field`): the masses and link the law believes and
    its disturbance estimate, b_hat [N] or d_hat [N, world]."""
    big, small, L = vehicle.quad_mass, vehicle.load_mass, vehicle.link_length
    tot = big + small
    k_tau = tot / (big * small * L * L) if small > 0.0 else 0.0
    if isinstance(dist_est, tuple):
        b = 0.0
        fx, fy, fz = dist_est
    else:
        b = float(dist_est)
        fx = fy = fz = 0.0
    return ModelConstants(body, locked, b, float(fx), float(fy), float(fz), 1.0 / tot, 1.0 / (L * big), k_tau,
                          vehicle.gravity)


__all__ = [
    "CHANNELS", "PLAIN_PREDICTOR", "AppliedCommand", "CompensationMemory", "CompensationParams", "Compensator",
    "Prediction", "PredictorKernels", "VehicleResponse",
]
