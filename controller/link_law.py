"""Link-orientation law on x2 = (n, w) (paper Sec. V-B, corrected in spec §7).

The law printed in the paper does not satisfy dV/dt = -W; spec §7 derives the one below::

    omega_d = S(n_d) n_d',  omega_d' = S(n_d) n_d''
    w_err   = w - Pi(n) omega_d + k_theta S(n_d) n
    a_perp  = Pi(n) omega_d' - (n^T omega_d) n' - k_theta Pi(n)(S(n_d') n + S(n_d) n')
              + (v_theta/v_omega) S(n) n_d - k_omega w_err
    alpha   = -S(n) a_perp
    V_x2 = v_theta (1 - n^T n_d) + (v_omega/2) ||w_err||^2
    W_x2 = v_theta k_theta (1 - (n^T n_d)^2) + v_omega k_omega ||w_err||^2
"""

from __future__ import annotations

from typing import NamedTuple

from aeromanip.controller.vec3 import Vec3, add, cross, dot, perp, scale, sub


class LinkLawOutput(NamedTuple):
    """link_acc_cmd: alpha (perpendicular to n); link_rate_err: w_err; link_err: 1 - n^T n_d;
    lyap: V_x2; lyap_rate_bound: W_x2; dlyap_dw: dV_x2/dw = v_omega w_err."""

    link_acc_cmd: Vec3
    link_rate_err: Vec3
    link_err: float
    lyap: float
    lyap_rate_bound: float
    dlyap_dw: Vec3


def link_law(
    att_weight: float,
    att_gain: float,
    rate_weight: float,
    rate_gain: float,
    link_dir: Vec3,
    link_rate: Vec3,
    link_dir_ref: Vec3,
    link_dir_ref_d: Vec3,
    link_dir_ref_dd: Vec3,
) -> LinkLawOutput:
    """Evaluate the law of spec §7 at x2 = (link_dir, link_rate)."""
    n, w, nd = link_dir, link_rate, link_dir_ref
    omega_d = cross(nd, link_dir_ref_d)
    omega_d_dot = cross(nd, link_dir_ref_dd)
    n_dot = cross(w, n)
    s_nd_n = cross(nd, n)
    w_err = add(sub(w, perp(n, omega_d)), scale(att_gain, s_nd_n))
    a_perp = sub(
        add(
            sub(perp(n, omega_d_dot), scale(dot(n, omega_d), n_dot)),
            scale(-att_gain, perp(n, add(cross(link_dir_ref_d, n), cross(nd, n_dot)))),
        ),
        sub(scale(rate_gain, w_err), scale(att_weight / rate_weight, cross(n, nd))),
    )
    c = dot(n, nd)
    werr2 = dot(w_err, w_err)
    return LinkLawOutput(
        link_acc_cmd=cross(a_perp, n),
        link_rate_err=w_err,
        link_err=1.0 - c,
        lyap=att_weight * (1.0 - c) + 0.5 * rate_weight * werr2,
        lyap_rate_bound=att_weight * att_gain * (1.0 - c * c) + rate_weight * rate_gain * werr2,
        dlyap_dw=scale(rate_weight, w_err),
    )
