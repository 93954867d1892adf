"""Rejection sampling of optional obstacles, compiled.

Office furniture and clutter obstacles are drawn by rejection: draw a shape and a place, keep it
if it lies inside its room and clear of the route, else draw again (at most ``tries`` times). A
world draws a few hundred candidates; in Python each one cost a dozen interpreter-level numpy
calls, most of an office world's generation time. These loops run compiled, drawing from the
caller's ``numpy.random.Generator`` itself (numba draws from its bit generator with numpy's own
algorithms), in the order the Python loops drew, so a seed gives the same world as before.

Each sampler returns ``(vertices, counts)``: ``vertices[i, :counts[i]]`` is the i-th kept polygon
(counter-clockwise, metres), in the order the obstacles were kept.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from rlnav.world.geometry import polygon_clear_of_route, polygon_inside_rect
from rlnav.world.shapes import box_into, regular_polygon_into

PILLAR_SIDES = 8


@numba.njit(cache=True, nogil=True)
def _draw(rng: np.random.Generator, lo: float, hi: float) -> float:
    # families._draw: a range draws uniformly, a fixed value draws nothing
    return rng.uniform(lo, hi) if hi > lo else lo


@numba.njit(cache=True, nogil=True)
def office_furniture(
    rng: np.random.Generator,
    rooms: np.ndarray,
    wall_thickness: float,
    per_room: tuple[int, int],
    size: tuple[float, float],
    route: np.ndarray,
    clearance: float,
    tries: int,
) -> tuple[np.ndarray, np.ndarray]:
    """Furniture for each room (x0, x1, y0, y1 of its wall lines, rows of ``rooms`` (n, 4)):
    a number of boxes drawn from ``per_room`` (inclusive), sides from ``size`` (m), each at a
    uniform place and either square to the room or turned, inside the walls and ``clearance``
    (m) off ``route`` (m, 2)."""
    out = np.empty((rooms.shape[0] * per_room[1], 4, 2))
    counts = np.full(out.shape[0], 4, dtype=np.int64)
    kept = 0
    half_t = wall_thickness / 2
    for r in range(rooms.shape[0]):
        x0, x1, y0, y1 = rooms[r, 0], rooms[r, 1], rooms[r, 2], rooms[r, 3]
        for _ in range(rng.integers(per_room[0], per_room[1] + 1)):
            for _try in range(tries):
                hx = _draw(rng, size[0], size[1]) / 2
                hy = _draw(rng, size[0], size[1]) / 2
                cx, cy = rng.uniform(x0, x1), rng.uniform(y0, y1)
                turned = rng.uniform(0.0, math.pi)
                angle = turned if rng.integers(0, 2) == 1 else 0.0
                box_into(out[kept], cx, cy, hx, hy, angle)
                if polygon_inside_rect(
                    out[kept], x0 + half_t, x1 - half_t, y0 + half_t, y1 - half_t
                ) and polygon_clear_of_route(out[kept], route, clearance):
                    kept += 1
                    break
    return out[:kept], counts[:kept]


@numba.njit(cache=True, nogil=True)
def clutter_obstacles(
    rng: np.random.Generator,
    n: int,
    bounds: tuple[float, float, float, float],
    pillar_share: float,
    pillar_radius: tuple[float, float],
    box_size: tuple[float, float],
    route: np.ndarray,
    clearance: float,
    tries: int,
) -> tuple[np.ndarray, np.ndarray]:
    """``n`` obstacles in the strip ``bounds`` (x0, x1, y0, y1, m), each a pillar (an octagon of
    radius from ``pillar_radius``) with probability ``pillar_share``, else a box of sides from
    ``box_size`` turned at random, inside the strip and ``clearance`` (m) off ``route``."""
    x0, x1, y0, y1 = bounds
    out = np.empty((n, PILLAR_SIDES, 2))
    counts = np.empty(n, dtype=np.int64)
    kept = 0
    for _ in range(n):
        for _try in range(tries):
            cx, cy = rng.uniform(x0, x1), rng.uniform(y0, y1)
            if rng.random() < pillar_share:
                radius = _draw(rng, pillar_radius[0], pillar_radius[1])
                k = PILLAR_SIDES
                regular_polygon_into(out[kept], cx, cy, radius, rng.uniform(0.0, math.pi / 4))
            else:
                hx = _draw(rng, box_size[0], box_size[1]) / 2
                hy = _draw(rng, box_size[0], box_size[1]) / 2
                k = 4
                box_into(out[kept, :4], cx, cy, hx, hy, rng.uniform(0.0, math.pi))
            poly = out[kept, :k]
            inside = polygon_inside_rect(poly, x0, x1, y0, y1)
            if inside and polygon_clear_of_route(poly, route, clearance):
                counts[kept] = k
                kept += 1
                break
    return out[:kept], counts[:kept]
