"""Is a world's route passable by the robot disc? A grid planner's answer, not hope.

The static obstacles are rasterised; an exact Euclidean distance transform (OpenCV's
``DIST_MASK_PRECISE``, Felzenszwalb and Huttenlocher's algorithm: the same distances as scipy's
``distance_transform_edt`` within float32 rounding, about 5x faster) gives every free cell's
clearance; a route is passable when its start and end lie in one connected region of cells with
clearance above the robot radius and every point of its centreline has that clearance too.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from rlnav.world.world import ROBOT_RADIUS_M, World

GRID_RESOLUTION_M = 0.04  # cell side of the planner's grid
MARGIN_CELLS = 5  # free cells around the obstacles' bounding box


@dataclass(frozen=True)
class Passability:
    """The planner's verdict on a world.

    Attributes:
        passable: start and end connected and the whole centreline clear.
        connected: start and end in one region the disc can move through.
        min_route_clearance_m: smallest clearance (distance to an obstacle minus the robot
            radius) along the centreline, metres; conservative by one grid cell.
    """

    passable: bool
    connected: bool
    min_route_clearance_m: float


def clearance_grid(
    world: World, resolution: float = GRID_RESOLUTION_M
) -> tuple[np.ndarray, np.ndarray]:
    """Distance (m) from each cell centre to the nearest obstacle cell, and the grid origin.

    Returns ``(distance (rows, cols) float64, origin (2,))`` with cell (r, c) centred at
    ``origin + (c + 0.5, r + 0.5) * resolution``.
    """
    xmin, ymin, xmax, ymax = world.bounds
    origin = np.array([xmin, ymin]) - MARGIN_CELLS * resolution
    cols = int(np.ceil((xmax - xmin) / resolution)) + 2 * MARGIN_CELLS
    rows = int(np.ceil((ymax - ymin) / resolution)) + 2 * MARGIN_CELLS
    occupied = np.zeros((rows, cols), dtype=np.uint8)
    # Fixed-point polygon fill (4 fractional bits) so thin walls are not lost.
    shift = 4
    # All vertices at once (the same element-wise operations), then one array per polygon.
    vertices = np.concatenate(world.obstacles)
    fixed = np.round((vertices - origin) / resolution * (1 << shift) - 0.5 * (1 << shift))
    polys = np.split(fixed.astype(np.int32), np.cumsum([len(p) for p in world.obstacles])[:-1])
    # One convex fill per polygon: a single fillPoly call would leave overlaps empty (even-odd).
    for poly in polys:
        cv2.fillConvexPoly(occupied, poly, 1, lineType=cv2.LINE_8, shift=shift)
    free = (occupied == 0).astype(np.uint8)
    cells = cv2.distanceTransform(free, cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
    return cells.astype(np.float64) * resolution, origin


def check_passable(
    world: World, radius: float = ROBOT_RADIUS_M, resolution: float = GRID_RESOLUTION_M
) -> Passability:
    """Plan on a grid whether the robot disc can travel the world's route (see module doc)."""
    distance, origin = clearance_grid(world, resolution)
    # A cell is safe when the disc centred anywhere in it cannot touch an obstacle cell.
    safe = distance > radius + resolution * 1.5
    # 4-connected components, as scipy.ndimage.label's default structure (OpenCV's is faster).
    _, labels = cv2.connectedComponents(safe.astype(np.uint8), connectivity=4)
    route = world.route
    samples = route.point_at(np.arange(0.0, route.length, resolution / 2))
    samples = np.concatenate([samples, route.points[-1:]])
    idx = np.floor((samples - origin) / resolution).astype(int)
    r = np.clip(idx[:, 1], 0, distance.shape[0] - 1)
    c = np.clip(idx[:, 0], 0, distance.shape[1] - 1)
    start_label, end_label = labels[r[0], c[0]], labels[r[-1], c[-1]]
    connected = bool(start_label != 0 and start_label == end_label)
    clearance = float(distance[r, c].min() - radius - resolution)
    return Passability(
        passable=connected and bool(safe[r, c].all()),
        connected=connected,
        min_route_clearance_m=clearance,
    )
