"""The reference of one mission phase: a position path and a link-direction path in the
phase's progress ``sigma``, composed with the phase's :class:`mission.trajectory.TimeWarp`."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol

from aeromanip.controller.references import Derivs
from aeromanip.controller.types import RefSample
from aeromanip.controller.vec3 import ZERO, Vec3
from aeromanip.mission.trajectory import (
    DirectionBlend,
    Launch,
    Segment,
    TimeWarp,
    WarpState,
    blend_derivatives,
    segment_derivatives,
    warp_derivs,
)


class Path(Protocol):
    def derivatives(self, u: float) -> Derivs: ...


@dataclass(frozen=True)
class FixedDirection:
    direction: Vec3

    def derivatives(self, u: float) -> Derivs:
        return (self.direction, ZERO, ZERO, ZERO)


@dataclass(frozen=True)
class Phase:
    """name: e.g. ``descend_pick``; task: 0-based task index or None; pos_path / dir_path:
    functions of the progress sigma in [0, duration] [s]; gated: the tolerance gate applies."""

    name: str
    task: int | None
    pos_path: Segment | Launch
    dir_path: DirectionBlend | FixedDirection
    duration: float
    gated: bool = False

    @property
    def end_pos(self) -> Vec3:
        return self.pos_path.end

    @property
    def end_dir(self) -> Vec3:
        return self.dir_path.end if isinstance(self.dir_path, DirectionBlend) else self.dir_path.direction


PhaseSampler = Callable[[Vec3, Vec3, float, bool, Vec3, Vec3, float, WarpState], tuple[Derivs, Derivs]]
""":func:`phase_sample`, plain or compiled (``mission/fast_compile.py``)."""


class PhaseReference:
    """Implements :class:`controller.references.Reference` for the current phase; ``sampler``:
    :func:`phase_sample` (None) or the same function compiled."""

    def __init__(self, phase: Phase, start_time: float, heading: float, sampler: PhaseSampler | None = None) -> None:
        self.phase = phase
        self.warp = TimeWarp(start_time)
        self.heading = heading
        self._sample: PhaseSampler = phase_sample if sampler is None else sampler

    def progress(self, t: float) -> float:
        """sigma(t), the phase's progress in nominal seconds."""
        return self.warp.sample(t)[0]

    def sample(self, t: float) -> RefSample:
        ph = self.phase
        seg, dp = ph.pos_path, ph.dir_path
        if isinstance(dp, DirectionBlend):
            blend, start, duration = True, dp.start, dp.duration
        else:
            blend, start, duration = False, dp.direction, 0.0
        warp = self.warp.sample(t)
        if isinstance(seg, Launch):  # a take-off in motion (the MAVLink ground phase): the plain path only
            _, direction = phase_sample(seg.start, seg.end, seg.duration, blend, start, ph.end_dir, duration, warp)
            return RefSample(warp_derivs(seg.derivatives(warp[0]), warp), direction, self.heading)
        pos, direction = self._sample(seg.start, seg.end, seg.duration, blend, start, ph.end_dir, duration, warp)
        return RefSample(pos, direction, self.heading)


def phase_sample(
    seg_start: Vec3, seg_end: Vec3, seg_duration: float, blend: bool, dir_start: Vec3, dir_end: Vec3,
    dir_duration: float, warp: WarpState,
) -> tuple[Derivs, Derivs]:
    """A phase's position and link-direction references with their time derivatives at the time
    warp ``warp`` (sigma and its derivatives): the segment and the direction (a blend from
    ``dir_start`` to ``dir_end``, or fixed at ``dir_end``) at sigma, composed with the warp."""
    sigma = warp[0]
    pos = warp_derivs(segment_derivatives(seg_start, seg_end, seg_duration, sigma), warp)
    if blend:
        d = blend_derivatives(dir_start, dir_end, dir_duration, sigma)
    else:
        d = (dir_end, ZERO, ZERO, ZERO)
    return pos, warp_derivs(d, warp)
