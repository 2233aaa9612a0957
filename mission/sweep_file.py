"""The ``sweep:`` section — of a mission file, or alone in a sweep file — read into a
:class:`~aeromanip.mission.sweep_spec.SweepSpec` for that mission.

::

    sweep:
      seed: 7                 # integer >= 0, default: the mission's simulator.seed
      runs: 200               # runs of the sweep, default 100 (--runs overrides)
      vary:                   # rows of the perturbation table; a per-object row here is drawn
                              #   separately for every object
        load_mass_factor: {dist: uniform, low: 0.9, high: 1.1}
        thrust_disturbance: {dist: normal, mean: 0.1, std: 0.05, low: 0.0, high: 0.2}
        gust_force_std_factor: 1.5          # a number: the same value in every run
      objects:                # per-object rows for one object (they replace vary's for it)
        box:
          object_offset_x: {dist: normal, mean: 0.0, std: 0.01, low: -0.03, high: 0.03}

Every problem is a one-line :class:`~aeromanip.mission.yaml_source.FileError`
``FILE:LINE: sweep.key.path: what was expected``; unknown keys are refused with the closest
known one.
"""

from __future__ import annotations

from pathlib import Path

from aeromanip.mission.errors import UserError
from aeromanip.mission.mission_file import SWEEP_KEY, mission_from_document
from aeromanip.mission.mission_model import Mission
from aeromanip.mission.perturbations import ORDER, PERTURBATIONS, Perturbation
from aeromanip.mission.sweep_spec import (
    DEFAULT_RUNS,
    DISTRIBUTIONS,
    Distribution,
    Fixed,
    SweepSpec,
    TruncatedNormal,
    Varied,
)
from aeromanip.mission.yaml_source import (
    Document,
    Section,
    file_keys,
    load_file,
    shipped_names,
    shipped_or_path,
)

SWEEPS_DIR = Path(__file__).parent / "sweeps"
"""The shipped sweep files (package data): ``ci-mild``, CI's dry run."""

SECTION_KEYS = ("seed", "runs", "vary", "objects")
"""The keys of a ``sweep:`` section."""

MIN_NORMAL_MASS = 1e-6
"""Least share of a normal's probability that its truncation bounds may hold."""


def seeds_only(mission: Mission, runs: int = DEFAULT_RUNS) -> SweepSpec:
    """The sweep of a mission without a sweep section or file: the seeds alone vary, from the
    mission's simulator.seed."""
    return SweepSpec(seed=mission.simulator.seed, runs=runs)


def sweep_from_document(doc: Document, mission: Mission) -> SweepSpec | None:
    """The ``sweep:`` section of ``doc`` (a mission file or a sweep file) for ``mission``; None
    when it has none."""
    root = doc.root()
    if not root.has(SWEEP_KEY):
        return None
    return _sweep(root.section(SWEEP_KEY), mission)


def shipped_sweeps() -> list[str]:
    """Names of the shipped sweep files, sorted."""
    return shipped_names(SWEEPS_DIR)


def resolve_sweep_path(name_or_path: str | Path) -> Path:
    """A shipped sweep's name (``ci-mild``) or a file path."""
    return shipped_or_path(name_or_path, SWEEPS_DIR, "sweep")


def load_sweep_file(path: str | Path, mission: Mission) -> SweepSpec:
    """The sweep file at ``path``, or the shipped sweep of that name (a YAML file whose only key
    is ``sweep:``), for ``mission``."""
    doc = load_file(resolve_sweep_path(path))
    root = doc.root()
    root.only((SWEEP_KEY,))
    spec = sweep_from_document(doc, mission)
    if spec is None:
        raise root.error(None, f"missing required key '{SWEEP_KEY}' (a sweep file holds one sweep: section)")
    return spec


def load_mission_and_sweep(mission_path: str | Path, sweep_path: str | Path | None) -> tuple[Mission, SweepSpec]:
    """The mission at ``mission_path`` and its sweep: the file at ``sweep_path``, else the
    mission file's own ``sweep:`` section, else the seeds alone (:func:`seeds_only`)."""
    doc = load_file(mission_path)
    mission = mission_from_document(doc)
    own = sweep_from_document(doc, mission)
    if sweep_path is not None:
        if own is not None:
            raise UserError(f"{mission_path}: the mission file has a sweep: section and --sweep {sweep_path} "
                            "gives another: give one of them")
        return mission, load_sweep_file(sweep_path, mission)
    return mission, own if own is not None else seeds_only(mission)


def _sweep(sec: Section, mission: Mission) -> SweepSpec:
    sec.only(SECTION_KEYS)
    seed = sec.number("seed", mission.simulator.seed, non_negative=True, integer=True)
    runs = sec.number("runs", DEFAULT_RUNS, positive=True, integer=True)
    names = [o.name for o in mission.world.objects]
    chosen: dict[tuple[str, str | None], tuple[Distribution, Section, str]] = {}

    vsec = sec.section("vary", None)
    vsec.only(tuple(PERTURBATIONS))
    for name in list(vsec.data):
        row = PERTURBATIONS[name]
        dist = _distribution(vsec, name)
        for obj in names if row.per_object else [None]:
            _check_range(vsec, name, row, mission, obj, dist)
            chosen[(name, obj)] = (dist, vsec, name)
    vsec.finish()

    osec = sec.section("objects", None)
    osec.only(names)
    per_object = tuple(p.name for p in PERTURBATIONS.values() if p.per_object)
    for obj in list(osec.data):
        psec = osec.section(obj)
        for name in psec.data:
            if name in PERTURBATIONS and not PERTURBATIONS[name].per_object:
                raise psec.error(name, f"not a per-object parameter: put it under {SWEEP_KEY}.vary")
        psec.only(per_object)
        for name in list(psec.data):
            dist = _distribution(psec, name)
            _check_range(psec, name, PERTURBATIONS[name], mission, obj, dist)
            chosen[(name, obj)] = (dist, psec, name)
        psec.finish()
    osec.finish()
    sec.finish()

    _check_masses(mission, chosen)
    order = {n: i for i, n in enumerate(names)}
    keys = sorted(chosen, key=lambda k: (ORDER[k[0]], -1 if k[1] is None else order[k[1]]))
    return SweepSpec(seed=seed, runs=runs, varied=tuple(Varied(p, o, chosen[(p, o)][0]) for p, o in keys))


_DISTRIBUTION_KEYS = tuple(dict.fromkeys(("dist", *(k for c in DISTRIBUTIONS.values() for k in file_keys(c)))))


def _distribution(sec: Section, name: str) -> Distribution:
    value = sec.raw(name)
    if not isinstance(value, dict):
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            return Fixed(sec.number(name))
        raise sec.error(name, "expected a number (the same value in every run) or a distribution "
                              "{dist: uniform, low, high} / {dist: normal, mean, std, low, high}")
    dsec = sec.subsection(name, value)
    dsec.only(_DISTRIBUTION_KEYS)
    kind = dsec.string("dist", choices=tuple(DISTRIBUTIONS))
    cls = DISTRIBUTIONS[kind]
    dsec.only(("dist", *file_keys(cls)))
    dist = cls(**dsec.read(cls))
    dsec.finish()
    if not dist.low < dist.high:
        raise dsec.error("high", f"expected more than low ({dist.low:g}), got {dist.high:g}")
    if isinstance(dist, TruncatedNormal) and dist.mass() < MIN_NORMAL_MASS:
        raise dsec.error("mean", f"expected bounds that hold some of the normal distribution (they hold "
                                 f"{dist.mass():.2g} of it): a mean and std nearer [low, high]")
    return dist


def _check_range(sec: Section, name: str, row: Perturbation, mission: Mission, obj: str | None,
                 dist: Distribution) -> None:
    problem = row.check(mission, obj, dist.low, dist.high)
    if problem is not None:
        where = f" for '{obj}'" if obj is not None and sec.key_path[-1] != obj else ""
        raise sec.error(name, f"expected {problem}{where}")


def _check_masses(mission: Mission,
                  chosen: dict[tuple[str, str | None], tuple[Distribution, Section, str]]) -> None:
    """A factor and an offset of the same mass together keep it positive."""
    for o in mission.world.objects:
        offset = chosen.get(("load_mass_offset", o.name))
        factor = chosen.get(("load_mass_factor", o.name))
        if offset is None or factor is None:
            continue
        lowest = o.mass * factor[0].low + offset[0].low
        if lowest <= 0.0:
            dist, sec, name = offset
            raise sec.error(name, f"expected a lower bound above -{o.mass * factor[0].low:g} kg with "
                                  f"load_mass_factor down to {factor[0].low:g} (the true mass of '{o.name}' "
                                  f"must stay positive), got {dist.low:g}")
