from pathlib import Path

import numpy as np
import pytest

from rlnav.world import (
    ROBOT_RADIUS_M,
    ConfigError,
    WorldGenerationError,
    check_passable,
    generate_world,
    known_families,
    load_family,
)
from rlnav.world.families import min_route_obstacle_distance
from rlnav.world.geometry import point_in_polygon

SEEDS_PER_SPLIT = 100


def test_known_families() -> None:
    assert set(known_families()) >= {"corridor", "office", "clutter", "mixed"}


@pytest.mark.parametrize("family", known_families())
def test_splits_are_disjoint(family) -> None:
    splits = load_family(family).splits
    seen: set[int] = set()
    for r in splits.values():
        assert seen.isdisjoint(range(r.start, min(r.stop, r.start + 1000)))
        assert all(
            not (r.start < o.stop and o.start < r.stop) for o in splits.values() if o is not r
        )
        seen |= set(range(r.start, r.start + 1000))


@pytest.mark.expensive
@pytest.mark.parametrize("split", ["train", "val", "test"])
@pytest.mark.parametrize("family", known_families())
def test_every_world_has_a_passable_route(family, split) -> None:
    """100 worlds per family and split: an exact geometric check and the grid planner."""
    config = load_family(family)
    for seed in list(config.splits[split])[:SEEDS_PER_SPLIT]:
        world = generate_world(config, seed)
        # exact: the centreline keeps the disc off every static edge ...
        assert min_route_obstacle_distance(world) > ROBOT_RADIUS_M, (family, seed)
        # ... and never runs through the inside of an obstacle
        for p in world.route.point_at(np.linspace(0, world.route.length, 60)):
            assert not any(point_in_polygon(p, poly) for poly in world.obstacles), (family, seed)
        verdict = check_passable(world)
        assert verdict.passable and verdict.connected, (family, seed, verdict)
        assert world.route.length > 3.0


def test_planner_detects_a_blocked_route() -> None:
    from dataclasses import replace

    from rlnav.world.world import box

    world = generate_world(load_family("corridor"), 7)
    mid = world.route.point_at(world.route.length / 2)
    blocked = replace(
        world,
        obstacles=(*world.obstacles, box(mid, (2.0, 2.0))),
        materials=np.append(world.materials, 0),
    )
    verdict = check_passable(blocked)
    assert not verdict.passable and not verdict.connected


def test_same_seed_same_world_other_seed_other_world() -> None:
    config = load_family("clutter")
    a, b, c = generate_world(config, 11), generate_world(config, 11), generate_world(config, 12)
    np.testing.assert_array_equal(a.edges, b.edges)
    assert a.edges.shape != c.edges.shape or not np.array_equal(a.edges, c.edges)


def test_moving_obstacles_cross_the_route() -> None:
    world = generate_world(load_family("corridor"), 3, moving_obstacles=2)
    assert len(world.moving) == 2
    for m in world.moving:
        span = np.linalg.norm(m.end - m.start)
        assert span > 0.3
        # it visits both ends of its patrol
        ts = np.linspace(0, 4 * span / m.speed, 400)
        pos = np.array([m.position(t) for t in ts])
        assert np.linalg.norm(pos - m.start, axis=1).min() < 0.05
        assert np.linalg.norm(pos - m.end, axis=1).min() < 0.05


def _yaml(tmp_path: Path, body: str) -> Path:
    path = tmp_path / "mine.yaml"
    path.write_text(body)
    return path


SPLITS = "splits: {train: [0, 10], val: [10, 20], test: [20, 30]}\n"


def test_misspelt_key_names_file_key_and_allowed(tmp_path) -> None:
    path = _yaml(tmp_path, "family: corridor\n" + SPLITS + "params: {widht_m: [1.2, 2.0]}\n")
    with pytest.raises(ConfigError) as exc:
        load_family(path)
    msg = str(exc.value)
    assert str(path) in msg and "params.widht_m" in msg and "did you mean 'width_m'" in msg
    assert "allowed:" in msg and "\n" not in msg


def test_out_of_range_value(tmp_path) -> None:
    path = _yaml(tmp_path, "family: office\n" + SPLITS + "params: {door_width_m: [0.3, 1.0]}\n")
    with pytest.raises(ConfigError, match=r"params.door_width_m.*out of range.*\[0.7, 3\]"):
        load_family(path)


@pytest.mark.parametrize(
    ("params", "pattern"),
    [
        ("{bends: 1.5}", "whole number"),
        ("{width_m: [2.0, 1.5]}", "low > high"),
        ("{width_m: wide}", "not valid"),
    ],
)
def test_bad_values(tmp_path, params, pattern) -> None:
    path = _yaml(tmp_path, "family: corridor\n" + SPLITS + f"params: {params}\n")
    with pytest.raises(ConfigError, match=pattern):
        load_family(path)


def test_overlapping_splits(tmp_path) -> None:
    path = _yaml(
        tmp_path,
        "family: clutter\nsplits: {train: [0, 10], val: [5, 20], test: [20, 30]}\nparams: {}\n",
    )
    with pytest.raises(ConfigError, match="overlap"):
        load_family(path)


def test_unknown_family_lists_known() -> None:
    with pytest.raises(ConfigError, match="known: building, clutter, corridor, mixed, office"):
        load_family("corridoor")


def test_unknown_top_level_key(tmp_path) -> None:
    path = _yaml(tmp_path, "family: clutter\n" + SPLITS + "parms: {}\n")
    with pytest.raises(ConfigError, match="'parms' is not allowed"):
        load_family(path)


def test_impossible_parameters_end_in_a_named_error(tmp_path) -> None:
    # Many sharp bends in short segments fold the corridor onto itself on every attempt.
    path = _yaml(
        tmp_path,
        "family: corridor\n"
        + SPLITS
        + "params: {bends: 6, bend_angle_deg: 90, segment_length_m: 2.0, width_m: 3.0}\n",
    )
    with pytest.raises(WorldGenerationError, match="attempts"):
        for seed in range(20):
            generate_world(load_family(path), seed)


def test_fast_obstacle_route_distance_equals_the_numpy_one() -> None:
    """World generation uses the compiled distance and its bounds; they must decide exactly
    as the vectorised definition does, or the same seed would give another world."""
    from rlnav.world.geometry import (
        polygon_clear_of_route,
        polygon_route_distance,
        polygon_route_distance_small,
    )

    rng = np.random.default_rng(0)
    for _ in range(2000):
        angles = np.sort(rng.uniform(0, 2 * np.pi, rng.integers(3, 9)))
        poly = rng.uniform(-3, 3, 2) + rng.uniform(0.1, 0.8) * np.stack(
            [np.cos(angles), np.sin(angles)], axis=1
        )
        route = np.cumsum(rng.uniform(-1.5, 1.5, (rng.integers(2, 12), 2)), axis=0)
        exact = polygon_route_distance(poly, route)
        assert polygon_route_distance_small(poly, route) == exact
        clearance = float(rng.uniform(0.0, 1.5))
        assert polygon_clear_of_route(poly, route, clearance) == (exact >= clearance)


def test_ray_hit_distances_known_answers() -> None:
    """The free distance that moving obstacles' spans and a flight's narrowest gap read: the
    nearest wall ahead, an edge's end included, inf past every wall or along one; a ray that
    starts on a wall meets it at 0 unless that is excluded, then the next one."""
    from rlnav.world.geometry import ray_hit_distances

    walls = np.array([[2.0, -1.0, 2.0, 1.0], [0.0, -1.0, 0.0, 1.0]])  # x = 2 and x = 0
    origins = np.array([[0.0, 0.0], [1.0, 0.5], [1.0, 1.0], [1.0, 0.0], [3.0, 0.0], [1.0, 1.5]])
    ahead = np.array([[1.0, 0.0], [-1.0, 0.0], [1.0, 0.0], [0.0, 1.0], [1.0, 0.0], [1.0, 0.0]])
    expected = [0.0, 1.0, 1.0, np.inf, np.inf, np.inf]
    assert ray_hit_distances(origins, ahead, walls).tolist() == expected
    beyond = ray_hit_distances(origins, ahead, walls, from_origin=False)
    assert beyond.tolist() == [2.0, *expected[1:]]
    assert ray_hit_distances(origins, ahead, np.zeros((0, 4))).tolist() == [np.inf] * 6


def test_world_fuzz_finds_no_start_in_an_obstacle_nor_an_impassable_route(capsys) -> None:
    """The CI share of `rlnav bench worlds` (10,000 resets per family, results/bench)."""
    from rlnav.cli import main

    assert main(["bench", "worlds", "--worlds", "60"]) == 0
    out = capsys.readouterr().out
    assert out.count(", 0 starts overlapping an obstacle, 0 impassable routes") == 4


def test_the_start_check_sees_a_disc_overlapping_or_inside_an_obstacle() -> None:
    import numpy as np

    from rlnav.sim.fuzz import start_clearance
    from rlnav.world.world import ROBOT_RADIUS_M

    world = generate_world(load_family("corridor"), 3)
    start = world.start_pose()
    assert start_clearance(world, start) > 0
    edge = world.edges[0]
    mid = (edge[:2] + edge[2:]) / 2
    assert start_clearance(world, np.array([*mid, 0.0])) == pytest.approx(-ROBOT_RADIUS_M)
    inside = world.obstacles[0].mean(axis=0)  # a wall box's centre
    assert start_clearance(world, np.array([*inside, 0.0])) < -ROBOT_RADIUS_M
