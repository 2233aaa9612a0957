"""The truth kept for comparison with the firmware's estimate: a short history of the true state
by physics step (the estimate arrives a few milliseconds after the instant it describes), and the
estimate's error statistics against it.

Errors are estimate minus truth, world frame (z up): position [m], velocity [m/s]; the attitude
error is the angle of ``R_true^T R_est`` [rad]. In lockstep the firmware's clock is the physics
clock (PX4: the HIL time itself; ArduPilot: the sum of the JSON time steps), so the estimate's
timestamp picks the true state it describes.
"""

from __future__ import annotations

import math
import threading
from collections import deque
from dataclasses import dataclass, field

from aeromanip.controller.vec3 import Mat3, Vec3
from aeromanip.vehicles.bridge.physics import Truth


class TruthHistory:
    """The last ``horizon`` [s] of the truth, one sample per physics step ``step`` [s]
    (thread-safe: the physics thread records, another looks up)."""

    def __init__(self, step: float, horizon: float = 2.0) -> None:
        self.step = step
        self._samples: deque[Truth] = deque(maxlen=max(2, round(horizon / step)))
        self._lock = threading.Lock()

    def record(self, truth: Truth) -> None:
        with self._lock:
            self._samples.append(truth)

    @property
    def latest(self) -> Truth | None:
        with self._lock:
            return self._samples[-1] if self._samples else None

    def at(self, t: float) -> Truth | None:
        """The sample nearest ``t`` (None when ``t`` is outside the history by more than a step)."""
        with self._lock:
            if not self._samples:
                return None
            last = self._samples[-1]
            back = round((last.t - t) / self.step)
            if back < 0:
                return last if back >= -1 else None
            if back >= len(self._samples):
                return None
            return self._samples[len(self._samples) - 1 - back]


def attitude_error(r_true: Mat3, r_est: Mat3) -> float:
    """The angle [rad] of the rotation between two attitudes, ``acos((tr(R_true^T R_est) - 1)/2)``."""
    tr = sum(r_true[i][j] * r_est[i][j] for i in range(3) for j in range(3))
    return math.acos(max(-1.0, min(1.0, 0.5 * (tr - 1.0))))


@dataclass
class _Axis:
    n: int = 0
    total: float = 0.0
    squares: float = 0.0
    peak: float = 0.0

    def add(self, x: float) -> None:
        self.n += 1
        self.total += x
        self.squares += x * x
        self.peak = max(self.peak, abs(x))

    def summary(self) -> dict[str, float]:
        if self.n == 0:
            return {}
        return {"mean": self.total / self.n, "rms": math.sqrt(self.squares / self.n), "max_abs": self.peak}


@dataclass
class ErrorStats:
    """Running statistics of the estimate's error: per axis (x, y, z) of position and velocity,
    the norms, the attitude angle; ``samples`` compared, ``unmatched`` estimates whose instant
    was not in the truth history."""

    position: list[_Axis] = field(default_factory=lambda: [_Axis(), _Axis(), _Axis()])
    velocity: list[_Axis] = field(default_factory=lambda: [_Axis(), _Axis(), _Axis()])
    position_norm: _Axis = field(default_factory=_Axis)
    velocity_norm: _Axis = field(default_factory=_Axis)
    attitude: _Axis = field(default_factory=_Axis)
    unmatched: int = 0

    @property
    def samples(self) -> int:
        return self.position_norm.n

    def add(self, est_pos: Vec3, est_vel: Vec3, est_att: Mat3, truth: Truth) -> None:
        s = truth.state
        dp = [est_pos[i] - s.quad_pos[i] for i in range(3)]
        dv = [est_vel[i] - s.quad_vel[i] for i in range(3)]
        for i in range(3):
            self.position[i].add(dp[i])
            self.velocity[i].add(dv[i])
        self.position_norm.add(math.sqrt(sum(d * d for d in dp)))
        self.velocity_norm.add(math.sqrt(sum(d * d for d in dv)))
        self.attitude.add(attitude_error(s.attitude, est_att))

    def summary(self) -> dict[str, object]:
        """JSON-ready: per-axis mean/rms/max_abs [m, m/s], norms' rms/max, attitude [rad]."""
        return {
            "samples": self.samples, "unmatched": self.unmatched,
            "position_m": {a: s.summary() for a, s in zip("xyz", self.position, strict=True)},
            "velocity_m_s": {a: s.summary() for a, s in zip("xyz", self.velocity, strict=True)},
            "position_norm_m": self.position_norm.summary(),
            "velocity_norm_m_s": self.velocity_norm.summary(),
            "attitude_rad": self.attitude.summary(),
        }


class StepTimer:
    """Wall-clock timing of the lockstep: the host time of every step, for the real-time factor
    and the step interval's median, tail and jitter."""

    def __init__(self, step: float) -> None:
        self.step = step
        self._wall: list[float] = []

    def tick(self, wall: float) -> None:
        self._wall.append(wall)

    def summary(self) -> dict[str, float]:
        """steps, simulated and wall seconds, real-time factor, step interval [ms] median, p95,
        p99, max and standard deviation (jitter)."""
        w = self._wall
        if len(w) < 3:
            return {"steps": float(len(w))}
        gaps = sorted(b - a for a, b in zip(w, w[1:], strict=False))
        n = len(gaps)
        mean = sum(gaps) / n
        std = math.sqrt(sum((g - mean) ** 2 for g in gaps) / n)
        span = w[-1] - w[0]
        return {"steps": float(len(w)), "sim_s": n * self.step, "wall_s": span,
                "real_time_factor": n * self.step / span if span > 0 else math.inf,
                "interval_median_ms": 1e3 * gaps[n // 2], "interval_p95_ms": 1e3 * gaps[int(0.95 * (n - 1))],
                "interval_p99_ms": 1e3 * gaps[int(0.99 * (n - 1))], "interval_max_ms": 1e3 * gaps[-1],
                "interval_std_ms": 1e3 * std}
