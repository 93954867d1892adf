"""The world: static obstacles as convex polygons, moving obstacles, a route and an appearance.

Everything in the plane is an obstacle at every height: the camera sees each polygon extruded from
the floor to the ceiling. Metres throughout.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from functools import cached_property
from typing import Any

import numpy as np

from rlnav.core.libm import apply_2x2, norm2
from rlnav.world.appearance import Appearance
from rlnav.world.route import Route
from rlnav.world.shapes import box_into, is_counter_clockwise, regular_polygon_into, wall_into

ROBOT_RADIUS_M = 0.26  # the paper's quadrotor is 0.52 m wide
CAMERA_HEIGHT_M = 1.0  # camera above the floor


class WorldGenerationError(RuntimeError):
    """A generator could not place what a world needs within its bounded number of tries."""


def box(
    center: np.ndarray | tuple[float, float], half_extents: tuple[float, float], angle: float = 0.0
) -> np.ndarray:
    """A rectangle as a (4, 2) counter-clockwise polygon (the same floats on every CPU)."""
    out, (hx, hy) = np.empty((4, 2)), half_extents
    box_into(out, float(center[0]), float(center[1]), float(hx), float(hy), float(angle))
    return out


def wall(
    a: np.ndarray | tuple[float, float],
    b: np.ndarray | tuple[float, float],
    thickness: float,
    side: float = 0.0,
) -> np.ndarray:
    """A wall between points ``a`` and ``b`` as a (4, 2) counter-clockwise polygon.

    ``side`` = 0 centres the wall on the line a-b; +1 puts all its thickness to the left of a->b
    (so the line is its right face), -1 to the right.
    """
    out = np.empty((4, 2))
    wall_into(
        out, float(a[0]), float(a[1]), float(b[0]), float(b[1]), float(thickness), float(side)
    )
    return out


def regular_polygon(
    center: np.ndarray | tuple[float, float], radius: float, sides: int = 8, angle: float = 0.0
) -> np.ndarray:
    """A regular polygon (a pillar) as a (sides, 2) counter-clockwise polygon."""
    out = np.empty((sides, 2))
    regular_polygon_into(out, float(center[0]), float(center[1]), float(radius), float(angle))
    return out


def _ccw(poly: np.ndarray) -> np.ndarray:
    return poly if is_counter_clockwise(poly) else poly[::-1].copy()


@dataclass(frozen=True)
class MovingObstacle:
    """An obstacle that patrols back and forth between two points at constant speed.

    Attributes:
        shape: (k, 2) convex polygon around the obstacle's centre, metres.
        start, end: the two ends of its patrol (2,), metres.
        speed: m/s.
        phase: where it starts, as a fraction of one round trip in [0, 1).
    """

    shape: np.ndarray
    start: np.ndarray
    end: np.ndarray
    speed: float
    phase: float

    def position(self, t: float) -> np.ndarray:
        """Centre (2,) at time ``t`` seconds after the episode starts."""
        span = norm2(self.end - self.start)
        if span < 1e-9 or self.speed <= 0:
            return self.start.copy()
        u = (self.phase + t * self.speed / (2 * span)) % 1.0
        frac = 2 * u if u < 0.5 else 2 - 2 * u
        return self.start + frac * (self.end - self.start)

    def velocity(self, t: float) -> np.ndarray:
        """Velocity (2,) in m/s at time ``t``."""
        span = norm2(self.end - self.start)
        if span < 1e-9 or self.speed <= 0:
            return np.zeros(2)
        u = (self.phase + t * self.speed / (2 * span)) % 1.0
        direction = (self.end - self.start) / span
        return direction * self.speed * (1.0 if u < 0.5 else -1.0)


@dataclass(frozen=True)
class World:
    """One generated world.

    Attributes:
        family: name of the family that generated it.
        seed: the world seed.
        obstacles: static convex polygons, each (k, 2), counter-clockwise, metres.
        materials: (N,) int, appearance material of each static obstacle.
        route: the free corridor's centreline from start to end.
        ceiling_height: metres above the floor.
        appearance: colours, textures and light.
        moving: obstacles that move during an episode.
        mirrored_textures: wall texture coordinates run from each edge's second vertex
            (set by :meth:`mirrored`, whose reflection reverses every polygon's vertex order).
    """

    family: str
    seed: int
    obstacles: tuple[np.ndarray, ...]
    materials: np.ndarray
    route: Route
    ceiling_height: float
    appearance: Appearance
    moving: tuple[MovingObstacle, ...] = field(default=())
    mirrored_textures: bool = False

    def __post_init__(self) -> None:
        object.__setattr__(
            self, "obstacles", tuple(_ccw(np.asarray(p, dtype=np.float64)) for p in self.obstacles)
        )
        object.__setattr__(self, "materials", np.asarray(self.materials, dtype=np.int32))

    @cached_property
    def memo(self) -> dict[str, Any]:
        """Values derived from this world object, each computed once by whoever needs it (the
        expert's distance field): a cache keyed by the object itself, never by (family, seed),
        which a ``mixed`` world shares with the single-family world of its member and seed."""
        return {}

    @cached_property
    def edges(self) -> np.ndarray:
        """Every static polygon edge as rows (ax, ay, bx, by), shape (E, 4), float64."""
        return np.concatenate(
            [np.concatenate([p, np.concatenate([p[1:], p[:1]])], axis=1) for p in self.obstacles]
        )

    @cached_property
    def edge_texture_u(self) -> np.ndarray:
        """Wall texture coordinate per edge as (u at vertex a, du/dlambda) in metres, (E, 2)."""
        e = self.edges
        length = np.hypot(e[:, 2] - e[:, 0], e[:, 3] - e[:, 1])
        if self.mirrored_textures:
            return np.stack([length, -length], axis=1)
        return np.stack([np.zeros_like(length), length], axis=1)

    @cached_property
    def edge_materials(self) -> np.ndarray:
        """Material of each row of :attr:`edges`, shape (E,), int32."""
        return np.repeat(self.materials, [len(p) for p in self.obstacles]).astype(np.int32)

    @cached_property
    def bounds(self) -> tuple[float, float, float, float]:
        """(xmin, ymin, xmax, ymax) of all static obstacles, metres."""
        allpts = np.concatenate(self.obstacles)
        return (
            float(allpts[:, 0].min()),
            float(allpts[:, 1].min()),
            float(allpts[:, 0].max()),
            float(allpts[:, 1].max()),
        )

    def start_pose(self) -> np.ndarray:
        """(x, y, heading) at the route's start, heading along the route."""
        p = self.route.points[0]
        return np.array([p[0], p[1], self.route.heading_at(0.0)])

    def transformed(self, matrix: np.ndarray, offset: np.ndarray) -> World:
        """The world under p -> matrix @ p + offset (a rigid motion or a reflection).

        The floor and ceiling textures stay attached to world coordinates; use
        :meth:`mirrored` for an exact mirror image including the appearance.
        """

        def tf(p: np.ndarray) -> np.ndarray:
            return apply_2x2(p, matrix.T) + offset

        moving = tuple(
            replace(m, shape=apply_2x2(m.shape, matrix.T), start=tf(m.start), end=tf(m.end))
            for m in self.moving
        )
        return replace(
            self,
            obstacles=tuple(tf(p) for p in self.obstacles),
            route=self.route.transformed(matrix, offset),
            moving=moving,
        )

    def mirrored(self) -> World:
        """The exact mirror image about the x axis (y -> -y), geometry and appearance."""
        flipped = self.transformed(np.diag([1.0, -1.0]), np.zeros(2))
        return replace(
            flipped,
            appearance=self.appearance.mirrored(),
            mirrored_textures=not self.mirrored_textures,
        )

    def with_moving(self, moving: tuple[MovingObstacle, ...]) -> World:
        """A copy with the given moving obstacles."""
        return replace(self, moving=moving)
