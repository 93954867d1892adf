"""The compiled pieces of world generation decide exactly as their plain definitions do.

World generation's shapes, rejection samplers and passability verdict run compiled or by a
shortcut; a seed must still give the world the plain definitions give (the golden digests in
test_world_digest.py hold whole worlds; these tests hold each piece, on inputs of every kind).
"""

import math
import zlib
from fractions import Fraction

import numpy as np
import pytest

from rlnav.world import families as F
from rlnav.world import load_family
from rlnav.world import passability as P
from rlnav.world.appearance import random_appearance
from rlnav.world.geometry import polygon_clear_of_route, polygon_inside_rect
from rlnav.world.passability import check_passable, is_passable
from rlnav.world.placement import clutter_obstacles, office_furniture
from rlnav.world.route import Route
from rlnav.world.world import World, box, regular_polygon, wall


def _fma(a: float, b: float, c: float) -> float:
    return float(Fraction(a) * Fraction(b) + Fraction(c))  # exact, rounded once


def test_box_is_the_fused_rotation_on_every_cpu() -> None:
    """Each box coordinate is fma(y, r1, x * r0) + centre rounded exactly so (what the Haswell
    BLAS kernel computed for ``local @ rotation``), whatever FMA unit the CPU has."""
    rng = np.random.default_rng(0)
    for _ in range(300):
        (cx, cy), (hx, hy) = rng.uniform(-9, 9, 2), rng.uniform(0.05, 1.0, 2)
        angle = float(rng.uniform(0, np.pi)) if rng.random() < 0.8 else 0.0
        got = box((cx, cy), (hx, hy), angle)
        c, s = math.cos(angle), math.sin(angle)
        corners = ((-hx, -hy), (hx, -hy), (hx, hy), (-hx, hy))
        want = [[_fma(y, -s, x * c) + cx, _fma(y, c, x * s) + cy] for x, y in corners]
        assert got.tolist() == want
    square = box((1.0, 2.0), (0.5, 0.25), 0.0)
    assert square.tolist() == [[0.5, 1.75], [1.5, 1.75], [1.5, 2.25], [0.5, 2.25]]


def test_wall_and_pillar_equal_their_plain_definitions() -> None:
    """Walls and pillars equal their definitions in plain floats and libm (the numpy forms
    they replaced, on the machines the results were made on: ``np.linalg.norm`` there is
    ``sqrt(x*x + y*y)``; another BLAS kernel rounds it otherwise, so it is not the reference)."""
    rng = np.random.default_rng(1)
    for _ in range(300):
        a, b = rng.uniform(-9, 9, 2), rng.uniform(-9, 9, 2)
        t, side = float(rng.uniform(0.05, 0.3)), float(rng.choice([-1.0, 0.0, 1.0]))
        dx, dy = float(b[0] - a[0]), float(b[1] - a[1])
        length = max(math.sqrt(dx * dx + dy * dy), 1e-12)
        n = np.array([-(b[1] - a[1]) / length, (b[0] - a[0]) / length])
        lo, hi = {0.0: (-0.5 * t, 0.5 * t), 1.0: (0.0, t), -1.0: (-t, 0.0)}[side]
        want = np.array([a + lo * n, b + lo * n, b + hi * n, a + hi * n])
        assert wall(a, b, t, side).tolist() == want.tolist()
        centre, radius, turn = rng.uniform(-9, 9, 2), float(rng.uniform(0.1, 0.4)), rng.random()
        angles = turn + np.arange(8) * 2 * np.pi / 8
        want = np.array([[math.cos(t), math.sin(t)] for t in angles]) * radius + centre
        assert regular_polygon(centre, radius, 8, turn).tolist() == want.tolist()


def _office_reference(rng, rooms, t, per_room, size, route, clearance, tries):
    # the Python loop the compiled sampler replaced, drawing with numpy's own calls
    kept = []
    for x0, x1, y0, y1 in rooms:
        for _ in range(int(rng.integers(per_room[0], per_room[1] + 1))):
            for _try in range(tries):
                half = (F._draw(rng, size) / 2, F._draw(rng, size) / 2)
                centre = (rng.uniform(x0, x1), rng.uniform(y0, y1))
                turned = float(rng.uniform(0, np.pi))
                poly = box(centre, half, float(rng.choice([0.0, turned])))
                inside = polygon_inside_rect(poly, x0 + t / 2, x1 - t / 2, y0 + t / 2, y1 - t / 2)
                if inside and polygon_clear_of_route(poly, route, clearance):
                    kept.append(poly)
                    break
    return kept


def _clutter_reference(rng, n, bounds, share, radius, size, route, clearance, tries):
    x0, x1, y0, y1 = bounds
    kept = []
    for _ in range(n):
        for _try in range(tries):
            centre = (rng.uniform(x0, x1), rng.uniform(y0, y1))
            if rng.random() < share:
                poly = regular_polygon(
                    centre, F._draw(rng, radius), 8, float(rng.uniform(0, np.pi / 4))
                )
            else:
                half = (F._draw(rng, size) / 2, F._draw(rng, size) / 2)
                poly = box(centre, half, float(rng.uniform(0, np.pi)))
            if polygon_inside_rect(poly, x0, x1, y0, y1) and polygon_clear_of_route(
                poly, route, clearance
            ):
                kept.append(poly)
                break
    return kept


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_compiled_samplers_draw_and_keep_what_the_python_loops_did(seed: int) -> None:
    """Same polygons in the same order, and the generator left in the same state (numba draws
    from the caller's numpy Generator with numpy's algorithms), for fixed and ranged sizes."""
    rooms = np.array([[0.0, 4.0, -2.0, 2.5], [4.0, 7.5, -1.0, 3.0], [7.5, 12.0, -3.0, 1.0]])
    route = np.array([[0.7, 0.0], [3.5, 0.5], [4.5, 0.5], [11.0, -1.0]])
    for size, per_room in (((0.4, 1.4), (1, 4)), ((0.6, 0.6), (2, 2)), ((0.3, 2.5), (0, 6))):
        a, b = np.random.default_rng([seed, 7]), np.random.default_rng([seed, 7])
        polys, counts = office_furniture(a, rooms, 0.1, per_room, size, route, 0.5, 40)
        want = _office_reference(b, rooms, 0.1, per_room, size, route, 0.5, 40)
        assert [p[:k].tolist() for p, k in zip(polys, counts, strict=True)] == [
            w.tolist() for w in want
        ]
        assert a.bit_generator.state == b.bit_generator.state
    bounds = (0.0, 14.0, -2.5, 2.5)
    for share, radius, size in ((0.5, (0.1, 0.35), (0.3, 1.0)), (1.0, (0.2, 0.2), (0.5, 0.5))):
        a, b = np.random.default_rng([seed, 8]), np.random.default_rng([seed, 8])
        args = (bounds, share, radius, size, route, 0.6, 40)
        polys, counts = clutter_obstacles(a, 25, *args)
        want = _clutter_reference(b, 25, *args)
        assert len(want) > 5
        assert [p[:k].tolist() for p, k in zip(polys, counts, strict=True)] == [
            w.tolist() for w in want
        ]
        assert a.bit_generator.state == b.bit_generator.state


def test_erosion_shortcut_gives_the_planners_verdict() -> None:
    """``is_passable`` (no distance transform) says what ``check_passable`` says, on drawn
    layouts before the passability check (so impassable ones too), for several disc sizes."""
    look = random_appearance(np.random.default_rng(0), True)
    verdicts = []
    for family in ("corridor", "office", "clutter", "building"):
        params, key = load_family(family).params, zlib.crc32(family.encode())
        for seed in range(12):
            try:
                layout = F.LAYOUTS[family](params, np.random.default_rng([seed, key, 0]))
            except F._Retry:
                continue
            world = World(
                family=family,
                seed=seed,
                obstacles=tuple(layout.obstacles),
                materials=np.array(layout.materials),
                route=Route(layout.route),
                ceiling_height=layout.ceiling_height,
                appearance=look,
            )
            for radius, resolution in ((0.26, 0.04), (0.45, 0.04), (0.7, 0.05)):
                verdict = check_passable(world, radius, resolution).passable
                assert is_passable(world, radius, resolution) == verdict
                verdicts.append(verdict)
    assert 0 < sum(verdicts) < len(verdicts)  # both answers were asked for


def test_a_route_of_safe_cells_is_connected_unless_a_diagonal_step_is_pinched(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """``is_passable`` skips the labelling when the route's cells join up on their own: each
    beside the one before, or diagonal to it with a safe cell between; a pinched diagonal (both
    cells between unsafe) or a jump says nothing, and the labelling decides."""
    safe = np.zeros((3, 4), np.uint8)
    safe[0, 0] = safe[1, 1] = safe[1, 2] = safe[2, 2] = 1
    r, c = np.array([0, 1, 1, 2, 2]), np.array([0, 1, 2, 2, 2])
    assert not P._chain_connected(safe, r, c)  # (0, 0) -> (1, 1): both (0, 1) and (1, 0) unsafe
    safe[1, 0] = 1
    assert P._chain_connected(safe, r, c)
    assert not P._chain_connected(safe, np.array([0, 2]), np.array([0, 0]))  # a jump
    assert P._chain_connected(safe, np.array([2]), np.array([2]))  # one cell
    # where the chain says nothing, the labelling gives the planner's verdict
    worlds = [F.generate_world(load_family(f), 3) for f in ("corridor", "building")]
    monkeypatch.setattr(P, "_chain_connected", lambda *args: False)
    for world in worlds:
        for radius in (0.26, 0.9):
            assert is_passable(world, radius) == check_passable(world, radius).passable
    assert all(is_passable(w) for w in worlds)  # generated passable, labelled passable
    assert not is_passable(worlds[1], 0.9)  # a building's 0.78 m doors stop a 1.8 m disc
