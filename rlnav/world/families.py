"""World families: each turns (parameters, random generator) into obstacles and a route.

A family overrides one generation hook (as MiniGrid's ``_gen_grid``); :func:`generate_world` owns
the rest: seeding, appearance, moving obstacles, the passability check and a bounded number of
attempts that ends in :class:`WorldGenerationError` rather than looping.
"""

from __future__ import annotations

import math
import zlib
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from rlnav.core.libm import norm2
from rlnav.world.appearance import FURNITURE_MATERIAL, WALL_MATERIAL, random_appearance
from rlnav.world.building import building_plan
from rlnav.world.config import (
    BuildingParams,
    ClutterParams,
    CorridorParams,
    FamilyConfig,
    MixedParams,
    OfficeParams,
    load_family,
)
from rlnav.world.geometry import (
    offset_polyline,
    point_segment_distance,
    polygon_route_distance_small,
    polyline_edges,
    ray_hit_distances,
    segment_set_distance,
)
from rlnav.world.passability import check_passable, is_passable
from rlnav.world.placement import clutter_obstacles, office_furniture
from rlnav.world.route import Route
from rlnav.world.world import (
    MovingObstacle,
    World,
    WorldGenerationError,
    box,
    wall,
)

MAX_ATTEMPTS = 8  # whole-world attempts before WorldGenerationError
MAX_PLACEMENT_TRIES = 40  # rejection-sampling tries per optional obstacle
END_MARGIN_M = 0.8  # free space between a route's end and the wall behind it
MOVING_HALF_SIZE_M = 0.2  # moving obstacles are boxes 0.4 m across


class _Retry(Exception):
    """This attempt drew an unusable layout; draw again (bounded by MAX_ATTEMPTS)."""


@dataclass
class Layout:
    """What a family hook returns: static polygons, their materials, route, ceiling height."""

    obstacles: list[np.ndarray]
    materials: list[int]
    route: np.ndarray
    ceiling_height: float

    def add(self, poly: np.ndarray, material: int = WALL_MATERIAL) -> None:
        self.obstacles.append(poly)
        self.materials.append(material)


def _draw(rng: np.random.Generator, spec: tuple[float, float]) -> float:
    return float(rng.uniform(spec[0], spec[1])) if spec[1] > spec[0] else float(spec[0])


def _add_kept(layout: Layout, polys: np.ndarray, counts: np.ndarray) -> None:
    # what the compiled samplers kept, as furniture, in the order they kept it
    for poly, k in zip(polys, counts.tolist(), strict=True):
        layout.add(poly[:k].copy(), FURNITURE_MATERIAL)


def _draw_int(rng: np.random.Generator, spec: tuple[float, float]) -> int:
    return int(rng.integers(int(spec[0]), int(spec[1]) + 1))


def corridor_layout(p: CorridorParams, rng: np.random.Generator) -> Layout:
    """A corridor of ``bends + 1`` straight segments with mitred walls and side alcoves."""
    width, t = _draw(rng, p.width_m), _draw(rng, p.wall_thickness_m)
    heading = 0.0
    pts: list[np.ndarray] = [np.zeros(2)]
    for i in range(_draw_int(rng, p.bends) + 1):
        if i > 0:
            heading += float(rng.choice([-1.0, 1.0])) * np.deg2rad(_draw(rng, p.bend_angle_deg))
        length = _draw(rng, p.segment_length_m)
        pts.append(pts[-1] + length * np.array([math.cos(heading), math.sin(heading)]))
    centre = np.array(pts)
    edges = polyline_edges(centre)
    for i in range(len(edges)):
        for j in range(i + 2, len(edges)):
            if segment_set_distance(edges[i : i + 1], edges[j : j + 1]) < width + 2 * t + 1.0:
                raise _Retry("corridor folds back onto itself")
    ext = centre.copy()
    d0 = (centre[1] - centre[0]) / norm2(centre[1] - centre[0])
    dn = (centre[-1] - centre[-2]) / norm2(centre[-1] - centre[-2])
    ext[0] -= END_MARGIN_M * d0
    ext[-1] += END_MARGIN_M * dn
    layout = Layout([], [], centre, _draw(rng, p.ceiling_height_m))
    left, right = offset_polyline(ext, width / 2), offset_polyline(ext, -width / 2)
    n_open = _draw_int(rng, p.side_openings)
    openings: dict[tuple[int, int], tuple[float, float]] = {}
    for _ in range(n_open):
        side, seg = int(rng.integers(2)), int(rng.integers(len(ext) - 1))
        boundary = left if side == 0 else right
        seg_len = norm2(boundary[seg + 1] - boundary[seg])
        g = _draw(rng, p.opening_width_m)
        lo, hi = 1.0 + g / 2, seg_len - 1.0 - g / 2
        if hi > lo and (side, seg) not in openings:
            openings[(side, seg)] = (float(rng.uniform(lo, hi)), g)
    for side, boundary, wall_side in ((0, left, 1.0), (1, right, -1.0)):
        for seg in range(len(boundary) - 1):
            a, b = boundary[seg], boundary[seg + 1]
            if (side, seg) not in openings:
                layout.add(wall(a, b, t, wall_side))
                continue
            u, g = openings[(side, seg)]
            d = (b - a) / norm2(b - a)
            p1, p2 = a + (u - g / 2) * d, a + (u + g / 2) * d
            layout.add(wall(a, p1, t, wall_side))
            layout.add(wall(p2, b, t, wall_side))
            n_out = wall_side * np.array([-d[1], d[0]])
            depth = _draw(rng, p.alcove_depth_m)
            q1, q2 = p1 + depth * n_out, p2 + depth * n_out
            alcove = [
                wall(p1, q1, t, wall_side),
                wall(p2, q2, t, -wall_side),
                wall(q1 - t * d, q2 + t * d, t, wall_side),
            ]
            for poly in alcove:
                if polygon_route_distance_small(poly, centre) < width / 2 - 0.05:
                    raise _Retry("an alcove reaches into another part of the corridor")
                layout.add(poly)
    layout.add(wall(right[0], left[0], t, 1.0))
    layout.add(wall(left[-1], right[-1], t, 1.0))
    return layout


def office_layout(p: OfficeParams, rng: np.random.Generator) -> Layout:
    """Rooms in a row, each joined to the next by a door, with furniture off the route."""
    n, t = _draw_int(rng, p.rooms), _draw(rng, p.wall_thickness_m)
    rooms: list[tuple[float, float, float, float]] = []  # x0, x1, y0, y1 of the wall lines
    doors: list[tuple[float, float, float]] = []  # x, y centre, width
    x = 0.0
    for k in range(n):
        wx, wy = _draw(rng, p.room_size_m), _draw(rng, p.room_size_m)
        door_w = _draw(rng, p.door_width_m)
        if k == 0:
            yc = 0.0
        else:
            py0, py1 = rooms[-1][2:]
            need = door_w + 2 * (t + 0.3)  # overlap that fits the door and its frame
            if need > min(wy, py1 - py0):
                raise _Retry("a room is too small for its door")
            yc = float(rng.uniform(py0 + need - wy / 2, py1 - need + wy / 2))
        room = (x, x + wx, yc - wy / 2, yc + wy / 2)
        if k > 0:
            lo = max(room[2], rooms[-1][2]) + t / 2 + 0.3 + door_w / 2
            hi = min(room[3], rooms[-1][3]) - t / 2 - 0.3 - door_w / 2
            if hi < lo:
                raise _Retry("rooms overlap too little for a door")
            doors.append((x, float(rng.uniform(lo, hi)), door_w))
        rooms.append(room)
        x += wx
    layout = Layout([], [], np.zeros((0, 2)), _draw(rng, p.ceiling_height_m))
    for x0, x1, y0, y1 in rooms:
        layout.add(wall((x0 - t / 2, y0), (x1 + t / 2, y0), t))
        layout.add(wall((x0 - t / 2, y1), (x1 + t / 2, y1), t))
    layout.add(wall((rooms[0][0], rooms[0][2]), (rooms[0][0], rooms[0][3]), t))
    layout.add(wall((rooms[-1][1], rooms[-1][2]), (rooms[-1][1], rooms[-1][3]), t))
    for k, (xd, yd, wd) in enumerate(doors):
        a, b = rooms[k], rooms[k + 1]
        ylo, yhi = min(a[2], b[2]), max(a[3], b[3])
        layout.add(wall((xd, ylo), (xd, yd - wd / 2), t))
        layout.add(wall((xd, yd + wd / 2), (xd, yhi), t))
    first, last = rooms[0], rooms[-1]
    route = [((first[0] + 0.7), (first[2] + first[3]) / 2)]
    for xd, yd, _ in doors:
        route += [(xd - 0.5, yd), (xd + 0.5, yd)]
    route.append((last[1] - 0.7, (last[2] + last[3]) / 2))
    layout.route = np.array(route)
    polys, counts = office_furniture(
        rng,
        np.array(rooms),
        t,
        (int(p.furniture_per_room[0]), int(p.furniture_per_room[1])),
        (float(p.furniture_size_m[0]), float(p.furniture_size_m[1])),
        layout.route,
        _draw(rng, p.route_clearance_m),
        MAX_PLACEMENT_TRIES,
    )
    _add_kept(layout, polys, counts)
    return layout


def clutter_layout(p: ClutterParams, rng: np.random.Generator) -> Layout:
    """A walled strip with a wandering route and pillars and boxes kept off it."""
    length, width = _draw(rng, p.length_m), _draw(rng, p.width_m)
    t, clearance = _draw(rng, p.wall_thickness_m), _draw(rng, p.route_clearance_m)
    x0, x1, y0, y1 = 0.0, length, -width / 2, width / 2
    layout = Layout([], [], np.zeros((0, 2)), _draw(rng, p.ceiling_height_m))
    for a, b in (
        ((x0, y0), (x1, y0)),
        ((x1, y0), (x1, y1)),
        ((x1, y1), (x0, y1)),
        ((x0, y1), (x0, y0)),
    ):
        layout.add(wall(a, b, t, -1.0))  # thickness outside the strip
    lateral = max(0.0, width / 2 - clearance - 0.2)
    xs = [1.0]
    while xs[-1] + p.waypoint_spacing_m[0] < length - 1.0:
        xs.append(min(xs[-1] + _draw(rng, p.waypoint_spacing_m), length - 1.0))
    if xs[-1] < length - 1.0:
        xs.append(length - 1.0)
    ys = np.concatenate([[0.0], rng.uniform(-lateral, lateral, len(xs) - 1)])
    layout.route = np.stack([np.array(xs), ys], axis=1)
    n_obstacles = round(_draw(rng, p.density_per_m2) * length * width)
    polys, counts = clutter_obstacles(
        rng,
        n_obstacles,
        (x0, x1, y0, y1),
        _draw(rng, p.pillar_fraction),
        (float(p.pillar_radius_m[0]), float(p.pillar_radius_m[1])),
        (float(p.box_size_m[0]), float(p.box_size_m[1])),
        layout.route,
        clearance,
        MAX_PLACEMENT_TRIES,
    )
    _add_kept(layout, polys, counts)
    return layout


def building_layout(p: BuildingParams, rng: np.random.Generator) -> Layout:
    """A floor of rooms and corridors (:mod:`rlnav.world.building`), with furniture in each
    room kept ``route_clearance_m`` off the paths from its doors to its centre."""
    walls, rooms, route, t = building_plan(p, rng, _draw, _draw_int)
    layout = Layout([], [], route, _draw(rng, p.ceiling_height_m))
    for poly in walls:
        layout.add(poly)
    clearance = _draw(rng, p.route_clearance_m)
    for room in rooms:
        paths = []
        for side, u, _w in room.doors:  # door -> inside it -> the centre, for every door
            on_wall, inside = room.door_points(side, u)
            paths += [on_wall, inside, room.centre]
        polys, counts = office_furniture(
            rng,
            np.array([[room.x0, room.x1, room.y0, room.y1]]),
            t,
            (int(p.furniture_per_room[0]), int(p.furniture_per_room[1])),
            (float(p.furniture_size_m[0]), float(p.furniture_size_m[1])),
            np.array(paths, dtype=np.float64),
            clearance,
            MAX_PLACEMENT_TRIES,
        )
        _add_kept(layout, polys, counts)
    return layout


LAYOUTS: dict[str, Callable[..., Layout]] = {
    "corridor": corridor_layout,
    "office": office_layout,
    "clutter": clutter_layout,
    "building": building_layout,
}


def place_moving_obstacles(
    world: World, n: int, rng: np.random.Generator
) -> tuple[MovingObstacle, ...]:
    """``n`` boxes that patrol across the route, each between the walls on either side."""
    route = world.route
    if n <= 0 or route.length < 4.0:
        return ()
    edges = world.edges
    out = []
    for s in np.sort(rng.uniform(3.0, route.length - 1.0, n)):
        centre, h = route.point_at(s), route.heading_at(float(s))
        normal = np.array([-math.sin(h), math.cos(h)])
        reach = [_free_distance(centre, sign * normal, edges) for sign in (1.0, -1.0)]
        span = [max(0.0, min(r - MOVING_HALF_SIZE_M - 0.05, 2.5)) for r in reach]
        out.append(
            MovingObstacle(
                shape=box((0.0, 0.0), (MOVING_HALF_SIZE_M, MOVING_HALF_SIZE_M)),
                start=centre + span[0] * normal,
                end=centre - span[1] * normal,
                speed=float(rng.uniform(0.3, 0.6)),
                phase=float(rng.random()),
            )
        )
    return tuple(out)


def _free_distance(origin: np.ndarray, direction: np.ndarray, edges: np.ndarray) -> float:
    """Distance from ``origin`` along ``direction`` to the first static edge (m), 10 if none."""
    t = ray_hit_distances(origin[None], direction[None], edges, from_origin=False)[0]
    return float(t) if np.isfinite(t) else 10.0


def generate_world(
    config: FamilyConfig, seed: int, textured: bool = True, moving_obstacles: int = 0
) -> World:
    """Generate the world of ``seed`` in a family, guaranteed passable by the robot disc.

    Args:
        config: the family, as :func:`rlnav.world.config.load_family` reads it.
        seed: world seed; the same seed gives the same world.
        textured: procedural textures (False: plain colours, as the paper's Gazebo test).
        moving_obstacles: boxes that patrol across the route.

    Raises:
        WorldGenerationError: no passable layout within MAX_ATTEMPTS attempts.
    """
    if seed < 0:
        raise ValueError(f"world seed must be >= 0, got {seed}")
    family, params = config.name, config.params
    # Streams: 0 layout, 1 appearance, 2 moving obstacles; the family's name is mixed in so
    # that the same seed gives unrelated worlds in different families.
    key = zlib.crc32(family.encode())
    rng = np.random.default_rng([seed, key, 0])
    if isinstance(params, MixedParams):
        names = ["corridor", "office", "clutter"]
        weights = np.array(
            [params.corridor_weight, params.office_weight, params.clutter_weight]
        )
        if weights.sum() <= 0:
            raise WorldGenerationError(f"{config.source}: every mixed weight is 0")
        family = names[int(rng.choice(3, p=weights / weights.sum()))]
        params = load_family(config.source.parent / f"{family}.yaml").params
    # Its own stream, so the same in every attempt: drawn once.
    appearance = random_appearance(np.random.default_rng([seed, key, 1]), textured)
    reason, blocked = "", None
    for _attempt in range(MAX_ATTEMPTS):
        try:
            layout = LAYOUTS[family](params, rng)
        except _Retry as exc:
            reason, blocked = str(exc), None
            continue
        world = World(
            family=family,
            seed=seed,
            obstacles=tuple(layout.obstacles),
            materials=np.array(layout.materials),
            route=Route(layout.route),
            ceiling_height=layout.ceiling_height,
            appearance=appearance,
        )
        if is_passable(world):
            if moving_obstacles <= 0:
                return world
            moving = place_moving_obstacles(
                world, moving_obstacles, np.random.default_rng([seed, key, 2])
            )
            return world.with_moving(moving)
        blocked = world
    if blocked is not None:  # the planner's numbers for the message, only now
        verdict = check_passable(blocked)
        reason = (
            f"the grid planner found no passage (route clearance "
            f"{verdict.min_route_clearance_m:.2f} m, connected={verdict.connected})"
        )
    raise WorldGenerationError(
        f"{config.source}: no passable {family} world for seed {seed} in {MAX_ATTEMPTS} "
        f"attempts; last reason: {reason}. Loosen the parameters (wider, fewer obstacles)."
    )


def min_route_obstacle_distance(world: World) -> float:
    """Exact smallest distance from the route's centreline to a static obstacle (m)."""
    edges = world.edges
    pts = world.route.point_at(np.linspace(0, world.route.length, 400))
    d = point_segment_distance(pts[:, None], edges[None, :, :2], edges[None, :, 2:])
    return float(d.min())
