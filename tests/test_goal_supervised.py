"""The route task for the supervised policy: datasets record the env's goal observation, the
label gains the cost label's goal term, and a classifier reads the goal beside the image."""

import shutil

import numpy as np
import pytest
import torch
from rich.console import Console

from rlnav.algos.supervised.config import load_config
from rlnav.algos.supervised.train import train_supervised
from rlnav.data.batch import to_batch
from rlnav.data.collect import CollectConfig, collect
from rlnav.data.format import DatasetError, FrameDataset
from rlnav.data.labels import goal_labels
from rlnav.eval.closed_loop import EvalSpec, PolicyKey, env_for
from rlnav.eval.offline import evaluate_run, predict_logits
from rlnav.eval.run import resolve
from rlnav.runs import load_policy
from rlnav.world import generate_world, load_family
from rlnav.world.geometry import point_segment_distance
from rlnav.world.route import GOAL_AHEAD_M

QUIET = Console(quiet=True)


@pytest.fixture(scope="module")
def goal_data(tmp_path_factory):
    root = tmp_path_factory.mktemp("goal")
    collect(
        CollectConfig("mixed", "train", 48, 0, window=3, frames_per_shard=24),
        root / "train",
        console=QUIET,
    )
    collect(CollectConfig("mixed", "val", 24, 1), root / "val", console=QUIET)
    return {"train": root / "train", "val": root / "val"}


def test_collected_goal_points_at_the_route_ahead(goal_data) -> None:
    """The stored (distance, bearing), laid out from the stored pose, lands on the route, no
    farther than the look-ahead plus the pose's lateral offset."""
    ds = FrameDataset.open(goal_data["train"])
    goal, pose, seeds = ds.field("goal"), ds.field("pose"), ds.field("world_seed")
    assert goal.shape == (48, 2) and goal.dtype == np.float32 and np.isfinite(goal).all()
    families = ds.families()
    for i in range(len(ds)):
        world = generate_world(load_family("mixed"), int(seeds[i]))
        assert world.family == families[ds.field("family")[i]]
        d, b = (float(v) for v in goal[i])
        x, y, h = (float(v) for v in pose[i])
        target = np.array([x + d * np.cos(h + b), y + d * np.sin(h + b)])
        pts = world.route.points
        on_route = point_segment_distance(target, pts[:-1], pts[1:]).min()
        assert on_route < 1e-3, (i, on_route)
        assert 0.0 <= d <= GOAL_AHEAD_M + CollectConfig.lateral_m + 1e-3  # less at the end


def test_goal_labels_known_answers_and_mirror_symmetry() -> None:
    rng = np.random.default_rng(0)
    costs = rng.uniform(0, 1, (200, 5)).astype(np.float32)
    bearing = rng.uniform(-1.0, 1.0, 200)
    np.testing.assert_array_equal(goal_labels(costs, bearing, 0.0), costs.argmin(1))
    # a goal far to the left (right) outweighs everything: the leftmost (rightmost) primitive
    assert (goal_labels(costs, np.full(200, 1.3), 1000.0) == 0).all()
    assert (goal_labels(costs, np.full(200, -1.3), 1000.0) == 4).all()
    # mirror: mirrored costs and negated bearings give the mirrored label
    np.testing.assert_array_equal(
        goal_labels(costs[:, ::-1], -bearing, 0.5), 4 - goal_labels(costs, bearing, 0.5)
    )


def test_flip_negates_the_goal_bearing_only() -> None:
    arrays = {
        "rgb": np.zeros((2, 4, 6, 3), np.uint8),
        "depth": np.ones((2, 4, 6), np.float32),
        "normal": np.zeros((2, 4, 6, 3), np.float32),
        "label": np.array([0, 1]),
        "goal": np.array([[2.0, 0.5], [1.5, -0.25]], np.float32),
    }
    obs, label = to_batch(arrays, np.array([True, False]))
    np.testing.assert_array_equal(obs["goal"].numpy(), [[2.0, -0.5], [1.5, -0.25]])
    np.testing.assert_array_equal(label.numpy(), [4, 1])
    assert arrays["goal"][0, 1] == 0.5  # the dataset's arrays are not changed


def test_datasets_made_before_the_goal_open_and_goal_training_names_what_is_missing(
    goal_data, tmp_path
) -> None:
    old = tmp_path / "old"
    shutil.copytree(goal_data["train"], old)
    for f in [*old.glob("shard-*/goal.npy"), *old.glob("shard-*/sha256")]:
        f.unlink()  # as written before the goal field (and the digests) existed
    ds = FrameDataset.open(old)
    assert not ds.has("goal") and len(ds) == 48
    cfg = _cfg(goal_data, train_data=str(old), goal=True, goal_weight=1.0)
    with pytest.raises(DatasetError, match=r"old: no 'goal' field, but goal=true"):
        train_supervised("direct-rgb", 0, tmp_path / "run", cfg, console=QUIET)
    with pytest.raises(Exception, match="set goal=true as well"):
        train_supervised(
            "direct-rgb", 0, tmp_path / "run2", _cfg(goal_data, goal_weight=1.0), console=QUIET
        )


def test_goal_classifier_trains_loads_reads_the_goal_and_flies(goal_data, tmp_path) -> None:
    cfg = _cfg(goal_data, goal=True, goal_weight=1.0)
    run = train_supervised("direct-rgb", 0, tmp_path / "run", cfg, console=QUIET)
    policy = load_policy(run)
    assert policy.obs_keys == ("rgb", "goal")
    key = resolve(str(run))[0]
    assert key == PolicyKey("supervised+goal", "direct-rgb", "none", 0, key.recipe)
    env = env_for(policy, EvalSpec("corridor", episodes=1))
    obs, info = env.reset(seed=0)
    assert set(obs) == {"rgb", "goal"}
    left, right = dict(obs), dict(obs)
    left["goal"] = np.array([2.0, 1.2], np.float32)
    right["goal"] = np.array([2.0, -1.2], np.float32)
    assert not torch.equal(policy.logits(left), policy.logits(right))  # it reads the goal
    assert 0 <= policy.act(obs, info) < 5
    result = evaluate_run(str(run), goal_data["val"], split="val")
    val = FrameDataset.open(goal_data["val"])
    pred = predict_logits(policy.model, val).argmax(1)
    expected = goal_labels(val.field("costs"), val.field("goal")[:, 1], 1.0)
    assert result["frames"] == 24 and result["accuracy"] == float((pred == expected).mean())


def _cfg(goal_data, **kw):
    return load_config(
        overrides={
            "epochs": 1,
            "batch_size": 16,
            "train_data": str(goal_data["train"]),
            "val_data": str(goal_data["val"]),
            "family": "mixed",
            "features_dim": 16,
            **kw,
        }
    )
