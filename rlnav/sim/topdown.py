"""Top-down ``rgb_array`` view: the map, the route, the robot, the primitives and the history."""

from __future__ import annotations

import math

import cv2
import numpy as np

from rlnav.core.libm import apply_2x2
from rlnav.sim.primitives import PrimitiveSet
from rlnav.world.world import World

BACKGROUND = (236, 236, 232)
OBSTACLE = (60, 60, 66)
MOVING = (200, 120, 40)
ROUTE = (150, 190, 150)
HISTORY = (40, 90, 200)
PRIMITIVE = (110, 140, 230)
CHOSEN = (220, 40, 40)
ROBOT = (30, 30, 30)


def draw_topdown(
    world: World,
    pose: np.ndarray,
    primitives: PrimitiveSet,
    chosen: int | None = None,
    history: np.ndarray | None = None,
    time_s: float = 0.0,
    size: int = 480,
    radius: float = 0.26,
) -> np.ndarray:
    """A (size', size, 3) uint8 top view, x to the right and y up, scaled to fit ``size`` px."""
    xmin, ymin, xmax, ymax = world.bounds
    margin = 0.5
    scale = (size - 1) / (xmax - xmin + 2 * margin)
    height = int(np.ceil((ymax - ymin + 2 * margin) * scale)) + 1
    img = np.empty((height, size, 3), np.uint8)
    img[:] = BACKGROUND
    shift = 4

    def px(points: np.ndarray) -> np.ndarray:
        p = np.asarray(points, dtype=np.float64).reshape(-1, 2)
        u = (p[:, 0] - xmin + margin) * scale
        v = (ymax + margin - p[:, 1]) * scale
        return np.round(np.stack([u, v], axis=1) * (1 << shift)).astype(np.int32)

    cv2.polylines(img, [px(world.route.points)], False, ROUTE, 2, cv2.LINE_AA, shift)
    for poly in world.obstacles:  # one by one: overlaps must stay filled
        cv2.fillConvexPoly(img, px(poly), OBSTACLE, cv2.LINE_AA, shift)
    for m in world.moving:
        cv2.fillConvexPoly(img, px(m.shape + m.position(time_s)), MOVING, cv2.LINE_AA, shift)
    if history is not None and len(history) > 1:
        cv2.polylines(img, [px(history)], False, HISTORY, 2, cv2.LINE_AA, shift)
    c, s = math.cos(pose[2]), math.sin(pose[2])
    rot = np.array([[c, -s], [s, c]])
    paths = primitives.sample()
    order = [k for k in range(len(primitives)) if k != chosen] + (
        [chosen] if chosen is not None else []
    )
    for k in order:
        pts = apply_2x2(paths[k], rot.T) + pose[:2]
        colour, width = (CHOSEN, 3) if k == chosen else (PRIMITIVE, 1)
        cv2.polylines(img, [px(pts)], False, colour, width, cv2.LINE_AA, shift)
    centre = px(pose[:2])[0]
    cv2.circle(
        img,
        tuple(int(v) for v in centre),
        int(radius * scale * (1 << shift)),
        ROBOT,
        2,
        cv2.LINE_AA,
        shift,
    )
    tip = px(pose[:2] + 0.45 * np.array([c, s]))[0]
    cv2.line(
        img, tuple(int(v) for v in centre), tuple(int(v) for v in tip), ROBOT, 2, cv2.LINE_AA, shift
    )
    return img
