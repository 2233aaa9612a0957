"""The continuous closed loop on the original plant z (spec §8, §13, §14) with the simulator's
``advance_closed_loop``, and the simulator's open-loop basics."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import aeromanip.vehicles.simulator as simulator
import numpy as np
import pytest
from aeromanip.controller import Command, DecoupledController, Gains, VehicleParams, VehicleState, fig2_reference
from aeromanip.controller.params import ParameterError
from aeromanip.controller.references import CircleRef, CompositeRef, Reference, SwingDirRef
from aeromanip.vehicles.plant import projected_onto_constraints
from aeromanip.vehicles.simulator import PlantParams, SimulatedVehicle, rest_state
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation
from strategies import fl, tup, units, vec

GRID = 0.01  # sampling of the recorded run [s]; also the physics step (spec: RK4 at 10 ms reproduces §13)
B_TRUE = 0.1  # Fig. 2 thrust disturbance [N]


Feedback = Callable[[float, VehicleState, float], tuple[Command, float]]


def feedback_of(ctl: DecoupledController, ref: Reference) -> Feedback:
    def feedback(t: float, state: VehicleState, b_hat: float) -> tuple[Command, float]:
        out = ctl.evaluate(state, ref.sample(t), b_hat)
        return out.command, out.dist_est_rate

    return feedback


def lyap_total(
    ctl: DecoupledController, ref: Reference, t: float, state: VehicleState, b_hat: float, b: float
) -> float:
    """V~ = k_b1 V_x1 + k_b2 V_x2 + (b - b_hat)^2/2 (spec §8)."""
    i = ctl.evaluate(state, ref.sample(t), b_hat).internals
    return ctl.gains.est_gain_cm * i.lyap_cm + ctl.est_gain_link * i.lyap_link + 0.5 * (b - b_hat) ** 2


@dataclass
class Run:
    t: np.ndarray
    lyap: np.ndarray
    quad_err: np.ndarray  # ||P - P*|| [m]
    link_err: np.ndarray  # 1 - n . n_d
    est_err: np.ndarray  # |b_hat - b| [N]
    est: np.ndarray  # b_hat [N]
    thrust: np.ndarray  # U [N]
    torque: np.ndarray  # ||tau|| [N m]
    sim: SimulatedVehicle
    drift_len: float  # max | ||P - p|| - L | before each re-projection [m], measured here
    drift_vel: float  # max |(V - v).(P - p)| before each re-projection [m^2/s]
    drift_rot: float  # max |R R^T - I| before each re-projection
    projections: int


@pytest.fixture(scope="module")
def fig2() -> Run:
    """90 s of Fig. 2 (spec §12) with the continuous controller, recorded every 10 ms; the
    constraint drift is measured independently just before each of the simulator's re-projections."""
    veh = VehicleParams()
    ref = fig2_reference()
    ctl = DecoupledController(vehicle=veh)
    drift = {"len": 0.0, "vel": 0.0, "rot": 0.0, "count": 0}

    def watched(s: tuple[float, ...], quad_mass: float, load_mass: float, link_length: float) -> tuple[float, ...]:
        a = np.array(s)
        d, rel = a[6:9] - a[0:3], a[9:12] - a[3:6]
        R = a[12:21].reshape(3, 3)
        drift["len"] = max(drift["len"], abs(float(np.linalg.norm(d)) - link_length))
        drift["vel"] = max(drift["vel"], abs(float(d @ rel)))
        drift["rot"] = max(drift["rot"], float(np.max(np.abs(R @ R.T - np.eye(3)))))
        drift["count"] += 1
        return projected_onto_constraints(s, quad_mass, load_mass, link_length)

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(simulator, "projected_onto_constraints", watched)
        sim = SimulatedVehicle(PlantParams(veh, B_TRUE), rest_state((0.0, 0.0, 0.0), (0.0, 0.0, 1.0), veh.link_length),
                               physics_step=GRID)
        drift.update({"len": 0.0, "vel": 0.0, "rot": 0.0, "count": 0})  # the constructor's projection is not drift
        fb = feedback_of(ctl, ref)
        rows = []
        b_hat = 0.0
        n = round(90.0 / GRID)
        for k in range(n + 1):
            t = k * GRID
            state = sim.state()
            r = ref.sample(t)
            out = ctl.evaluate(state, r, b_hat)
            i = out.internals
            rows.append((
                t,
                ctl.gains.est_gain_cm * i.lyap_cm + ctl.est_gain_link * i.lyap_link + 0.5 * (B_TRUE - b_hat) ** 2,
                math.dist(state.quad_pos, r.quad_pos[0]),
                1.0 - float(np.dot(state.link_dir, r.link_dir[0])),
                abs(b_hat - B_TRUE),
                b_hat,
                out.command.thrust,
                float(np.linalg.norm(out.command.link_torque)),
            ))
            if k < n:
                b_hat = sim.advance_closed_loop(GRID, fb, b_hat)
    cols = [np.array(c) for c in zip(*rows, strict=True)]
    return Run(*cols, sim=sim, drift_len=drift["len"], drift_vel=drift["vel"], drift_rot=drift["rot"],
               projections=int(drift["count"]))


# --- constraints ------------------------------------------------------------------------------
def test_constraint_and_orthonormality_drift_stay_below_1e8(fig2: Run) -> None:
    """||P - p|| - L, (V - v).(P - p) and R R^T - I drift by < 1e-8 per step over 90 s (spec §13
    measured 8.5e-12, 2.2e-12, 9.4e-12); the measurement saw real (non-zero) drift before every
    re-projection, and re-projection ran at least every 50 steps (the simulator skips it while a
    step drifts less than 1e-13; the drift it corrects then has accumulated over those steps)."""
    assert 9000 // 50 <= fig2.projections <= 9000
    assert 0.0 < fig2.drift_len < 1e-8
    assert 0.0 < fig2.drift_vel < 1e-8
    assert 0.0 < fig2.drift_rot < 1e-8


def test_simulator_records_the_drift_before_reprojection(fig2: Run) -> None:
    """max_constraint_drift and max_velocity_constraint_drift (the latter divided by L) are the
    maxima seen before re-projection, as measured independently."""
    L = VehicleParams().link_length
    assert fig2.sim.max_constraint_drift == pytest.approx(fig2.drift_len, rel=1e-6)
    assert fig2.sim.max_velocity_constraint_drift == pytest.approx(fig2.drift_vel / L, rel=1e-6)
    assert fig2.sim.max_constraint_drift < 1e-8 and fig2.sim.max_velocity_constraint_drift < 1e-8


def test_drift_grows_with_a_coarse_step() -> None:
    """The drift attributes measure something: at a 20x coarser step the same loop drifts far more."""
    veh = VehicleParams()
    ref = fig2_reference()
    ctl = DecoupledController(vehicle=veh)
    drifts = []
    for step in (0.01, 0.2):
        sim = SimulatedVehicle(PlantParams(veh, B_TRUE), rest_state((0.0, 0.0, 0.0), (0.0, 0.0, 1.0), veh.link_length),
                               physics_step=step)
        sim.advance_closed_loop(4.0, feedback_of(ctl, ref), 0.0)
        drifts.append(sim.max_constraint_drift)
    assert drifts[1] > 1e3 * drifts[0] > 0.0


# --- the whole-loop Lyapunov function --------------------------------------------------------------
def test_lyapunov_initial_value(fig2: Run) -> None:
    """V~(0) = 2.00695 (spec §13), just above k_b2 xi = 2."""
    assert fig2.lyap[0] == pytest.approx(2.00695, abs=5e-6)
    assert fig2.lyap[0] > 0.05 * 2 * 20


def test_lyapunov_non_increasing_on_the_10ms_grid(fig2: Run) -> None:
    """V~ never increases on the 10 ms grid while V~ > 1e-6 (up to integration noise), and falls
    to (numerically) zero."""
    above = fig2.lyap[:-1] > 1e-6
    increases = np.diff(fig2.lyap)[above]
    assert above.sum() > 1000  # the check covers the transient
    assert float(increases.max()) <= 1e-12
    assert fig2.lyap[-1] < 1e-8


def _settle_time(t: np.ndarray, x: np.ndarray, threshold: float) -> float:
    """The first grid time from which x stays below threshold."""
    above = np.nonzero(x >= threshold)[0]
    assert above.size == 0 or above[-1] < len(x) - 1, "never settles"
    return 0.0 if above.size == 0 else float(t[above[-1] + 1])


@pytest.mark.parametrize(
    ("signal", "threshold", "expected"),
    [
        ("quad_err", 1e-2, 15.63),
        ("quad_err", 1e-3, 23.29),
        ("link_err", 1e-3, 2.16),
        ("link_err", 1e-5, 11.34),
        ("est_err", 1e-2, 9.90),
        ("est_err", 1e-3, 18.84),
    ],
)
def test_fig2_convergence_times(fig2: Run, signal: str, threshold: float, expected: float) -> None:
    """Spec §13, Fig. 2 row: settling times within +-0.3 s."""
    assert _settle_time(fig2.t, getattr(fig2, signal), threshold) == pytest.approx(expected, abs=0.3)


def test_fig2_peaks(fig2: Run) -> None:
    """Spec §13: U in [17.54, 17.76] N, peak ||tau|| 0.901 N m, b_hat overshoots to 0.138 N at
    t ~ 4 s and the projector never activates (|b_hat| < b_max = 0.3)."""
    assert float(fig2.thrust.min()) == pytest.approx(17.54, abs=0.01)
    assert float(fig2.thrust.max()) == pytest.approx(17.76, abs=0.01)
    assert float(fig2.torque.max()) == pytest.approx(0.901, abs=0.002)
    k = int(np.argmax(fig2.est))
    assert fig2.est[k] == pytest.approx(0.138, abs=0.001)
    assert fig2.t[k] == pytest.approx(4.0, abs=0.5)
    assert float(np.max(np.abs(fig2.est))) < Gains().dist_bound
    assert fig2.quad_err[-1] < 1e-8 and fig2.est_err[-1] < 1e-8


# --- V~' at random states along the z closed loop ---------------------------------------------
@settings(deadline=None, max_examples=60)
@given(
    st.builds(VehicleParams, quad_mass=fl(0.5, 3.0), load_mass=fl(0.02, 1.0), link_length=fl(0.15, 1.0)),
    st.sampled_from(["kkk", "smooth"]),
    fl(0.0, 40.0),
    units, vec(-2, 2), vec(-1.5, 1.5), vec(-1.5, 1.5),
    st.tuples(fl(-math.pi, math.pi), fl(0.0, 1.2), fl(-math.pi, math.pi)),
    fl(-0.3, 0.3), fl(-0.39, 0.39),
)
def test_lyapunov_rate_at_random_states_of_the_z_loop(
    veh: VehicleParams, projection: str, t0: float, n: np.ndarray, P: np.ndarray, V: np.ndarray, wl: np.ndarray,
    euler: tuple[float, float, float], b: float, b_hat: float,
) -> None:
    """dV~/dt = -k_b1 W_x1 - k_b2 W_x2 - (b - b_hat)(Proj(y, b_hat) - y) <= 0 (spec §8) along the
    simulator's continuous closed loop (5-point one-sided differences of advance_closed_loop)."""
    ref = CompositeRef(CircleRef(radius=1.5, rev_per_s=0.25), SwingDirRef(amplitude=1.0, frequency=0.9))
    ctl = DecoupledController(vehicle=veh, gains=Gains(projection=projection))
    L = veh.link_length
    w = np.cross(n, wl)
    R = Rotation.from_euler("ZYZ", euler).as_matrix()
    state = VehicleState(tup(P), tup(V), tup(P - L * n), tup(V - L * np.cross(w, n)), tuple(map(tuple, R)))  # type: ignore[arg-type]
    fb = feedback_of(ctl, ref)
    out = ctl.evaluate(state, ref.sample(t0), b_hat)
    i = out.internals
    # In the projection's margin the estimator is fast: b_hat' = Proj relaxes with rate up to
    # |y| (q+1) 2 (b_max+eps)/((b_max+eps)^2 - b_max^2) (~500/s here); resolve it.
    g = ctl.gains
    big = g.dist_bound + g.proj_margin
    rate = abs(i.est_input) * (g.smooth_proj_order + 1) * 2.0 * big / (big * big - g.dist_bound**2)
    h = min(5e-5, 0.01 / (rate + 1e-9))
    sim = SimulatedVehicle(PlantParams(veh, b), state, physics_step=h, start_time=t0)
    ests, vals, branch = [b_hat], [lyap_total(ctl, ref, t0, state, b_hat, b)], [i.est_input * b_hat > 0.0]
    est = b_hat
    for _ in range(4):
        est = sim.advance_closed_loop(h, fb, est)
        ests.append(est)
        vals.append(lyap_total(ctl, ref, sim.time, sim.state(), est, b))
        branch.append(ctl.evaluate(sim.state(), ref.sample(sim.time), est).internals.est_input * est > 0.0)
    # the KKK projector is only Lipschitz: keep the difference stencil on one side of its switches
    if projection == "kkk":
        level = [(x * x - g.dist_bound**2) > 0.0 for x in ests]
        assume(all(lv == level[0] for lv in level))
        assume(not level[0] or all(br == branch[0] for br in branch))
    vdot = (-25 * vals[0] + 48 * vals[1] - 36 * vals[2] + 16 * vals[3] - 3 * vals[4]) / (12 * h)
    k1, k2 = ctl.gains.est_gain_cm, ctl.est_gain_link
    proj_term = (b - b_hat) * (out.dist_est_rate - i.est_input)
    assert proj_term >= 0.0
    expected = -k1 * i.lyap_rate_cm - k2 * i.lyap_rate_link - proj_term
    scale = k1 * i.lyap_rate_cm + k2 * i.lyap_rate_link + proj_term + 1e-3 * vals[0]
    assert abs(vdot - expected) <= 1e-6 * scale + 1e-8, (vdot, expected)


# --- integration order of the continuous loop ------------------------------------------------------
def _final_state(step: float, duration: float = 2.0) -> np.ndarray:
    veh = VehicleParams()
    ref = fig2_reference()
    ctl = DecoupledController(vehicle=veh)
    sim = SimulatedVehicle(PlantParams(veh, B_TRUE), rest_state((0.0, 0.0, 0.0), (0.0, 0.0, 1.0), veh.link_length),
                           physics_step=step)
    est = sim.advance_closed_loop(duration, feedback_of(ctl, ref), 0.0)
    s = sim.state()
    return np.array([*s.load_pos, *s.load_vel, *s.quad_pos, *s.quad_vel, *np.ravel(s.attitude), est])


def test_closed_loop_integration_is_fourth_order() -> None:
    """The feedback is evaluated in every RK4 stage and b_hat integrated along: halving the step
    divides the error by ~16 (a law held over each step would make the scheme first order)."""
    ref_state = _final_state(0.0025)
    e1 = float(np.max(np.abs(_final_state(0.02) - ref_state)))
    e2 = float(np.max(np.abs(_final_state(0.01) - ref_state)))
    assert e2 < 1e-7
    assert 10.0 < e1 / e2 < 20.0


# --- simulator basics -------------------------------------------------------------------------------
def _hanging(veh: VehicleParams) -> VehicleState:
    return rest_state((0.5, -1.0, 2.0), (0.0, 0.0, 1.0), veh.link_length)


def test_free_fall_is_exact() -> None:
    """U = 0: everything falls at g; RK4 is exact on the quadratic."""
    veh = VehicleParams()
    sim = SimulatedVehicle(PlantParams(veh, 0.0), _hanging(veh), physics_step=0.01)
    sim.apply(Command(0.0, (0.0, 0.0, 0.0)))
    sim.advance(1.5)
    s = sim.state()
    assert sim.time == pytest.approx(1.5)
    assert np.allclose(s.quad_pos, [0.5, -1.0, 2.0 - 0.5 * 9.81 * 1.5**2], atol=1e-12)
    assert np.allclose(s.quad_vel, [0.0, 0.0, -9.81 * 1.5], atol=1e-12)
    assert np.allclose(s.load_pos, [0.5, -1.0, 2.0 - veh.link_length - 0.5 * 9.81 * 1.5**2], atol=1e-12)


def test_hover_with_disturbance_compensated_is_an_equilibrium() -> None:
    veh = VehicleParams()
    b = 0.1
    sim = SimulatedVehicle(PlantParams(veh, b), _hanging(veh), physics_step=0.01)
    sim.apply(Command(veh.total_mass * veh.gravity - b, (0.0, 0.0, 0.0)))
    sim.advance(5.0)
    s = sim.state()
    assert np.allclose(s.quad_pos, [0.5, -1.0, 2.0], atol=1e-12)
    assert np.allclose(s.load_vel, [0.0, 0.0, 0.0], atol=1e-12)


def test_constant_rate_rotates_the_attitude_exactly() -> None:
    """R' = S(varpi) R: R(t) = exp(t S(varpi)) R(0) (world-frame rate)."""
    veh = VehicleParams()
    sim = SimulatedVehicle(PlantParams(veh, 0.0), _hanging(veh), physics_step=0.01)
    rate = np.array([0.3, -0.2, 0.5])
    sim.apply(Command(veh.total_mass * veh.gravity, tup(rate)))
    sim.advance(2.0)
    expected = Rotation.from_rotvec(2.0 * rate).as_matrix()
    assert np.allclose(np.array(sim.state().attitude), expected, atol=1e-9)


def test_simulator_refuses_bad_input() -> None:
    veh = VehicleParams()
    sim = SimulatedVehicle(PlantParams(veh, 0.0), _hanging(veh), physics_step=0.01)
    with pytest.raises(ParameterError, match="^physics_step:"):
        sim.advance(0.015)
    with pytest.raises(ParameterError, match="^physics_step:"):
        sim.advance_closed_loop(0.015, lambda t, s, a: (Command(0.0, (0.0, 0.0, 0.0)), 0.0), 0.0)
    with pytest.raises(ValueError, match="^command:"):
        sim.apply(Command(math.nan, (0.0, 0.0, 0.0)))
    with pytest.raises(ParameterError, match="^physics_step:"):
        SimulatedVehicle(PlantParams(veh, 0.0), _hanging(veh), physics_step=0.0)
    off = VehicleState((0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, -0.5), (0.0, 0.0, 0.0),
                       ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0)))
    with pytest.raises(ParameterError, match="^initial:"):
        SimulatedVehicle(PlantParams(veh, 0.0), off, physics_step=0.01)


def test_massless_load_closed_loop() -> None:
    """Spec §10: m = 1e-6 (true and believed) is not stiff: the same 10 ms step keeps the
    constraints and V~ decreasing."""
    veh = VehicleParams(load_mass=1e-6)
    ref = fig2_reference()
    ctl = DecoupledController(vehicle=veh)
    sim = SimulatedVehicle(PlantParams(veh, B_TRUE), rest_state((0.0, 0.0, 0.0), (0.0, 0.0, 1.0), veh.link_length),
                           physics_step=GRID)
    fb = feedback_of(ctl, ref)
    est, vals = 0.0, []
    for _ in range(1500):
        vals.append(lyap_total(ctl, ref, sim.time, sim.state(), est, B_TRUE))
        est = sim.advance_closed_loop(GRID, fb, est)
    v = np.array(vals)
    assert float(np.diff(v)[v[:-1] > 1e-6].max()) <= 1e-12
    assert sim.max_constraint_drift < 1e-8 and sim.max_velocity_constraint_drift < 1e-8
    assert v[-1] < 1e-2 * v[0]
