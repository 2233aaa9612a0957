"""Linear single-input single-output responses: how a vehicle's rate loop, its motors or its joint
torque's reaction turn a held command into what the plant feels, as the controller models them
(controller/compensation.md §2).

A :class:`LinearResponse` is ``y = G(s) e^{-s D} u`` with ``G`` strictly proper, rational, with
simple stable poles, kept in modal form ``G(s) = sum_i c_i / (s - p_i)`` (poles ``p_i``,
residues ``c_i``; complex ones in conjugate pairs). Its state is one complex number per mode,
``z_i' = p_i z_i + u``, ``y = Re sum_i c_i z_i``; over an interval ``h`` with the input held the
state moves exactly (no discretisation error)::

    z_i(h) = e^{p_i h} z_i + (e^{p_i h} - 1)/p_i u

A first-order lag ``1/(tau s + 1)`` is one mode, ``p = -1/tau``, ``c = 1/tau``. The dead time ``D``
delays the input: the response at ``t`` is driven by the input of ``t - D``.
"""

from __future__ import annotations

import cmath
from collections.abc import Sequence
from dataclasses import dataclass

from aeromanip.controller.params import ParameterError, require_non_negative, require_positive

Modes = tuple[complex, ...]
"""The state of a :class:`LinearResponse`: one complex number per mode."""


@dataclass(frozen=True)
class LinearResponse:
    """``y = e^{-s dead_time} sum_i residues[i]/(s - poles[i]) u`` (see the module docstring).

    poles [1/s]: simple, real part < 0; residues: as many, the transfer function real (complex
    poles and residues in conjugate pairs); dead_time [s] >= 0."""

    poles: tuple[complex, ...]
    residues: tuple[complex, ...]
    dead_time: float = 0.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "poles", tuple(complex(p) for p in self.poles))
        object.__setattr__(self, "residues", tuple(complex(c) for c in self.residues))
        require_non_negative("dead_time", self.dead_time)
        if not self.poles or len(self.poles) != len(self.residues):
            raise ParameterError("poles", f"expected as many residues as poles (at least one), got "
                                 f"{len(self.poles)} poles and {len(self.residues)} residues")
        for p in self.poles:
            if not (cmath.isfinite(p) and p.real < 0.0):
                raise ParameterError("poles", f"expected stable poles (real part < 0), got {p}")
        for i, p in enumerate(self.poles):
            for q in self.poles[i + 1:]:
                if abs(p - q) <= 1e-9 * max(1.0, abs(p)):
                    raise ParameterError("poles", f"expected simple poles, got {p} twice")
        probe = self.frequency_response(1.2345)
        if abs(self.frequency_response(-1.2345) - probe.conjugate()) > 1e-9 * max(1.0, abs(probe)):
            raise ParameterError("residues", "expected a real transfer function (conjugate pairs)")

    @classmethod
    def first_order_lag(cls, time_constant: float, dead_time: float = 0.0) -> LinearResponse:
        """``e^{-s dead_time}/(time_constant s + 1)``: a first-order lag [s]."""
        tau = require_positive("time_constant", time_constant)
        return cls((-1.0 / tau,), (1.0 / tau,), dead_time)

    @classmethod
    def from_transfer_function(cls, num: Sequence[float], den: Sequence[float],
                               dead_time: float = 0.0) -> LinearResponse:
        """``num(s)/den(s) e^{-s dead_time}`` (coefficients, highest power first; degree of
        ``num`` below that of ``den``), in modal form."""
        import numpy as np  # the partial fractions only; the hot path uses none

        b = np.trim_zeros(np.asarray(num, dtype=float), "f")
        a = np.trim_zeros(np.asarray(den, dtype=float), "f")
        if a.size < 2 or b.size >= a.size:
            raise ParameterError("num", f"expected a strictly proper transfer function, got num {list(num)}, "
                                 f"den {list(den)}")
        b, a = b / a[0], a / a[0]
        poles = np.roots(a)
        residues = [complex(np.polyval(b, p) / np.polyval(np.polyder(a), p)) for p in poles]
        return cls(tuple(complex(p) for p in poles), tuple(residues), dead_time)

    @property
    def order(self) -> int:
        return len(self.poles)

    def frequency_response(self, omega: float) -> complex:
        """``G(j omega) e^{-j omega D}``."""
        s = 1j * omega
        return sum(c / (s - p) for p, c in zip(self.poles, self.residues, strict=True)) * cmath.exp(-s * self.dead_time)

    @property
    def dc_gain(self) -> float:
        """``G(0)``: the steady output per unit input."""
        return sum(-c / p for p, c in zip(self.poles, self.residues, strict=True)).real

    def with_time_scale(self, factor: float) -> LinearResponse:
        """The same response ``factor`` times slower: every time constant and the dead time
        multiplied by ``factor`` (``G(s factor)``, same DC gain)."""
        k = require_positive("factor", factor)
        return LinearResponse(tuple(p / k for p in self.poles), tuple(c / k for c in self.residues),
                              self.dead_time * k)

    def at_rest(self, u: float) -> Modes:
        """The state settled under the constant input ``u``."""
        return tuple(-u / p for p in self.poles)

    def advance(self, z: Modes, u: float, h: float) -> Modes:
        """The state ``h`` [s] later with the input ``u`` held (exact)."""
        if h == 0.0:
            return z
        out = []
        for p, zi in zip(self.poles, z, strict=True):
            e = cmath.exp(p * h)
            out.append(e * zi + (e - 1.0) / p * u)
        return tuple(out)

    def output(self, z: Modes) -> float:
        """``y = Re sum_i c_i z_i``."""
        return sum(c * zi for c, zi in zip(self.residues, z, strict=True)).real

    def held_input_for(self, z: Modes, target: float, h: float) -> float:
        """The input that, held for ``h`` [s] from the state ``z``, brings the output to ``target``
        at the end: the exact inverse of the response over one hold interval (the first-order
        lead ``(target - a y)/(1 - a)``, ``a = e^{-h/tau}``, for a lag)."""
        free = 0.0j
        gain = 0.0j
        for p, c, zi in zip(self.poles, self.residues, z, strict=True):
            e = cmath.exp(p * h)
            free += c * e * zi
            gain += c * (e - 1.0) / p
        if abs(gain.real) < 1e-12:
            raise ParameterError("residues", f"the response does not move within {h} s: it cannot be inverted")
        return (target - free.real) / gain.real

    def mean_fraction(self, h: float) -> float:
        """beta = (mean of the unit-step response from rest over [0, h]) / (its value at h): 1/2
        for a response much slower than h, 1 for one that follows at once (compensation.md §4)."""
        end = 0.0j
        area = 0.0j
        for p, c in zip(self.poles, self.residues, strict=True):
            e = cmath.exp(p * h)
            end += c * (e - 1.0) / p
            area += c * ((e - 1.0) / p - h) / p
        return (area.real / h) / end.real


def scaled_time(response: LinearResponse | None, factor: float) -> LinearResponse | None:
    """:meth:`LinearResponse.with_time_scale` of ``response``, or None."""
    return None if response is None else response.with_time_scale(factor)


def settling_time(response: LinearResponse) -> float:
    """An upper bound [s] on how long the response remembers its input: the dead time plus 10
    times the slowest mode's time constant (its memory has decayed by e^-10)."""
    slowest = max(-1.0 / p.real for p in response.poles)
    return response.dead_time + 10.0 * slowest


__all__ = ["LinearResponse", "Modes", "scaled_time", "settling_time"]
