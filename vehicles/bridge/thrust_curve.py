"""The electronic speed controller and propeller seen from the autopilot's output: which thrust a
normalised motor output makes. The autopilot linearises the same curve before it outputs
(ArduPilot's ``MOT_THST_EXPO``, PX4's ``THR_MDL_FAC``), so that its thrust command is linear in
newtons; the bridge's physics has to use the curve the parameters describe.

Model (ArduPilot's ``AP_MotorsMulticopter::apply_thrust_curve_and_volt_scaling`` inverted, PX4's
``THR_MDL_FAC`` the same): with ``a`` the output within the spin range,
``a = (output - spin_min)/(spin_max - spin_min)`` clipped to [0, 1], the rotor thrust is

    T = thrust_max ((1 - expo) a + expo a^2)

``output`` is the autopilot's normalised output: ArduPilot's PWM as a fraction of
``[MOT_PWM_MIN, MOT_PWM_MAX]`` with ``spin_min = MOT_SPIN_MIN`` (below it the motor makes no
thrust: disarmed, or spinning at ``MOT_SPIN_ARM``) and ``spin_max = MOT_SPIN_MAX``; PX4's
``HIL_ACTUATOR_CONTROLS`` motor control in [0, 1] with the spin range [0, 1].
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from aeromanip.controller.params import ParameterError, require_positive


@dataclass(frozen=True)
class ThrustCurve:
    """expo: curvature in [0, 1] (0 linear, 1 quadratic; MOT_THST_EXPO / THR_MDL_FAC);
    spin_min, spin_max: the output range over which the thrust goes from 0 to ``thrust_max``,
    0 <= spin_min < spin_max <= 1."""

    expo: float
    spin_min: float = 0.0
    spin_max: float = 1.0

    def __post_init__(self) -> None:
        if not 0.0 <= self.expo <= 1.0:
            raise ParameterError("expo", f"expected a value in [0, 1], got {self.expo!r}")
        if not 0.0 <= self.spin_min < self.spin_max <= 1.0:
            raise ParameterError("spin_min", f"expected 0 <= spin_min < spin_max <= 1, got {self.spin_min}, "
                                 f"{self.spin_max}")

    def thrust_fraction(self, output: float) -> float:
        """The rotor thrust as a fraction of its maximum for a normalised output."""
        a = (output - self.spin_min) / (self.spin_max - self.spin_min)
        if a <= 0.0:
            return 0.0
        if a >= 1.0:
            return 1.0
        e = self.expo
        return (1.0 - e) * a + e * a * a

    def output_for(self, thrust_fraction: float) -> float:
        """The normalised output that makes ``thrust_fraction`` (in [0, 1]) of the maximum thrust:
        what the autopilot's linearisation computes."""
        if not 0.0 <= thrust_fraction <= 1.0:
            raise ValueError(f"thrust_fraction: expected a value in [0, 1], got {thrust_fraction!r}")
        e = self.expo
        if e == 0.0:
            a = thrust_fraction
        else:
            a = ((e - 1.0) + math.sqrt((1.0 - e) ** 2 + 4.0 * e * thrust_fraction)) / (2.0 * e)
        return self.spin_min + (self.spin_max - self.spin_min) * a


def hover_fraction(weight: float, rotors: int, thrust_max: float) -> float:
    """The thrust fraction each of ``rotors`` rotors of ``thrust_max`` [N] needs to carry
    ``weight`` [N] (the autopilot's normalised hover thrust: MOT_THST_HOVER, MPC_THR_HOVER)."""
    require_positive("weight", weight)
    fraction = weight / (rotors * require_positive("thrust_max", thrust_max))
    if fraction >= 1.0:
        raise ParameterError("thrust_max", f"{rotors} x {thrust_max} N cannot carry the weight {weight:.2f} N")
    return fraction
