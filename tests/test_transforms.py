"""The change of coordinates (spec §3), the decoupled vector field (13) with Phi b (spec §4), and
the plant (spec §2) it is derived from."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pytest
from aeromanip.controller.params import VehicleParams
from aeromanip.controller.references import CircleRef, CompositeRef, SwingDirRef, fig2_reference
from aeromanip.controller.transforms import (
    DecoupledCoords,
    PlantCoords,
    cm_pos_vel,
    cm_reference,
    decoupled_to_plant,
    decoupled_vector_field,
    disturbance_vector,
    force_disturbance_field,
    input_decoupled_to_plant,
    input_plant_to_decoupled,
    link_torque_from_acc,
    plant_to_decoupled,
)
from aeromanip.vehicles.plant import plant_rhs, rk4_step
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation
from strategies import fl, tup, units, vec

prop = settings(deadline=None, max_examples=200)
E3 = np.array([0.0, 0.0, 1.0])


rotations = (
    st.tuples(fl(-1, 1), fl(-1, 1), fl(-1, 1), fl(-1, 1))
    .filter(lambda q: math.hypot(*q) > 0.2)
    .map(lambda q: Rotation.from_quat(q).as_matrix())
)


@dataclass
class Case:
    """A random vehicle, reference, time, state z in Omega_z (with attitude), input and b."""

    veh: VehicleParams
    ref: CompositeRef
    t: float
    p: np.ndarray
    v: np.ndarray
    P: np.ndarray
    V: np.ndarray
    R: np.ndarray
    thrust: float
    rate: np.ndarray
    torque: np.ndarray  # perpendicular to n
    b: float

    @property
    def n(self) -> np.ndarray:
        return (self.P - self.p) / np.linalg.norm(self.P - self.p)

    @property
    def z(self) -> PlantCoords:
        return PlantCoords(tup(self.p), tup(self.v), tup(self.P), tup(self.V), tup(self.R[:, 2]))

    @property
    def flat(self) -> list[float]:
        return [*self.p, *self.v, *self.P, *self.V, *self.R.reshape(-1)]


@st.composite
def cases(draw: st.DrawFn) -> Case:
    veh = VehicleParams(draw(fl(0.3, 3.0)), draw(fl(0.02, 1.5)), draw(fl(0.15, 1.5)), 9.81)
    ref = CompositeRef(
        CircleRef(
            center=tuple(draw(vec(-2, 2))), radius=draw(fl(0.1, 3.0)),
            rev_per_s=draw(fl(-0.4, 0.4)), phase=draw(fl(-math.pi, math.pi)),
        ),
        SwingDirRef(amplitude=draw(fl(-1.2, 1.2)), frequency=draw(fl(-1.5, 1.5))),
    )
    n = draw(units)
    p = draw(vec(-5, 5))
    v = draw(vec(-3, 3))
    w = np.cross(n, draw(vec(-3, 3)))  # link rate, perpendicular to n
    P = p + veh.link_length * n
    V = v + veh.link_length * np.cross(w, n)
    # joint torque perpendicular to n, scaled so the link's angular acceleration stays below
    # ~50 rad/s^2 (finite differences of step 1e-3 s need the motion resolved)
    M, m, L = veh.quad_mass, veh.load_mass, veh.link_length
    torque = m * L * L * M / (M + m) * np.cross(n, draw(vec(-30, 30)))
    return Case(
        veh, ref, draw(fl(-20, 60)), p, v, P, V, draw(rotations),
        draw(fl(0.0, 40.0)), draw(vec(-2, 2)), torque, draw(fl(-1.0, 1.0)),
    )


def x_array(x: DecoupledCoords) -> np.ndarray:
    return np.array([c for part in x for c in part])


def z_array(z: PlantCoords) -> np.ndarray:
    return np.array([c for part in z for c in part])


def coords_at(c: Case, t: float, s: list[float]) -> np.ndarray:
    """x = T_z^x(t, z) as a 15-vector, z from the flat plant state s."""
    cm = cm_reference(c.veh, c.ref.sample(t))
    z = PlantCoords(tuple(s[0:3]), tuple(s[3:6]), tuple(s[6:9]), tuple(s[9:12]), (s[14], s[17], s[20]))  # type: ignore[arg-type]
    return x_array(plant_to_decoupled(c.veh, cm[0], cm[1], z))


# --- the coordinates themselves -------------------------------------------------------------
@prop
@given(cases())
def test_coordinates_match_the_spec_definitions(c: Case) -> None:
    """e = p_cm - p*_cm, ve = v_cm - p*_cm', n = (P - p)/||P - p||, w = S(n)(V - v)/L, with
    p_cm = (M P + m p)/(M + m) and p*_cm = P* - (L m/(M+m)) n_d (spec §3)."""
    M, m, L = c.veh.quad_mass, c.veh.load_mass, c.veh.link_length
    s = c.ref.sample(c.t)
    pstar = np.array(s.quad_pos[0]) - L * m / (M + m) * np.array(s.link_dir[0])
    vstar = np.array(s.quad_pos[1]) - L * m / (M + m) * np.array(s.link_dir[1])
    cm = cm_reference(c.veh, s)
    for k in range(4):
        expected = np.array(s.quad_pos[k]) - L * m / (M + m) * np.array(s.link_dir[k])
        assert np.allclose(cm[k], expected, rtol=1e-14, atol=1e-14)
    x = plant_to_decoupled(c.veh, cm[0], cm[1], c.z)
    assert np.allclose(x.cm_pos_err, (M * c.P + m * c.p) / (M + m) - pstar, rtol=1e-13, atol=1e-13)
    assert np.allclose(x.cm_vel_err, (M * c.V + m * c.v) / (M + m) - vstar, rtol=1e-13, atol=1e-13)
    assert np.allclose(x.thrust_dir, c.R[:, 2], rtol=0, atol=0)
    assert np.allclose(x.link_dir, c.n, rtol=0, atol=1e-15)
    assert np.allclose(x.link_rate, np.cross(c.n, c.V - c.v) / L, rtol=1e-13, atol=1e-13)
    p_cm, v_cm = cm_pos_vel(c.veh, c.z)
    assert np.allclose(p_cm, (M * c.P + m * c.p) / (M + m), rtol=1e-14, atol=1e-14)
    assert np.allclose(v_cm, (M * c.V + m * c.v) / (M + m), rtol=1e-14, atol=1e-14)


def test_fig2_cm_offset() -> None:
    """Spec §3: the Fig. 2 centre of mass sits 0.0684 m from the quadrotor along the link."""
    veh = VehicleParams()
    assert veh.cm_offset == pytest.approx(0.0684, abs=5e-5)
    cm = cm_reference(veh, fig2_reference().sample(0.0))
    assert np.allclose(cm[0], [1.0, -0.0684 * math.sqrt(0.5), -0.0684 * math.sqrt(0.5)], atol=5e-5)


# --- round trips ------------------------------------------------------------------------------
@prop
@given(cases())
def test_state_round_trips(c: Case) -> None:
    """T_x^z o T_z^x = id on Omega_z and T_z^x o T_x^z = id (n unit, w perpendicular to n)."""
    cm = cm_reference(c.veh, c.ref.sample(c.t))
    x = plant_to_decoupled(c.veh, cm[0], cm[1], c.z)
    back = decoupled_to_plant(c.veh, cm[0], cm[1], x)
    scale = 1.0 + float(np.max(np.abs(z_array(c.z))))
    assert float(np.max(np.abs(z_array(back) - z_array(c.z)))) < 1e-12 * scale
    again = plant_to_decoupled(c.veh, cm[0], cm[1], back)
    assert float(np.max(np.abs(x_array(again) - x_array(x)))) < 1e-12 * (1.0 + float(np.max(np.abs(x_array(x)))))


@prop
@given(cases())
def test_input_round_trips(c: Case) -> None:
    """T_ux^uz o T_uz^ux = id for tau perpendicular to n; T_uz^ux o T_ux^uz = id for alpha
    perpendicular to n (spec §3)."""
    cm = cm_reference(c.veh, c.ref.sample(c.t))
    x = plant_to_decoupled(c.veh, cm[0], cm[1], c.z)
    u, rate, alpha = input_plant_to_decoupled(c.veh, c.z, c.thrust, tup(c.rate), tup(c.torque))
    assert abs(float(np.dot(alpha, c.n))) < 1e-12 * (1.0 + float(np.linalg.norm(alpha)))
    thrust, rate2, torque = input_decoupled_to_plant(c.veh, x, u, rate, alpha)
    assert abs(thrust - c.thrust) < 1e-12 * (1.0 + c.thrust)
    assert rate2 == tup(c.rate)
    assert float(np.max(np.abs(np.array(torque) - c.torque))) < 1e-12 * (1.0 + float(np.max(np.abs(c.torque))))

    alpha_in = np.cross(c.n, c.rate)  # any vector perpendicular to n
    u_in = c.thrust / 7.0
    thrust, rate3, torque = input_decoupled_to_plant(c.veh, x, u_in, tup(c.rate), tup(alpha_in))
    assert abs(float(np.dot(torque, c.n))) < 1e-12 * (1.0 + float(np.linalg.norm(torque)))
    u_back, rate4, alpha_back = input_plant_to_decoupled(c.veh, c.z, thrust, rate3, torque)
    assert abs(u_back - u_in) < 1e-12 * (1.0 + u_in)
    assert rate4 == tup(c.rate)
    assert float(np.max(np.abs(np.array(alpha_back) - alpha_in))) < 1e-12 * (1.0 + float(np.max(np.abs(alpha_in))))


@prop
@given(cases())
def test_input_transform_matches_spec_formulas(c: Case) -> None:
    """(11) tau = L^2 (M m/(M+m)) S(n)(alpha - ((M+m) u/(L M)) r) and
    (12) alpha = -(1/(L M)) S(n)(((M+m)/(m L)) tau + U S(n) r), written out."""
    M, m, L = c.veh.quad_mass, c.veh.load_mass, c.veh.link_length
    n, r = c.n, c.R[:, 2]
    alpha = np.cross(n, c.rate)
    u = c.thrust / (M + m)
    tau = L * L * M * m / (M + m) * np.cross(n, alpha - (M + m) * u / (L * M) * r)
    got = link_torque_from_acc(c.veh, tup(n), tup(r), u, tup(alpha))
    assert np.allclose(got, tau, rtol=1e-12, atol=1e-13)
    a12 = -1.0 / (L * M) * np.cross(n, (M + m) / (m * L) * c.torque + c.thrust * np.cross(n, r))
    assert np.allclose(input_plant_to_decoupled(c.veh, c.z, c.thrust, tup(c.rate), tup(c.torque))[2], a12,
                       rtol=1e-12, atol=1e-12)


def test_input_transform_12_needs_a_load() -> None:
    veh = VehicleParams(load_mass=0.0)
    z = PlantCoords((0.0, 0.0, -0.35), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 1.0))
    with pytest.raises(ValueError, match="^load_mass:"):
        input_plant_to_decoupled(veh, z, 10.0, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    # (11) is finite and zero: the torque is proportional to m
    assert link_torque_from_acc(veh, (0.0, 0.0, 1.0), (0.0, 1.0, 0.0), 9.81, (1.0, 0.0, 0.0)) == (0.0, 0.0, 0.0)


# --- the decoupled vector field against the plant ------------------------------------------------
def assert_blocks_match(fd: np.ndarray, fx: np.ndarray) -> None:
    """Each of the five 3-blocks of the finite differences ``fd`` matches the vector field ``fx`` to
    1e-7 of its own size, so that a small block (e.g. w') cannot hide in a large one, plus a floor
    for the differences' truncation error: it reached 1.3e-9 of ||f_x|| on a block whose exact
    value is zero (a body rate of 2 rad/s), so the floor is 1e-8 of ||f_x||."""
    floor = 1e-1 * float(np.linalg.norm(fx))
    for blk in range(5):
        sl = slice(3 * blk, 3 * blk + 3)
        assert float(np.linalg.norm(fd[sl] - fx[sl])) < 1e-7 * (float(np.linalg.norm(fx[sl])) + floor), blk


@prop
@given(cases())
def test_decoupled_vector_field_matches_finite_differences_along_the_plant(c: Case) -> None:
    """d/dt T_z^x(t, z(t)) along z' = f_z(z, u_z) with thrust U + b equals f_x(t, x, u_x) + Phi(x) b,
    u_x = T_uz^ux(z, u_z) (spec §4); fourth-order central differences of an RK4-integrated z."""
    veh = c.veh
    big, small, g = veh.quad_mass, veh.load_mass, veh.gravity
    rate, torque = tup(c.rate), tup(c.torque)

    def f(_t: float, s: list[float]) -> list[float]:
        return plant_rhs(s, c.thrust + c.b, rate, torque, big, small, g)

    h = 1e-3
    s0 = c.flat
    xs = [coords_at(c, c.t + k * h, rk4_step(f, c.t, s0, k * h)) for k in (-2, -1, 1, 2)]
    fd = (xs[0] - 8.0 * xs[1] + 8.0 * xs[2] - xs[3]) / (12.0 * h)

    s = c.ref.sample(c.t)
    cm = cm_reference(veh, s)
    x = plant_to_decoupled(veh, cm[0], cm[1], c.z)
    u, varpi, alpha = input_plant_to_decoupled(veh, c.z, c.thrust, rate, torque)
    fx = x_array(decoupled_vector_field(veh, x, cm[2], u, varpi, alpha, c.b))
    err = float(np.linalg.norm(fd - fx)) / float(np.linalg.norm(fx))
    assert err < 1e-7, err
    assert_blocks_match(fd, fx)


@prop
@given(cases(), vec(-3, 3))
def test_decoupled_vector_field_with_a_force_matches_finite_differences(c: Case, force: np.ndarray) -> None:
    """A force d [N] on the quadrotor (the plant's external_force) enters (13) as Phi_d(x) d with
    Phi_d = [0; I/(M+m); 0; 0; S(n)/(L M)] (controller/disturbance_force3.md §1): d/dt T_z^x along
    the plant with the force equals f_x + Phi b + Phi_d d, block by block; and d = b r is Phi b."""
    veh = c.veh
    big, small, g = veh.quad_mass, veh.load_mass, veh.gravity
    rate, torque, d = tup(c.rate), tup(c.torque), tup(force)

    def f(_t: float, s: list[float]) -> list[float]:
        return plant_rhs(s, c.thrust + c.b, rate, torque, big, small, g, d)

    h = 1e-3
    xs = [coords_at(c, c.t + k * h, rk4_step(f, c.t, c.flat, k * h)) for k in (-2, -1, 1, 2)]
    fd = (xs[0] - 8.0 * xs[1] + 8.0 * xs[2] - xs[3]) / (12.0 * h)
    cm = cm_reference(veh, c.ref.sample(c.t))
    x = plant_to_decoupled(veh, cm[0], cm[1], c.z)
    u, varpi, alpha = input_plant_to_decoupled(veh, c.z, c.thrust, rate, torque)
    fx = x_array(decoupled_vector_field(veh, x, cm[2], u, varpi, alpha, c.b, d))
    assert_blocks_match(fd, fx)
    M, L = veh.quad_mass, veh.link_length
    force_cm, force_link = force_disturbance_field(veh, x.link_dir, d)
    assert np.allclose(force_cm, force / (M + small), rtol=1e-14, atol=0)
    assert np.allclose(force_link, np.cross(c.n, force) / (L * M), rtol=1e-13, atol=1e-15)
    phi_cm, phi_link = disturbance_vector(veh, x)
    along = force_disturbance_field(veh, x.link_dir, tup(c.b * c.R[:, 2]))
    assert np.allclose(along[0], c.b * np.array(phi_cm), rtol=1e-13, atol=1e-15)
    assert np.allclose(along[1], c.b * np.array(phi_link), rtol=1e-13, atol=1e-15)


@prop
@given(cases())
def test_vector_field_and_phi_match_spec_formulas(c: Case) -> None:
    """(13): ve' = u r - (g e3 + p*_cm'') + b r/(M+m), w' = S(n) alpha + b S(n) r/(L M);
    Phi = [0; r/(M+m); 0; 0; S(n) r/(L M)]."""
    M, m, L, g = c.veh.quad_mass, c.veh.load_mass, c.veh.link_length, c.veh.gravity
    cm = cm_reference(c.veh, c.ref.sample(c.t))
    x = plant_to_decoupled(c.veh, cm[0], cm[1], c.z)
    r, n, w = c.R[:, 2], c.n, np.array(x.link_rate)
    u, alpha = c.thrust / (M + m), np.cross(c.n, c.rate)
    out = decoupled_vector_field(c.veh, x, cm[2], u, tup(c.rate), tup(alpha), c.b)
    assert np.allclose(out.cm_pos_err, x.cm_vel_err, rtol=0, atol=0)
    ve_dot = u * r - (g * E3 + np.array(cm[2])) + c.b * r / (M + m)
    assert np.allclose(out.cm_vel_err, ve_dot, rtol=1e-13, atol=1e-13)
    assert np.allclose(out.thrust_dir, np.cross(c.rate, r), rtol=1e-13, atol=1e-14)
    assert np.allclose(out.link_dir, np.cross(w, n), rtol=1e-13, atol=1e-14)
    assert np.allclose(out.link_rate, np.cross(n, alpha) + c.b * np.cross(n, r) / (L * M), rtol=1e-13, atol=1e-13)
    phi_cm, phi_link = disturbance_vector(c.veh, x)
    assert np.allclose(phi_cm, r / (M + m), rtol=1e-14, atol=0)
    assert np.allclose(phi_link, np.cross(n, r) / (L * M), rtol=1e-14, atol=1e-15)


# --- the plant ------------------------------------------------------------------------------
def _plant_derivs(c: Case, thrust: float, mass: float | None = None) -> dict[str, np.ndarray]:
    small = c.veh.load_mass if mass is None else mass
    d = np.array(plant_rhs(c.flat, thrust, tup(c.rate), tup(c.torque), c.veh.quad_mass, small, c.veh.gravity))
    return {"p": d[0:3], "v": d[3:6], "P": d[6:9], "V": d[9:12], "R": d[12:21].reshape(3, 3)}


@prop
@given(cases())
def test_plant_matches_spec_equations(c: Case) -> None:
    """Spec §2 with the true thrust U + b, written out with numpy."""
    M, m, L, g = c.veh.quad_mass, c.veh.load_mass, c.veh.link_length, c.veh.gravity
    thrust = c.thrust + c.b
    n, r = c.n, c.R[:, 2]
    t_per_m = (thrust * float(r @ n) + (M / L) * float(np.dot(c.V - c.v, c.V - c.v))) / (M + m)
    vdot = t_per_m * n + np.cross(n, c.torque) / (m * L) - g * E3
    Vdot = thrust / M * r - (m / M) * t_per_m * n - np.cross(n, c.torque) / (M * L) - g * E3
    d = _plant_derivs(c, thrust)
    assert np.allclose(d["p"], c.v, rtol=0, atol=0) and np.allclose(d["P"], c.V, rtol=0, atol=0)
    assert np.allclose(d["v"], vdot, rtol=1e-12, atol=1e-11)
    assert np.allclose(d["V"], Vdot, rtol=1e-12, atol=1e-11)
    skew = np.array([[0, -c.rate[2], c.rate[1]], [c.rate[2], 0, -c.rate[0]], [-c.rate[1], c.rate[0], 0]])
    assert np.allclose(d["R"], skew @ c.R, rtol=1e-13, atol=1e-14)


@prop
@given(cases())
def test_plant_keeps_the_constraints_and_internal_forces_cancel(c: Case) -> None:
    """d/dt (V - v).(P - p) = 0 on Omega_z (the tension holds the link), and the centre of mass
    accelerates as ((U + b)/(M + m)) r - g e3 (tension and torque are internal)."""
    M, m, g = c.veh.quad_mass, c.veh.load_mass, c.veh.gravity
    thrust = c.thrust + c.b
    d = _plant_derivs(c, thrust)
    rel = c.V - c.v
    second = float(np.dot(d["V"] - d["v"], c.P - c.p) + np.dot(rel, rel))
    assert abs(second) < 1e-11 * (1.0 + abs(thrust) / m + float(np.dot(rel, rel)))
    assert abs(float(np.dot(rel, c.P - c.p))) < 1e-12 * (1.0 + float(np.linalg.norm(rel)))
    acm = (M * d["V"] + m * d["v"]) / (M + m)
    assert np.allclose(acm, thrust / (M + m) * c.R[:, 2] - g * E3, rtol=1e-12, atol=1e-11)


@prop
@given(cases())
def test_plant_massless_limit(c: Case) -> None:
    """m -> 0 without torque is regular (spec §10): m = 1e-12 is close to m = 0 (differences of
    order (m/M) T/m); a torque on a massless load is refused."""
    c.torque = np.zeros(3)
    d0 = _plant_derivs(c, c.thrust, mass=0.0)
    d1 = _plant_derivs(c, c.thrust, mass=1e-12)
    for key in d0:
        assert np.allclose(d0[key], d1[key], rtol=1e-9, atol=1e-9)
    c.torque = np.array([0.0, 1e-3, 0.0]) if abs(c.n[1]) < 0.9 else np.array([1e-3, 0.0, 0.0])
    with pytest.raises(ValueError, match="^link_torque:"):
        _plant_derivs(c, c.thrust, mass=0.0)
