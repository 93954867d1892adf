"""A world's clearance: the distance from any point to the nearest static obstacle.

:class:`DistanceField` is a Euclidean distance transform (scipy) of the world's obstacles
rasterised at 4 cm, made once per world (:func:`distance_field`). The privileged expert scores
its candidate paths with it, and :func:`egocentric_map` cuts from it the ``map`` observation:
the clearance around the robot as an image, robot-centred and heading up, which a learned
privileged-state policy reads (the expert's own input, learned; a ceiling, not a camera
policy). Moving obstacles are not in it.
"""

from __future__ import annotations

import math

import cv2
import numpy as np
from scipy.ndimage import distance_transform_edt

from rlnav.world.world import World

GRID_M = 0.04  # distance-field resolution
MAP_CELL_M = 0.1  # one pixel of the ``map`` observation
MAP_CLIP_M = 2.0  # its values: clearance in metres, clipped here


class DistanceField:
    """Distance (m) from any point to the nearest static obstacle of a world (EDT grid)."""

    def __init__(self, world: World, resolution: float = GRID_M) -> None:
        xmin, ymin, xmax, ymax = world.bounds
        pad = 1.0
        self.origin = np.array([xmin - pad, ymin - pad])
        self.resolution = resolution
        w = int(np.ceil((xmax - xmin + 2 * pad) / resolution)) + 1
        h = int(np.ceil((ymax - ymin + 2 * pad) / resolution)) + 1
        free = np.ones((h, w), np.uint8)
        for poly in world.obstacles:
            pix = np.round((poly - self.origin) / resolution).astype(np.int32)
            cv2.fillConvexPoly(free, pix, 0)
        self.grid = distance_transform_edt(free).astype(np.float32) * resolution

    def __call__(self, points: np.ndarray) -> np.ndarray:
        """Distance (m) at points (..., 2); outside the grid: 0 (treated as blocked)."""
        idx = np.round((points - self.origin) / self.resolution).astype(np.int64)
        h, w = self.grid.shape
        inside = (idx[..., 0] >= 0) & (idx[..., 0] < w) & (idx[..., 1] >= 0) & (idx[..., 1] < h)
        out = np.zeros(points.shape[:-1], np.float32)
        out[inside] = self.grid[idx[..., 1][inside], idx[..., 0][inside]]
        return out


def distance_field(world: World) -> DistanceField:
    """The world's distance field, made once per world object (kept in :attr:`World.memo`)."""
    if "distance_field" not in world.memo:
        world.memo["distance_field"] = DistanceField(world)
    field: DistanceField = world.memo["distance_field"]
    return field


def map_offsets(height: int, width: int, cell: float = MAP_CELL_M) -> tuple[np.ndarray, ...]:
    """(forward, right) offsets in metres of the ``map`` image's pixel centres from the robot,
    each (H, W): the robot at the middle of the bottom edge, the top row farthest ahead."""
    forward = (height - np.arange(height) - 0.5) * cell
    right = (np.arange(width) + 0.5 - width / 2) * cell
    return np.broadcast_to(forward[:, None], (height, width)), np.broadcast_to(
        right[None, :], (height, width)
    )


def egocentric_map(
    world: World, pose: np.ndarray, height: int, width: int, cell: float = MAP_CELL_M
) -> np.ndarray:
    """The ``map`` observation (H, W, 1) float32: the static obstacles' clearance in metres
    (clipped at :data:`MAP_CLIP_M`) at each pixel's point, ``cell`` metres a pixel, robot
    at the bottom centre looking up the image (x right, as the camera's). Plain float products
    and the C library's cos and sin: the same bits on every CPU."""
    forward, right = map_offsets(height, width, cell)
    c, s = math.cos(float(pose[2])), math.sin(float(pose[2]))
    # right of the heading is (sin h, -cos h)
    x = float(pose[0]) + forward * c + right * s
    y = float(pose[1]) + forward * s - right * c
    clear = distance_field(world)(np.stack([x, y], axis=-1))
    return np.minimum(clear, np.float32(MAP_CLIP_M))[..., None]
