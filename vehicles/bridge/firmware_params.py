"""The firmware parameters that make an autopilot's model of the vehicle the bridge's physics, and
where its position comes from. Each value says why it is set (:class:`Param`); the physics
gives the numbers (motors, thrust curve, hover thrust), never the other way round.

ArduPilot (a defaults file for ``arducopter --defaults``):

- frame: ``FRAME_CLASS`` 1 (quad), ``FRAME_TYPE`` 1 (X) or 0 (+) as the motors' layout (the
  physics numbers its motors in ArduPilot's order);
- thrust curve: ``MOT_THST_EXPO`` = the physics' curve, ``MOT_SPIN_MIN`` / ``MOT_SPIN_MAX`` = its
  spin range, ``MOT_PWM_MIN`` / ``MAX`` 1000 / 2000, no battery compensation (``MOT_BAT_VOLT_MAX``
  0: the physics has no battery sag), a battery monitor on the SITL's simulated pack
  (``BATT_MONITOR`` 4) so that the battery can be read;
- ``MOT_THST_HOVER`` = the hover thrust of the vehicle with its gripper and no object (the
  runner reads it as its thrust calibration; ``MOT_HOVER_LEARN`` stays on);
- ``SIM_RATE_HZ`` = 1 / physics step (one JSON frame per physics step);
- gripper: ``GRIP_ENABLE`` 1, ``GRIP_TYPE`` 1 (servo), ``SERVO9_FUNCTION`` 28 (gripper on output
  9; grab 1900 us, release 1100 us, the defaults);
- GNSS (default): ArduPilot's SITL GPS made from the bridge's position (its ``SIM_GPS1_*``
  noise); the local origin is where the EKF first uses GPS, the vehicle's boot position:
  ``BARO_ALT_OFFSET`` = the home height above the ground, so that its local z is the world's z
  (its horizontal origin is the home's; the bridge refuses a home off the world's origin);
- motion capture: ``VISO_TYPE`` 1 (MAVLink), ``VISO_DELAY_MS`` = the mocap delay, noise
  ``VISO_POS_M_NSE`` / ``VISO_YAW_M_NSE``, EKF sources ``EK3_SRC1_POSXY/POSZ/YAW`` 6 (external
  navigation), ``EK3_SRC1_VELXY/VELZ`` 0 (none: mocap gives poses), ``GPS1_TYPE`` 0 (no GPS,
  indoors); the bridge sets the origin with SET_GPS_GLOBAL_ORIGIN.

PX4 (``PX4_PARAM_<NAME>`` variables for the airframe 10016 ``none_iris``):

- geometry: ``CA_ROTOR0..3_PX/PY`` [m, FRD] and ``CA_ROTOR0..3_KM`` (+: CCW) = the physics'
  rotors (PX4's and ArduPilot's quad-X orders agree: front-right CCW, back-left CCW, front-left
  CW, back-right CW);
- ``THR_MDL_FAC`` = the physics' curve, ``MPC_THR_HOVER`` = its hover thrust (the seed of PX4's
  hover-thrust estimator and the runner's calibration);
- gripper: ``PWM_MAIN_FUNC5`` 430 (gripper on output 5, HIL control 4: +1 grab, -1 release);
- GNSS (default): EKF2's stock GNSS + barometer + magnetometer fusion;
- motion capture: ``EKF2_EV_CTRL`` 11 (horizontal and vertical position, yaw), ``EKF2_HGT_REF`` 3
  (vision), ``EKF2_GPS_CTRL`` 0, ``EKF2_BARO_CTRL`` 0, ``EKF2_MAG_TYPE`` 5 (none: yaw from vision),
  ``EKF2_EV_DELAY`` = the mocap delay [ms], ``EKF2_EVP_NOISE`` / ``EKF2_EVA_NOISE``,
  ``EKF2_EV_NOISE_MD`` 1 (the parameters, not the message's covariance), ``SYS_HAS_GPS`` 0.
"""

from __future__ import annotations

from dataclasses import dataclass

from aeromanip.vehicles.bridge.sensors import MocapParams
from aeromanip.vehicles.bridge.thrust_curve import ThrustCurve
from aeromanip.vehicles.motors import MotorParams, rotor_layout

POSITION_SOURCES = ("gnss", "mocap")
AUTOPILOTS = ("ardupilot", "px4")

ARDUPILOT_PWM_MIN = 1000
ARDUPILOT_PWM_MAX = 2000
ARDUPILOT_GRIPPER_SERVO = 9
ARDUPILOT_GRIP_GRAB_US = 1900
ARDUPILOT_GRIP_RELEASE_US = 1100
PX4_GRIPPER_OUTPUT = 5
PX4_GRIPPER_FUNCTION = 430


@dataclass(frozen=True)
class Param:
    """A parameter to set: its value and why."""

    value: float
    why: str


@dataclass(frozen=True)
class PhysicsFacts:
    """What the firmware must know of the physics: the motors, the thrust curve as the firmware's
    output sees it, the hover thrust fraction (gripper, no object), the physics step [s], the
    home's height above the ground [m]."""

    motors: MotorParams
    curve: ThrustCurve
    hover_fraction: float
    physics_step: float
    home_height: float


def ardupilot_params(facts: PhysicsFacts, source: str, mocap: MocapParams) -> dict[str, Param]:
    """ArduPilot Copter's parameters for the physics and the position source (module docstring)."""
    if source not in POSITION_SOURCES:
        raise ValueError(f"position source: expected one of {', '.join(POSITION_SOURCES)}, got {source!r}")
    c = facts.curve
    p: dict[str, Param] = {
        "FRAME_CLASS": Param(1, "quadrotor"),
        "FRAME_TYPE": Param(1 if facts.motors.layout == "x" else 0, f"the physics' {facts.motors.layout} layout"),
        "MOT_THST_EXPO": Param(c.expo, "the physics' thrust curve"),
        "MOT_SPIN_MIN": Param(c.spin_min, "output where the physics' rotors start making thrust"),
        "MOT_SPIN_MAX": Param(c.spin_max, "output of the physics' full thrust"),
        "MOT_PWM_MIN": Param(ARDUPILOT_PWM_MIN, "the bridge reads PWM over this range"),
        "MOT_PWM_MAX": Param(ARDUPILOT_PWM_MAX, "the bridge reads PWM over this range"),
        "MOT_BAT_VOLT_MAX": Param(0, "no battery compensation: the physics has no voltage sag"),
        "BATT_MONITOR": Param(4, "a battery the pilot and the runner's pre-flight can read: the SITL's simulated "
                                 "pack (its voltage does not change the physics' thrust)"),
        "MOT_THST_HOVER": Param(round(facts.hover_fraction, 4), "hover thrust with the gripper and no object"),
        "SIM_RATE_HZ": Param(round(1.0 / facts.physics_step), "one JSON frame per physics step"),
        "GRIP_ENABLE": Param(1, "the gripper"),
        "GRIP_TYPE": Param(1, "a servo gripper"),
        f"SERVO{ARDUPILOT_GRIPPER_SERVO}_FUNCTION": Param(28, "the gripper on this output (the bridge reads it)"),
    }
    if source == "gnss":
        p["BARO_ALT_OFFSET"] = Param(round(facts.home_height, 4),
                                     "local z = world z: the EKF's height origin is the boot position")
    else:
        delay_ms = round(mocap.delay * 1000.0)
        p.update({
            "VISO_TYPE": Param(1, "external navigation over MAVLink (motion capture)"),
            "VISO_DELAY_MS": Param(delay_ms, "the motion capture's latency"),
            "VISO_POS_M_NSE": Param(max(0.01, round(mocap.position_noise * 10, 3)),
                                    "position noise the EKF assumes: 10x the mocap's (ArduPilot's bound 0.01 m)"),
            "VISO_YAW_M_NSE": Param(max(0.01, round(mocap.attitude_noise * 5, 3)), "yaw noise the EKF assumes"),
            "EK3_SRC1_POSXY": Param(6, "horizontal position from external navigation"),
            "EK3_SRC1_POSZ": Param(6, "height from external navigation"),
            "EK3_SRC1_YAW": Param(6, "yaw from external navigation"),
            "EK3_SRC1_VELXY": Param(0, "no velocity source: mocap gives poses"),
            "EK3_SRC1_VELZ": Param(0, "no velocity source: mocap gives poses"),
            "GPS1_TYPE": Param(0, "no GPS indoors"),
        })
    return p


def px4_params(facts: PhysicsFacts, source: str, mocap: MocapParams) -> dict[str, Param]:
    """PX4's parameters for the airframe 10016 none_iris flying the physics (module docstring)."""
    if source not in POSITION_SOURCES:
        raise ValueError(f"position source: expected one of {', '.join(POSITION_SOURCES)}, got {source!r}")
    m = facts.motors
    if m.layout != "x":
        raise ValueError(f"motors.layout: PX4's none_iris airframe is a quad X, got {m.layout!r}")
    p: dict[str, Param] = {}
    for i, rotor in enumerate(rotor_layout(m)):
        # FLU -> FRD: y flips; a CCW rotor (+1) is PX4's positive KM
        p[f"CA_ROTOR{i}_PX"] = Param(round(rotor.x, 5), "the physics' rotor position (forward)")
        p[f"CA_ROTOR{i}_PY"] = Param(round(-rotor.y, 5), "the physics' rotor position (right)")
        p[f"CA_ROTOR{i}_KM"] = Param(rotor.spin * m.yaw_moment_coeff, "the physics' rotor drag torque per thrust")
    p.update({
        "THR_MDL_FAC": Param(facts.curve.expo, "the physics' thrust curve"),
        "MPC_THR_HOVER": Param(round(facts.hover_fraction, 4), "hover thrust with the gripper and no object"),
        f"PWM_MAIN_FUNC{PX4_GRIPPER_OUTPUT}": Param(PX4_GRIPPER_FUNCTION, "the gripper on this output"),
    })
    if source == "mocap":
        p.update({
            "EKF2_EV_CTRL": Param(11, "fuse vision horizontal and vertical position and yaw"),
            "EKF2_HGT_REF": Param(3, "height reference: vision"),
            "EKF2_GPS_CTRL": Param(0, "no GNSS indoors"),
            "EKF2_BARO_CTRL": Param(0, "height from vision only"),
            "EKF2_MAG_TYPE": Param(5, "no magnetometer fusion: yaw from vision"),
            "EKF2_EV_DELAY": Param(round(mocap.delay * 1000.0, 1), "the motion capture's latency [ms]"),
            "EKF2_EVP_NOISE": Param(max(0.01, round(mocap.position_noise * 10, 3)),
                                    "position noise the EKF assumes: 10x the mocap's (PX4's bound 0.01 m)"),
            "EKF2_EVA_NOISE": Param(max(0.01, round(mocap.attitude_noise * 5, 3)), "attitude noise the EKF assumes"),
            "EKF2_EV_NOISE_MD": Param(1, "noise from these parameters"),
            "SYS_HAS_GPS": Param(0, "no GNSS receiver"),
        })
    return p


def values(params: dict[str, Param]) -> dict[str, float]:
    """The bare values (for a defaults file or the environment)."""
    return {k: float(v.value) for k, v in params.items()}
