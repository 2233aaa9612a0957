"""What the built-in simulator knows about the world besides the vehicle: the ground (the plane
z = ``ground_z``, 0 by default),
the launch stand, the objects with their true positions, the surfaces objects are dropped on,
and the gripper."""

from __future__ import annotations

from dataclasses import dataclass, field

from aeromanip.controller.vec3 import Vec3

# Horizontal radius of a surface pad (a target's or an object's resting place) by default [m].
PAD_RADIUS = 0.15
# How close above a surface the quadrotor (stand) or the link tip (ground, pad) must be to land [m].
LANDING_HEIGHT = 0.05
# Horizontal radius of the launch stand [m].
STAND_RADIUS = 0.3
# Fastest speed at which a landing is accepted [m/s].
LANDING_SPEED = 0.3


@dataclass(frozen=True)
class SimObject:
    """An object: name, mass [kg], true position of its grasp point at rest [m]."""

    name: str
    mass: float
    position: Vec3


@dataclass(frozen=True)
class SimWorld:
    """The simulator's world. stand: the quadrotor's position on the launch stand [m] (None: no
    stand); objects; pads: surface points (xy centre, z height) objects can rest on besides the
    ground, each a disc of ``pad_radius`` [m]; gripper_mass: mass at the link tip with no object
    [kg]; capture_radius [m]; ground_z: the ground's height [m]."""

    stand: Vec3 | None = None
    objects: tuple[SimObject, ...] = ()
    pads: tuple[Vec3, ...] = ()
    gripper_mass: float = 0.0
    capture_radius: float = 0.03
    pad_radius: float = PAD_RADIUS
    ground_z: float = 0.0


def highest_surface(pads: tuple[Vec3, ...], pad_radius: float, x: float, y: float, ground_z: float = 0.0) -> float:
    """Height [m] of the highest surface under (x, y): a pad (centre and height) within
    ``pad_radius`` [m], else the ground (z = ``ground_z``)."""
    z = ground_z
    for px, py, pz in pads:
        if (x - px) ** 2 + (y - py) ** 2 <= pad_radius**2 and pz > z:
            z = pz
    return z


def surface_height(world: SimWorld, x: float, y: float) -> float:
    """Height [m] of the highest surface of ``world`` under (x, y)."""
    return highest_surface(world.pads, world.pad_radius, x, y, world.ground_z)


@dataclass
class ObjectStates:
    """Mutable bookkeeping of where each object is and which one the gripper holds."""

    positions: dict[str, Vec3] = field(default_factory=dict)
    held: str | None = None
