"""The quadrotor as a rigid body with four motors, integrated together with the plant of spec §2:
physics only, driven by per-motor thrust commands (from the on-board rate controller, or from an
autopilot's outputs).

State: the plant's 21 floats plus the body rate ``omega`` [rad/s, body FLU]; the attitude obeys
``R' = R S(omega)``, the body rate Euler's equations with the motors' torque and:

- joint ``"actuated"``: the body is the quadrotor alone (``body.inertia``); the joint torque
  ``tau`` [N m, world] that drives the link reacts on it: ``-R^T tau`` in the body frame. The
  link's tension acts through the joint at the quadrotor's centre of mass (no torque), as do the
  thrust disturbance along r and an external force.
- joint ``"locked"``: the body is quadrotor + link + load (inertia about the common centre of mass,
  :func:`vehicles.rigid_body.locked_inertia`). The motors' thrust acts along the body z axis,
  which passes through that centre of mass, so it makes no torque and the rotors' torque is the
  same as about the quadrotor alone; an external force (turbulence) acts on the quadrotor,
  ``L m/(M+m)`` above the centre of mass, and so also turns the body.

Each step holds the motor commands; the motors advance exactly over the step
(:class:`vehicles.motors.MotorSet`) and their mean thrust over the step drives the RK4 step.
"""

from __future__ import annotations

from collections.abc import Sequence

from aeromanip.controller.params import VehicleParams
from aeromanip.controller.vec3 import ZERO, Vec3, cross
from aeromanip.vehicles.motors import MOTOR_COUNT, MotorParams, MotorSet, torque_arms, wrench_of
from aeromanip.vehicles.plant import Rhs, full_to_locked, locked_rhs, locked_to_full, plant_rhs
from aeromanip.vehicles.rigid_body import RigidBodyParams, inverse, locked_inertia, torque_of_offset_force

Contact = tuple[Vec3, Vec3]
"""A surface's push on the locked body: (the point it acts at [m, body FLU, from the quadrotor's
centre], the force [N, world])."""


class RigidAirframe:
    """Rigid-body attitude and motors of one vehicle, stepped every ``step`` [s].

    vehicle: the true masses and link (the mission's); joint: ``"actuated"`` or ``"locked"``;
    hovering: start the rotors at the thrust that carries the vehicle's weight (else at idle).
    """

    def __init__(self, body: RigidBodyParams, motors: MotorParams, step: float, vehicle: VehicleParams,
                 joint: str, hovering: bool) -> None:
        self.body = body
        self.motor_params = motors
        self.locked = joint == "locked"
        weight = vehicle.total_mass * vehicle.gravity / MOTOR_COUNT
        self.motors = MotorSet(motors, step, [weight] * MOTOR_COUNT if hovering else None)
        self.omega: Vec3 = ZERO
        self._arms = torque_arms(self.motors.rotors, motors.yaw_moment_coeff)
        self._damping = body.angular_damping
        self.set_vehicle(vehicle)

    def set_vehicle(self, vehicle: VehicleParams) -> None:
        """New true masses (a grasp or a release): the locked body's inertia and the height of
        the quadrotor above its centre of mass change with the load."""
        if self.locked:
            self.inertia = locked_inertia(self.body.inertia, vehicle.quad_mass, vehicle.load_mass, vehicle.link_length)
            self._force_height = vehicle.cm_offset
        else:
            self.inertia = self.body.inertia
            self._force_height = 0.0
        self._inertia_inv = inverse(self.inertia)
        self._vehicle = vehicle
        j, k = self.inertia, self._inertia_inv
        # what the vector field reads, flat (one unpacking per physics step)
        self._flat = (vehicle.quad_mass, vehicle.load_mass, vehicle.gravity, *j[0], *j[1], *j[2], *k[0], *k[1], *k[2])

    def land(self) -> None:
        """Touched down: the body stops turning."""
        self.omega = ZERO

    def step_motors(self, thrust_commands: Sequence[float]) -> tuple[float, Vec3]:
        """Advance the motors one step holding ``thrust_commands`` [N]; returns the step's mean
        (total thrust [N], body torque [N m])."""
        return wrench_of(self._arms, self.motors.step_commands(thrust_commands))

    def step_field(self, s: list[float], thrust_commands: Sequence[float], disturbance: float, link_torque: Vec3,
                   force: Vec3 | None, contacts: Sequence[Contact] = ()) -> Rhs:
        """One physics step's inputs at once: advance the motors holding ``thrust_commands`` [N]
        (:meth:`step_motors`) and return the vector field (:meth:`rhs`) with their mean thrust plus
        the thrust ``disturbance`` [N] along r and the held body torque (:meth:`held_torque`);
        ``contacts``: forces of surfaces on points of the locked body (the link tip on a box, the
        feet on the stand), which move the centre of mass and turn the body (:meth:`contact_torque`)."""
        total, motor_torque = wrench_of(self._arms, self.motors.step_commands(thrust_commands))
        torque = self.held_torque(s, motor_torque, link_torque, force)
        for point, push in contacts:
            ex, ey, ez = self.contact_torque(s, point, push)
            torque = (torque[0] + ex, torque[1] + ey, torque[2] + ez)
            force = push if force is None else (force[0] + push[0], force[1] + push[1], force[2] + push[2])
        return self.rhs(total + disturbance, torque, link_torque, force)

    def contact_torque(self, s: Sequence[float], point: Vec3, force: Vec3) -> Vec3:
        """The body torque [N m] about the locked body's centre of mass of ``force`` [N, world] at
        ``point`` [m, body FLU, from the quadrotor's centre] (the link tip: ``(0, 0, -L)``; the
        centre of mass is ``cm_offset`` below the quadrotor on the body z axis), at the plant
        state ``s`` (21 floats): ``(point + cm_offset e3) x R^T force``."""
        if not self.locked:
            raise ValueError("joint: a contact force needs a locked link")
        fx, fy, fz = force
        body = (s[12] * fx + s[15] * fy + s[18] * fz, s[13] * fx + s[16] * fy + s[19] * fz,
                s[14] * fx + s[17] * fy + s[20] * fz)
        return cross((point[0], point[1], point[2] + self._vehicle.cm_offset), body)

    def pack(self, s: list[float]) -> list[float]:
        """The integrated state: the plant's 21 floats (or, locked, the body's 15) and omega."""
        if self.locked:
            v = self._vehicle
            return [*full_to_locked(s, v.quad_mass, v.load_mass), *self.omega]
        return [*s, *self.omega]

    def unpack(self, ext: list[float]) -> list[float]:
        """The plant's 21 floats of an integrated state (and omega kept)."""
        if self.locked:
            self.omega = (ext[15], ext[16], ext[17])
            v = self._vehicle
            return list(locked_to_full(ext, self.world_rate(ext, 6), v.quad_mass, v.load_mass, v.link_length))
        self.omega = (ext[21], ext[22], ext[23])
        return ext[:21]

    def world_rate(self, s: Sequence[float], r0: int = 12) -> Vec3:
        """``varpi = R omega`` [rad/s] with R stored row-major from ``s[r0]``."""
        wx, wy, wz = self.omega
        return (s[r0] * wx + s[r0 + 1] * wy + s[r0 + 2] * wz,
                s[r0 + 3] * wx + s[r0 + 4] * wy + s[r0 + 5] * wz,
                s[r0 + 6] * wx + s[r0 + 7] * wy + s[r0 + 8] * wz)

    def held_torque(self, s: Sequence[float], motor_torque: Vec3, link_torque: Vec3, force: Vec3 | None) -> Vec3:
        """The body torque [N m] held over a step starting at the plant state ``s`` (21 floats):
        the motors' mean torque, plus, actuated, the joint torque's reaction ``-R^T tau``
        (``link_torque`` [N m, world]), or, locked, the torque of ``force`` [N, world] on the
        quadrotor above the centre of mass. Like the motors' thrust, the outside torques are
        taken at the step's start attitude."""
        tx, ty, tz = motor_torque
        if self.locked:
            if force is not None and self._force_height != 0.0:
                fx, fy, fz = force
                ex, ey, _ = torque_of_offset_force(self._force_height, (s[12] * fx + s[15] * fy + s[18] * fz,
                                                                        s[13] * fx + s[16] * fy + s[19] * fz, 0.0))
                return (tx + ex, ty + ey, tz)
            return motor_torque
        jx, jy, jz = link_torque
        if jx == 0.0 and jy == 0.0 and jz == 0.0:
            return motor_torque
        return (tx - (s[12] * jx + s[15] * jy + s[18] * jz), ty - (s[13] * jx + s[16] * jy + s[19] * jz),
                tz - (s[14] * jx + s[17] * jy + s[20] * jz))

    def rhs(self, total_thrust: float, body_torque: Vec3, link_torque: Vec3, force: Vec3 | None) -> Rhs:
        """The vector field of the integrated state with the step's held inputs: ``total_thrust``
        along r (motors + disturbance) [N], the body torque [N m] (:meth:`held_torque`), the
        joint torque [N m, world] and an external force on the quadrotor [N, world] (None: none).

        The body rate obeys :func:`vehicles.rigid_body.body_rate_derivative`, written out here
        (the hot path: four evaluations per physics step)."""
        (big, small, g, j00, j01, j02, j10, j11, j12, j20, j21, j22,
         k00, k01, k02, k10, k11, k12, k20, k21, k22) = self._flat
        c = self._damping
        tx, ty, tz = body_torque
        total_mass = big + small

        if self.locked:

            def locked(_t: float, s: list[float]) -> Sequence[float]:
                r00, r01, r02, r10, r11, r12, r20, r21, r22 = s[6:15]
                wx, wy, wz = s[15:18]
                out = locked_rhs(s, total_thrust, (r00 * wx + r01 * wy + r02 * wz, r10 * wx + r11 * wy + r12 * wz,
                                                   r20 * wx + r21 * wy + r22 * wz), total_mass, g, force)
                hx = j00 * wx + j01 * wy + j02 * wz
                hy = j10 * wx + j11 * wy + j12 * wz
                hz = j20 * wx + j21 * wy + j22 * wz
                ux, uy, uz = tx - (wy * hz - wz * hy), ty - (wz * hx - wx * hz), tz - (wx * hy - wy * hx)
                out += (k00 * ux + k01 * uy + k02 * uz - c * wx, k10 * ux + k11 * uy + k12 * uz - c * wy,
                        k20 * ux + k21 * uy + k22 * uz - c * wz)
                return out

            return locked

        def actuated(_t: float, s: list[float]) -> Sequence[float]:
            r00, r01, r02, r10, r11, r12, r20, r21, r22 = s[12:21]
            wx, wy, wz = s[21:24]
            out = plant_rhs(s, total_thrust, (r00 * wx + r01 * wy + r02 * wz, r10 * wx + r11 * wy + r12 * wz,
                                              r20 * wx + r21 * wy + r22 * wz), link_torque, big, small, g, force)
            hx = j00 * wx + j01 * wy + j02 * wz
            hy = j10 * wx + j11 * wy + j12 * wz
            hz = j20 * wx + j21 * wy + j22 * wz
            ux, uy, uz = tx - (wy * hz - wz * hy), ty - (wz * hx - wx * hz), tz - (wx * hy - wy * hx)
            out += (k00 * ux + k01 * uy + k02 * uz - c * wx, k10 * ux + k11 * uy + k12 * uz - c * wy,
                    k20 * ux + k21 * uy + k22 * uz - c * wz)
            return out

        return actuated
