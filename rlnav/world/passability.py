"""Is a world's route passable by the robot disc? A grid planner's answer, not hope.

The static obstacles are rasterised; an exact Euclidean distance transform (OpenCV's
``DIST_MASK_PRECISE``, Felzenszwalb and Huttenlocher's algorithm: the same distances as scipy's
``distance_transform_edt`` within float32 rounding, about 5x faster) gives every free cell's
clearance; a route is passable when its start and end lie in one connected region of cells with
clearance above the robot radius and every point of its centreline has that clearance too.

World generation needs only the yes or no: :func:`is_passable` gets it without the transform, by
eroding the free cells with the set of offsets the transform puts within the threshold, and
answers exactly as :func:`check_passable` does.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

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
    cells, origin = _distance_cells(world, resolution)
    return cells.astype(np.float64) * resolution, origin


def _distance_cells(world: World, resolution: float) -> tuple[np.ndarray, np.ndarray]:
    # The distance transform in cells (float32) and the grid origin: see clearance_grid.
    free, origin = _free_cells(world, resolution)
    return cv2.distanceTransform(free, cv2.DIST_L2, cv2.DIST_MASK_PRECISE), origin


def _free_cells(world: World, resolution: float) -> tuple[np.ndarray, np.ndarray]:
    # The rasterised plan: 1 where no static obstacle covers a cell (uint8), and its origin.
    xmin, ymin, xmax, ymax = world.bounds
    origin = np.array([xmin, ymin]) - MARGIN_CELLS * resolution
    cols = int(np.ceil((xmax - xmin) / resolution)) + 2 * MARGIN_CELLS
    rows = int(np.ceil((ymax - ymin) / resolution)) + 2 * MARGIN_CELLS
    free = np.ones((rows, cols), dtype=np.uint8)
    # Fixed-point polygon fill (4 fractional bits) so thin walls are not lost.
    shift = 4
    # All vertices at once (the same element-wise operations), then one array per polygon.
    vertices = np.concatenate(world.obstacles)
    fixed = np.round((vertices - origin) / resolution * (1 << shift) - 0.5 * (1 << shift))
    polys = np.split(fixed.astype(np.int32), np.cumsum([len(p) for p in world.obstacles])[:-1])
    # One convex fill per polygon: a single fillPoly call would leave overlaps empty (even-odd).
    for poly in polys:
        cv2.fillConvexPoly(free, poly, 0, lineType=cv2.LINE_8, shift=shift)
    return free, origin


def _cells_at_most(distance: float, resolution: float) -> np.float32:
    """The largest float32 cell count ``c`` with ``float64(c) * resolution <= distance``: a
    threshold on the float32 transform that selects exactly the cells the float64 grid of
    :func:`clearance_grid` would (the map from cells to metres is monotone), without it."""
    c = np.float32(distance / resolution)
    while float(c) * resolution > distance:
        c = np.nextafter(c, np.float32(-np.inf))
    while float(np.nextafter(c, np.float32(np.inf))) * resolution <= distance:
        c = np.nextafter(c, np.float32(np.inf))
    return c


def is_passable(
    world: World, radius: float = ROBOT_RADIUS_M, resolution: float = GRID_RESOLUTION_M
) -> bool:
    """``check_passable(world, radius, resolution).passable``, decided without the distance
    transform: the safe cells (distance above the threshold) are the free cells eroded by the
    set of offsets within the threshold, a disc, eroded as the rectangles it is made of. World
    generation asks only this; the full verdict costs a distance transform of the whole plan."""
    free, origin = _free_cells(world, resolution)
    safe = np.ones_like(free)
    for element in _disc_rectangles(float(radius + resolution * 1.5), resolution):
        cv2.bitwise_and(safe, cv2.erode(free, element), dst=safe)
    r, c = _route_cells(world, safe.shape, origin, resolution)
    if not safe[r, c].all():
        return False
    # the centreline's cells, all safe, join its start to its end: connected without labelling
    return _chain_connected(safe, r, c) or _route_passable(safe, r, c)[0]


@lru_cache(maxsize=8)
def _disc_rectangles(distance: float, resolution: float) -> tuple[np.ndarray, ...]:
    """Rectangular structuring elements whose union is every cell offset at most ``distance``
    from a cell by the distance transform's own measure (it is run on one obstacle cell), so
    that eroding by each and intersecting selects exactly the cells it puts beyond."""
    c = _cells_at_most(distance, resolution)
    reach = int(np.ceil(c)) + 1
    one = np.ones((2 * reach + 1, 2 * reach + 1), np.uint8)
    one[reach, reach] = 0
    disc = cv2.distanceTransform(one, cv2.DIST_L2, cv2.DIST_MASK_PRECISE) <= c
    half = [
        int(disc[reach + dy].sum()) // 2 if disc[reach + dy].any() else -1
        for dy in range(reach + 1)
    ]  # half-width of each row above the centre; -1: empty
    elements = []
    for w in sorted({h for h in half if h >= 0}):
        h = max(dy for dy, hw in enumerate(half) if hw >= w)
        elements.append(cv2.getStructuringElement(cv2.MORPH_RECT, (2 * w + 1, 2 * h + 1)))
    return tuple(elements)


def _route_cells(
    world: World, shape: tuple[int, ...], origin: np.ndarray, resolution: float
) -> tuple[np.ndarray, np.ndarray]:
    # rows and columns of the cells of the route's samples, every half cell along it and its end
    route = world.route
    samples = route.point_at(np.arange(0.0, route.length, resolution / 2))
    samples = np.concatenate([samples, route.points[-1:]])
    idx = np.floor((samples - origin) / resolution).astype(int)
    return np.clip(idx[:, 1], 0, shape[0] - 1), np.clip(idx[:, 0], 0, shape[1] - 1)


def _chain_connected(safe: np.ndarray, r: np.ndarray, c: np.ndarray) -> bool:
    """Whether the cells ``(r, c)`` (each safe) form a 4-connected chain through safe cells:
    each the same as the one before or beside it, or diagonal to it with one of the two cells
    between them safe. Then the first and last are in one 4-connected region; False says
    nothing (a diagonal step with both cells between them unsafe may still be joined round)."""
    dr, dc = np.abs(np.diff(r)), np.abs(np.diff(c))
    if (dr > 1).any() or (dc > 1).any():
        return False
    diagonal = np.flatnonzero((dr == 1) & (dc == 1))
    return bool((safe[r[diagonal], c[diagonal + 1]] | safe[r[diagonal + 1], c[diagonal]]).all())


def _route_passable(safe: np.ndarray, r: np.ndarray, c: np.ndarray) -> tuple[bool, bool]:
    # (passable, connected) on the safe cells (uint8 0/1) for the route's cells (r, c):
    # 4-connected components, as scipy.ndimage.label's default structure (OpenCV's is faster).
    _, labels = cv2.connectedComponents(safe, connectivity=4)
    start_label, end_label = labels[r[0], c[0]], labels[r[-1], c[-1]]
    connected = bool(start_label != 0 and start_label == end_label)
    return connected and bool(safe[r, c].all()), connected


def check_passable(
    world: World, radius: float = ROBOT_RADIUS_M, resolution: float = GRID_RESOLUTION_M
) -> Passability:
    """Plan on a grid whether the robot disc can travel the world's route (see module doc)."""
    cells, origin = _distance_cells(world, resolution)
    # A cell is safe when the disc centred anywhere in it cannot touch an obstacle cell.
    safe = cells > _cells_at_most(radius + resolution * 1.5, resolution)
    r, c = _route_cells(world, safe.shape, origin, resolution)
    passable, connected = _route_passable(safe.view(np.uint8), r, c)
    # the float64 grid's minimum: the map from cells to metres is monotone
    clearance = float(cells[r, c].min()) * resolution - radius - resolution
    return Passability(passable=passable, connected=connected, min_route_clearance_m=clearance)
