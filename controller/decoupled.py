"""The full decoupled control law (16)-(17) as one object (spec §9).

``DecoupledController.evaluate(state, ref, dist_est)`` is pure: it returns the plant input
``(U, varpi, tau)``, the estimator's vector field ``b_hat'`` and the internals (errors and
Lyapunov values) without touching any clock or I/O. The estimate ``b_hat`` is state owned by the
caller: integrated continuously (the paper) or advanced by one Euler step per control tick.

With ``gains.disturbance_model == "force3"`` the estimate is a force d_hat in R^3 (a Vec3, world
frame, N) and so is its rate; controller/disturbance_force3.md derives the law. The helpers
:meth:`~DecoupledController.zero_dist_est`, :meth:`~DecoupledController.advance_dist_est`,
:meth:`~DecoupledController.dist_est_force` and :meth:`~DecoupledController.dist_est_along_thrust`
let a caller handle both models alike.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import NamedTuple

from aeromanip.controller.bounded_di import BoundedLaw, DIEval, SaturatedDoubleIntegrator, saturated_di
from aeromanip.controller.cm_law import CMLawOutput, cm_law_from_di, quad_rate_for_acc_rate
from aeromanip.controller.estimator import (
    euler_step,
    euler_step_in_ball,
    project_kkk,
    project_kkk_ball,
    project_smooth,
    project_smooth_ball,
)
from aeromanip.controller.heading import with_heading_rate
from aeromanip.controller.link_law import LinkLawOutput, link_law
from aeromanip.controller.params import Gains, ParameterError, VehicleParams
from aeromanip.controller.references import Derivs
from aeromanip.controller.transforms import (
    DecoupledCoords,
    PlantCoords,
    cm_reference_of,
    link_torque_from_acc_of,
    plant_to_decoupled_of,
)
from aeromanip.controller.types import Command, DistEst, RefSample, VehicleState
from aeromanip.controller.vec3 import ZERO, Mat3, Vec3, add, axpy, column, cross, dot, scale


def dist_est_force(dist_est: DistEst, thrust_dir: Vec3) -> Vec3:
    """A disturbance estimate as a force on the quadrotor [N, world]: b_hat r (``thrust``: a
    float) or d_hat (``force3``: a Vec3)."""
    if isinstance(dist_est, tuple):
        return dist_est
    return scale(dist_est, thrust_dir)


def dist_est_along_thrust(dist_est: DistEst, thrust_dir: Vec3) -> float:
    """A disturbance estimate's thrust-axis component [N]: b_hat (``thrust``) or r . d_hat
    (``force3``: the thrust disturbance that would explain the same force along r)."""
    if isinstance(dist_est, tuple):
        return dot(thrust_dir, dist_est)
    return dist_est


@dataclass(frozen=True)
class ControlInternals:
    """What the law computed on the way to the command (logged, plotted, tested).

    cm_pos_err, cm_vel_err: e, ve [m, m/s]; thrust_dir_cmd: n* = T*/||T*||; acc_cmd: T* [m/s^2];
    thrust_dir_err: 1 - r^T n*; link_err: 1 - n^T n_d; link_rate_err: w_err [rad/s];
    lyap_cm, lyap_rate_cm: V_x1, W_x1; lyap_link, lyap_rate_link: V_x2, W_x2;
    est_input: y = Phi^T dV_x/dx, the estimator input before projection [N/s] (a Vec3,
    y = Phi_d^T dV_x/dx, with ``force3``);
    thrust_acc: u = r^T T*, the nominal thrust per total mass [m/s^2].
    With ``force3``, acc_cmd is the shifted T* = G + u_xi - d_hat/(M+m).
    """

    cm_pos_err: Vec3
    cm_vel_err: Vec3
    acc_cmd: Vec3
    thrust_dir_cmd: Vec3
    thrust_dir_err: float
    link_err: float
    link_rate_err: Vec3
    lyap_cm: float
    lyap_rate_cm: float
    lyap_link: float
    lyap_rate_link: float
    est_input: DistEst
    thrust_acc: float


@dataclass(frozen=True)
class ControlOutput:
    """command: the plant input; dist_est_rate: b_hat' = Proj(y, b_hat) [N/s] (a float), or
    d_hat' = Proj(y, d_hat) [N/s, world] (a Vec3) with ``force3``."""

    command: Command
    dist_est_rate: DistEst
    internals: ControlInternals


class LawParams(NamedTuple):
    """The numbers the law of spec §9 uses, flat (what :class:`DecoupledController` believes):
    masses M, m [kg], link length L [m], gravity g, M+m and the centre-of-mass offset L m/(M+m)
    as the vehicle parameters compute them; the gains; ``est_gain_link`` as used (0 with no load or
    a locked joint); ``smooth``: the smooth projection (else KKK); ``link_control``: the joint
    torque is computed (else 0, a locked joint)."""

    quad_mass: float
    load_mass: float
    link_length: float
    gravity: float
    total_mass: float
    cm_offset: float
    pos_sat_amp: float
    vel_sat_amp: float
    di_lyap_weight: float
    thrust_dir_weight: float
    thrust_dir_gain: float
    link_att_weight: float
    link_att_gain: float
    link_rate_weight: float
    link_rate_gain: float
    est_gain_cm: float
    est_gain_link: float
    dist_bound: float
    proj_margin: float
    smooth: bool
    smooth_proj_order: int
    smooth_proj_mu: float
    heading_gain: float
    link_control: bool


class LawOutput(NamedTuple):
    """One evaluation of the law, flat: the command (thrust U [N], rate varpi [rad/s, world],
    joint torque tau [N m]), the estimate's rate and the internals of :class:`ControlInternals`."""

    thrust: float
    quad_rate: Vec3
    link_torque: Vec3
    dist_est_rate: DistEst
    cm_pos_err: Vec3
    cm_vel_err: Vec3
    acc_cmd: Vec3
    thrust_dir_cmd: Vec3
    thrust_dir_err: float
    link_err: float
    link_rate_err: Vec3
    lyap_cm: float
    lyap_rate_cm: float
    lyap_link: float
    lyap_rate_link: float
    est_input: DistEst
    thrust_acc: float


def law_coords(
    p: LawParams, quad_pos: Vec3, quad_vel: Vec3, load_pos: Vec3, load_vel: Vec3, thrust_dir: Vec3,
    ref_quad_pos: Derivs, ref_link_dir: Derivs,
) -> tuple[Derivs, DecoupledCoords]:
    """Step 1 of spec §9: the centre-of-mass reference p*_cm^(0..3) and the decoupled coordinates
    x = T_z^x(t, z) (10) of the plant state."""
    cm_ref = cm_reference_of(p.cm_offset, ref_quad_pos, ref_link_dir)
    z = PlantCoords(load_pos, load_vel, quad_pos, quad_vel, thrust_dir)
    return cm_ref, plant_to_decoupled_of(p.quad_mass, p.load_mass, p.link_length, cm_ref[0], cm_ref[1], z)


def _laws(p: LawParams, x: DecoupledCoords, cm_ref: Derivs, di: DIEval, ref_link_dir: Derivs,
          shifted: bool, acc_shift: Vec3) -> tuple[CMLawOutput, LinkLawOutput]:
    x1 = cm_law_from_di(di, p.gravity, p.thrust_dir_weight, p.thrust_dir_gain, x.cm_vel_err, x.thrust_dir,
                        cm_ref[2], cm_ref[3], shifted, acc_shift)
    x2 = link_law(p.link_att_weight, p.link_att_gain, p.link_rate_weight, p.link_rate_gain,
                  x.link_dir, x.link_rate, ref_link_dir[0], ref_link_dir[1], ref_link_dir[2])
    return x1, x2


def _law_output(p: LawParams, x: DecoupledCoords, x1: CMLawOutput, x2: LinkLawOutput, attitude: Mat3,
                heading: float, thrust: float, quad_rate: Vec3, link_acc: Vec3, rate: DistEst,
                y: DistEst) -> LawOutput:
    """Steps 4-5 of spec §9: the torque (11) from the nominal u, the heading law's rate about r."""
    if p.link_control:
        torque = link_torque_from_acc_of(p.quad_mass, p.load_mass, p.link_length, x.link_dir, x.thrust_dir,
                                         x1.thrust_acc, link_acc)
    else:
        torque = ZERO
    quad_rate = with_heading_rate(quad_rate, attitude, heading, p.heading_gain)
    return LawOutput(thrust, quad_rate, torque, rate, x.cm_pos_err, x.cm_vel_err, x1.acc_cmd, x1.thrust_dir_cmd,
                     x1.thrust_dir_err, x2.link_err, x2.link_rate_err, x1.lyap, x1.lyap_rate_bound, x2.lyap,
                     x2.lyap_rate_bound, y, x1.thrust_acc)


def law_thrust(p: LawParams, x: DecoupledCoords, cm_ref: Derivs, di: DIEval, attitude: Mat3,
               ref_link_dir: Derivs, heading: float, dist_est: float) -> LawOutput:
    """Steps 2-5 of spec §9 with the paper's thrust disturbance model: b_hat [N] a float, U =
    (M+m) u - b_hat, y = k_b1 r^T dV_x1/dve/(M+m) + k_b2 (S(n) r)^T dV_x2/dw/(L M) (15)."""
    x1, x2 = _laws(p, x, cm_ref, di, ref_link_dir, False, ZERO)
    tot = p.total_mass
    thrust = tot * x1.thrust_acc - dist_est
    y_b = p.est_gain_cm * dot(x.thrust_dir, x1.dlyap_dve) / tot
    kb2 = p.est_gain_link
    if kb2 != 0.0:
        y_b += kb2 * dot(cross(x.link_dir, x.thrust_dir), x2.dlyap_dw) / (p.link_length * p.quad_mass)
    if p.smooth:
        rate = project_smooth(y_b, dist_est, p.dist_bound, p.proj_margin, p.smooth_proj_order, p.smooth_proj_mu)
    else:
        rate = project_kkk(y_b, dist_est, p.dist_bound, p.proj_margin)
    return _law_output(p, x, x1, x2, attitude, heading, thrust, x1.quad_rate, x2.link_acc_cmd, rate, y_b)


def law_force3(p: LawParams, x: DecoupledCoords, cm_ref: Derivs, di: DIEval, attitude: Mat3,
               ref_link_dir: Derivs, heading: float, dist_est: Vec3) -> LawOutput:
    """Steps 2-5 of spec §9 with the force model (controller/disturbance_force3.md §3-§4): d_hat
    [N, world] a Vec3, T* = G + u_xi - d_hat/(M+m), U = (M+m) u, the estimate's rate fed forward
    through T*', the link's commanded acceleration alpha - d_hat/(L M),
    y = k_b1 dV_x1/dve/(M+m) + k_b2 (dV_x2/dw x n)/(L M), d_hat' = Proj(y, d_hat) on the ball."""
    tot = p.total_mass
    x1, x2 = _laws(p, x, cm_ref, di, ref_link_dir, True, scale(-1.0 / tot, dist_est))
    inv_tot = 1.0 / tot
    inv_lm = 1.0 / (p.link_length * p.quad_mass)
    y = scale(p.est_gain_cm * inv_tot, x1.dlyap_dve)
    kb2 = p.est_gain_link
    if kb2 != 0.0:
        y = axpy(kb2 * inv_lm, cross(x2.dlyap_dw, x.link_dir), y)
    if p.smooth:
        rate = project_smooth_ball(y, dist_est, p.dist_bound, p.proj_margin, p.smooth_proj_order, p.smooth_proj_mu)
    else:
        rate = project_kkk_ball(y, dist_est, p.dist_bound, p.proj_margin)
    quad_rate = add(x1.quad_rate, quad_rate_for_acc_rate(x1.thrust_dir_cmd, x1.acc_cmd, scale(-inv_tot, rate)))
    link_acc = axpy(-inv_lm, dist_est, x2.link_acc_cmd)
    return _law_output(p, x, x1, x2, attitude, heading, tot * x1.thrust_acc, quad_rate, link_acc, rate, y)


def law_link_torque(
    p: LawParams, quad_pos: Vec3, quad_vel: Vec3, load_pos: Vec3, load_vel: Vec3, thrust_dir: Vec3,
    ref_link_dir: Derivs, thrust_acc: float, force3: bool, dist_est: Vec3,
) -> Vec3:
    """Step 4 of spec §9 alone: the torque (11) of the link law (§7) at the plant state with the
    nominal thrust per total mass ``thrust_acc`` [m/s^2]; with ``force3`` the link's commanded
    acceleration gains -d_hat/(L M) (``dist_est``, N, world; ignored otherwise). The caller checks
    ``p.link_control`` (a locked joint has no torque)."""
    z = PlantCoords(load_pos, load_vel, quad_pos, quad_vel, thrust_dir)
    x = plant_to_decoupled_of(p.quad_mass, p.load_mass, p.link_length, ZERO, ZERO, z)
    x2 = link_law(p.link_att_weight, p.link_att_gain, p.link_rate_weight, p.link_rate_gain,
                  x.link_dir, x.link_rate, ref_link_dir[0], ref_link_dir[1], ref_link_dir[2])
    link_acc = x2.link_acc_cmd
    if force3:
        link_acc = axpy(-1.0 / (p.link_length * p.quad_mass), dist_est, link_acc)
    return link_torque_from_acc_of(p.quad_mass, p.load_mass, p.link_length, x.link_dir, x.thrust_dir,
                                   thrust_acc, link_acc)


def evaluate_thrust(
    p: LawParams, quad_pos: Vec3, quad_vel: Vec3, load_pos: Vec3, load_vel: Vec3, attitude: Mat3,
    ref_quad_pos: Derivs, ref_link_dir: Derivs, heading: float, dist_est: float,
) -> LawOutput:
    """The whole law of spec §9 with the thrust model and spec §5's bounded law at the gains'
    amplitudes (:func:`law_coords`, :func:`~aeromanip.controller.bounded_di.saturated_di`,
    :func:`law_thrust`): what :meth:`DecoupledController.evaluate` computes, in one function of
    floats and tuples (the one call the compiled path makes per evaluation)."""
    cm_ref, x = law_coords(p, quad_pos, quad_vel, load_pos, load_vel, column(attitude, 2), ref_quad_pos, ref_link_dir)
    di = saturated_di(p.pos_sat_amp, p.vel_sat_amp, p.di_lyap_weight, x.cm_pos_err, x.cm_vel_err)
    return law_thrust(p, x, cm_ref, di, attitude, ref_link_dir, heading, dist_est)


def evaluate_force3(
    p: LawParams, quad_pos: Vec3, quad_vel: Vec3, load_pos: Vec3, load_vel: Vec3, attitude: Mat3,
    ref_quad_pos: Derivs, ref_link_dir: Derivs, heading: float, dist_est: Vec3,
) -> LawOutput:
    """:func:`evaluate_thrust` with the force model (:func:`law_force3`)."""
    cm_ref, x = law_coords(p, quad_pos, quad_vel, load_pos, load_vel, column(attitude, 2), ref_quad_pos, ref_link_dir)
    di = saturated_di(p.pos_sat_amp, p.vel_sat_amp, p.di_lyap_weight, x.cm_pos_err, x.cm_vel_err)
    return law_force3(p, x, cm_ref, di, attitude, ref_link_dir, heading, dist_est)


class LawKernels(NamedTuple):
    """The functions :class:`DecoupledController` evaluates the law with: these plain ones
    (:data:`PLAIN_LAW`), or the same functions compiled (``mission/fast_compile.py``)."""

    thrust: Callable[..., LawOutput]
    force3: Callable[..., LawOutput]
    link_torque: Callable[..., Vec3]


PLAIN_LAW = LawKernels(evaluate_thrust, evaluate_force3, law_link_torque)


@dataclass(frozen=True)
class DecoupledController:
    """The decoupled controller with the parameters it *believes* (spec §9).

    vehicle: masses and link length the law uses (switch ``load_mass`` at grasp and release with
    :meth:`with_load_mass`, spec §10); gains: the law's gains; di_law: the bounded
    double-integrator law (default: spec §5 with the gains' amplitudes); link_control: False for a
    locked joint (the link is rigid along the thrust axis): no torque and no link term in the
    estimator.

    With ``force3`` the construction checks that the estimate cannot cancel the thrust command:
    ``(dist_bound + proj_margin)/(M+m) < g - bound(u_xi)`` (so ``||T*|| > 0`` whenever the
    reference's vertical acceleration is above ``-(g - bound(u_xi) - (b_max+eps)/(M+m))``).
    A mass switch keeps the estimate d_hat [N] as it is (the force on the quadrotor does not change
    when the load does), controller/disturbance_force3.md §7.
    """

    vehicle: VehicleParams = field(default_factory=VehicleParams)
    gains: Gains = field(default_factory=Gains)
    di_law: BoundedLaw | None = None
    link_control: bool = True
    kernels: LawKernels = PLAIN_LAW

    def __post_init__(self) -> None:
        if self.di_law is None:
            g = self.gains
            law = SaturatedDoubleIntegrator(g.pos_sat_amp, g.vel_sat_amp, g.di_lyap_weight)
            object.__setattr__(self, "di_law", law)
        object.__setattr__(self, "_compilable", self.compilable)
        veh, g = self.vehicle, self.gains
        object.__setattr__(self, "_law_params", LawParams(
            veh.quad_mass, veh.load_mass, veh.link_length, veh.gravity, veh.total_mass, veh.cm_offset,
            g.pos_sat_amp, g.vel_sat_amp, g.di_lyap_weight, g.thrust_dir_weight, g.thrust_dir_gain,
            g.link_att_weight, g.link_att_gain, g.link_rate_weight, g.link_rate_gain, g.est_gain_cm,
            self.est_gain_link, g.dist_bound, g.proj_margin, g.projection == "smooth", int(g.smooth_proj_order),
            g.smooth_proj_mu, g.heading_gain, self.link_control,
        ))
        if self.gains.disturbance_model == "force3":
            assert self.di_law is not None
            g, veh = self.gains, self.vehicle
            margin = veh.gravity - self.di_law.bound
            acc = (g.dist_bound + g.proj_margin) / veh.total_mass
            if not acc < margin:
                raise ParameterError(
                    "dist_bound",
                    f"force3 needs (dist_bound + proj_margin)/(M+m) < g - (pos_sat_amp + vel_sat_amp), so that the "
                    f"estimate cannot cancel the thrust: ({g.dist_bound:g} + {g.proj_margin:g}) N / "
                    f"{veh.total_mass:g} kg = {acc:.3g} m/s^2, limit {margin:.3g} m/s^2",
                )

    @property
    def law_params(self) -> LawParams:
        """The numbers the law uses, flat (:func:`law_thrust`, :func:`law_force3`)."""
        params: LawParams = self.__dict__["_law_params"]
        return params

    @property
    def compilable(self) -> bool:
        """Whether the law is the one the compiled path computes: spec §5's bounded law with the
        gains' amplitudes (a custom ``di_law`` is evaluated in Python only)."""
        law, g = self.di_law, self.gains
        return (type(law) is SaturatedDoubleIntegrator and law.pos_sat_amp == g.pos_sat_amp
                and law.vel_sat_amp == g.vel_sat_amp and law.lyap_weight == g.di_lyap_weight)

    def with_load_mass(self, load_mass: float) -> DecoupledController:
        """The same controller re-parametrised for a new load mass (centre of mass recomputed)."""
        return replace(self, vehicle=self.vehicle.with_load_mass(load_mass))

    @property
    def est_gain_link(self) -> float:
        """k_b2 as used: 0 with no load (spec §10) or a locked joint."""
        if self.vehicle.load_mass == 0.0 or not self.link_control:
            return 0.0
        return self.gains.est_gain_link

    @property
    def dist_est_size(self) -> int:
        """The dimension of the estimate the caller integrates: 1 (``thrust``) or 3 (``force3``)."""
        return 3 if self.gains.disturbance_model == "force3" else 1

    def zero_dist_est(self) -> DistEst:
        """The initial estimate, 0: ``0.0`` or ``(0.0, 0.0, 0.0)``."""
        return ZERO if self.gains.disturbance_model == "force3" else 0.0

    def dist_est_for_hover(self, hover_thrust: float) -> DistEst:
        """The estimate under which a level vehicle at rest needs the thrust ``hover_thrust`` [N]
        (a measured hover thrust, in the units of the commands): the force ``(M+m) g - U``
        along e3 (``force3``), or that much along the thrust axis (``thrust``: b_hat), inside the
        projection's bound ``dist_bound``."""
        veh = self.vehicle
        vertical = veh.total_mass * veh.gravity - hover_thrust
        vertical = max(-self.gains.dist_bound, min(self.gains.dist_bound, vertical))
        return (0.0, 0.0, vertical) if self.gains.disturbance_model == "force3" else vertical

    def dist_est_for_force(self, dist_est: DistEst, force: Vec3, thrust_dir: Vec3) -> DistEst:
        """The estimate that stands for the force ``force`` [N, world]: that force (``force3``), or
        the b_hat whose force ``b_hat r`` along the current thrust direction ``r`` has its vertical
        component (``thrust``, which has no horizontal part; ``dist_est`` unchanged when ``r`` does
        not point up); inside the projection's outer bound ``b_max + eps``. What a release hands
        back to the estimator (controller/disturbance_force3.md §7)."""
        radius = self.gains.dist_bound + self.gains.proj_margin
        if isinstance(dist_est, tuple):
            return euler_step_in_ball(force, ZERO, 0.0, radius)
        if thrust_dir[2] <= 0.0:
            return dist_est
        return euler_step(force[2] / thrust_dir[2], 0.0, 0.0, radius)

    def advance_dist_est(self, dist_est: DistEst, rate: DistEst, dt: float) -> DistEst:
        """One explicit Euler step ``dist_est + dt rate`` of the estimator (a sampled-data loop
        advances it once per control tick with the tick's rate), kept within the projection's
        outer bound ``b_max + eps`` (:func:`controller.estimator.euler_step_in_ball`; the step
        itself can leave it by O(dt^2) where the continuous estimator cannot)."""
        radius = self.gains.dist_bound + self.gains.proj_margin
        if isinstance(dist_est, tuple):
            assert isinstance(rate, tuple), "a vector estimate needs a vector rate"
            return euler_step_in_ball(dist_est, rate, dt, radius)
        assert not isinstance(rate, tuple), "a scalar estimate needs a scalar rate"
        return euler_step(dist_est, rate, dt, radius)

    def dist_est_force(self, dist_est: DistEst, thrust_dir: Vec3) -> Vec3:
        """The estimate as a force on the quadrotor [N, world] (:func:`dist_est_force`)."""
        return dist_est_force(dist_est, thrust_dir)

    def dist_est_along_thrust(self, dist_est: DistEst, thrust_dir: Vec3) -> float:
        """The estimate's thrust-axis component [N] (:func:`dist_est_along_thrust`)."""
        return dist_est_along_thrust(dist_est, thrust_dir)

    def evaluate(self, state: VehicleState, ref: RefSample, dist_est: DistEst) -> ControlOutput:
        """The law of spec §9 at plant state ``state``, references ``ref``, estimate ``dist_est``
        (a float b_hat; a Vec3 d_hat with ``force3``: controller/disturbance_force3.md §3-§4,
        T* = G + u_xi - d_hat/(M+m), U = (M+m) r^T T*, T*' gains -d_hat'/(M+m), the link's
        commanded acceleration gains -d_hat/(L M), d_hat' = Proj(y, d_hat) with
        y = k_b1 dV_x1/dve/(M+m) + k_b2 S(n)^T dV_x2/dw/(L M))."""
        law = self.di_law
        assert law is not None
        p = self.law_params
        force3 = self.gains.disturbance_model == "force3"
        if force3:
            if not (isinstance(dist_est, tuple) and len(dist_est) == 3):
                raise TypeError(f"disturbance_model force3: the estimate d_hat is a 3-tuple, got {dist_est!r}")
        elif isinstance(dist_est, tuple):
            raise TypeError(f"disturbance_model thrust: the estimate b_hat is a float, got {dist_est!r}")
        if self.__dict__["_compilable"]:
            kernel = self.kernels.force3 if force3 else self.kernels.thrust
            o = kernel(p, state.quad_pos, state.quad_vel, state.load_pos, state.load_vel, state.attitude,
                       ref.quad_pos, ref.link_dir, ref.heading, dist_est)
        else:
            cm_ref, x = law_coords(p, state.quad_pos, state.quad_vel, state.load_pos, state.load_vel,
                                   column(state.attitude, 2), ref.quad_pos, ref.link_dir)
            di = law.evaluate(x.cm_pos_err, x.cm_vel_err)
            if isinstance(dist_est, tuple):
                o = law_force3(p, x, cm_ref, di, state.attitude, ref.link_dir, ref.heading, dist_est)
            else:
                o = law_thrust(p, x, cm_ref, di, state.attitude, ref.link_dir, ref.heading, dist_est)
        internals = ControlInternals(
            cm_pos_err=o.cm_pos_err,
            cm_vel_err=o.cm_vel_err,
            acc_cmd=o.acc_cmd,
            thrust_dir_cmd=o.thrust_dir_cmd,
            thrust_dir_err=o.thrust_dir_err,
            link_err=o.link_err,
            link_rate_err=o.link_rate_err,
            lyap_cm=o.lyap_cm,
            lyap_rate_cm=o.lyap_rate_cm,
            lyap_link=o.lyap_link,
            lyap_rate_link=o.lyap_rate_link,
            est_input=o.est_input,
            thrust_acc=o.thrust_acc,
        )
        return ControlOutput(Command(o.thrust, o.quad_rate, o.link_torque), o.dist_est_rate, internals)

    def link_torque_at(self, state: VehicleState, ref: RefSample, dist_est: DistEst, thrust_acc: float) -> Vec3:
        """The joint torque [N m] the law gives at ``state`` and ``ref`` with the nominal thrust per
        total mass ``thrust_acc`` [m/s^2] (step 4 of spec §9 with the link law of §7): the torque of
        :meth:`evaluate` when ``thrust_acc`` is its own ``internals.thrust_acc``, without the
        centre-of-mass law (the compensation stage places the torque at an instant of its own,
        controller/compensation.md §5). Zero with a locked joint."""
        if not self.link_control:
            return ZERO
        force3 = self.gains.disturbance_model == "force3"
        if force3:
            assert isinstance(dist_est, tuple)
        return self.kernels.link_torque(self.law_params, state.quad_pos, state.quad_vel, state.load_pos, state.load_vel,
                               state.thrust_dir, ref.link_dir, thrust_acc, force3,
                               dist_est if isinstance(dist_est, tuple) else ZERO)
