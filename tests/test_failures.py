"""Where episodes fail (rlnav.eval.failures): known answers on a hand-built world."""

from __future__ import annotations

import math

import numpy as np

from rlnav.eval.closed_loop import EpisodeRecord
from rlnav.eval.failures import (
    collision_cause,
    episode_cause,
    failure_rows,
    failures_figure,
    write_failures,
)
from rlnav.world.appearance import FURNITURE_MATERIAL, WALL_MATERIAL, random_appearance
from rlnav.world.route import Route
from rlnav.world.world import World, box

R = 0.255  # a contact: the robot's radius (0.26 m) less a little penetration


def _world() -> World:
    """A 2 m corridor (inner faces y = -1 and +1, x from 0 to 10), a cross wall at x = 5 with a
    0.9 m door at y = 0, a box at (2, 0.5) and an octagonal pillar at (7, 0.5)."""
    pillar = np.array([(7 + 0.2 * math.cos(k * math.pi / 4), 0.5 + 0.2 * math.sin(k * math.pi / 4))
                       for k in range(8)])
    polys = [
        box((5.0, -1.1), (5.0, 0.1)),
        box((5.0, 1.1), (5.0, 0.1)),
        box((5.0, -0.725), (0.1, 0.275)),  # from y = -1 up to the door's edge at -0.45
        box((5.0, 0.725), (0.1, 0.275)),
        box((2.0, 0.5), (0.2, 0.2)),
        pillar,
    ]
    materials = [WALL_MATERIAL] * 4 + [FURNITURE_MATERIAL] * 2
    return World(
        family="test", seed=0, obstacles=tuple(polys), materials=np.array(materials),
        route=Route(np.array([[0.5, 0.0], [9.5, 0.0]])), ceiling_height=2.5,
        appearance=random_appearance(np.random.default_rng(0)),
    )


def test_what_the_robot_touched_is_named() -> None:
    world = _world()
    d = R / math.sqrt(2)
    assert collision_cause(world, 3.0, -1.0 + R) == "wall face"
    assert collision_cause(world, 4.9 - d, -0.45 + d) == "wall corner"  # the door frame
    # where the cross wall meets the side wall the corner is inside a wall: a face, not a corner
    # (the cross wall is nearest, 0.025 m from its vertex on the side wall's face)
    assert collision_cause(world, 4.9 - 0.015, -1.0 + 0.025) == "wall face"
    assert collision_cause(world, 2.0, 0.3 - R) == "box"
    assert collision_cause(world, 7.0, 0.3 - R) == "pillar"
    assert collision_cause(world, 8.5, 0.0) == "moving obstacle"  # nothing static in reach


def _record(success: bool, collided: bool, end: tuple[float, float], progress: float,
            policy: str = "p", path: tuple[tuple[float, float], ...] = ()) -> EpisodeRecord:
    return EpisodeRecord(
        family="test", task="route", split="test", algo="a", backbone="b", fusion="none",
        train_seed=0, policy=policy, episode=0, world_seed=0, start_seed=0, success=success,
        collided=collided, route_progress=progress, spl=0.0, distance_m=1.0, steps=2,
        mean_clearance_m=0.5, min_clearance_m=0.3, latency_ms_median=1.0, latency_ms_p95=1.0,
        latencies_ms=[1.0], trajectory=[[0.5, 0.0], *map(list, path), list(end)],
    )


def test_failures_are_counted_by_cause_per_policy(tmp_path) -> None:
    world = _world()
    episodes = [
        _record(True, False, (9.5, 0.0), 1.0),
        _record(False, False, (3.0, 0.0), 0.3),  # neither success nor collision: timeout
        _record(False, True, (3.0, -1.0 + R), 0.2),
        _record(False, True, (2.0, 0.3 - R), 0.1),
        _record(False, True, (3.0, 1.0 - R), 0.4, policy="q"),
    ]
    assert episode_cause(episodes[0], world) is None
    assert episode_cause(episodes[1], world) == "timeout"
    rows = failure_rows(episodes, world_of=lambda family, seed: world)
    p, q = rows
    assert (p["policy"], p["episodes"], p["failures"]) == ("p", 4, 3)
    assert {c: n for c, n in p["causes"].items() if n} == {"timeout": 1, "wall face": 1, "box": 1}
    assert abs(p["progress_at_failure"] - 0.2) < 1e-12
    assert (q["failures"], q["causes"]["wall face"]) == (1, 1)
    assert p["progress_by_cause"] == {"wall face": [0.2], "box": [0.1], "timeout": [0.3]}
    assert failures_figure(rows, tmp_path / "all.png").is_file()
    assert write_failures([episodes[0]], tmp_path)["png"].is_file()  # no failure: still a figure


def test_a_timeout_off_the_route_or_turned_back_is_a_lost_route() -> None:
    """Known answers on the corridor's route (y = 0 from x = 0.5 to 9.5): ending 1.6 m beside
    it or 2.5 m behind the farthest point reached is ``lost route``; 1.4 m beside it, 1.5 m
    behind, or slow progress along it is ``timeout``."""
    world = _world()
    on_route = [(1.5, 0.0), (2.5, 0.0), (3.5, 0.0), (4.5, 0.0)]

    def cause(end: tuple[float, float], path=on_route) -> str | None:
        return episode_cause(_record(False, False, end, 0.3, path=tuple(path)), world)

    assert cause((4.5, 1.6)) == "lost route"  # off the route (the geometry is not checked)
    assert cause((4.5, 1.4)) == "timeout"
    assert cause((2.0, 0.0)) == "lost route"  # 2.5 m back from x = 4.5
    assert cause((3.0, 0.0)) == "timeout"  # 1.5 m back
    assert cause((1.0, 0.1), path=[(0.6, 0.0), (0.8, 0.1)]) == "timeout"  # slow, on the route


def test_a_stored_collision_is_flown_again_exactly_and_drawn(tmp_path) -> None:
    """The straight policy's first collided corridor test episode, flown again: the same
    trajectory to the millimetre, every decision straight, a frame per decision and one at
    the contact; the figure is written."""
    from rlnav.agents import reference_policy
    from rlnav.eval.closed_loop import EvalSpec, PolicyKey, evaluate_episodes
    from rlnav.eval.crashes import crash_figure, fly_again

    policy = reference_policy("straight")
    records = evaluate_episodes(policy, PolicyKey("straight"), EvalSpec("corridor", episodes=6),
                                range(6))
    record = next(r for r in records if r.collided)
    flight = fly_again(policy, record)
    assert flight.retraced and len(flight.actions) == record.steps
    assert set(flight.actions) == {2} and len(flight.rgb) == len(flight.depth) == record.steps + 1
    assert crash_figure(policy, record, flight, tmp_path / "crash.png", "straight").is_file()


def test_the_camera_view_is_in_colour_for_a_depth_only_env() -> None:
    """``view("camera")`` of an env observing depth alone drew the frame's unrendered (black)
    colour buffer."""
    from rlnav.sim.env import NavEnv

    depth_only, rgb = (NavEnv("corridor", obs_keys=[k], size=(16, 20)) for k in ("depth", "rgb"))
    depth_only.reset(seed=0)
    rgb.reset(seed=0)
    assert depth_only.frame.rgb.max() == 0  # its colour buffer is never rendered
    np.testing.assert_array_equal(depth_only.view("camera"), rgb.view("camera"))
