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


def test_a_map_collection_stores_the_envs_map_at_each_frame_and_mirrors_it(tmp_path) -> None:
    """``rlnav data collect --map`` stores each frame's map as the env computes it there (the
    stored pose is float32, hence the tolerance of the 4 cm raster); a flip mirrors it with
    the image. Without ``--map`` no map is stored and meta.json records the settings as it
    did before the option (a dataset's settings, and a suite's folder hash, unchanged)."""
    from rlnav.data.batch import to_batch
    from rlnav.data.format import FrameDataset

    plain, mapped = tmp_path / "plain", tmp_path / "mapped"
    for out, extra in ((plain, []), (mapped, ["--map"])):
        assert main(["data", "collect", "--family", "clutter", "--split", "train", "--frames",
                     "12", "--seed", "4", "--size", "32x40", "--out", str(out), *extra]) == 0
    ds, bare = FrameDataset.open(mapped), FrameDataset.open(plain)
    assert ds.has("map") and not bare.has("map")
    assert "map" not in bare.meta["collect"] and ds.meta["collect"]["map"] is True
    assert ds.meta["command"].endswith(" --map")
    arrays = ds.take(np.arange(12), ("map", "pose", "world_seed", "rgb", "depth", "normal",
                                     "label"))
    np.testing.assert_array_equal(arrays["rgb"], bare.take(np.arange(12), ("rgb",))["rgb"])
    family = load_family("clutter")
    for stored, pose, seed in zip(arrays["map"], arrays["pose"], arrays["world_seed"],
                                  strict=True):
        expected = egocentric_map(generate_world(family, int(seed)), pose.astype(float), 32, 40)
        assert stored.shape == (32, 40, 1) and np.abs(stored - expected).mean() < 1e-3
    obs, _ = to_batch(arrays, np.arange(12) % 2 == 0)
    np.testing.assert_array_equal(obs["map"][0].numpy(), arrays["map"][0][:, ::-1])
    np.testing.assert_array_equal(obs["map"][1].numpy(), arrays["map"][1])


@pytest.mark.expensive  # collects two small datasets and trains
def test_a_supervised_privileged_map_run_trains_loads_and_flies(tmp_path, capsys) -> None:
    """``rlnav train --algo supervised --backbone privileged-map`` collects its datasets with
    the map, trains, loads through ``load_policy`` and flies ``rlnav eval``; handed a dataset
    without the map it stops with one line naming the dataset and the field."""
    from rlnav.runs import load_policy

    run, plain = tmp_path / "run", tmp_path / "plain"
    tiny = ["--set", "epochs=1", "--set", "batch_size=16", "--set", "features_dim=16",
            "--set", "train_frames=32", "--set", "val_frames=16", "--set", "family=corridor"]
    assert main(["train", "--algo", "supervised", "--backbone", "privileged-map", "--out",
                 str(run), "--set", f"train_data={tmp_path / 'train'}",
                 "--set", f"val_data={tmp_path / 'val'}", *tiny]) == 0
    assert json.loads((tmp_path / "train" / "meta.json").read_text())["collect"]["map"]
    policy = load_policy(run)
    assert policy.obs_keys == ("map",) and not policy.privileged
    out = tmp_path / "eval"
    assert main(["eval", str(run), "--family", "corridor", "--episodes", "2",
                 "--out", str(out)]) == 0
    rows = json.loads((out / "summary.json").read_text())["summary"]
    assert [(r["algo"], r["backbone"], r["episodes"]) for r in rows] == [
        ("supervised", "privileged-map", 2)]
    assert main(["data", "collect", "--family", "corridor", "--split", "train", "--frames", "16",
                 "--out", str(plain)]) == 0
    capsys.readouterr()
    assert main(["train", "--algo", "supervised", "--backbone", "privileged-map", "--out",
                 str(tmp_path / "refused"), "--set", f"train_data={plain}",
                 "--set", f"val_data={tmp_path / 'val'}", *tiny]) != 0
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and str(plain) in err[0] and "'map'" in err[0] and "--map" in err[0]


def test_a_suite_collects_the_map_only_for_the_backbone_that_reads_it(tmp_path) -> None:
    """A supervised grid of two-stage and privileged-map: privileged-map's datasets are
    collected with ``--map``, two-stage's are the folders a suite without it would use."""
    from rlnav.suite.plan import resolve
    from rlnav.suite.spec import load_suite

    def plan(backbones: str):
        path = tmp_path / backbones.replace(",", "-").replace(" ", "") / "suite.yaml"
        path.parent.mkdir()
        path.write_text(f"""name: maps
runs:
  - algo: supervised
    backbones: [{backbones}]
    seeds: [0]
    set: {{epochs: 1, train_frames: 32, val_frames: 16, family: corridor}}
evaluate: {{families: [corridor], episodes: 2}}
""")
        return resolve(load_suite(path), tmp_path / "work")

    both, alone = plan("two-stage, privileged-map"), plan("two-stage")
    data = {u.label: u for u in both.units if u.kind == "data"}
    assert sorted(data) == ["data corridor train 32", "data corridor train 32 +map",
                            "data corridor val 16", "data corridor val 16 +map"]
    assert all(("--map" in u.argv) == u.label.endswith("+map") for u in data.values())
    assert {u.folder for u in alone.units if u.kind == "data"} == {
        u.folder for u in data.values() if "--map" not in u.argv}
    runs = {u.backbone: u for u in both.runs}
    assert all(d.folder in runs["privileged-map"].needs for d in data.values()
               if "--map" in d.argv)
