"""The change of coordinates (6)-(12) and the decoupled vector field (13) (spec §3, §4).

``z = (p, v, P, V, r)`` are the plant's coordinates (load position and velocity, quadrotor
position and velocity, thrust direction); ``x = (e, ve, r, n, w)`` the decoupled ones
(centre-of-mass position and velocity errors, thrust direction, link direction, link rate).
"""

from __future__ import annotations

from typing import NamedTuple

from aeromanip.controller.params import VehicleParams
from aeromanip.controller.references import Derivs
from aeromanip.controller.types import RefSample
from aeromanip.controller.vec3 import E3, Vec3, add, axpy, cross, dot, norm, scale, sub


class PlantCoords(NamedTuple):
    """z of spec §2: load_pos p, load_vel v, quad_pos P, quad_vel V, thrust_dir r."""

    load_pos: Vec3
    load_vel: Vec3
    quad_pos: Vec3
    quad_vel: Vec3
    thrust_dir: Vec3


class DecoupledCoords(NamedTuple):
    """x of spec §3: cm_pos_err e, cm_vel_err ve, thrust_dir r, link_dir n, link_rate w."""

    cm_pos_err: Vec3
    cm_vel_err: Vec3
    thrust_dir: Vec3
    link_dir: Vec3
    link_rate: Vec3


def cm_reference(vehicle: VehicleParams, ref: RefSample) -> Derivs:
    """p*_cm^(k) = P*^(k) - (L m/(M+m)) n_d^(k), k = 0..3 (spec §3, §12)."""
    return cm_reference_of(vehicle.cm_offset, ref.quad_pos, ref.link_dir)


def cm_reference_of(cm_offset: float, quad_pos: Derivs, link_dir: Derivs) -> Derivs:
    """:func:`cm_reference` with the offset ``cm_offset`` = L m/(M+m) [m] and the references' derivatives."""
    c = -cm_offset
    q, n = quad_pos, link_dir
    return (axpy(c, n[0], q[0]), axpy(c, n[1], q[1]), axpy(c, n[2], q[2]), axpy(c, n[3], q[3]))


def cm_pos_vel(vehicle: VehicleParams, z: PlantCoords) -> tuple[Vec3, Vec3]:
    """p_cm = (M P + m p)/(M+m) and v_cm likewise (6)."""
    return cm_pos_vel_of(vehicle.quad_mass, vehicle.load_mass, z)


def cm_pos_vel_of(quad_mass: float, load_mass: float, z: PlantCoords) -> tuple[Vec3, Vec3]:
    """:func:`cm_pos_vel` with the masses M, m [kg]."""
    big, small = quad_mass, load_mass
    tot = big + small
    a, b = big / tot, small / tot
    P, V, p, v = z.quad_pos, z.quad_vel, z.load_pos, z.load_vel
    return (
        (a * P[0] + b * p[0], a * P[1] + b * p[1], a * P[2] + b * p[2]),
        (a * V[0] + b * v[0], a * V[1] + b * v[1], a * V[2] + b * v[2]),
    )


def plant_to_decoupled(
    vehicle: VehicleParams, cm_ref_pos: Vec3, cm_ref_vel: Vec3, z: PlantCoords
) -> DecoupledCoords:
    """x = T_z^x(t, z) (10): e = p_cm - p*_cm, ve = v_cm - p*_cm', r, n = (P-p)/||P-p||,
    w = S(n)(V - v)/L."""
    return plant_to_decoupled_of(vehicle.quad_mass, vehicle.load_mass, vehicle.link_length, cm_ref_pos, cm_ref_vel, z)


def plant_to_decoupled_of(
    quad_mass: float, load_mass: float, link_length: float, cm_ref_pos: Vec3, cm_ref_vel: Vec3, z: PlantCoords
) -> DecoupledCoords:
    """:func:`plant_to_decoupled` with M, m [kg] and L [m]."""
    p_cm, v_cm = cm_pos_vel_of(quad_mass, load_mass, z)
    d = sub(z.quad_pos, z.load_pos)
    n = scale(1.0 / norm(d), d)
    w = scale(1.0 / link_length, cross(n, sub(z.quad_vel, z.load_vel)))
    return DecoupledCoords(sub(p_cm, cm_ref_pos), sub(v_cm, cm_ref_vel), z.thrust_dir, n, w)


def decoupled_to_plant(
    vehicle: VehicleParams, cm_ref_pos: Vec3, cm_ref_vel: Vec3, x: DecoupledCoords
) -> PlantCoords:
    """z = T_x^z(t, x), the inverse of (10) with the factor L the extracted text drops (§3)."""
    L, tot = vehicle.link_length, vehicle.total_mass
    a = L * vehicle.quad_mass / tot
    b = L * vehicle.load_mass / tot
    p_cm = add(x.cm_pos_err, cm_ref_pos)
    v_cm = add(x.cm_vel_err, cm_ref_vel)
    wn = cross(x.link_rate, x.link_dir)
    return PlantCoords(
        load_pos=axpy(-a, x.link_dir, p_cm),
        load_vel=axpy(-a, wn, v_cm),
        quad_pos=axpy(b, x.link_dir, p_cm),
        quad_vel=axpy(b, wn, v_cm),
        thrust_dir=x.thrust_dir,
    )


def link_torque_from_acc(
    vehicle: VehicleParams, link_dir: Vec3, thrust_dir: Vec3, thrust_acc: float, link_acc_cmd: Vec3
) -> Vec3:
    """The torque row of T_ux^uz (11): tau = L^2 (M m/(M+m)) S(n)(alpha - ((M+m)u/(L M)) r).

    ``thrust_acc`` is u = U/(M+m) [m/s^2] (the nominal one, spec §9 step 4)."""
    return link_torque_from_acc_of(vehicle.quad_mass, vehicle.load_mass, vehicle.link_length, link_dir, thrust_dir,
                                   thrust_acc, link_acc_cmd)


def link_torque_from_acc_of(
    quad_mass: float, load_mass: float, link_length: float, link_dir: Vec3, thrust_dir: Vec3, thrust_acc: float,
    link_acc_cmd: Vec3,
) -> Vec3:
    """:func:`link_torque_from_acc` with M, m [kg] and L [m]."""
    big, small, L = quad_mass, load_mass, link_length
    tot = big + small
    k = L * L * big * small / tot
    a = axpy(-tot * thrust_acc / (L * big), thrust_dir, link_acc_cmd)
    return scale(k, cross(link_dir, a))


def input_decoupled_to_plant(
    vehicle: VehicleParams, x: DecoupledCoords, thrust_acc: float, quad_rate: Vec3, link_acc_cmd: Vec3
) -> tuple[float, Vec3, Vec3]:
    """u_z = T_ux^uz(x, u_x) (11): (U, varpi, tau) from (u, varpi, alpha)."""
    tau = link_torque_from_acc(vehicle, x.link_dir, x.thrust_dir, thrust_acc, link_acc_cmd)
    return vehicle.total_mass * thrust_acc, quad_rate, tau


def input_plant_to_decoupled(
    vehicle: VehicleParams, z: PlantCoords, thrust: float, quad_rate: Vec3, link_torque: Vec3
) -> tuple[float, Vec3, Vec3]:
    """u_x = T_uz^ux(z, u_z) (12): (u, varpi, alpha) from (U, varpi, tau); needs m > 0."""
    big, small, L = vehicle.quad_mass, vehicle.load_mass, vehicle.link_length
    if small <= 0.0:
        raise ValueError("load_mass: (12) needs a positive load mass")
    tot = big + small
    d = sub(z.quad_pos, z.load_pos)
    n = scale(1.0 / norm(d), d)
    inner = add(scale(tot / (small * L), link_torque), scale(thrust, cross(n, z.thrust_dir)))
    alpha = scale(-1.0 / (L * big), cross(n, inner))
    return thrust / tot, quad_rate, alpha


def decoupled_vector_field(
    vehicle: VehicleParams,
    x: DecoupledCoords,
    cm_ref_acc: Vec3,
    thrust_acc: float,
    quad_rate: Vec3,
    link_acc_cmd: Vec3,
    thrust_disturbance: float,
    force_disturbance: Vec3 | None = None,
) -> DecoupledCoords:
    """f_x(t, x, u_x) + Phi(x) b + Phi_d(x) d of (13), returned as the time derivative of each
    coordinate:
    e' = ve;  ve' = u r - (g e3 + p*_cm'') + b r/(M+m) + d/(M+m);  r' = S(varpi) r;  n' = S(w) n;
    w' = S(n) alpha + b S(n) r/(L M) + S(n) d/(L M).

    ``force_disturbance`` d [N, world] acts on the quadrotor (controller/disturbance_force3.md §1);
    None for none."""
    g = vehicle.gravity
    r, n, w = x.thrust_dir, x.link_dir, x.link_rate
    phi_cm, phi_link = disturbance_vector(vehicle, x)
    b = thrust_disturbance
    ve_dot = axpy(b, phi_cm, sub(scale(thrust_acc, r), axpy(g, E3, cm_ref_acc)))
    w_dot = axpy(b, phi_link, cross(n, link_acc_cmd))
    if force_disturbance is not None:
        force_cm, force_link = force_disturbance_field(vehicle, n, force_disturbance)
        ve_dot = add(ve_dot, force_cm)
        w_dot = add(w_dot, force_link)
    return DecoupledCoords(
        cm_pos_err=x.cm_vel_err,
        cm_vel_err=ve_dot,
        thrust_dir=cross(quad_rate, r),
        link_dir=cross(w, n),
        link_rate=w_dot,
    )


def disturbance_vector(vehicle: VehicleParams, x: DecoupledCoords) -> tuple[Vec3, Vec3]:
    """The non-zero blocks of Phi(x) = [0; r/(M+m); 0; 0; S(n) r/(L M)] (spec §4):
    the cm_vel_err block and the link_rate block."""
    r, n = x.thrust_dir, x.link_dir
    return (
        scale(1.0 / vehicle.total_mass, r),
        scale(1.0 / (vehicle.link_length * vehicle.quad_mass), cross(n, r)),
    )


def force_disturbance_field(vehicle: VehicleParams, link_dir: Vec3, force: Vec3) -> tuple[Vec3, Vec3]:
    """Phi_d(x) d for a force d [N, world] on the quadrotor: the cm_vel_err block d/(M+m) and the
    link_rate block S(n) d/(L M) (controller/disturbance_force3.md §1). With d = b r it is Phi b."""
    return (
        scale(1.0 / vehicle.total_mass, force),
        scale(1.0 / (vehicle.link_length * vehicle.quad_mass), cross(link_dir, force)),
    )


def link_error(link_dir: Vec3, link_dir_ref: Vec3) -> float:
    """1 - n . n_d, the link-orientation error of spec §13 (0 aligned, 2 opposite)."""
    return 1.0 - dot(link_dir, link_dir_ref)
