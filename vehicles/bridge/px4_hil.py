"""PX4's external-simulator interface (``simulator_mavlink``, PX4's
``src/modules/simulation/simulator_mavlink/SimulatorMavlink.cpp``), served in lockstep.

PX4 started with ``PX4_SIMULATOR=none`` and an airframe without SIH (10016 ``none_iris``)
connects as a TCP client to port ``4560 + i``; its boot waits for the first ``HIL_SENSOR``.
Each ``HIL_SENSOR`` with ``id`` 0 sets PX4's clock to its ``time_usec`` and releases one lockstep
step; PX4 then runs its estimator and controllers and answers with one ``HIL_ACTUATOR_CONTROLS``
(``controls[i]`` = the output of ``PWM_MAIN_FUNCi+1``: motors 1..4 in [0, 1], the gripper
(function 430) in [-1, 1]; all 0 while disarmed). The server sends, every HIL step of ``hil_step``
[s] (250 Hz; the physics steps several times within it holding PX4's answer):

- ``HIL_STATE_QUATERNION`` at 50 Hz (PX4's ground-truth topics, for its own logs);
- ``HIL_SENSOR`` for IMUs 2, 1, 0 (id 0 last: it moves the clock): specific force [m/s^2] and
  rates [rad/s] in body FRD, each IMU with its own noise (:class:`~.sensors.ImuSynth`); with
  magnetometers 0 and 1 [gauss, body FRD] and the barometer (pressure [hPa], pressure altitude
  [m], temperature [degC]) at 50 Hz;
- ``HIL_GPS`` at 10 Hz when the position source is GNSS (lat/lon 1e-7 deg, alt mm, velocities
  cm/s; noise :data:`~.sensors.GNSS_PX4_SIH`);
- ``VISION_POSITION_ESTIMATE`` at the motion capture's rate when it is: the pose measured
  ``delay`` earlier (PX4 stamps it on arrival, after IMU 0 moved its clock to this step;
  ``EKF2_EV_DELAY`` tells its estimator the age).

then waits for the answer to that step (an answer stamped with this step's time) and holds it
over the step. Paced to ``speed`` times the wall clock when the host keeps up; slower otherwise,
with the same result (lockstep), and never faster to make up lost time (:func:`pacing`).
"""

from __future__ import annotations

import math
import select
import socket
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from aeromanip.controller.vec3 import matTvec
from aeromanip.vehicles.bridge.physics import BridgePhysics, Truth
from aeromanip.vehicles.bridge.sensors import (
    BARO_NOISE_PA,
    MAG_NOISE_GAUSS,
    EarthField,
    GnssNoise,
    ImuNoise,
    ImuSynth,
    MocapSynth,
    PoseSample,
    pressure_pa,
    temperature_c,
)
from aeromanip.vehicles.bridge.truth import StepTimer
from aeromanip.vehicles.mavlink.frames import (
    GeoOrigin,
    attitude_enu_flu_to_ned_frd,
    enu_to_ned,
    euler_ned_frd,
    matrix_to_quaternion,
    ned_to_geodetic,
)
from pymavlink.dialects.v20 import all as mavlink

IMU_COUNT = 3
FIELDS_IMU = 0b111111  # accel x/y/z, gyro x/y/z
FIELDS_MAG = 0b111 << 6
FIELDS_BARO = (1 << 9) | (1 << 11) | (1 << 12)  # abs pressure, pressure altitude, temperature
GPS_RATE_HZ = 10.0
SLOW_RATE_HZ = 50.0
GPS_TIME_OFFSET_US = 1_700_000_000_000_000
"""HIL_GPS's time is taken as UTC: the simulation's clock from a fixed date (2023-11-14)."""


# How far the lockstep may fall behind its wall-clock schedule and still catch up [s]; further
# behind, the schedule starts again from now instead (:func:`pacing`).
CATCH_UP_LIMIT_S = 0.05


def pacing(wall0: float, sim_s: float, speed: float, now: float) -> tuple[float, float]:
    """(seconds to sleep, the schedule's new start) for a lockstep at ``sim_s`` simulated seconds
    on a schedule started at wall time ``wall0`` at ``speed`` times real time. Ahead: sleep until
    due. Behind by up to CATCH_UP_LIMIT_S: no sleep (it catches up). Further behind (a slow host):
    the schedule re-starts at ``now``, so the firmware's clock never runs faster than ``speed``
    to make up lost time (a real vehicle's clock never does; Gazebo does not either). It used to
    sprint after a stall: the suspected cause of the runner's stall-watchdog aborts over the
    bridge (its estimate of the vehicle clock learns the sprint's rate, runs ahead of the vehicle
    once the sprint ends, and the loop holds its setpoints waiting on it: 3 of 12 PX4 flights at
    stop 24)."""
    ahead = wall0 + sim_s / speed - now
    if ahead > 0.0:
        return ahead, wall0
    if ahead < -CATCH_UP_LIMIT_S:
        return 0.0, now - sim_s / speed
    return 0.0, wall0


@dataclass
class HilStats:
    """Steps sent, answers received, steps that timed out waiting for an answer (then the last
    answer is held), answers stamped with another step's time."""

    steps: int = 0
    first_answer_step: int | None = None
    """The step at which PX4 first answered (it answers once it has booted; the lockstep waits
    from then on)."""
    answers: int = 0
    timeouts: int = 0
    stale_answers: int = 0
    answer_wait_s: list[float] = field(default_factory=list)


class Px4HilServer:
    """The simulator as PX4's physics over ``conn`` (PX4's accepted TCP connection).

    imu_noise: the IMUs' errors; origin: where the world's origin is; field: the Earth's
    magnetic field; gnss: GNSS errors (None: no GNSS is sent); mocap: the motion capture (None:
    none); hil_step [s]: a whole number of physics steps; speed: times real time;
    after_step(truth) runs after every HIL step; seed: the sensor noise."""

    def __init__(self, physics: BridgePhysics, conn: socket.socket, *, imu_noise: ImuNoise, origin: GeoOrigin,
                 field: EarthField, gnss: GnssNoise | None, mocap: MocapSynth | None, hil_step: float = 0.004,
                 speed: float = 1.0, after_step: Callable[[Truth], None] | None = None, seed: int = 0,
                 answer_timeout_s: float = 0.5) -> None:
        self.physics = physics
        self.conn = conn
        if conn.family in (socket.AF_INET, socket.AF_INET6):
            conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        h = physics.sim.physics_step
        self.substeps = round(hil_step / h)
        if self.substeps < 1 or abs(self.substeps * h - hil_step) > 1e-9:
            raise ValueError(f"hil_step: {hil_step} s is not a whole number of physics steps ({h} s)")
        self.hil_step = self.substeps * h
        self.origin = origin
        self.field = field
        self.gnss = gnss
        self.mocap = mocap
        self.speed = speed
        self.after_step = after_step
        self.answer_timeout_s = answer_timeout_s
        rngs = np.random.default_rng([seed, 0x4E11]).spawn(IMU_COUNT + 3)
        self._imus = [ImuSynth(imu_noise, self.hil_step, rngs[i]) for i in range(IMU_COUNT)]
        self._rng_slow, self._rng_gnss = rngs[IMU_COUNT], rngs[IMU_COUNT + 1]
        self._mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
        self._parser = mavlink.MAVLink(None)
        self._parser.robust_parsing = True
        self.controls = [0.0] * 16
        self.armed = False
        self.stats = HilStats()
        self.timer = StepTimer(self.hil_step)
        self._answered_once = False
        self._last_answer_us = -1
        self._stop = False

    def stop(self) -> None:
        self._stop = True

    def _send(self, msg: mavlink.MAVLink_message) -> None:
        self.conn.sendall(msg.pack(self._mav))

    def _step_us(self, step: int) -> int:
        return round(step * self.hil_step * 1e6)

    def send_sensors(self, step: int, truth: Truth) -> None:
        """Everything PX4 gets at HIL step ``step`` (time ``step * hil_step``): ground truth, the
        IMUs (id 0 last) with magnetometers and barometer, then GNSS and motion capture."""
        t_us = self._step_us(step)
        every = max(1, round(1.0 / (SLOW_RATE_HZ * self.hil_step)))
        slow = step % every == 0
        s = truth.state
        pos_ned = enu_to_ned(s.quad_pos)
        lat, lon, alt = ned_to_geodetic(self.origin, pos_ned)
        r_ned = attitude_enu_flu_to_ned_frd(s.attitude)
        if slow:
            q = matrix_to_quaternion(r_ned)
            v = enu_to_ned(s.quad_vel)
            self._send(mavlink.MAVLink_hil_state_quaternion_message(
                t_us, list(q), *truth.gyro_frd, round(lat * 1e7), round(lon * 1e7), round(alt * 1000),
                *(int(max(-32767, min(32767, round(100 * c)))) for c in v), 0, 0, 0, 0, 0))
        mag = matTvec(r_ned, self.field.ned)
        for imu in range(IMU_COUNT - 1, -1, -1):
            accel, gyro = self._imus[imu].sample(truth.specific_force_frd, truth.gyro_frd)
            fields = FIELDS_IMU
            m = (0.0, 0.0, 0.0)
            press = palt = temp = 0.0
            if slow and imu < 2:
                n = self._rng_slow.standard_normal(3) * MAG_NOISE_GAUSS
                m = (mag[0] + float(n[0]), mag[1] + float(n[1]), mag[2] + float(n[2]))
                fields |= FIELDS_MAG
            if slow and imu == 0:
                p = pressure_pa(alt) + BARO_NOISE_PA * float(self._rng_slow.standard_normal())
                press, palt, temp = p * 0.01, alt, temperature_c(alt)
                fields |= FIELDS_BARO
            self._send(mavlink.MAVLink_hil_sensor_message(t_us, *accel, *gyro, *m, press, 0.0, palt, temp, fields,
                                                          imu))
        # after IMU 0 has moved PX4's clock to this step: PX4 stamps these on arrival
        if self.gnss is not None and step % max(1, round(1.0 / (GPS_RATE_HZ * self.hil_step))) == 0:
            self._send_gps(t_us, pos_ned, enu_to_ned(s.quad_vel))
        if self.mocap is not None:
            self.mocap.record(truth.t, s.quad_pos, s.attitude)
            pose = self.mocap.due(truth.t)
            if pose is not None:
                self._send_vision(t_us, pose)

    def _send_gps(self, t_us: int, pos_ned: tuple[float, float, float], vel_ned: tuple[float, float, float]) -> None:
        g = self.gnss
        assert g is not None
        n = self._rng_gnss.standard_normal(6)
        noisy = (pos_ned[0] + g.horizontal * float(n[0]), pos_ned[1] + g.horizontal * float(n[1]),
                 pos_ned[2] + g.vertical * float(n[2]))
        lat, lon, alt = ned_to_geodetic(self.origin, noisy)
        vn, ve, vd = (vel_ned[i] + g.velocity[i] * float(n[3 + i]) for i in range(3))
        speed = math.hypot(vn, ve)
        cog = round(math.degrees(math.atan2(ve, vn)) % 360.0 * 100) if speed > 0.1 else 65535
        self._send(mavlink.MAVLink_hil_gps_message(
            GPS_TIME_OFFSET_US + t_us, 3, round(lat * 1e7), round(lon * 1e7), round(alt * 1000),
            max(1, round(100 * g.horizontal)), max(1, round(100 * g.vertical)), round(speed * 100), round(vn * 100),
            round(ve * 100), round(vd * 100), cog, 12, 0, 0))

    def _send_vision(self, t_us: int, pose: PoseSample) -> None:
        n, e, d = enu_to_ned(pose.position)
        roll, pitch, yaw = euler_ned_frd(pose.attitude)
        cov = [math.nan] + [0.0] * 20
        self._send(mavlink.MAVLink_vision_position_estimate_message(t_us, n, e, d, roll, pitch, yaw, cov, 0))

    def _receive(self, wait_s: float) -> None:
        """Read what PX4 sent within ``wait_s`` [s]; keeps the latest actuator controls."""
        ready, _, _ = select.select([self.conn], [], [], wait_s)
        if not ready:
            return
        data = self.conn.recv(65536)
        if not data:
            raise ConnectionError("PX4 closed the simulator connection")
        for msg in self._parser.parse_buffer(data) or []:
            if msg.get_type() == "HIL_ACTUATOR_CONTROLS":
                self.controls = list(msg.controls)
                self.armed = bool(msg.mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
                self.stats.answers += 1
                self._last_answer_us = int(msg.time_usec)
                if not self._answered_once:
                    self.stats.first_answer_step = self.stats.steps
                self._answered_once = True

    def _await_answer(self, t_us: int) -> None:
        """Wait (host time, at most ``answer_timeout_s``) for PX4's answer to the step at ``t_us``."""
        start = time.monotonic()
        self._last_answer_us = -1
        deadline = start + self.answer_timeout_s
        while self._last_answer_us < t_us:
            left = deadline - time.monotonic()
            if left <= 0.0:
                self.stats.timeouts += 1
                return
            self._receive(left)
        if self._last_answer_us != t_us:
            self.stats.stale_answers += 1
        self.stats.answer_wait_s.append(time.monotonic() - start)

    def serve(self, until: Callable[[], bool] | None = None) -> None:
        """Run the lockstep until :meth:`stop` (or ``until()`` is true) or PX4 disconnects."""
        ph = self.physics
        step = 0
        wall0 = time.monotonic()
        while not self._stop and not (until is not None and until()):
            truth = ph.truth()
            t_us = self._step_us(step)
            self.send_sensors(step, truth)
            self.stats.steps += 1
            if self._answered_once:
                self._await_answer(t_us)
            else:
                self._receive(0.0)
            ph.set_gripper_output(self.controls[4] if self.armed else 0.0)
            ph.step(self.controls[:4], self.hil_step)
            step += 1
            self.timer.tick(time.monotonic())
            if self.after_step is not None:
                self.after_step(ph.truth())
            pause, wall0 = pacing(wall0, step * self.hil_step, self.speed, time.monotonic())
            if pause > 0.0:
                time.sleep(pause)
