"""The ``building`` family, roam flights as the paper flew them, and the flight table (issue 27)."""

from __future__ import annotations

import json

import numpy as np
import pytest
from rich.console import Console

from rlnav.cli import main
from rlnav.eval.closed_loop import EpisodeRecord
from rlnav.eval.flight import (
    coverage_m2,
    flight_metrics,
    flight_rows,
    narrowest_gap,
)
from rlnav.sim.env import NavEnv
from rlnav.world.appearance import random_appearance
from rlnav.world.building import TOUR_M, building_plan
from rlnav.world.config import load_family
from rlnav.world.families import _draw, _draw_int, generate_world
from rlnav.world.passability import check_passable
from rlnav.world.route import Route
from rlnav.world.world import World, box

QUIET = Console(quiet=True)


@pytest.mark.parametrize("split", ["train", "val", "test"])
def test_building_worlds_are_large_passable_and_the_same_under_a_seed(split) -> None:
    config = load_family("building")
    for seed in list(config.splits[split])[:3]:
        world = generate_world(config, seed)
        again = generate_world(config, seed)
        assert len(world.obstacles) == len(again.obstacles) > 40
        assert all(np.array_equal(a, b) for a, b in zip(world.obstacles, again.obstacles,
                                                        strict=True))
        np.testing.assert_array_equal(world.route.points, again.route.points)
        xmin, ymin, xmax, ymax = world.bounds
        assert min(xmax - xmin, ymax - ymin) > 13.5 and max(xmax - xmin, ymax - ymin) > 15.0
        verdict = check_passable(world)
        assert verdict.passable and verdict.min_route_clearance_m > 0
        assert world.route.length >= TOUR_M  # longer than a 1,000-step flight
        # the tour goes round a loop of corridors: its corners come back
        corners = [tuple(p) for p in world.route.points.round(6)]
        assert len(set(corners)) < len(corners)


def test_a_building_has_rooms_with_doors_from_0_78_m_and_dead_ends() -> None:
    config = load_family("building")
    p = config.params
    widths, one_door = [], 0
    for seed in range(20):
        _, rooms, _, _ = building_plan(p, np.random.default_rng(seed), _draw, _draw_int)
        assert len(rooms) >= 9
        widths += [w for room in rooms for _, _, w in room.doors]
        one_door += sum(len(room.doors) == 1 for room in rooms)
        assert all(len(room.doors) >= 1 for room in rooms)
    assert 0.78 <= min(widths) < 0.85 and max(widths) <= 1.2
    assert one_door > 0  # rooms with one door: dead ends


def test_a_building_too_small_for_a_corridor_loop_is_refused_in_one_line(tmp_path) -> None:
    from rlnav.world.config import ConfigError

    path = tmp_path / "small.yaml"
    path.write_text("family: building\nsplits: {train: [0, 10], val: [10, 20], test: [20, 30]}\n"
                    "params: {room_columns: 2}\n")
    said = r"small.yaml: key 'params.room_columns' = 2 is out of range.*within \[3, 8\]"
    with pytest.raises(ConfigError, match=said):
        load_family(str(path))


def test_the_textureless_building_is_the_same_floor_in_plain_colours() -> None:
    config = load_family("building")
    seed = config.splits["test"].start
    plain, textured = generate_world(config, seed, textured=False), generate_world(config, seed)
    assert all(np.array_equal(a, b) for a, b in zip(plain.obstacles, textured.obstacles,
                                                    strict=True))
    assert plain.appearance.contrast.max() == 0 < textured.appearance.contrast.max()


def _open_room_family(tmp_path) -> str:
    """A building of big empty rooms: a flight that circles in one meets nothing."""
    path = tmp_path / "open.yaml"
    path.write_text("""family: building
splits: {train: [0, 10], val: [10, 20], test: [20, 30]}
params: {room_columns: 3, room_rows: 3, room_size_m: 11.0, furniture_per_room: 0,
         doors_per_room: 1}
""")
    return str(path)


def test_roam_in_a_building_flies_to_its_limit_unless_a_collision_ends_it(tmp_path) -> None:
    env = NavEnv(_open_room_family(tmp_path), split="test", task="roam", size=(16, 20))
    env.reset(seed=0)
    steps, info, done = 0, {}, False
    while not done:  # always the hardest left turn: a circle 2.6 m across inside the room
        _, _, terminated, truncated, info = env.step(0)
        steps += 1
        done = terminated or truncated
    assert (steps, terminated, truncated, info["is_success"]) == (1000, False, True, True)
    # straight ahead meets a wall long before the limit: the first collision ends the flight
    env = NavEnv("building", split="test", task="roam", size=(16, 20))
    env.reset(seed=0)
    steps = 0
    while steps < 1000:
        _, _, terminated, truncated, info = env.step(2)
        steps += 1
        if terminated or truncated:
            break
    assert terminated and not truncated and steps < 100 and info["collided"]
    # the other families keep their short, closed flights
    env = NavEnv("corridor", split="test", task="roam", size=(16, 20))
    env.reset(seed=0)
    assert env._max_steps == 60


def _record(trajectory, distance, success, collided, clearances=(0.5, 0.3), policy="p",
            world_seed=0, train_seed=0) -> EpisodeRecord:
    return EpisodeRecord(
        family="test", task="roam", split="test", algo="a", backbone="b", fusion="none",
        train_seed=train_seed, policy=policy, episode=world_seed, world_seed=world_seed,
        start_seed=world_seed, success=success, collided=collided, route_progress=0.0, spl=0.0,
        distance_m=distance, steps=len(trajectory) - 1, mean_clearance_m=float(np.mean(clearances)),
        min_clearance_m=float(np.min(clearances)), latency_ms_median=1.0, latency_ms_p95=1.0,
        latencies_ms=[1.0, 2.0, 3.0], trajectory=[list(map(float, p)) for p in trajectory],
    )


def _corridor_with_a_door() -> World:
    """Walls whose inner faces are y = -1 and y = +1 (a 2 m corridor) from x = 0 to 10, and a
    wall across it at x = 5 (0.2 m thick) with a 0.9 m door centred on y = 0."""
    walls = [
        box((5.0, -1.1), (5.0, 0.1)),
        box((5.0, 1.1), (5.0, 0.1)),
        box((5.0, -0.725), (0.1, 0.275)),  # from y = -1 up to the door at -0.45
        box((5.0, 0.725), (0.1, 0.275)),   # from the door at +0.45 up to y = +1
    ]
    return World(
        family="test", seed=0, obstacles=tuple(walls), materials=np.zeros(4, int),
        route=Route(np.array([[0.5, 0.0], [9.5, 0.0]])), ceiling_height=2.5,
        appearance=random_appearance(np.random.default_rng(0)),
    )


def test_flight_metrics_of_scripted_flights_are_the_hand_computed_ones() -> None:
    world = _corridor_with_a_door()
    before = [(0.5, 0.0), (1.0, 0.0), (1.5, 0.0), (2.0, 0.0), (2.5, 0.0)]
    assert narrowest_gap(world, np.array(before)) == pytest.approx(2.0)  # the corridor
    through = [(4.0, 0.0), (4.5, 0.0), (5.0, 0.0), (5.5, 0.0), (6.0, 0.0)]
    assert narrowest_gap(world, np.array(through)) == pytest.approx(0.9)  # the door
    # cells of 1 m crossed: x in [0.5, 2.5] at y = 0.0 -> cells (0..2, 0): 3 m^2
    assert coverage_m2(np.array(before)) == 3.0
    assert coverage_m2(np.array([(0.5, 0.5), (0.5, 0.5)])) == 1.0  # a flight that never moved
    m = flight_metrics(_record(through, 2.0, True, False), world)
    assert m == pytest.approx({"distance_m": 2.0, "hit_limit": 1.0, "mean_clearance_m": 0.4,
                               "min_clearance_m": 0.3, "narrowest_gap_m": 0.9,
                               "coverage_m2": 3.0})


def test_the_flight_table_is_the_mean_over_flights_with_its_interval() -> None:
    world = _corridor_with_a_door()
    worlds = {("test", 0): world, ("test", 1): world}
    flights = [
        _record([(0.5, 0.0), (2.5, 0.0)], 2.0, False, True, policy="short", world_seed=0),
        _record([(0.5, 0.0), (6.5, 0.0)], 6.0, False, True, policy="short", world_seed=1),
        _record([(4.0, 0.0), (6.0, 0.0)], 500.0, True, False, policy="long", world_seed=0),
        _record([(4.0, 0.0), (6.0, 0.0)], 500.0, True, False, policy="long", world_seed=1),
    ]
    rows = flight_rows(flights, worlds, n_boot=200)
    assert [r["policy"] for r in rows] == ["long", "short"]  # ranked by distance
    long, short = rows
    assert long["distance_m"] == [500.0, 500.0, 500.0] and long["hit_limit"][0] == 1.0
    assert short["distance_m"][0] == 4.0 and short["distance_m"][1] <= 4.0 <= short["distance_m"][2]
    assert (short["median_distance_m"], short["longest_m"]) == (4.0, 6.0)
    assert short["narrowest_passed_m"] == pytest.approx(0.9)  # the second flight passed the door
    assert short["narrowest_gap_m"][0] == pytest.approx((2.0 + 0.9) / 2)
    with pytest.raises(ValueError, match="flights are roam episodes"):
        flight_rows([_record([(0, 0), (1, 0)], 1.0, False, True).__class__(
            **{**flights[0].to_json(), "task": "route"})], worlds)


@pytest.mark.expensive
def test_rlnav_flight_writes_the_table_and_figure_of_a_roam_suite(tmp_path) -> None:
    results = tmp_path / "results"
    results.mkdir()
    (results / "suite.yaml").write_text("""name: tinyflight
references: [straight, route-follower]
evaluate: {families: [building], task: roam, episodes: 2}
""")
    assert main(["suite", str(results / "suite.yaml"), "--work", str(tmp_path / "work")]) == 0
    assert main(["flight", str(results)]) == 0
    table = (results / "flight.md").read_text()
    assert "| paper: two-stage, willowgarage | - | 264.8 |" in table
    rows = json.loads((results / "flight.json").read_text())["rows"]
    assert {r["policy"] for r in rows} == {"straight", "route-follower"}
    assert all(r["flights"] == 2 and r["distance_m"][0] < 500 for r in rows)
    assert (results / "flights.png").stat().st_size > 10_000
    assert (results / "flight.csv").read_text().startswith("family,policy,flights,distance_m,")


def test_rlnav_flight_of_a_route_suite_is_one_line(tmp_path, capsys) -> None:
    results = tmp_path / "route"
    results.mkdir()
    (results / "plan.json").write_text(json.dumps(
        {"protocol": {"task": "route", "episodes": 1}, "specs": {}, "policies": []}))
    assert main(["flight", str(results)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "flew the route task; the flight table is of roam flights" in err[0]
