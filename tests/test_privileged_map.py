"""The privileged-state policy (issue 28): the ``map`` observation, the ``privileged-map``
backbone, and its PPO and BC runs loading through ``load_policy`` and flying in ``rlnav eval``."""

from __future__ import annotations

import json

import numpy as np
import pytest

from rlnav.cli import main
from rlnav.sim.clearance import MAP_CELL_M, MAP_CLIP_M, egocentric_map, map_offsets
from rlnav.sim.env import NavEnv
from rlnav.world import generate_world, load_family
from rlnav.world.geometry import point_in_polygon, point_segment_distance

from .conftest import free_poses


@pytest.mark.parametrize("family", ["corridor", "clutter"])
def test_the_map_is_the_clearance_of_each_pixels_point_robot_centred_heading_up(family) -> None:
    """Each pixel holds the distance from its point (the robot at the bottom centre, forward
    up the image, right to the right) to the nearest obstacle edge, clipped at 2 m, within the
    distance field's 4 cm raster; 0 inside an obstacle."""
    world = generate_world(load_family(family), 3)
    rng = np.random.default_rng(1)
    forward, right = map_offsets(64, 80)
    checked = 0
    for pose in free_poses(world, 3, rng):
        image = egocentric_map(world, pose, 64, 80)
        assert image.shape == (64, 80, 1) and image.dtype == np.float32
        c, s = np.cos(pose[2]), np.sin(pose[2])
        for i, j in zip(rng.integers(0, 64, 150), rng.integers(0, 80, 150), strict=True):
            p = pose[:2] + forward[i, j] * np.array([c, s]) + right[i, j] * np.array([s, -c])
            if any(point_in_polygon(p, poly) for poly in world.obstacles):
                assert image[i, j, 0] == 0.0
                continue
            xmin, ymin, xmax, ymax = world.bounds
            if not (xmin <= p[0] <= xmax and ymin <= p[1] <= ymax):
                continue
            edges = world.edges
            d = point_segment_distance(p[None], edges[:, :2], edges[:, 2:]).min()
            assert image[i, j, 0] == pytest.approx(min(d, MAP_CLIP_M), abs=0.08), (pose, i, j)
            checked += 1
    assert checked > 200
    assert forward[-1, 0] == pytest.approx(MAP_CELL_M / 2) and right[0, 40] > 0 > right[0, 39]


def test_a_mirrored_world_gives_the_mirrored_map() -> None:
    """The flip augmentation's premise: mirroring the world mirrors the map left to right."""
    world = generate_world(load_family("clutter"), 5)
    pose = free_poses(world, 1, np.random.default_rng(3))[0]
    c, s = np.cos(-pose[2]), np.sin(-pose[2])
    rot = np.array([[c, -s], [s, c]])
    local = world.transformed(rot, -rot @ pose[:2])
    a = egocentric_map(local, np.zeros(3), 64, 80)
    b = egocentric_map(local.mirrored(), np.zeros(3), 64, 80)
    # equal up to the distance field's 4 cm raster, which the mirror does not map onto itself
    diff = np.abs(b - a[:, ::-1])
    assert diff.max() <= 0.041 and diff.mean() < 0.02
    assert np.abs(b - a).mean() > 5 * diff.mean()  # and not merely symmetric


def test_the_env_observes_the_map_and_returns_it_in_info() -> None:
    env = NavEnv("corridor", obs_keys=["map"], goal=True, info_images=["map"])
    obs, info = env.reset(seed=0)
    assert env.observation_space["map"].shape == (64, 80, 1)
    expected = egocentric_map(env.world, env.pose, 64, 80)
    np.testing.assert_array_equal(obs["map"], expected)
    obs, _, _, _, info = env.step(2)
    np.testing.assert_array_equal(info["map"], obs["map"])
    assert env.observation_space.contains(obs)


@pytest.mark.expensive  # trains PPO and BC, records demos
def test_privileged_map_policies_train_load_and_fly_through_rlnav_eval(tmp_path) -> None:
    """PPO on the map from scratch and BC on demos recorded with it: each loads through
    ``load_policy`` and flies ``rlnav eval`` beside the expert."""
    from rlnav.runs import load_policy

    ppo, bc, demos = tmp_path / "ppo", tmp_path / "bc", tmp_path / "demos"
    assert main(["train", "--algo", "ppo", "--backbone", "privileged-map", "--out", str(ppo),
                 "--set", "total_timesteps=128", "--set", "n_steps=32", "--set", "batch_size=32",
                 "--set", "eval_freq=128", "--set", "eval_episodes=1", "--set", "vec_env=dummy",
                 "--set", "features_dim=16"]) == 0
    assert main(["data", "demos", "--family", "corridor", "--episodes", "2", "--images",
                 "rgb,map", "--out", str(demos)]) == 0
    assert main(["train", "--algo", "bc", "--backbone", "privileged-map", "--out", str(bc),
                 "--set", f"dataset={demos}", "--set", "steps=4", "--set", "eval_freq=4",
                 "--set", "eval_episodes=1", "--set", "features_dim=16",
                 "--set", "batch_size=8"]) == 0
    for run in (ppo, bc):
        policy = load_policy(run)
        assert "map" in policy.obs_keys and not policy.privileged
    out = tmp_path / "eval"
    assert main(["eval", str(ppo), str(bc), "expert", "--family", "corridor", "--episodes", "2",
                 "--out", str(out)]) == 0
    rows = json.loads((out / "summary.json").read_text())["summary"]
    assert {r["backbone"] for r in rows} >= {"privileged-map"}
    assert {r["algo"] for r in rows} == {"ppo", "bc", "expert"}
    assert all(r["episodes"] == 2 for r in rows)
