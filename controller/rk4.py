"""The classical Runge-Kutta stages and update on flat tuples of 21 and 15 floats, written out
(no loop) so that the compiled fast path (``mission/fast_compile.py``) compiles them to registers:
the simulator's plant steps (``vehicles/plant.py``: the plant of spec §2, 21 floats; the locked
body, 15 floats) and the compensation stage's predictor (``controller/predictor.py``, 21 floats)
run these same functions.
"""

from __future__ import annotations

from collections.abc import Sequence

State = tuple[float, ...]
"""A flat state (21 or 15 floats) or a derivative of one."""


def stage21(h: float, k: Sequence[float], s: Sequence[float]) -> State:
    """``s + h k`` for 21 floats: an RK4 stage, written out (no loop) so that it compiles to registers."""
    return (
        s[0] + h * k[0], s[1] + h * k[1], s[2] + h * k[2], s[3] + h * k[3], s[4] + h * k[4],
        s[5] + h * k[5], s[6] + h * k[6], s[7] + h * k[7], s[8] + h * k[8], s[9] + h * k[9],
        s[10] + h * k[10], s[11] + h * k[11], s[12] + h * k[12], s[13] + h * k[13], s[14] + h * k[14],
        s[15] + h * k[15], s[16] + h * k[16], s[17] + h * k[17], s[18] + h * k[18], s[19] + h * k[19],
        s[20] + h * k[20],
    )


def rk4_sum21(
    s: Sequence[float], k1: Sequence[float], k2: Sequence[float], k3: Sequence[float], k4: Sequence[float], h6: float
) -> State:
    """``s + h6 (k1 + 2 (k2 + k3) + k4)`` for 21 floats: the RK4 update, written out."""
    return (
        s[0] + h6 * (k1[0] + 2.0 * (k2[0] + k3[0]) + k4[0]),
        s[1] + h6 * (k1[1] + 2.0 * (k2[1] + k3[1]) + k4[1]),
        s[2] + h6 * (k1[2] + 2.0 * (k2[2] + k3[2]) + k4[2]),
        s[3] + h6 * (k1[3] + 2.0 * (k2[3] + k3[3]) + k4[3]),
        s[4] + h6 * (k1[4] + 2.0 * (k2[4] + k3[4]) + k4[4]),
        s[5] + h6 * (k1[5] + 2.0 * (k2[5] + k3[5]) + k4[5]),
        s[6] + h6 * (k1[6] + 2.0 * (k2[6] + k3[6]) + k4[6]),
        s[7] + h6 * (k1[7] + 2.0 * (k2[7] + k3[7]) + k4[7]),
        s[8] + h6 * (k1[8] + 2.0 * (k2[8] + k3[8]) + k4[8]),
        s[9] + h6 * (k1[9] + 2.0 * (k2[9] + k3[9]) + k4[9]),
        s[10] + h6 * (k1[10] + 2.0 * (k2[10] + k3[10]) + k4[10]),
        s[11] + h6 * (k1[11] + 2.0 * (k2[11] + k3[11]) + k4[11]),
        s[12] + h6 * (k1[12] + 2.0 * (k2[12] + k3[12]) + k4[12]),
        s[13] + h6 * (k1[13] + 2.0 * (k2[13] + k3[13]) + k4[13]),
        s[14] + h6 * (k1[14] + 2.0 * (k2[14] + k3[14]) + k4[14]),
        s[15] + h6 * (k1[15] + 2.0 * (k2[15] + k3[15]) + k4[15]),
        s[16] + h6 * (k1[16] + 2.0 * (k2[16] + k3[16]) + k4[16]),
        s[17] + h6 * (k1[17] + 2.0 * (k2[17] + k3[17]) + k4[17]),
        s[18] + h6 * (k1[18] + 2.0 * (k2[18] + k3[18]) + k4[18]),
        s[19] + h6 * (k1[19] + 2.0 * (k2[19] + k3[19]) + k4[19]),
        s[20] + h6 * (k1[20] + 2.0 * (k2[20] + k3[20]) + k4[20]),
    )


def stage15(h: float, k: Sequence[float], s: Sequence[float]) -> State:
    """``s + h k`` for 15 floats: an RK4 stage, written out (no loop) so that it compiles to registers."""
    return (
        s[0] + h * k[0], s[1] + h * k[1], s[2] + h * k[2], s[3] + h * k[3], s[4] + h * k[4],
        s[5] + h * k[5], s[6] + h * k[6], s[7] + h * k[7], s[8] + h * k[8], s[9] + h * k[9],
        s[10] + h * k[10], s[11] + h * k[11], s[12] + h * k[12], s[13] + h * k[13], s[14] + h * k[14],
    )


def rk4_sum15(
    s: Sequence[float], k1: Sequence[float], k2: Sequence[float], k3: Sequence[float], k4: Sequence[float], h6: float
) -> State:
    """``s + h6 (k1 + 2 (k2 + k3) + k4)`` for 15 floats: the RK4 update, written out."""
    return (
        s[0] + h6 * (k1[0] + 2.0 * (k2[0] + k3[0]) + k4[0]),
        s[1] + h6 * (k1[1] + 2.0 * (k2[1] + k3[1]) + k4[1]),
        s[2] + h6 * (k1[2] + 2.0 * (k2[2] + k3[2]) + k4[2]),
        s[3] + h6 * (k1[3] + 2.0 * (k2[3] + k3[3]) + k4[3]),
        s[4] + h6 * (k1[4] + 2.0 * (k2[4] + k3[4]) + k4[4]),
        s[5] + h6 * (k1[5] + 2.0 * (k2[5] + k3[5]) + k4[5]),
        s[6] + h6 * (k1[6] + 2.0 * (k2[6] + k3[6]) + k4[6]),
        s[7] + h6 * (k1[7] + 2.0 * (k2[7] + k3[7]) + k4[7]),
        s[8] + h6 * (k1[8] + 2.0 * (k2[8] + k3[8]) + k4[8]),
        s[9] + h6 * (k1[9] + 2.0 * (k2[9] + k3[9]) + k4[9]),
        s[10] + h6 * (k1[10] + 2.0 * (k2[10] + k3[10]) + k4[10]),
        s[11] + h6 * (k1[11] + 2.0 * (k2[11] + k3[11]) + k4[11]),
        s[12] + h6 * (k1[12] + 2.0 * (k2[12] + k3[12]) + k4[12]),
        s[13] + h6 * (k1[13] + 2.0 * (k2[13] + k3[13]) + k4[13]),
        s[14] + h6 * (k1[14] + 2.0 * (k2[14] + k3[14]) + k4[14]),
    )


__all__ = ["State", "rk4_sum15", "rk4_sum21", "stage15", "stage21"]
