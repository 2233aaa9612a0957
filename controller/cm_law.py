"""Centre-of-mass / thrust-direction law (18) on x1 = (e, ve, r) (spec §6, corrected).

With ``G(t) = g e3 + p*_cm''(t)``::

    T*   = G + u_xi(e, ve)           n* = T*/||T*||            u = r^T T*
    ve'  = u_xi - Pi(r) T*           (nominal closed loop)
    T*'  = p*_cm''' + (du/de) ve + (du/dve) ve'
    w*   = S(n*) T*' / ||T*||
    varpi = w* - k_theta S(n*) r - (||T*||/v_theta) S(r) dV_xi/dve
    V_x1 = V_xi + v_theta (1 - r^T n*),  W_x1 = W_xi + v_theta k_theta xi (2 - xi)

With the force model (controller/disturbance_force3.md §3) T* is shifted by ``acc_shift`` =
-d_hat/(M+m): ``T* = G + u_xi + acc_shift``, so n*, u, ve', xi and dV_x1/dve all use the shifted
T*. The shift's own rate -d_hat'/(M+m) belongs in T*' too; it is known only after the estimator
has used dV_x1/dve, so the caller adds its part of varpi with :func:`quad_rate_for_acc_rate`
(varpi is linear in T*').
"""

from __future__ import annotations

from typing import NamedTuple

from aeromanip.controller.bounded_di import BoundedLaw, DIEval
from aeromanip.controller.vec3 import ZERO, Vec3, add, axpy, cross, dot, matTvec, matvec, norm, perp, scale, sub


class CMLawOutput(NamedTuple):
    """thrust_acc: u = r^T T* [m/s^2]; quad_rate: varpi [rad/s, world]; acc_cmd: T*;
    thrust_dir_cmd: n*; thrust_dir_err: xi1 = 1 - r^T n*; lyap: V_x1; lyap_rate_bound: W_x1;
    dlyap_dve: dV_x1/dve (used by the estimator)."""

    thrust_acc: float
    quad_rate: Vec3
    acc_cmd: Vec3
    thrust_dir_cmd: Vec3
    thrust_dir_err: float
    lyap: float
    lyap_rate_bound: float
    dlyap_dve: Vec3


def cm_law(
    di_law: BoundedLaw,
    gravity: float,
    thrust_dir_weight: float,
    thrust_dir_gain: float,
    cm_pos_err: Vec3,
    cm_vel_err: Vec3,
    thrust_dir: Vec3,
    cm_ref_acc: Vec3,
    cm_ref_jerk: Vec3,
    acc_shift: Vec3 | None = None,
) -> CMLawOutput:
    """Evaluate (18) at x1 = (cm_pos_err, cm_vel_err, thrust_dir), spec §6; ``acc_shift`` [m/s^2]
    is added to T* (None: the paper's law)."""
    di = di_law.evaluate(cm_pos_err, cm_vel_err)
    shifted = acc_shift is not None
    return cm_law_from_di(di, gravity, thrust_dir_weight, thrust_dir_gain, cm_vel_err, thrust_dir, cm_ref_acc,
                          cm_ref_jerk, shifted, acc_shift if acc_shift is not None else ZERO)


def cm_law_from_di(
    di: DIEval,
    gravity: float,
    thrust_dir_weight: float,
    thrust_dir_gain: float,
    cm_vel_err: Vec3,
    thrust_dir: Vec3,
    cm_ref_acc: Vec3,
    cm_ref_jerk: Vec3,
    shifted: bool,
    acc_shift: Vec3,
) -> CMLawOutput:
    """(18) from the bounded law's evaluation ``di`` at (e, ve), spec §6: what :func:`cm_law`
    computes, on floats and tuples (the compiled path calls it too); ``acc_shift`` is added to T*
    when ``shifted``."""
    r = thrust_dir
    acc_cmd = add((cm_ref_acc[0], cm_ref_acc[1], cm_ref_acc[2] + gravity), di.u)
    if shifted:
        acc_cmd = add(acc_cmd, acc_shift)
    acc_norm = norm(acc_cmd)
    inv = 1.0 / acc_norm
    n_cmd = scale(inv, acc_cmd)
    thrust_acc = dot(r, acc_cmd)
    ve_dot = sub(di.u, perp(r, acc_cmd))
    acc_cmd_dot = add(cm_ref_jerk, add(matvec(di.du_de, cm_vel_err), matvec(di.du_dve, ve_dot)))
    rate_ff = scale(inv, cross(n_cmd, acc_cmd_dot))
    quad_rate = sub(
        sub(rate_ff, scale(thrust_dir_gain, cross(n_cmd, r))),
        scale(acc_norm / thrust_dir_weight, cross(r, di.dlyap_dve)),
    )
    xi = 1.0 - dot(r, n_cmd)
    dxi_dve = scale(-inv, matTvec(di.du_dve, perp(n_cmd, r)))
    return CMLawOutput(
        thrust_acc=thrust_acc,
        quad_rate=quad_rate,
        acc_cmd=acc_cmd,
        thrust_dir_cmd=n_cmd,
        thrust_dir_err=xi,
        lyap=di.lyap + thrust_dir_weight * xi,
        lyap_rate_bound=di.lyap_rate_bound + thrust_dir_weight * thrust_dir_gain * xi * (2.0 - xi),
        dlyap_dve=axpy(thrust_dir_weight, dxi_dve, di.dlyap_dve),
    )


def quad_rate_for_acc_rate(thrust_dir_cmd: Vec3, acc_cmd: Vec3, acc_cmd_rate: Vec3) -> Vec3:
    """The part S(n*) T*'/||T*|| of varpi* that a term ``acc_cmd_rate`` of T*' contributes
    (varpi* is linear in T*'): with the force model, ``acc_cmd_rate = -d_hat'/(M+m)``."""
    return scale(1.0 / norm(acc_cmd), cross(thrust_dir_cmd, acc_cmd_rate))
