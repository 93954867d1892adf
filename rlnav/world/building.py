"""The ``building`` family: a floor of an office building, for long roam flights.

A grid of ``room_columns`` x ``room_rows`` rooms, with a corridor between every two columns and
every two rows of them: the corridors cross, form loops and end at the floor's outer wall (dead
ends). Each room opens onto ``doors_per_room`` of the corridors beside it (a room with one door
is a dead end too) and holds furniture kept off the paths from its doors to its centre, so every
room can be entered and left. The route (where a flight starts, what the privileged expert
follows) leaves a room by a door onto the outermost corridors and tours the loop they make,
round and round, for :data:`TOUR_M` metres: longer than any roam flight, so the expert shows
that 500 m can be flown in the world without a collision.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from rlnav.world.config import BuildingParams
from rlnav.world.world import wall

DOOR_APPROACH_M = 0.7  # a door's route point inside its room, off the wall line
TOUR_M = 600.0  # the route's least length: longer than a 1,000-step roam flight (500 m)
CORNER_MARGIN_M = 0.3  # wall kept between a door's frame and the room's corner


@dataclass(frozen=True)
class Room:
    """A room's wall lines (m) and its doors: (side, position along the side, width)."""

    x0: float
    x1: float
    y0: float
    y1: float
    doors: tuple[tuple[str, float, float], ...]

    @property
    def centre(self) -> tuple[float, float]:
        return ((self.x0 + self.x1) / 2, (self.y0 + self.y1) / 2)

    def door_points(self, side: str, u: float) -> tuple[tuple[float, float], tuple[float, float]]:
        """A door's point on the wall line and its approach point inside the room."""
        if side == "left":
            return (self.x0, self.y0 + u), (self.x0 + DOOR_APPROACH_M, self.y0 + u)
        if side == "right":
            return (self.x1, self.y0 + u), (self.x1 - DOOR_APPROACH_M, self.y0 + u)
        if side == "bottom":
            return (self.x0 + u, self.y0), (self.x0 + u, self.y0 + DOOR_APPROACH_M)
        return (self.x0 + u, self.y1), (self.x0 + u, self.y1 - DOOR_APPROACH_M)


def _length(dx: float, dy: float) -> float:
    # sqrt(x*x + y*y) in this order, correctly rounded on every CPU (math.hypot is the C
    # library's, which may pick another variant by CPU)
    return math.sqrt(dx * dx + dy * dy)


def _spans(sizes: list[float], gaps: list[float]) -> list[tuple[float, float]]:
    """Consecutive intervals of ``sizes`` separated by ``gaps`` (one fewer), from 0."""
    out, x = [], 0.0
    for k, size in enumerate(sizes):
        out.append((x, x + size))
        x += size + (gaps[k] if k < len(gaps) else 0.0)
    return out


def _side_wall(
    a: tuple[float, float], b: tuple[float, float], doors: list[tuple[float, float]], t: float
) -> list[np.ndarray]:
    """A straight wall from ``a`` to ``b`` (centred on the line, extended by t/2 at both
    ends to close the corners) with gaps at ``doors`` (position along it from ``a``, width)."""
    ax, ay = a
    length = _length(b[0] - a[0], b[1] - a[1])
    dx, dy = (b[0] - a[0]) / length, (b[1] - a[1]) / length
    cuts = [-t / 2]
    for u, width in sorted(doors):
        cuts += [u - width / 2, u + width / 2]
    cuts.append(length + t / 2)
    return [
        wall((ax + dx * s, ay + dy * s), (ax + dx * e, ay + dy * e), t)
        for s, e in zip(cuts[::2], cuts[1::2], strict=True)
    ]


def _turn(a: np.ndarray, b: np.ndarray, c: np.ndarray) -> float:
    """The cross product of a->b and b->c: 0 where b lies on a straight run."""
    return float((b[0] - a[0]) * (c[1] - b[1]) - (b[1] - a[1]) * (c[0] - b[0]))


Draw = Callable[[np.random.Generator, tuple[float, float]], float]


def building_plan(
    p: BuildingParams, rng: np.random.Generator, draw: Draw, draw_int: Draw
) -> tuple[list[np.ndarray], list[Room], np.ndarray, float]:
    """The floor's walls (polygons), its rooms and the route (m, 2), and the wall thickness.
    ``draw`` and ``draw_int`` are the families' range samplers (a value or a uniform draw)."""
    t = float(draw(rng, p.wall_thickness_m))
    nx, ny = int(draw_int(rng, p.room_columns)), int(draw_int(rng, p.room_rows))
    cols = _spans(
        [draw(rng, p.room_size_m) for _ in range(nx)],
        [draw(rng, p.corridor_width_m) for _ in range(nx - 1)],
    )
    rows = _spans(
        [draw(rng, p.room_size_m) for _ in range(ny)],
        [draw(rng, p.corridor_width_m) for _ in range(ny - 1)],
    )
    width, height = cols[-1][1], rows[-1][1]
    corridor_x = [(cols[i][1] + cols[i + 1][0]) / 2 for i in range(nx - 1)]  # centre lines
    corridor_y = [(rows[j][1] + rows[j + 1][0]) / 2 for j in range(ny - 1)]
    polys: list[np.ndarray] = []
    for a, b in (
        ((0, 0), (width, 0)),
        ((width, 0), (width, height)),
        ((width, height), (0, height)),
        ((0, height), (0, 0)),
    ):
        polys += _side_wall(a, b, [], t)  # the outer wall
    rooms: list[Room] = []
    for i, (x0, x1) in enumerate(cols):
        for j, (y0, y1) in enumerate(rows):
            open_sides = [  # the sides facing a corridor
                side
                for side, ok in (
                    ("left", i > 0),
                    ("right", i < nx - 1),
                    ("bottom", j > 0),
                    ("top", j < ny - 1),
                )
                if ok
            ]
            n_doors = min(int(draw_int(rng, p.doors_per_room)), len(open_sides))
            order = rng.permutation(len(open_sides))
            doors = []
            for k in order[:n_doors]:
                side = open_sides[int(k)]
                door_w = float(draw(rng, p.door_width_m))
                side_len = (y1 - y0) if side in ("left", "right") else (x1 - x0)
                margin = t + CORNER_MARGIN_M + door_w / 2
                u = (
                    float(rng.uniform(margin, side_len - margin))
                    if side_len > 2 * margin
                    else side_len / 2
                )
                doors.append((side, u, door_w))
            room = Room(x0, x1, y0, y1, tuple(doors))
            rooms.append(room)
            corners = {
                "left": ((x0, y0), (x0, y1)),
                "right": ((x1, y0), (x1, y1)),
                "bottom": ((x0, y0), (x1, y0)),
                "top": ((x0, y1), (x1, y1)),
            }
            for side in open_sides:  # sides on the outer wall are that wall
                cut = [(u, w) for s, u, w in doors if s == side]
                polys += _side_wall(*corners[side], cut, t)
    route = _route(rooms, corridor_x, corridor_y, rng)
    return polys, rooms, route, t


def _route(
    rooms: list[Room],
    corridor_x: list[float],
    corridor_y: list[float],
    rng: np.random.Generator,
) -> np.ndarray:
    """A tour of :data:`TOUR_M` or more: from a room drawn at random among those with a door
    onto the outermost corridors, out of that door, then round the loop those corridors make
    (in a direction drawn at random), again and again. (m, 2) points, corners only."""
    x0, x1, y0, y1 = corridor_x[0], corridor_x[-1], corridor_y[0], corridor_y[-1]
    starts = []
    for r, room in enumerate(rooms):
        for side, u, _w in room.doors:
            on_wall, inside = room.door_points(side, u)
            if side in ("left", "right"):
                hall_x = min(corridor_x, key=lambda x: abs(x - on_wall[0]))
                if hall_x in (x0, x1):
                    starts.append((r, on_wall, inside, (hall_x, on_wall[1])))
            else:
                hall_y = min(corridor_y, key=lambda y: abs(y - on_wall[1]))
                if hall_y in (y0, y1):
                    starts.append((r, on_wall, inside, (on_wall[0], hall_y)))
    r, on_wall, inside, hall = starts[int(rng.integers(len(starts)))]
    # onto the loop along the door's corridor, then corner to corner
    entry = (min(max(hall[0], x0), x1), min(max(hall[1], y0), y1))
    corners = [(x0, y0), (x1, y0), (x1, y1), (x0, y1)]
    if rng.integers(2) == 1:
        corners.reverse()
    # the corner the tour heads for first: the end of the loop side the entry lies on
    sides = list(zip(corners, corners[1:] + corners[:1], strict=True))
    k = next(i for i, (a, b) in enumerate(sides) if _on_segment(entry, a, b) and entry != b)
    points = [rooms[r].centre, inside, on_wall, hall, entry]
    length = 0.0
    while length < TOUR_M:
        k = (k + 1) % 4
        length += _length(corners[k][0] - points[-1][0], corners[k][1] - points[-1][1])
        points.append(corners[k])
    out = np.array(points, dtype=np.float64)
    step = np.diff(out, axis=0)
    keep = np.concatenate([[True], (step[:, 0] != 0) | (step[:, 1] != 0)])  # no repeated point
    out = out[keep]
    corner = (
        [0]
        + [k for k in range(1, len(out) - 1) if abs(_turn(out[k - 1], out[k], out[k + 1])) > 1e-9]
        + [len(out) - 1]
    )
    return out[corner]


def _on_segment(p: tuple[float, float], a: tuple[float, float], b: tuple[float, float]) -> bool:
    """Whether ``p`` lies on the axis-aligned segment a-b."""
    return (min(a[0], b[0]) <= p[0] <= max(a[0], b[0])) and (
        min(a[1], b[1]) <= p[1] <= max(a[1], b[1])
    )
