"""The one check of a sampled-data loop's rates: the torque rate is a whole multiple of the
control rate, and the physics step divides the control and torque periods into whole steps."""

from __future__ import annotations

import math


def divides(period: float, step: float) -> bool:
    """True when ``step`` [s] goes a whole number (>= 1) of times into ``period`` [s]."""
    ratio = period / step
    if not math.isfinite(ratio):
        return False
    n = round(ratio)
    return n >= 1 and abs(n * step - period) <= 1e-9 * period


def torque_rate_problem(control_rate: float, torque_rate: float | None) -> str | None:
    """What is wrong with ``torque_rate`` [Hz] (None: fine)."""
    if torque_rate is None:
        return None
    ratio = torque_rate / control_rate
    if not math.isfinite(ratio) or round(ratio) < 1 or abs(ratio - round(ratio)) > 1e-9 * ratio:
        return f"expected a whole multiple of the control rate {control_rate:g} Hz, got {torque_rate:g}"
    return None


def physics_step_problem(control_rate: float, torque_rate: float | None, step: float) -> str | None:
    """What is wrong with the physics ``step`` [s] for these rates [Hz] (None: fine)."""
    periods = [("control period", 1.0 / control_rate)]
    if torque_rate is not None:
        periods.append(("torque period", 1.0 / torque_rate))
    for what, period in periods:
        if not divides(period, step):
            return f"expected a step that divides the {what} {period:.6g} s into whole steps, got {step:g}"
    return None
