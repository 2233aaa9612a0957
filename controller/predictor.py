"""The compensation stage's inner loops (controller/compensation.md §2, §3), on floats, tuples and
indexable buffers only, so that the compiled fast path (``mission/fast_compile.py``) compiles
these same functions: the plain path runs them on Python lists, the compiled one on numpy arrays
(nothing is written twice, and the two give the same bits).

- :func:`walk_responses`: every modelled channel's response (modal form, exact over an interval
  with its input held, ``controller/linear_response.py``) driven by the applied commands, its
  outputs at a channel's queries and its state at the last one;
- :func:`predicted_states`: the controller's plant model (the field (13) in absolute coordinates
  with the full attitude, :func:`model_field`) integrated with classical RK4 over a grid, driven
  by those responses' outputs and the applied commands.

Buffers are indexed ``a[i][j]`` (a list of lists, or a 2-D array): ``history[k]`` is one applied
command (:data:`ROW_SIZE` floats: its time [s], its six channel inputs in
``compensation.CHANNELS``' order, its world rate [rad/s] and joint torque [N m]; the indices below).
"""

from __future__ import annotations

import cmath
import math
from collections.abc import Sequence
from typing import Any, NamedTuple

from aeromanip.controller.rk4 import State, rk4_sum21, stage21
from aeromanip.controller.vec3 import Vec3

MODEL_SIZE = 21
"""The integrated state: p_cm, v_cm, R (row-major) and n, w (zeros with a locked link)."""

ROLL, PITCH, YAW, THRUST, ROLL_TORQUE, PITCH_TORQUE = range(6)
"""The channels (``compensation.CHANNELS``): body rates, thrust, the joint torque's reaction."""

T, INPUTS, QUAD_RATE, LINK_TORQUE, ROW_SIZE = 0, 1, 7, 10, 13
"""Where a history row holds its time, its channels' inputs (channel ``c`` at ``INPUTS + c``), its
world rate (3) and joint torque (3, world), and its length."""

OUT_SIZE = MODEL_SIZE + 3
"""A row of :func:`predicted_states`' output: the state and the rate the plant feels there."""


class ResponseTable(NamedTuple):
    """The channels' responses as buffers: per channel its poles and residues (padded to the
    largest order) and its dead time [s]."""

    poles: Any
    residues: Any
    dead_times: Any


class ModelConstants(NamedTuple):
    """What the predictor's field needs of the vehicle the law believes (:func:`model_field`):
    body: the rate is a body rate (``varpi = R rate``); locked: the link rigid along r (no link
    state); b: the thrust disturbance estimate [N]; fx, fy, fz: the force estimate [N, world];
    inv_tot = 1/(M+m); c_link = 1/(L M); k_tau = (M+m)/(M m L^2) (0 without a load); g."""

    body: bool
    locked: bool
    b: float
    fx: float
    fy: float
    fz: float
    inv_tot: float
    c_link: float
    k_tau: float
    gravity: float


# -- the responses --------------------------------------------------------------------------------
def advance_modes(poles: Sequence[complex], order: int, z: Any, u: float, h: float) -> None:
    """The modal state ``z`` moved ``h`` [s] on in place with the input ``u`` held (exact,
    compensation.md §2: ``z_i <- e^{p_i h} z_i + (e^{p_i h} - 1)/p_i u``); ``h == 0``: unchanged."""
    if h == 0.0:
        return
    for i in range(order):
        p = poles[i]
        e = cmath.exp(p * h)
        z[i] = e * z[i] + (e - 1.0) / p * u


def modes_output(residues: Sequence[complex], order: int, z: Sequence[complex]) -> float:
    """``y = Re sum_i c_i z_i`` (compensation.md §2)."""
    acc = 0j
    for i in range(order):
        acc = acc + residues[i] * z[i]
    return acc.real


def last_acting(history: Any, dead: float, t: float) -> int:
    """The index of the last command acting at or before ``t`` (each acts from its time plus
    ``dead``; 0 when none does yet: before the first, the first is held)."""
    k = 0
    while k + 1 < len(history) and history[k + 1][T] + dead <= t:
        k += 1
    return k


def walk_to(poles: Sequence[complex], order: int, dead: float, channel: int, z: Any, history: Any, k: int,
            cur: float, q: float) -> int:
    """One channel's modal state ``z`` moved in place from ``cur`` to ``q`` (>= cur) under the
    history's inputs, ``history[k]`` the command acting at ``cur`` (each acts from its time plus
    ``dead``); the index of the one acting at ``q``."""
    n = len(history)
    u = history[k][INPUTS + channel] if n > 0 else 0.0
    while k + 1 < n and history[k + 1][T] + dead <= q:
        nxt = history[k + 1][T] + dead
        advance_modes(poles, order, z, u, nxt - cur)
        cur = nxt
        k += 1
        u = history[k][INPUTS + channel]
    advance_modes(poles, order, z, u, q - cur)
    return k


def walk_channel(poles: Sequence[complex], residues: Sequence[complex], order: int, dead: float, channel: int,
                 z: Any, t0: float, history: Any, queries: Sequence[float], out: Any) -> None:
    """One channel's response from its state ``z`` at ``t0`` driven by ``history``: its outputs
    at the increasing ``queries`` (>= t0) into ``out``, and ``z`` moved in place to the last."""
    k = last_acting(history, dead, t0)
    cur = t0
    for j in range(len(queries)):
        k = walk_to(poles, order, dead, channel, z, history, k, cur, queries[j])
        cur = queries[j]
        out[j] = modes_output(residues, order, z)


def walk_responses(table: ResponseTable, orders: Sequence[int], modes: Any, t0: float, history: Any,
                   queries: Any, out: Any) -> None:
    """:func:`walk_channel` for every channel ``c`` of ``orders[c]`` modes (0: none, skipped):
    ``modes[c]`` (its state at ``t0``) moved in place to ``queries[c]``'s last, its outputs there
    into ``out[c]``."""
    for c in range(len(orders)):
        if orders[c] > 0:
            walk_channel(table.poles[c], table.residues[c], orders[c], table.dead_times[c], c, modes[c], t0,
                         history, queries[c], out[c])


def walk_states(table: ResponseTable, orders: Sequence[int], modes: Any, t0: float, history: Any, t: float,
                acting: bool) -> None:
    """Every channel's modal state ``modes[c]`` moved in place from ``t0`` to ``t`` or, with
    ``acting``, to when a command sent at ``t`` starts to act on it (``max(t + dead time, t0)``)."""
    for c in range(len(orders)):
        if orders[c] > 0:
            dead = table.dead_times[c]
            q = max(t + dead, t0) if acting else t
            walk_to(table.poles[c], orders[c], dead, c, modes[c], history, last_acting(history, dead, t0), t0, q)


def copy_modes(orders: Sequence[int], source: Any, target: Any) -> None:
    """``target[c] = source[c]`` for every modelled channel."""
    for c in range(len(orders)):
        for i in range(orders[c]):
            target[c][i] = source[c][i]


# -- the plant model ------------------------------------------------------------------------------
def model_field(s: Sequence[float], thrust: float, rate: Vec3, torque: Vec3, m: ModelConstants) -> State:
    """The controller's plant model in absolute coordinates (compensation.md §3): the field (13)
    of :func:`controller.transforms.decoupled_vector_field` with ``p*_cm = 0`` and the actual
    thrust ``U`` (u = U/(M+m), alpha from (12) with the joint torque ``torque`` [N m, world]), plus
    ``R' = S(varpi) R``, written out (the hot path); the link's six derivatives are zero when
    ``m.locked``. With ``m.body`` the rate is the body rate (``varpi = R rate``)."""
    r00, r01, r02, r10, r11, r12, r20, r21, r22 = s[6], s[7], s[8], s[9], s[10], s[11], s[12], s[13], s[14]
    if m.body:
        bx, by, bz = rate
        wx, wy, wz = (r00 * bx + r01 * by + r02 * bz, r10 * bx + r11 * by + r12 * bz,
                      r20 * bx + r21 * by + r22 * bz)
    else:
        wx, wy, wz = rate
    inv_tot, fx, fy, fz = m.inv_tot, m.fx, m.fy, m.fz
    a = (thrust + m.b) * inv_tot
    cm = (s[3], s[4], s[5], a * r02 + fx * inv_tot, a * r12 + fy * inv_tot, a * r22 + fz * inv_tot - m.gravity,
          wy * r20 - wz * r10, wy * r21 - wz * r11, wy * r22 - wz * r12,
          wz * r00 - wx * r20, wz * r01 - wx * r21, wz * r02 - wx * r22,
          wx * r10 - wy * r00, wx * r11 - wy * r01, wx * r12 - wy * r02)
    if m.locked:
        return cm + (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    nx, ny, nz, vx, vy, vz = s[15], s[16], s[17], s[18], s[19], s[20]
    c_link, k_tau = m.c_link, m.k_tau
    q = (thrust + m.b) * c_link
    tx, ty, tz = torque
    tn = tx * nx + ty * ny + tz * nz
    return cm + (vy * nz - vz * ny, vz * nx - vx * nz, vx * ny - vy * nx,
                 q * (ny * r22 - nz * r12) + c_link * (ny * fz - nz * fy) + k_tau * (tx - tn * nx),
                 q * (nz * r02 - nx * r22) + c_link * (nz * fx - nx * fz) + k_tau * (ty - tn * ny),
                 q * (nx * r12 - ny * r02) + c_link * (nx * fy - ny * fx) + k_tau * (tz - tn * nz))


def model_step(s: Sequence[float], h: float, thrust0: float, thrust1: float, thrust2: float, rate0: Vec3,
               rate1: Vec3, rate2: Vec3, torque: Vec3, m: ModelConstants) -> State:
    """One classical RK4 step of :func:`model_field` over ``h`` [s] with the thrust and the rate
    at the step's start, middle and end, the joint torque held (compensation.md §3)."""
    h2 = 0.5 * h
    k1 = model_field(s, thrust0, rate0, torque, m)
    k2 = model_field(stage21(h2, k1, s), thrust1, rate1, torque, m)
    k3 = model_field(stage21(h2, k2, s), thrust1, rate1, torque, m)
    k4 = model_field(stage21(h, k3, s), thrust2, rate2, torque, m)
    return rk4_sum21(s, k1, k2, k3, k4, h / 6.0)


def mean_torque(history: Any, a: float, b: float) -> Vec3:
    """The time average of the applied joint torque over [a, b] [N m, world] (at ``a`` when the
    interval is empty)."""
    n = len(history)
    k = last_acting(history, 0.0, a)
    sx = sy = sz = 0.0
    cur = a
    while cur < b:
        nxt = history[k + 1][T] if k + 1 < n else math.inf
        end = min(nxt, b)
        w = end - cur
        tq = history[k]
        sx, sy, sz = sx + w * tq[LINK_TORQUE], sy + w * tq[LINK_TORQUE + 1], sz + w * tq[LINK_TORQUE + 2]
        cur = end
        if nxt <= b:
            k += 1
    h = b - a
    if h > 0.0:
        return (sx / h, sy / h, sz / h)
    last = history[k]
    return (last[LINK_TORQUE], last[LINK_TORQUE + 1], last[LINK_TORQUE + 2])


def felt_thrust(command: Sequence[float], orders: Sequence[int], outs: Any, j: int) -> float:
    """The thrust [N] the plant feels at query ``j``: the thrust response's output there, or,
    unmodelled, the ``command`` in effect."""
    return outs[THRUST][j] if orders[THRUST] > 0 else command[INPUTS + THRUST]


def felt_rate(command: Sequence[float], orders: Sequence[int], outs: Any, j: int, body: bool) -> Vec3:
    """The rate the plant feels at query ``j``: on body axes (``body``), each axis's response
    output there (or, unmodelled, the ``command``'s body rate) plus the joint torque's reaction on
    roll and pitch; else the command's world rate."""
    if not body:
        return (command[QUAD_RATE], command[QUAD_RATE + 1], command[QUAD_RATE + 2])
    wx, wy, wz = command[INPUTS + ROLL], command[INPUTS + PITCH], command[INPUTS + YAW]
    if orders[ROLL] > 0:
        wx = outs[ROLL][j]
    if orders[PITCH] > 0:
        wy = outs[PITCH][j]
    if orders[YAW] > 0:
        wz = outs[YAW][j]
    if orders[ROLL_TORQUE] > 0:
        wx += outs[ROLL_TORQUE][j]
    if orders[PITCH_TORQUE] > 0:
        wy += outs[PITCH_TORQUE][j]
    return (wx, wy, wz)


def step_queries(grid: Sequence[float], anchor: float, queries: Any) -> None:
    """Every channel's queries (``queries[c]``): the grid's start, then each step's middle and
    end, none before ``anchor`` (where the responses' states are known)."""
    for c in range(len(queries)):
        row = queries[c]
        row[0] = max(grid[0], anchor)
        for i in range(len(grid) - 1):
            row[2 * i + 1] = max(0.5 * (grid[i] + grid[i + 1]), anchor)
            row[2 * i + 2] = max(grid[i + 1], anchor)


def write_row(out: Any, i: int, x: Sequence[float], rate: Vec3) -> None:
    """``out[i]``: the state ``x`` and the rate felt there."""
    row = out[i]
    for j in range(MODEL_SIZE):
        row[j] = x[j]
    row[MODEL_SIZE], row[MODEL_SIZE + 1], row[MODEL_SIZE + 2] = rate


def predicted_states(table: ResponseTable, orders: Sequence[int], modes: Any, anchor: float, history: Any,
                     grid: Sequence[float], s: Sequence[float], m: ModelConstants, queries: Any, outs: Any,
                     out: Any) -> None:
    """The plant model integrated from ``s`` (:data:`MODEL_SIZE` floats) at ``grid[0]`` over the
    grid (compensation.md §3), driven per step by the thrust and rates the plant feels at the
    step's start, middle and end (the responses from their ``modes`` at ``anchor``, walked over
    the ``history``, at ``queries``, outputs in ``outs``; :func:`felt_thrust`, :func:`felt_rate`)
    and the applied joint torque's mean over the step. ``out[0]``: ``s`` and the rate felt at
    the start; ``out[i + 1]``: the state at ``grid[i + 1]`` and the rate felt there."""
    step_queries(grid, anchor, queries)
    walk_responses(table, orders, modes, anchor, history, queries, outs)
    x: State = (s[0], s[1], s[2], s[3], s[4], s[5], s[6], s[7], s[8], s[9], s[10], s[11], s[12], s[13], s[14],
                s[15], s[16], s[17], s[18], s[19], s[20])
    write_row(out, 0, x, felt_rate(history[last_acting(history, 0.0, grid[0])], orders, outs, 0, m.body))
    for i in range(len(grid) - 1):
        e = history[last_acting(history, 0.0, grid[i])]
        j = 2 * i
        end = felt_rate(e, orders, outs, j + 2, m.body)
        x = model_step(x, grid[i + 1] - grid[i], felt_thrust(e, orders, outs, j), felt_thrust(e, orders, outs, j + 1),
                       felt_thrust(e, orders, outs, j + 2), felt_rate(e, orders, outs, j, m.body),
                       felt_rate(e, orders, outs, j + 1, m.body), end, mean_torque(history, grid[i], grid[i + 1]), m)
        write_row(out, i + 1, x, end)


def predicted(table: ResponseTable, orders: Sequence[int], history: Any, pruned: int, anchor: float, t_meas: float,
              t_effect: float, grid: Sequence[float], s: Sequence[float], m: ModelConstants, modes: Any, effect: Any,
              scratch: Any, queries: Any, outs: Any, out: Any) -> None:
    """The stage's prediction at a tick (compensation.md §3): the responses' ``modes`` moved in
    place from ``anchor`` to the reported state's instant ``t_meas`` (when later) under the
    ``history``; then, with the commands still needed (``history[pruned:]``), ``effect`` (unless
    ``t_effect`` is NaN) their states when a command sent at ``t_effect`` starts to act
    (:func:`walk_states`), and the plant model from ``s`` at ``grid[0]`` over the grid into
    ``out`` (:func:`predicted_states`, on ``scratch``, a copy of the moved modes)."""
    t0 = anchor
    if t_meas > anchor:
        walk_states(table, orders, modes, anchor, history, t_meas, False)
        t0 = t_meas
    needed = history[pruned:]
    if t_effect == t_effect:
        copy_modes(orders, modes, effect)
        walk_states(table, orders, effect, t0, needed, t_effect, True)
    copy_modes(orders, modes, scratch)
    predicted_states(table, orders, scratch, t0, needed, grid, s, m, queries, outs, out)


__all__ = [
    "INPUTS", "LINK_TORQUE", "MODEL_SIZE", "OUT_SIZE", "PITCH", "PITCH_TORQUE", "QUAD_RATE", "ROLL", "ROLL_TORQUE",
    "ROW_SIZE", "T", "THRUST", "YAW",
    "ModelConstants", "ResponseTable", "advance_modes", "felt_rate", "felt_thrust", "last_acting", "mean_torque",
    "copy_modes", "model_field", "model_step", "modes_output", "predicted", "predicted_states", "step_queries",
    "walk_channel", "walk_responses", "walk_states", "walk_to", "write_row",
]
