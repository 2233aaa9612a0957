"""The original plant (1)-(5) of the paper on z = (p, v, P, V, R), spec §2, integrated with a
fixed-step classical Runge-Kutta scheme.

The state is a flat tuple of 21 floats: load position p (0-2), load velocity v (3-5), quadrotor
position P (6-8), quadrotor velocity V (9-11) and the attitude R row-major (12-20), world frame z
up. ``R' = S(varpi) R``; the thrust direction is ``r = R e3``. Hot-path code: scalar floats and
tuples only, so that the compiled fast path (``mission/fast_compile.py``) compiles these same
functions: the simulator's step (:func:`plant_step`, :func:`locked_step`) is one definition for
both paths. The RK4 stages and update on 21 and 15 floats are the controller's
(``controller/rk4.py``), shared with the compensation stage's predictor.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

from aeromanip.controller.rk4 import State, rk4_sum15, rk4_sum21, stage15, stage21
from aeromanip.controller.types import VehicleState
from aeromanip.controller.vec3 import Vec3, orthonormalized

STATE_SIZE = 21

def state_to_list(state: VehicleState) -> list[float]:
    a = state.attitude
    return [*state.load_pos, *state.load_vel, *state.quad_pos, *state.quad_vel, *a[0], *a[1], *a[2]]


def state_to_tuple(state: VehicleState) -> State:
    """The 21 floats of ``state`` (the order of :func:`state_to_list`)."""
    p, v, P, V, a = state.load_pos, state.load_vel, state.quad_pos, state.quad_vel, state.attitude
    return (p[0], p[1], p[2], v[0], v[1], v[2], P[0], P[1], P[2], V[0], V[1], V[2],
            a[0][0], a[0][1], a[0][2], a[1][0], a[1][1], a[1][2], a[2][0], a[2][1], a[2][2])


def list_to_state(s: Sequence[float]) -> VehicleState:
    return VehicleState(
        quad_pos=(s[6], s[7], s[8]),
        quad_vel=(s[9], s[10], s[11]),
        load_pos=(s[0], s[1], s[2]),
        load_vel=(s[3], s[4], s[5]),
        attitude=((s[12], s[13], s[14]), (s[15], s[16], s[17]), (s[18], s[19], s[20])),
    )


def plant_rhs(
    s: Sequence[float],
    total_thrust: float,
    quad_rate: Vec3,
    link_torque: Vec3,
    quad_mass: float,
    load_mass: float,
    gravity: float,
    external_force: Vec3 | None = None,
    load_force: Vec3 | None = None,
) -> State:
    """z' = f_z(z, u_z) of spec §2 with the true thrust ``total_thrust = U + b`` [N].

    ``T/m = [(U + b) r^T n + (M/L)||V - v||^2]/(M + m)`` keeps the m -> 0 limit finite; the link
    length is taken as the current ||P - p|| (equal to L on the constraint set). A joint torque
    with ``load_mass == 0`` is undefined (infinite link acceleration) and raises.
    ``external_force`` [N] acts on the quadrotor (turbulence, wind), ``load_force`` [N] on the
    load (a surface bearing it); None for none. Both enter the link's tension, which keeps the
    link's length: ``T/m`` gains ``(F_q - (M/m) F_l)^T n/(M + m)`` (from ``n^T (V' - v') =
    -||V - v||^2/L`` with ``M V' = (U + b) r - T n + F_q - M g e3``, ``m v' = T n + F_l - m g e3``).
    A load force with ``load_mass == 0`` is undefined and raises.
    """
    px, py, pz, vx, vy, vz = s[0], s[1], s[2], s[3], s[4], s[5]
    Px, Py, Pz, Vx, Vy, Vz = s[6], s[7], s[8], s[9], s[10], s[11]
    r00, r01, r02, r10, r11, r12, r20, r21, r22 = s[12], s[13], s[14], s[15], s[16], s[17], s[18], s[19], s[20]
    dx, dy, dz = Px - px, Py - py, Pz - pz
    length = math.sqrt(dx * dx + dy * dy + dz * dz)
    inv = 1.0 / length
    nx, ny, nz = dx * inv, dy * inv, dz * inv
    ux, uy, uz = Vx - vx, Vy - vy, Vz - vz
    big, small = quad_mass, load_mass
    tot = big + small
    pull = total_thrust * (r02 * nx + r12 * ny + r22 * nz) + big * inv * (ux * ux + uy * uy + uz * uz)
    if external_force is not None:
        pull += external_force[0] * nx + external_force[1] * ny + external_force[2] * nz
    if load_force is not None:
        if small <= 0.0:
            raise ValueError("load_force: a force on the load needs a positive load mass")
        pull -= big / small * (load_force[0] * nx + load_force[1] * ny + load_force[2] * nz)
    t_per_m = pull / tot
    ab = total_thrust / big
    am = small / big * t_per_m
    # load: v' = (T/m) n + S(n) tau/(m L) - g e3 ; quad: V' = (U+b)/M r - (m/M)(T/m) n - S(n) tau/(M L) - g e3
    alx, aly, alz = t_per_m * nx, t_per_m * ny, t_per_m * nz - gravity
    aqx, aqy, aqz = ab * r02 - am * nx, ab * r12 - am * ny, ab * r22 - am * nz - gravity
    tx, ty, tz = link_torque
    if tx != 0.0 or ty != 0.0 or tz != 0.0:
        if small <= 0.0:
            raise ValueError("link_torque: a joint torque needs a positive load mass")
        sx, sy, sz = ny * tz - nz * ty, nz * tx - nx * tz, nx * ty - ny * tx
        kl, kq = inv / small, inv / big
        alx, aly, alz = alx + kl * sx, aly + kl * sy, alz + kl * sz
        aqx, aqy, aqz = aqx - kq * sx, aqy - kq * sy, aqz - kq * sz
    if external_force is not None:
        fx, fy, fz = external_force
        aqx, aqy, aqz = aqx + fx / big, aqy + fy / big, aqz + fz / big
    if load_force is not None:
        lx, ly, lz = load_force
        alx, aly, alz = alx + lx / small, aly + ly / small, alz + lz / small
    wx, wy, wz = quad_rate
    return (
        vx, vy, vz, alx, aly, alz, Vx, Vy, Vz, aqx, aqy, aqz,
        wy * r20 - wz * r10, wy * r21 - wz * r11, wy * r22 - wz * r12,
        wz * r00 - wx * r20, wz * r01 - wx * r21, wz * r02 - wx * r22,
        wx * r10 - wy * r00, wx * r11 - wy * r01, wx * r12 - wy * r02,
    )


Rhs = Callable[[float, list[float]], Sequence[float]]


def rk4_step(f: Rhs, t: float, s: list[float], h: float) -> list[float]:
    """One classical Runge-Kutta step of ``s' = f(t, s)`` for a state of any length (a list).

    The plant's own steps (:func:`plant_step`, :func:`locked_step`) write the same four stages out
    on their vector fields by name: a compiled function can be cached on disk only when it calls
    the compiled functions it needs by name (numba cannot cache one that passes them as values)."""
    h2 = 0.5 * h
    k1 = f(t, s)
    k2 = f(t + h2, _stage_any(h2, k1, s))
    k3 = f(t + h2, _stage_any(h2, k2, s))
    k4 = f(t + h, _stage_any(h, k3, s))
    return _rk4_sum_any(s, k1, k2, k3, k4, h / 6.0)


def _stage_any(h: float, k: Sequence[float], s: Sequence[float]) -> list[float]:
    return [a + h * b for a, b in zip(s, k, strict=True)]


def _rk4_sum_any(s: Sequence[float], k1: Sequence[float], k2: Sequence[float], k3: Sequence[float],
                 k4: Sequence[float], h6: float) -> list[float]:
    return [a + h6 * (b + 2.0 * (c + d) + e) for a, b, c, d, e in zip(s, k1, k2, k3, k4, strict=True)]


def plant_step(
    s: State, h: float, total_thrust: float, quad_rate: Vec3, link_torque: Vec3, quad_mass: float, load_mass: float,
    gravity: float, external_force: Vec3 | None, load_force: Vec3 | None = None,
) -> State:
    """One classical RK4 step of ``h`` [s] of the plant (actuated joint, :func:`plant_rhs`) holding its inputs."""
    h2 = 0.5 * h
    k1 = plant_rhs(s, total_thrust, quad_rate, link_torque, quad_mass, load_mass, gravity, external_force, load_force)
    k2 = plant_rhs(stage21(h2, k1, s), total_thrust, quad_rate, link_torque, quad_mass, load_mass, gravity,
                   external_force, load_force)
    k3 = plant_rhs(stage21(h2, k2, s), total_thrust, quad_rate, link_torque, quad_mass, load_mass, gravity,
                   external_force, load_force)
    k4 = plant_rhs(stage21(h, k3, s), total_thrust, quad_rate, link_torque, quad_mass, load_mass, gravity,
                   external_force, load_force)
    return rk4_sum21(s, k1, k2, k3, k4, h / 6.0)


def constraint_drift(s: Sequence[float], link_length: float) -> tuple[float, float]:
    """(|‖P − p‖ − L| [m], |(V − v)·(P − p)|/L [m/s]): distance from the constraint set Ω_z."""
    dx, dy, dz = s[6] - s[0], s[7] - s[1], s[8] - s[2]
    ux, uy, uz = s[9] - s[3], s[10] - s[4], s[11] - s[5]
    length = math.sqrt(dx * dx + dy * dy + dz * dz)
    return abs(length - link_length), abs(dx * ux + dy * uy + dz * uz) / link_length


def project_to_constraints(s: list[float], quad_mass: float, load_mass: float, link_length: float) -> None:
    """Re-project ``s`` in place onto Ω_z (:func:`projected_onto_constraints`)."""
    s[:] = projected_onto_constraints(s, quad_mass, load_mass, link_length)


def projected_onto_constraints(s: Sequence[float], quad_mass: float, load_mass: float, link_length: float) -> State:
    """``s`` re-projected onto Ω_z keeping the centre of mass and its velocity, with R
    re-orthonormalised (keeping r = R e3's direction)."""
    tot = quad_mass + load_mass
    fq, fl = quad_mass / tot, load_mass / tot
    cm = (fq * s[6] + fl * s[0], fq * s[7] + fl * s[1], fq * s[8] + fl * s[2])
    vcm = (fq * s[9] + fl * s[3], fq * s[10] + fl * s[4], fq * s[11] + fl * s[5])
    d = (s[6] - s[0], s[7] - s[1], s[8] - s[2])
    dn = math.sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2])
    n = (d[0] / dn, d[1] / dn, d[2] / dn)
    rel = (s[9] - s[3], s[10] - s[4], s[11] - s[5])
    rn = rel[0] * n[0] + rel[1] * n[1] + rel[2] * n[2]
    rel = (rel[0] - rn * n[0], rel[1] - rn * n[1], rel[2] - rn * n[2])
    a, b = fq * link_length, fl * link_length
    rot = orthonormalized(((s[12], s[13], s[14]), (s[15], s[16], s[17]), (s[18], s[19], s[20])))
    return (
        cm[0] - a * n[0], cm[1] - a * n[1], cm[2] - a * n[2],
        vcm[0] - fq * rel[0], vcm[1] - fq * rel[1], vcm[2] - fq * rel[2],
        cm[0] + b * n[0], cm[1] + b * n[1], cm[2] + b * n[2],
        vcm[0] + fl * rel[0], vcm[1] + fl * rel[1], vcm[2] + fl * rel[2],
        rot[0][0], rot[0][1], rot[0][2], rot[1][0], rot[1][1], rot[1][2], rot[2][0], rot[2][1], rot[2][2],
    )


def locked_rhs(
    s: Sequence[float],
    total_thrust: float,
    quad_rate: Vec3,
    total_mass: float,
    gravity: float,
    external_force: Vec3 | None = None,
) -> State:
    """Locked joint: quadrotor, link and load as one rigid body on (p_cm, v_cm, R) (15 floats).

    The centre of mass obeys ``v_cm' = ((U + b) r + F)/(M + m) - g e3``; ``R' = S(varpi) R``.
    The quadrotor sits ``L m/(M+m)`` above the centre of mass along r, the load ``L M/(M+m)``
    below it."""
    r00, r01, r02, r10, r11, r12, r20, r21, r22 = s[6], s[7], s[8], s[9], s[10], s[11], s[12], s[13], s[14]
    a = total_thrust / total_mass
    ax, ay, az = a * r02, a * r12, a * r22 - gravity
    if external_force is not None:
        ax += external_force[0] / total_mass
        ay += external_force[1] / total_mass
        az += external_force[2] / total_mass
    wx, wy, wz = quad_rate
    return (
        s[3], s[4], s[5], ax, ay, az,
        wy * r20 - wz * r10, wy * r21 - wz * r11, wy * r22 - wz * r12,
        wz * r00 - wx * r20, wz * r01 - wx * r21, wz * r02 - wx * r22,
        wx * r10 - wy * r00, wx * r11 - wy * r01, wx * r12 - wy * r02,
    )


def locked_step(
    s: Sequence[float], h: float, total_thrust: float, quad_rate: Vec3, quad_mass: float, load_mass: float,
    link_length: float, gravity: float, external_force: Vec3 | None,
) -> State:
    """One classical RK4 step of ``h`` [s] of the locked body (:func:`locked_rhs`) from the
    21-float plant state ``s`` holding its inputs, returned as the 21-float plant state (turning
    at ``quad_rate``)."""
    tot = quad_mass + load_mass
    b = full_to_locked(s, quad_mass, load_mass)
    h2 = 0.5 * h
    k1 = locked_rhs(b, total_thrust, quad_rate, tot, gravity, external_force)
    k2 = locked_rhs(stage15(h2, k1, b), total_thrust, quad_rate, tot, gravity, external_force)
    k3 = locked_rhs(stage15(h2, k2, b), total_thrust, quad_rate, tot, gravity, external_force)
    k4 = locked_rhs(stage15(h, k3, b), total_thrust, quad_rate, tot, gravity, external_force)
    return locked_to_full(rk4_sum15(b, k1, k2, k3, k4, h / 6.0), quad_rate, quad_mass, load_mass, link_length)


def full_to_locked(s: Sequence[float], quad_mass: float, load_mass: float) -> State:
    """(p_cm, v_cm, R) of a 21-float state."""
    tot = quad_mass + load_mass
    fq, fl = quad_mass / tot, load_mass / tot
    return (
        fq * s[6] + fl * s[0], fq * s[7] + fl * s[1], fq * s[8] + fl * s[2],
        fq * s[9] + fl * s[3], fq * s[10] + fl * s[4], fq * s[11] + fl * s[5],
        s[12], s[13], s[14], s[15], s[16], s[17], s[18], s[19], s[20],
    )


def locked_to_full(
    s: Sequence[float], quad_rate: Vec3, quad_mass: float, load_mass: float, link_length: float
) -> State:
    """The 21-float state of a rigid body (p_cm, v_cm, R) turning at ``quad_rate``: the link along
    r = R e3, the load below the quadrotor."""
    tot = quad_mass + load_mass
    cq, cl = link_length * load_mass / tot, link_length * quad_mass / tot
    rot = orthonormalized(((s[6], s[7], s[8]), (s[9], s[10], s[11]), (s[12], s[13], s[14])))
    r = (rot[0][2], rot[1][2], rot[2][2])
    w = quad_rate
    rd = (w[1] * r[2] - w[2] * r[1], w[2] * r[0] - w[0] * r[2], w[0] * r[1] - w[1] * r[0])
    return (
        s[0] - cl * r[0], s[1] - cl * r[1], s[2] - cl * r[2],
        s[3] - cl * rd[0], s[4] - cl * rd[1], s[5] - cl * rd[2],
        s[0] + cq * r[0], s[1] + cq * r[1], s[2] + cq * r[2],
        s[3] + cq * rd[0], s[4] + cq * rd[1], s[5] + cq * rd[2],
        rot[0][0], rot[0][1], rot[0][2], rot[1][0], rot[1][1], rot[1][2], rot[2][0], rot[2][1], rot[2][2],
    )
