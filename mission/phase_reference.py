"""The reference of one mission phase: a position path and a link-direction path in the
phase's progress ``sigma``, composed with the phase's :class:`mission.trajectory.TimeWarp`."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

from aeromanip.controller.references import Derivs
from aeromanip.controller.types import RefSample
from aeromanip.controller.vec3 import ZERO, Vec3
from aeromanip.mission.trajectory import DirectionBlend, Launch, Segment, TimeWarp, warp_derivs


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


class PhaseReference:
    """Implements :class:`controller.references.Reference` for the current phase."""

    def __init__(self, phase: Phase, start_time: float, heading: float) -> None:
        self.phase = phase
        self.warp = TimeWarp(start_time)
        self.heading = heading

    def progress(self, t: float) -> float:
        """sigma(t), the phase's progress in nominal seconds."""
        return self.warp.sample(t)[0]

    def sample(self, t: float) -> RefSample:
        w = self.warp.sample(t)
        sigma = w[0]
        pos = warp_derivs(self.phase.pos_path.derivatives(sigma), w)
        direction = warp_derivs(self.phase.dir_path.derivatives(sigma), w)
        return RefSample(pos, direction, self.heading)
