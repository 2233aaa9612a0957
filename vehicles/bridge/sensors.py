"""Sensor synthesis for an autopilot flying the bridge's physics: what each sensor reports given
the true state, with the noise each model states and its source. Seeded and deterministic (one
numpy generator per sensor, spawned from the run's seed).

Where the numbers come from:

- IMU, PX4 (``IMU_GAZEBO_IRIS``): PX4's standard multicopter SITL pairs the airframe 10016
  ``none_iris`` with the Gazebo-classic iris model; its IMU plugin (PX4-SITL_gazebo-classic
  ``models/iris/iris.sdf.jinja``, ``libgazebo_imu_plugin``): gyro noise density 1.8665e-4
  rad/s/sqrt(Hz), bias random walk 3.8785e-5 rad/s^2/sqrt(Hz), bias correlation time 1000 s,
  turn-on bias 0.0087 rad/s; accelerometer 1.86e-3 m/s^2/sqrt(Hz), 6e-3 m/s^3/sqrt(Hz), 300 s,
  0.196 m/s^2. Discretised as the plugin does (``sigma_d = density / sqrt(dt)``, the bias a
  first-order Gauss-Markov process with the exact discrete variance): at the 250 Hz HIL rate
  the white noise is 2.95e-3 rad/s and 2.94e-2 m/s^2 (1 sigma per axis).
- IMU, ArduPilot: none here. ArduPilot's SITL adds its own sensor errors to the physics it is
  given (``AP_InertialSensor_SITL``): accelerometer uniform +-0.01 m/s^2, gyro uniform +-0.04
  deg/s, plus ``SIM_ACC1_RND`` / ``SIM_GYR1_RND`` with the motors running (default 0) and the
  gyro drift ``SIM_DRIFT_SPEED`` (0.05 deg/s/min, over ``SIM_DRIFT_TIME`` 5 min); its GPS,
  barometer and compass are made from the position and attitude the bridge sends
  (``SIM_GPS1_*``, ``SIM_BARO_RND``, ``SIM_MAG_RND``). The bridge sends the truth so that
  noise is not added twice.
- Barometer (PX4): ISA troposphere (288 K at sea level, 6.5 K/km, exponent 5.256) with 1 Pa
  RMS white noise (Gazebo's barometer plugin and PX4's ``sensor_baro_sim``), 1 Pa ~ 8 cm.
- Magnetometer (PX4): the Earth's field at PX4's default SITL site (Zurich: 0.48 G,
  inclination 63.5 deg, declination 3 deg; accepted by PX4's strength and inclination checks),
  white noise 4e-3 G at 50 Hz (Gazebo's magnetometer plugin: 4e-4 G/sqrt(Hz) at 100 Hz).
- GNSS (PX4, ``GNSS_PX4_SIH``): PX4's own simulated receiver (``simulator_sih/sih.cpp``):
  white noise 0.2 m north and east, 0.5 m up, velocity 0.06 / 0.077 / 0.158 m/s (N, E, D);
  measured on the shared PX4 build: 0.17-0.20 m and 0.48-0.52 m.
- Motion capture (``MOCAP_LAB``): position 1 mm per axis (Merriaux et al., "A Study of Vicon
  System Positioning Performance", Sensors 17(7) 1591, 2017: dynamic error below 2 mm),
  attitude 3.5 mrad per axis (1 mm over a 0.3 m marker baseline), 10 ms from the sample to the
  autopilot (Qualisys Oqus at 200 Hz: 6-7 ms to the host, plus the link), 50 Hz.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np
from aeromanip.controller.params import ParameterError, require_non_negative, require_positive
from aeromanip.controller.vec3 import Mat3, Vec3, matmul
from aeromanip.vehicles.state_sensing import small_rotation

GRAVITY_MSL = 9.80665


@dataclass(frozen=True)
class ImuNoise:
    """An IMU's errors in the Gazebo IMU plugin's terms (per axis): white noise densities
    [rad/s/sqrt(Hz), m/s^2/sqrt(Hz)], bias random walks [rad/s^2/sqrt(Hz), m/s^3/sqrt(Hz)],
    bias correlation times [s] and turn-on bias standard deviations [rad/s, m/s^2]."""

    gyro_noise_density: float
    gyro_random_walk: float
    gyro_bias_correlation_time: float
    gyro_turn_on_bias: float
    accel_noise_density: float
    accel_random_walk: float
    accel_bias_correlation_time: float
    accel_turn_on_bias: float

    def __post_init__(self) -> None:
        for name in ("gyro_noise_density", "gyro_random_walk", "gyro_turn_on_bias", "accel_noise_density",
                     "accel_random_walk", "accel_turn_on_bias"):
            require_non_negative(name, getattr(self, name))
        require_positive("gyro_bias_correlation_time", self.gyro_bias_correlation_time)
        require_positive("accel_bias_correlation_time", self.accel_bias_correlation_time)


IMU_GAZEBO_IRIS = ImuNoise(1.8665e-4, 3.8785e-5, 1000.0, 0.0087, 1.86e-3, 6e-3, 300.0, 0.196)
"""The Gazebo-classic iris model's IMU (the module docstring)."""
IMU_PERFECT = ImuNoise(0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0)


class _Bias:
    """One Gauss-Markov bias per axis plus a turn-on bias (Gazebo's ``gazebo_imu_plugin``)."""

    def __init__(self, density: float, walk: float, tau: float, turn_on: float, dt: float,
                 rng: np.random.Generator) -> None:
        self.sigma_white = density / math.sqrt(dt)
        self.sigma_walk = math.sqrt(-walk * walk * tau / 2.0 * math.expm1(-2.0 * dt / tau))
        self.phi = math.exp(-dt / tau)
        self.turn_on = rng.standard_normal(3) * turn_on
        self.bias = np.zeros(3)
        self.rng = rng

    def corrupt(self, value: Vec3) -> Vec3:
        self.bias = self.phi * self.bias + self.sigma_walk * self.rng.standard_normal(3)
        out = np.asarray(value) + self.bias + self.turn_on + self.sigma_white * self.rng.standard_normal(3)
        return (float(out[0]), float(out[1]), float(out[2]))


class ImuSynth:
    """Accelerometer and gyro samples every ``dt`` [s] from the true specific force and body rate
    (both body FRD), with :class:`ImuNoise` errors."""

    def __init__(self, noise: ImuNoise, dt: float, rng: np.random.Generator) -> None:
        self.noise = noise
        self._gyro = _Bias(noise.gyro_noise_density, noise.gyro_random_walk, noise.gyro_bias_correlation_time,
                           noise.gyro_turn_on_bias, dt, rng)
        self._accel = _Bias(noise.accel_noise_density, noise.accel_random_walk, noise.accel_bias_correlation_time,
                            noise.accel_turn_on_bias, dt, rng)

    def sample(self, specific_force_frd: Vec3, rate_frd: Vec3) -> tuple[Vec3, Vec3]:
        """(accelerometer [m/s^2], gyro [rad/s]), body FRD."""
        return self._accel.corrupt(specific_force_frd), self._gyro.corrupt(rate_frd)


# -- barometer ---------------------------------------------------------------------------------
_T0_K = 288.0
_LAPSE_K_M = 0.0065
_P0_PA = 101325.0
BARO_NOISE_PA = 1.0
"""Barometer white noise [Pa] (the module docstring)."""


def pressure_pa(altitude_msl_m: float) -> float:
    """ISA troposphere pressure [Pa] at ``altitude_msl_m`` (Gazebo's barometer model)."""
    return _P0_PA / (_T0_K / (_T0_K - _LAPSE_K_M * altitude_msl_m)) ** 5.256


def density_ratio(altitude_msl_m: float) -> float:
    """ISA air density at ``altitude_msl_m`` over its sea-level value (ideal gas: the pressure
    ratio over the temperature ratio): 0.945 at ArduPilot's SITL field (584 m)."""
    temperature_k = _T0_K - _LAPSE_K_M * altitude_msl_m
    return pressure_pa(altitude_msl_m) / _P0_PA * _T0_K / temperature_k


def temperature_c(altitude_msl_m: float) -> float:
    """ISA temperature [degC] at ``altitude_msl_m``."""
    return _T0_K - _LAPSE_K_M * altitude_msl_m - 273.15


# -- magnetometer ------------------------------------------------------------------------------
@dataclass(frozen=True)
class EarthField:
    """The Earth's magnetic field where the vehicle flies: strength [gauss], inclination and
    declination [rad]."""

    strength_gauss: float
    inclination: float
    declination: float

    @property
    def ned(self) -> Vec3:
        """The field in local NED [gauss]."""
        h = self.strength_gauss * math.cos(self.inclination)
        return (h * math.cos(self.declination), h * math.sin(self.declination),
                self.strength_gauss * math.sin(self.inclination))


ZURICH_FIELD = EarthField(0.48, math.radians(63.5), math.radians(3.0))
MAG_NOISE_GAUSS = 4e-3


# -- GNSS ---------------------------------------------------------------------------------------
@dataclass(frozen=True)
class GnssNoise:
    """A GNSS receiver's white errors (1 sigma): horizontal and vertical position [m], velocity
    north, east, down [m/s]."""

    horizontal: float
    vertical: float
    velocity: Vec3

    def __post_init__(self) -> None:
        require_non_negative("horizontal", self.horizontal)
        require_non_negative("vertical", self.vertical)


GNSS_PX4_SIH = GnssNoise(0.2, 0.5, (0.06, 0.077, 0.158))
"""PX4 SIH's simulated GNSS (the module docstring)."""


# -- motion capture ----------------------------------------------------------------------------
@dataclass(frozen=True)
class MocapParams:
    """A motion-capture position source: noise of the position [m] and of the attitude [rad]
    (1 sigma per axis), latency from the sample to the autopilot [s], sample rate [Hz]."""

    position_noise: float = 0.001
    attitude_noise: float = 0.0035
    delay: float = 0.01
    rate_hz: float = 50.0

    def __post_init__(self) -> None:
        require_non_negative("mocap position_noise", self.position_noise)
        require_non_negative("mocap attitude_noise", self.attitude_noise)
        require_non_negative("mocap delay", self.delay)
        require_positive("mocap rate_hz", self.rate_hz)
        if self.delay > 0.5:
            raise ParameterError("mocap delay", f"expected at most 0.5 s, got {self.delay}")


MOCAP_LAB = MocapParams()
"""The lab's motion capture (the module docstring)."""


@dataclass(frozen=True)
class PoseSample:
    """A pose measurement: the time it was taken [s], position (world, z up) [m], attitude R."""

    t: float
    position: Vec3
    attitude: Mat3


class MocapSynth:
    """Delivers at ``t`` the pose measured ``delay`` earlier, with noise: feed it the true pose
    every physics step (:meth:`record`); :meth:`due` returns the measurement to send now (at the
    mocap rate), None otherwise."""

    def __init__(self, params: MocapParams, rng: np.random.Generator) -> None:
        self.params = params
        self._rng = rng
        self._history: deque[PoseSample] = deque()
        self._next_sample = 0.0

    def record(self, t: float, position: Vec3, attitude: Mat3) -> None:
        self._history.append(PoseSample(t, position, attitude))
        horizon = t - self.params.delay - 1.0
        while len(self._history) > 2 and self._history[1].t <= horizon:
            self._history.popleft()

    def due(self, t: float) -> PoseSample | None:
        """The noisy pose sampled at ``t - delay`` when a mocap frame is due at ``t``."""
        p = self.params
        sample_t = t - p.delay
        if sample_t + 1e-9 < self._next_sample or not self._history or self._history[0].t > sample_t + 1e-9:
            return None
        self._next_sample = max(self._next_sample + 1.0 / p.rate_hz, sample_t - 0.5 / p.rate_hz)
        chosen = self._history[0]
        for s in self._history:
            if s.t > sample_t + 1e-9:
                break
            chosen = s
        n = self._rng.standard_normal(6)
        pos = chosen.position
        noisy = (pos[0] + p.position_noise * float(n[0]), pos[1] + p.position_noise * float(n[1]),
                 pos[2] + p.position_noise * float(n[2]))
        delta = (p.attitude_noise * float(n[3]), p.attitude_noise * float(n[4]), p.attitude_noise * float(n[5]))
        return PoseSample(chosen.t, noisy, matmul(chosen.attitude, small_rotation(delta)))
