"""The three-axis force disturbance model ``force3`` (controller/disturbance_force3.md): the
compensated dynamics on the exact plant, the estimator's regressor against finite differences of
the Lyapunov functions, dV~/dt along the closed loop at random states, and the relation to the
paper's thrust-axis model."""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
import pytest
from aeromanip.controller import DecoupledController, Gains, VehicleParams, VehicleState, decoupled
from aeromanip.controller.bounded_di import SaturatedDoubleIntegrator
from aeromanip.controller.link_law import link_law
from aeromanip.controller.params import ParameterError, weight_sized_dist_bound
from aeromanip.controller.references import CircleRef, CompositeRef, SwingDirRef
from aeromanip.controller.transforms import cm_reference
from aeromanip.controller.types import RefSample
from aeromanip.vehicles.plant import list_to_state, plant_rhs, rk4_step, state_to_list
from aeromanip.vehicles.simulator import rest_state
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation
from strategies import fl, tup, units, vec

prop = settings(deadline=None, max_examples=120)
E3 = np.array([0.0, 0.0, 1.0])
BOUND, MARGIN = 2.0, 0.5  # [N]: a weight-sized bound for the vehicles drawn below
FORCE3 = Gains(disturbance_model="force3", dist_bound=BOUND, proj_margin=MARGIN)

vehicles = st.builds(VehicleParams, quad_mass=fl(0.5, 3.0), load_mass=fl(0.02, 1.0), link_length=fl(0.15, 1.0))
references = st.builds(
    CompositeRef,
    st.builds(CircleRef, radius=fl(0.1, 2.0), rev_per_s=fl(-0.3, 0.3), phase=fl(-3.0, 3.0)),
    st.builds(SwingDirRef, amplitude=fl(-1.0, 1.0), frequency=fl(-1.2, 1.2)),
    heading=fl(-3.0, 3.0),
)
tilted = st.tuples(fl(-math.pi, math.pi), fl(0.0, 1.0), fl(-math.pi, math.pi)).map(
    lambda a: Rotation.from_euler("ZYZ", a).as_matrix()
)


def ball(radius: float) -> st.SearchStrategy[np.ndarray]:
    """3-vectors of norm <= radius (not uniform, but reaching the sphere)."""
    return st.tuples(units, fl(0.0, 1.0)).map(lambda a: radius * a[1] * a[0])


@dataclass
class Case:
    veh: VehicleParams
    ref: CompositeRef
    t: float
    state: VehicleState
    force: np.ndarray  # d, the true force on the quadrotor [N]
    est: np.ndarray  # d_hat [N]


@st.composite
def cases(draw: st.DrawFn, est_radius: float = BOUND + MARGIN) -> Case:
    veh = draw(vehicles)
    n = draw(units)
    P, V = draw(vec(-2, 2)), draw(vec(-1.5, 1.5))
    wl = np.cross(n, draw(vec(-1.5, 1.5)))
    L = veh.link_length
    state = VehicleState(tup(P), tup(V), tup(P - L * n), tup(V - L * np.cross(wl, n)),
                         tuple(map(tuple, draw(tilted))))  # type: ignore[arg-type]
    return Case(veh, draw(references), draw(fl(0.0, 40.0)), state, draw(ball(BOUND)), draw(ball(est_radius)))


def evaluate(ctl: DecoupledController, c: Case, state: VehicleState | None = None, t: float | None = None,
             est: np.ndarray | None = None):  # type: ignore[no-untyped-def]
    return ctl.evaluate(state or c.state, c.ref.sample(c.t if t is None else t), tup(c.est if est is None else est))


# --- the compensated dynamics --------------------------------------------------------------------
@prop
@given(cases())
def test_compensation_on_the_exact_plant(c: Case) -> None:
    """With a force d on the quadrotor and the estimate d_hat: T* = G + u_xi - d_hat/(M+m),
    U = (M+m) r^T T*, and the plant's centre of mass and link then obey
    ve' = u_xi - Pi(r) T* + (d - d_hat)/(M+m) and w' = a_perp + S(n)(d - d_hat)/(L M), with a_perp
    the x2 law's commanded link acceleration: only the estimation error d - d_hat is left."""
    veh = c.veh
    M, m, L, g = veh.quad_mass, veh.load_mass, veh.link_length, veh.gravity
    ctl = DecoupledController(vehicle=veh, gains=FORCE3)
    rs = c.ref.sample(c.t)
    out = evaluate(ctl, c)
    i, cmd = out.internals, out.command
    cm = cm_reference(veh, rs)
    G = g * E3 + np.array(cm[2])
    law = SaturatedDoubleIntegrator()
    u_xi = np.array(law.evaluate(i.cm_pos_err, i.cm_vel_err).u)
    tstar = G + u_xi - c.est / (M + m)
    r = np.array(c.state.thrust_dir)
    assert np.allclose(i.acc_cmd, tstar, rtol=1e-13, atol=1e-13)
    assert cmd.thrust == pytest.approx((M + m) * float(r @ tstar), rel=1e-13, abs=1e-12)
    deriv = np.array(plant_rhs(state_to_list(c.state), cmd.thrust, cmd.quad_rate, cmd.link_torque, M, m, g,
                               tup(c.force)))
    ve_dot = (M * deriv[9:12] + m * deriv[3:6]) / (M + m) - np.array(cm[2])
    resid = (c.force - c.est) / (M + m)
    assert np.allclose(ve_dot, u_xi - (tstar - (r @ tstar) * r) + resid, rtol=1e-12, atol=1e-12)
    P, p, V, v = (np.array(a) for a in (c.state.quad_pos, c.state.load_pos, c.state.quad_vel, c.state.load_vel))
    n, rel = (P - p) / L, V - v
    w = np.cross(n, rel) / L
    w_dot = np.cross(rel / L, rel) / L + np.cross(n, deriv[9:12] - deriv[3:6]) / L
    gn = FORCE3
    nd = rs.link_dir
    x2 = link_law(gn.link_att_weight, gn.link_att_gain, gn.link_rate_weight, gn.link_rate_gain, tup(n), tup(w),
                  nd[0], nd[1], nd[2])
    a_perp = np.cross(n, x2.link_acc_cmd)
    assert np.allclose(w_dot, a_perp + np.cross(n, c.force - c.est) / (L * M), rtol=1e-10, atol=1e-10)


def _shift_cm_vel(state: VehicleState, dv: np.ndarray) -> VehicleState:
    """The state with the centre-of-mass velocity moved by dv and the link rate unchanged."""
    return replace(state, quad_vel=tup(np.array(state.quad_vel) + dv), load_vel=tup(np.array(state.load_vel) + dv))


def _shift_link_rate(state: VehicleState, veh: VehicleParams, dw: np.ndarray) -> VehicleState:
    """The state with the link rate moved by dw (perpendicular to n) and the centre of mass unchanged."""
    M, m, L = veh.quad_mass, veh.load_mass, veh.link_length
    n = np.array(state.link_dir)
    dv = L * np.cross(dw, n)  # change of V - v
    return replace(state, quad_vel=tup(np.array(state.quad_vel) + m / (M + m) * dv),
                   load_vel=tup(np.array(state.load_vel) - M / (M + m) * dv))


def _fd4(values: list[float], h: float) -> float:
    return (values[0] - 8.0 * values[1] + 8.0 * values[2] - values[3]) / (12.0 * h)


@prop
@given(cases())
def test_regressor_is_phi_d_transpose_times_the_lyapunov_gradient(c: Case) -> None:
    """y = k_b1 dV_x1/dve/(M+m) + k_b2 S(n)^T dV_x2/dw/(L M), with both gradients taken by finite
    differences of the controller's V_x1 (which depends on ve through u_xi *and* n*) and V_x2."""
    veh = c.veh
    M, m, L = veh.quad_mass, veh.load_mass, veh.link_length
    ctl = DecoupledController(vehicle=veh, gains=FORCE3)
    h = 1e-5
    dv1 = np.zeros(3)
    dw2 = np.zeros(3)
    n = np.array(c.state.link_dir)
    for j in range(3):
        ej = np.eye(3)[j]
        dv1[j] = _fd4([evaluate(ctl, c, _shift_cm_vel(c.state, k * h * ej)).internals.lyap_cm
                       for k in (-2, -1, 1, 2)], h)
    for j in range(3):
        ej = np.eye(3)[j] - n[j] * n  # a basis of the plane perpendicular to n (rank 2)
        dw2 += _fd4([evaluate(ctl, c, _shift_link_rate(c.state, veh, k * h * ej)).internals.lyap_link
                     for k in (-2, -1, 1, 2)], h) * np.eye(3)[j]
    out = evaluate(ctl, c)
    # dw2 holds d V_x2/dw projected on the plane, which is all that S(n)^T sees
    expected = FORCE3.est_gain_cm * dv1 / (M + m) + FORCE3.est_gain_link * np.cross(dw2, n) / (L * M)
    assert m > 0.0
    scale = 1.0 + float(np.linalg.norm(expected))
    assert np.allclose(out.internals.est_input, expected, rtol=1e-6, atol=1e-6 * scale)


# --- dV~/dt along the closed loop --------------------------------------------------------------
def lyap_total(ctl: DecoupledController, c: Case, t: float, s: list[float]) -> float:
    """V~ = k_b1 V_x1 + k_b2 V_x2 + ||d - d_hat||^2/2 at the flat loop state s (plant + d_hat)."""
    est = np.array(s[21:24])
    i = ctl.evaluate(list_to_state(s[:21]), c.ref.sample(t), tup(est)).internals
    e = c.force - est
    return ctl.gains.est_gain_cm * i.lyap_cm + ctl.est_gain_link * i.lyap_link + 0.5 * float(e @ e)


def loop_rhs(ctl: DecoupledController, c: Case):  # type: ignore[no-untyped-def]
    """The closed loop on the true plant with the force d, the estimate integrated along."""
    veh = c.veh
    force = tup(c.force)

    def f(t: float, s: list[float]) -> list[float]:
        out = ctl.evaluate(list_to_state(s[:21]), c.ref.sample(t), (s[21], s[22], s[23]))
        cmd = out.command
        d = plant_rhs(s[:21], cmd.thrust, cmd.quad_rate, cmd.link_torque, veh.quad_mass, veh.load_mass,
                      veh.gravity, force)
        return [*d, *out.dist_est_rate]  # type: ignore[misc]

    return f


@settings(deadline=None, max_examples=80)
@given(cases(), st.sampled_from(["kkk", "smooth"]))
def test_lyapunov_rate_along_the_closed_loop_at_random_states(c: Case, projection: str) -> None:
    """dV~/dt = -k_b1 W_x1 - k_b2 W_x2 - (d - d_hat).(Proj(y, d_hat) - y) <= -k_b1 W_x1 - k_b2 W_x2
    for ||d|| <= b_max (controller/disturbance_force3.md §5), by fourth-order central differences of
    V~ along the RK4-integrated loop (the plant of vehicles.plant with the force, d_hat along)."""
    g = replace(FORCE3, projection=projection)
    ctl = DecoupledController(vehicle=c.veh, gains=g)
    out = evaluate(ctl, c)
    i = out.internals
    y, rate = np.array(i.est_input), np.array(out.dist_est_rate)
    # In the margin the estimator relaxes fast; resolve it (as the thrust-model test does).
    big = g.dist_bound + g.proj_margin
    fast = float(np.linalg.norm(y)) * (g.smooth_proj_order + 1) * 2.0 * big / (big * big - g.dist_bound**2)
    h = min(1e-4, 0.01 / (fast + 1e-9))
    f = loop_rhs(ctl, c)
    s0 = [*state_to_list(c.state), *c.est]
    stencil = [rk4_step(f, c.t, s0, k * h) for k in (-2, -1, 1, 2)]
    if projection == "kkk":  # only Lipschitz: keep the stencil on one side of its switches
        def side(t: float, s: list[float]) -> tuple[bool, bool]:
            e = np.array(s[21:24])
            yy = np.array(ctl.evaluate(list_to_state(s[:21]), c.ref.sample(t), tup(e)).internals.est_input)
            return (float(e @ e) > g.dist_bound**2, float(e @ yy) > 0.0)

        times = [c.t + k * h for k in (0, -2, -1, 1, 2)]
        sides = [side(t, s) for t, s in zip(times, [s0, *stencil], strict=True)]
        assume(all(sd[0] == sides[0][0] for sd in sides))
        assume(not sides[0][0] or all(sd[1] == sides[0][1] for sd in sides))
    vals = [lyap_total(ctl, c, c.t + k * h, s) for k, s in zip((-2, -1, 1, 2), stencil, strict=True)]
    vdot = _fd4(vals, h)
    k1, k2 = g.est_gain_cm, ctl.est_gain_link
    proj_term = float((c.force - c.est) @ (rate - y))
    assert proj_term >= -1e-12 * (1.0 + float(np.linalg.norm(y)))
    expected = -k1 * i.lyap_rate_cm - k2 * i.lyap_rate_link - proj_term
    assert vdot <= -k1 * i.lyap_rate_cm - k2 * i.lyap_rate_link + 1e-6 * (1.0 + abs(expected))
    v0 = lyap_total(ctl, c, c.t, s0)
    tol = 1e-6 * (k1 * i.lyap_rate_cm + k2 * i.lyap_rate_link + abs(proj_term) + 1e-3 * v0) + 1e-7
    assert abs(vdot - expected) <= tol, (vdot, expected)


def test_lyapunov_check_sees_a_missing_feed_forward() -> None:
    """Sanity of the check above: without the -d_hat'/(M+m) term in T*' (here: the estimator's rate
    not fed forward, as a caller that forgot it would do), dV~/dt differs from the expression."""
    veh = VehicleParams()
    ref = CompositeRef(CircleRef(), SwingDirRef())
    state = VehicleState((0.8, 0.3, 0.2), (0.2, -0.4, 0.1), (0.8, 0.3 - 0.35 * 0.6, 0.2 - 0.35 * 0.8),
                         (0.2, -0.4, 0.1), tuple(map(tuple, Rotation.from_euler("xy", [0.3, -0.2]).as_matrix())))  # type: ignore[arg-type]
    c = Case(veh, ref, 2.0, state, np.array([1.0, -0.8, 0.5]), np.array([-0.5, 0.4, 0.2]))
    ctl = DecoupledController(vehicle=veh, gains=FORCE3)
    out = evaluate(ctl, c)
    i = out.internals
    h = 1e-4
    f_ok = loop_rhs(ctl, c)
    def vdot_of(f) -> float:  # type: ignore[no-untyped-def]
        s0 = [*state_to_list(c.state), *c.est]
        return _fd4([lyap_total(ctl, c, c.t + k * h, rk4_step(f, c.t, s0, k * h)) for k in (-2, -1, 1, 2)], h)

    y, rate = np.array(i.est_input), np.array(out.dist_est_rate)
    expected = (-i.lyap_rate_cm - ctl.est_gain_link * i.lyap_rate_link - float((c.force - c.est) @ (rate - y)))
    assert vdot_of(f_ok) == pytest.approx(expected, rel=1e-6, abs=1e-7)
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(decoupled, "quad_rate_for_acc_rate", lambda n, a, r: (0.0, 0.0, 0.0))
        assert abs(vdot_of(loop_rhs(ctl, c)) - expected) > 1e-3


# --- the thrust model as a special case ----------------------------------------------------------
@prop
@given(cases(est_radius=BOUND), fl(-BOUND, BOUND))
def test_thrust_model_is_force3_with_d_along_r_when_r_is_the_commanded_direction(c: Case, b_hat: float) -> None:
    """With d_hat = b_hat r and r along T* (the commanded direction, so that the shift keeps n*):
    the same thrust U and torque tau as the thrust model with b_hat, and the thrust model's
    estimator input and rate are the force model's along r: y_b = r . y_d (Phi_b = Phi_d r)."""
    veh = c.veh
    thrust = DecoupledController(vehicle=veh, gains=replace(FORCE3, disturbance_model="thrust"))
    force3 = DecoupledController(vehicle=veh, gains=FORCE3)
    rs = c.ref.sample(c.t)
    tstar = np.array(thrust.evaluate(c.state, rs, b_hat).internals.acc_cmd)  # independent of r
    r = tstar / np.linalg.norm(tstar)
    R = Rotation.align_vectors([r], [E3])[0].as_matrix()
    state = replace(c.state, attitude=tuple(map(tuple, R)))  # type: ignore[arg-type]
    a = thrust.evaluate(state, rs, b_hat)
    b = force3.evaluate(state, rs, tup(b_hat * r))
    assert b.command.thrust == pytest.approx(a.command.thrust, rel=1e-12, abs=1e-12)
    assert np.allclose(b.command.link_torque, a.command.link_torque, rtol=1e-10, atol=1e-12)
    assert np.allclose(b.internals.thrust_dir_cmd, a.internals.thrust_dir_cmd, rtol=0, atol=1e-12)
    assert float(r @ np.array(b.internals.est_input)) == pytest.approx(a.internals.est_input, rel=1e-9, abs=1e-12)
    assert float(r @ np.array(b.dist_est_rate)) == pytest.approx(a.dist_est_rate, rel=1e-9, abs=1e-12)
    assert force3.dist_est_along_thrust(tup(b_hat * r), tup(r)) == pytest.approx(b_hat, rel=1e-12, abs=1e-15)
    assert np.allclose(thrust.dist_est_force(b_hat, tup(r)), b_hat * r, rtol=0, atol=0)


# --- parameters and the estimate's bookkeeping ----------------------------------------------------
def test_default_model_is_the_papers() -> None:
    assert Gains().disturbance_model == "thrust"
    ctl = DecoupledController()
    assert ctl.dist_est_size == 1 and ctl.zero_dist_est() == 0.0
    f3 = DecoupledController(gains=FORCE3)
    assert f3.dist_est_size == 3 and f3.zero_dist_est() == (0.0, 0.0, 0.0)
    assert f3.advance_dist_est((1.0, 0.5, -1.0), (0.5, -1.0, 2.0), 0.1) == pytest.approx((1.05, 0.4, -0.8))
    assert ctl.advance_dist_est(0.1, 2.0, 0.01) == pytest.approx(0.12)
    # kept within b_max + eps (the continuous estimator's invariant set)
    out = f3.advance_dist_est((2.0, 1.0, 0.0), (10.0, 0.0, 0.0), 0.1)
    assert math.hypot(*out) == pytest.approx(BOUND + MARGIN, rel=1e-14) and out[1] > 0.0
    assert ctl.advance_dist_est(0.35, 20.0, 0.01) == ctl.gains.dist_bound + ctl.gains.proj_margin


def test_bad_model_and_bad_estimate_are_refused() -> None:
    with pytest.raises(ParameterError, match="^disturbance_model: expected one of thrust, force3"):
        Gains(disturbance_model="wind")
    f3 = DecoupledController(gains=FORCE3)
    ref = CompositeRef(CircleRef(), SwingDirRef()).sample(0.0)
    state = VehicleState((1.0, 0.0, 0.0), (0.0, 0.0, 0.0), (1.0, 0.0, -0.35), (0.0, 0.0, 0.0),
                         ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0)))
    with pytest.raises(TypeError, match="force3: the estimate d_hat is a 3-tuple"):
        f3.evaluate(state, ref, 0.0)


def test_weight_sized_bound_and_the_thrust_margin_check() -> None:
    """weight_sized_dist_bound = fraction (M+m) g; force3 refuses a bound whose estimate could
    cancel the thrust command, (b_max + eps)/(M+m) >= g - (a_s + a_r), naming dist_bound."""
    veh = VehicleParams(quad_mass=2.99, load_mass=0.01)
    assert weight_sized_dist_bound(veh, 0.1) == pytest.approx(0.1 * 3.0 * 9.81, rel=1e-15)
    with pytest.raises(ParameterError, match="^weight_fraction:"):
        weight_sized_dist_bound(veh, 0.0)
    ok = replace(FORCE3, dist_bound=weight_sized_dist_bound(veh, 0.5))
    DecoupledController(vehicle=veh, gains=ok)
    limit = (veh.gravity - 0.95) * veh.total_mass - MARGIN  # just at the limit
    with pytest.raises(ParameterError, match="^dist_bound: force3 needs"):
        DecoupledController(vehicle=veh, gains=replace(FORCE3, dist_bound=limit))
    DecoupledController(vehicle=veh, gains=replace(FORCE3, dist_bound=0.99 * limit))
    # the thrust model has no such check (its estimate does not enter T*)
    DecoupledController(vehicle=veh, gains=replace(FORCE3, dist_bound=limit, disturbance_model="thrust"))
    # the check follows the mass the controller believes: a release can make a bound too large
    heavy = DecoupledController(vehicle=VehicleParams(quad_mass=1.0, load_mass=1.0),
                                gains=replace(FORCE3, dist_bound=12.0))
    with pytest.raises(ParameterError, match="^dist_bound:"):
        heavy.with_load_mass(0.0)


@settings(deadline=None, max_examples=40)
@given(model=st.sampled_from(["force3", "thrust"]), weight_frac=fl(0.9, 1.1))
def test_the_estimate_for_a_measured_hover_thrust_makes_that_thrust_hover(model: str, weight_frac: float) -> None:
    """At lift-off the loop restarts the estimate from the hover thrust the ground phase measured:
    at rest, level, on the reference, the law then commands exactly that thrust (while the
    difference to the weight is within dist_bound); beyond, the estimate stays at the bound."""
    veh = VehicleParams(quad_mass=3.0, load_mass=0.01, link_length=0.1)
    bound = weight_sized_dist_bound(veh, 0.05)
    ctl = DecoupledController(veh, replace(FORCE3, disturbance_model=model, dist_bound=bound, proj_margin=0.1))
    state = rest_state((0.0, 0.0, 1.0), (0.0, 0.0, 1.0), veh.link_length)
    ref = RefSample(((0.0, 0.0, 1.0), (0.0,) * 3, (0.0,) * 3, (0.0,) * 3), ((0.0, 0.0, 1.0),) + ((0.0,) * 3,) * 3, 0.0)
    hover = weight_frac * veh.total_mass * veh.gravity
    est = ctl.dist_est_for_hover(hover)
    thrust = ctl.evaluate(state, ref, est).command.thrust
    expected = veh.total_mass * veh.gravity - max(-bound, min(bound, veh.total_mass * veh.gravity - hover))
    assert thrust == pytest.approx(expected, rel=1e-9)
    if abs(veh.total_mass * veh.gravity - hover) <= bound:
        assert thrust == pytest.approx(hover, rel=1e-9)
