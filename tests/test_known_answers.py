"""Known answers for what the rest of the suite let pass: each test here fails on a plausible
mistake (a sign, a dropped term, a reversed sort, a rotation the wrong way, an id reused)."""

from dataclasses import replace

import gymnasium as gym
import numpy as np
import pytest
import torch
from rich.console import Console

from rlnav.data.collect import CollectConfig, collect
from rlnav.data.format import DatasetError, FrameDataset
from rlnav.data.truth import primitive_safety
from rlnav.eval.offline import classification_metrics
from rlnav.perception.losses import scale_invariant_depth_loss
from rlnav.sim.camera import Camera, CameraSpec, Scene
from rlnav.sim.env import NavEnv
from rlnav.sim.primitives import DEFAULT_PRIMITIVES, Primitive, max_dispersion_set
from rlnav.world import ConfigError, generate_world, load_family
from rlnav.world.world import regular_polygon

from .conftest import free_poses

QUIET = Console(quiet=True)


@pytest.mark.parametrize("family", ["corridor", "office"])
def test_depth_and_normals_do_not_depend_on_rendering_rgb(family) -> None:
    """The render path without RGB gives the same depth and normals, floor facing up."""
    spec = CameraSpec(height=48, width=64)
    cam = Camera(spec)
    world = generate_world(load_family(family), 1)
    scene = Scene(world)
    _, ys = spec.ray_slopes()
    n_floor = 0
    for pose in free_poses(world, 8, np.random.default_rng(0)):
        with_rgb = cam.render(scene, pose, rgb=True)
        depth, normal = with_rgb.depth.copy(), with_rgb.normal.copy()
        without = cam.render(scene, pose, rgb=False)
        np.testing.assert_array_equal(without.depth, depth)
        np.testing.assert_array_equal(without.normal, normal)
        floor = (ys[:, None] > 0) & np.isclose(without.depth, spec.mount_height_m / ys[:, None])
        n_floor += int(floor.sum())
        assert (without.normal[floor] == np.array([0.0, -1.0, 0.0], np.float32)).all()
    assert n_floor > 0


def test_depth_loss_counts_vertical_gradients() -> None:
    """d varies down the rows only: the loss is mse - scale + the vertical gradient term."""
    true = torch.ones(1, 3, 2)
    d = torch.tensor([0.0, 0.5, 2.0])[None, :, None].expand(1, 3, 2)  # rows 0, 0.5, 2
    loss = float(scale_invariant_depth_loss(d.clone(), true))
    n = 6
    mse = (2 * (0.0 + 0.25 + 4.0)) / n
    scale = (2 * (0.0 + 0.5 + 2.0)) ** 2 / (2 * n**2)
    vertical = 2 * (0.5**2 + 1.5**2) / n  # two columns, two row differences each
    assert loss == pytest.approx(mse - scale + vertical, rel=1e-6)
    # and horizontally (the transpose) the same value
    loss_t = float(scale_invariant_depth_loss(d.transpose(1, 2).clone(), true.transpose(1, 2)))
    assert loss_t == pytest.approx(loss, rel=1e-6)


class _Frames:
    """Labelled frames in memory, read like a FrameDataset's fields."""

    def __init__(self, **fields: np.ndarray) -> None:
        self.fields = fields

    def field(self, name: str) -> np.ndarray:
        return self.fields[name]


def test_top2_accuracy_uses_the_two_cheapest_primitives() -> None:
    costs = np.array(
        [
            [0.1, 0.2, 5.0, 6.0, 7.0],  # cheapest 0 then 1
            [9.0, 8.0, 0.3, 0.0, 7.0],  # cheapest 3 then 2
            [1.0, 2.0, 3.0, 4.0, 0.5],  # cheapest 4 then 0
        ],
        np.float32,
    )
    frames = _Frames(
        label=costs.argmin(1),
        costs=costs,
        safe=np.ones((3, 5), bool),
        safe2m=np.ones((3, 5), bool),
        window=np.arange(3),  # each frame its own flight
    )
    second = np.array([1, 2, 0])
    costliest = costs.argmax(1)
    assert classification_metrics(second, frames)["top2_accuracy"] == 1.0
    assert classification_metrics(second, frames)["accuracy"] == 0.0
    assert classification_metrics(costliest, frames)["top2_accuracy"] == 0.0


@pytest.mark.parametrize("heading", [np.pi / 2, -2.0, 2.8])
def test_safety_turns_primitives_with_the_robot(heading) -> None:
    """A pillar on the left turn's path, whatever the heading: only the leftward ones hit it."""
    base = generate_world(load_family("clutter"), 0)
    pose = np.array([1.0, -2.0, heading])
    point = DEFAULT_PRIMITIVES.pose_at(Primitive.LEFT_TURN, 1.6)[:2]  # robot frame
    c, s = np.cos(heading), np.sin(heading)
    where = pose[:2] + np.array([c * point[0] - s * point[1], s * point[0] + c * point[1]])
    pillar = regular_polygon(where, 0.15)
    world = replace(base, obstacles=(pillar,), materials=np.zeros(1))
    safe, _ = primitive_safety(world, pose, DEFAULT_PRIMITIVES)
    assert not safe[Primitive.LEFT_TURN]
    assert safe[Primitive.STRAIGHT] and safe[Primitive.RIGHT_FORWARD] and safe[Primitive.RIGHT_TURN]
    # the mirror image of the world about the robot's axis blocks the right turn instead
    mirror_where = pose[:2] + np.array([c * point[0] + s * point[1], s * point[0] - c * point[1]])
    mirrored = replace(base, obstacles=(regular_polygon(mirror_where, 0.15),), materials=[0])
    safe_m, _ = primitive_safety(mirrored, pose, DEFAULT_PRIMITIVES)
    assert not safe_m[Primitive.RIGHT_TURN] and safe_m[Primitive.LEFT_TURN]


def test_frame_before_reset_is_a_clear_error() -> None:
    env = NavEnv("corridor", size=(16, 20))
    with pytest.raises(gym.error.ResetNeeded, match="reset"):
        _ = env.frame


@pytest.mark.parametrize("bad", [0, -3, 2.5, True])
def test_max_steps_must_be_positive(bad) -> None:
    with pytest.raises(ConfigError, match="max_steps"):
        NavEnv("corridor", size=(16, 20), max_steps=bad)


def test_max_steps_one_truncates_after_one_step() -> None:
    env = NavEnv("corridor", size=(16, 20), max_steps=1)
    env.reset(seed=0)
    _, _, terminated, truncated, _ = env.step(Primitive.STRAIGHT)
    assert truncated and not terminated


@pytest.mark.parametrize("n_candidates", [180, 181, 60])
def test_max_dispersion_set_is_symmetric_for_any_candidate_count(n_candidates) -> None:
    prims = max_dispersion_set(7, n_candidates=n_candidates)
    assert prims.profiles[3] == ((prims.length(3), 0.0),)  # straight in the middle
    mirrored = prims.mirrored()
    for a, b in zip(prims.profiles, mirrored.profiles, strict=True):
        np.testing.assert_allclose(np.array(a), np.array(b), atol=1e-12)


def test_flip_maps_labels_by_the_primitive_set() -> None:
    from rlnav.algos.supervised.train import to_batch

    seven = max_dispersion_set(7)
    arrays = {
        "rgb": np.zeros((7, 2, 3, 3), np.uint8),
        "depth": np.ones((7, 2, 3), np.float32),
        "normal": np.zeros((7, 2, 3, 3), np.float32),
        "label": np.arange(7),
    }
    _, labels = to_batch(arrays, np.ones(7, bool), primitives=seven)
    assert labels.tolist() == [6, 5, 4, 3, 2, 1, 0]
    _, five = to_batch({**arrays, "label": np.arange(7) % 5}, np.ones(7, bool))
    assert five.tolist() == [4, 3, 2, 1, 0, 4, 3]


def test_window_ids_are_unique_when_the_last_shard_is_smaller(tmp_path) -> None:
    cfg = CollectConfig("corridor", "train", frames=12, seed=0, window=2, frames_per_shard=8)
    ds = FrameDataset.open(collect(cfg, tmp_path / "d", console=QUIET))
    window, seed, step = ds.field("window"), ds.field("world_seed"), ds.field("step")
    assert [len(s["label"]) for s in ds.shards] == [8, 4]
    assert len(np.unique(window)) == 6
    for w in np.unique(window):
        assert len(np.unique(seed[window == w])) == 1  # one world per window
        assert sorted(step[window == w]) == [0, 1]


def test_split_mismatches_are_errors(tmp_path) -> None:
    from rlnav.algos.supervised.config import load_config
    from rlnav.algos.supervised.train import train_supervised
    from rlnav.eval.offline import evaluate_run

    val = collect(CollectConfig("corridor", "val", 16, 1), tmp_path / "val", console=QUIET)
    assert FrameDataset.open(val).split == "val"
    with pytest.raises(DatasetError, match=r"'split' is 'val', but --split test needs 'test'"):
        evaluate_run("random", val)
    cfg = load_config(overrides={"train_data": str(val), "val_data": str(val), "epochs": 1})
    with pytest.raises(DatasetError, match="train_data needs 'train'"):
        train_supervised("direct-rgb", 0, tmp_path / "run", cfg, console=QUIET)
