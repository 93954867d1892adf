"""A fuzz of world generation as the env uses it: many resets, each checked independently.

For each reset of a :class:`rlnav.sim.env.NavEnv` (a world drawn from the train split, the start
pose with its random jitter) it checks, by code other than the generator's:

- the robot's disc at the start pose is clear of every obstacle: the pose is outside every
  polygon (OpenCV's point-in-polygon test) and at least the robot's radius from every edge;
- the route is passable for the robot's disc: the full planner
  (:func:`rlnav.world.passability.check_passable`, distance transform and flood fill), where
  the generator decides with the erosion test.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import cv2
import numpy as np

from rlnav.world.geometry import point_segment_distance
from rlnav.world.passability import check_passable
from rlnav.world.world import ROBOT_RADIUS_M, World


def start_clearance(world: World, pose: np.ndarray) -> float:
    """Distance (m) from the robot's disc at ``pose`` to the nearest obstacle (negative when
    it overlaps one, or when the centre lies inside a polygon)."""
    p = np.asarray(pose[:2], np.float64)
    edges = world.edges
    dist = float(point_segment_distance(p[None], edges[:, :2], edges[:, 2:]).min())
    inside = any(
        cv2.pointPolygonTest(poly.astype(np.float32), (float(p[0]), float(p[1])), False) > 0
        for poly in world.obstacles
    )
    return (-dist if inside else dist) - ROBOT_RADIUS_M


@dataclass
class FuzzReport:
    """What a fuzz of ``worlds`` resets found: the world seeds whose start overlapped an
    obstacle and whose route was impassable, and the smallest start clearance (m)."""

    family: str
    worlds: int = 0
    inside: list[int] = field(default_factory=list)
    impassable: list[int] = field(default_factory=list)
    min_start_clearance_m: float = float("inf")

    @property
    def failures(self) -> int:
        return len(self.inside) + len(self.impassable)


def fuzz_worlds(
    family: str, worlds: int, seed: int = 0, on_world: Callable[[], None] | None = None
) -> FuzzReport:
    """Reset a train-split NavEnv of ``family`` ``worlds`` times (seeded) and check each
    world (see the module doc)."""
    from rlnav.sim.env import NavEnv

    env = NavEnv(family, split="train", size=(8, 10))  # the checks need no pixels
    report = FuzzReport(family)
    for i in range(worlds):
        env.reset(seed=seed * 1_000_003 + i)
        world = env.world
        assert world is not None
        clearance = start_clearance(world, env.pose)
        report.min_start_clearance_m = min(report.min_start_clearance_m, clearance)
        if clearance < 0:
            report.inside.append(int(world.seed))
        if not check_passable(world).passable:
            report.impassable.append(int(world.seed))
        report.worlds += 1
        if on_world is not None:
            on_world()
    env.close()
    return report
