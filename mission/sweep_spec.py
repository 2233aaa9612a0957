"""A Monte Carlo sweep as plain data: its seed, its number of runs, the parameters it varies (rows
of :data:`aeromanip.mission.perturbations.PERTURBATIONS`) with their distributions, and the
per-run seeds.

Run ``k`` of a sweep with seed ``s`` draws everything from ``SeedSequence(s, spawn_key=(k,))``,
the k-th child of ``SeedSequence(s).spawn``: its simulator seed from that run's child 0, each
varied parameter from a stream of its own (child 1, keyed by the parameter's name). So run k is
the same whatever the number of runs, the workers or the cluster, can be flown alone
(``aeromanip run ... --sweep-run k``), and varying one more parameter leaves the draws of the
others unchanged.
"""

from __future__ import annotations

import zlib
from dataclasses import dataclass

import numpy as np
from aeromanip.mission.yaml_source import key
from scipy.special import ndtr, ndtri


@dataclass(frozen=True)
class Fixed:
    """Not drawn: every run gets ``value``."""

    value: float

    @property
    def low(self) -> float:
        return self.value

    @property
    def high(self) -> float:
        return self.value

    def draw(self, rng: np.random.Generator) -> float:
        return self.value


@dataclass(frozen=True)
class Uniform:
    """Uniform on [low, high], low < high (``{dist: uniform, low: .., high: ..}``)."""

    low: float = key("number")
    high: float = key("number")

    def draw(self, rng: np.random.Generator) -> float:
        return float(rng.uniform(self.low, self.high))


@dataclass(frozen=True)
class TruncatedNormal:
    """A normal distribution (``mean``, ``std`` > 0) truncated to [low, high], low < high
    (``{dist: normal, mean: .., std: .., low: .., high: ..}``), drawn by inverting its CDF."""

    mean: float = key("number")
    std: float = key("number", positive=True)
    low: float = key("number")
    high: float = key("number")

    def draw(self, rng: np.random.Generator) -> float:
        u = float(rng.uniform())
        lo, hi = self._standard_bounds()
        flip, a, b = self._lower_side()
        ca, cb = float(ndtr(a)), float(ndtr(b))
        z = float(ndtri(ca + u * (cb - ca)))
        z = -z if flip else z
        return self.mean + self.std * min(max(z, lo), hi)

    def _standard_bounds(self) -> tuple[float, float]:
        return (self.low - self.mean) / self.std, (self.high - self.mean) / self.std

    def _lower_side(self) -> tuple[bool, float, float]:
        """The standardised bounds mirrored, when both are above the mean, to the side where the
        normal CDF is small (accurate in either tail): (mirrored, a, b)."""
        lo, hi = self._standard_bounds()
        return (True, -hi, -lo) if lo > 0.0 else (False, lo, hi)

    def mass(self) -> float:
        """The share of the untruncated normal's probability inside [low, high]."""
        _, a, b = self._lower_side()
        return float(ndtr(b) - ndtr(a))


Distribution = Fixed | Uniform | TruncatedNormal

DISTRIBUTIONS: dict[str, type[Uniform] | type[TruncatedNormal]] = {"uniform": Uniform, "normal": TruncatedNormal}
"""The ``dist:`` names of a sweep file."""


@dataclass(frozen=True)
class Varied:
    """A parameter the sweep varies: a row of the perturbation table, the object it is drawn for
    (per-object rows; else None), and its distribution."""

    parameter: str
    obj: str | None
    dist: Distribution

    @property
    def key(self) -> str:
        """Its name in reports: ``thrust_disturbance``, ``load_mass_factor[box]``."""
        return self.parameter if self.obj is None else f"{self.parameter}[{self.obj}]"


DEFAULT_RUNS = 100
"""Runs of a sweep when neither the sweep nor ``--runs`` says."""


@dataclass(frozen=True)
class SweepSpec:
    """seed: the sweep's seed (integer >= 0); runs: how many runs (> 0); varied: what is drawn,
    in the order of application (empty: the seeds alone vary)."""

    seed: int
    runs: int = DEFAULT_RUNS
    varied: tuple[Varied, ...] = ()


def simulator_seed(sweep_seed: int, index: int) -> int:
    """The simulator (turbulence) seed of run ``index``, an integer in [0, 2**32)."""
    child = np.random.SeedSequence(sweep_seed, spawn_key=(index, 0))
    return int(child.generate_state(1, np.uint32)[0])


def parameter_rng(sweep_seed: int, index: int, name: str) -> np.random.Generator:
    """The random stream of run ``index`` for the parameter called ``name`` (:attr:`Varied.key`)."""
    child = np.random.SeedSequence(sweep_seed, spawn_key=(index, 1, zlib.crc32(name.encode("utf-8"))))
    return np.random.default_rng(child)


def draw_values(spec: SweepSpec, index: int) -> tuple[tuple[str, float], ...]:
    """Run ``index``'s value of every varied parameter, as (key, value) in the spec's order."""
    return tuple((v.key, v.dist.draw(parameter_rng(spec.seed, index, v.key))) for v in spec.varied)
