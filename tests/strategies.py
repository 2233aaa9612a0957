"""Hypothesis strategies and small conversions shared by the controller tests."""

from __future__ import annotations

import numpy as np
from hypothesis import strategies as st


def fl(lo: float, hi: float) -> st.SearchStrategy[float]:
    """Finite floats in [lo, hi]."""
    return st.floats(min_value=lo, max_value=hi, allow_nan=False, allow_infinity=False)


def vec(lo: float, hi: float) -> st.SearchStrategy[np.ndarray]:
    """3-vectors with components in [lo, hi]."""
    return st.tuples(fl(lo, hi), fl(lo, hi), fl(lo, hi)).map(np.array)


units = vec(-1.0, 1.0).filter(lambda a: float(np.linalg.norm(a)) > 0.2).map(lambda a: a / np.linalg.norm(a))
"""Unit 3-vectors (not uniform on the sphere, but covering it)."""


def tup(a: np.ndarray) -> tuple[float, float, float]:
    """A numpy 3-vector as the controller's tuple."""
    return (float(a[0]), float(a[1]), float(a[2]))
