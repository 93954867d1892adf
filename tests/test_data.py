import shutil

import numpy as np
import pytest
from rich.console import Console

from rlnav.data.collect import CollectConfig, collect
from rlnav.data.format import FIELDS, DatasetError, FrameDataset, complete_shards
from rlnav.data.labels import CostParams, Intrinsics, Labeller
from rlnav.data.stats import NYU_DISTRIBUTION, advice, dataset_stats, plot_stats
from rlnav.data.truth import primitive_safety
from rlnav.sim.primitives import DEFAULT_PRIMITIVES, Primitive
from rlnav.world import generate_world, load_family
from rlnav.world.world import box

QUIET = Console(quiet=True)
SMALL = CollectConfig("mixed", "train", frames=48, seed=3, window=3, frames_per_shard=12)


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    root = tmp_path_factory.mktemp("ds") / "a"
    collect(SMALL, root, console=QUIET)
    return root


def test_collected_fields_shapes_and_types(dataset) -> None:
    ds = FrameDataset.open(dataset)
    assert len(ds) == 48 and complete_shards(dataset) == [0, 1, 2, 3]
    frame = ds[5]
    assert set(frame) == {*FIELDS, "goal", "action"}
    assert frame["rgb"].shape == (64, 80, 3) and frame["rgb"].dtype == np.uint8
    assert frame["depth"].shape == (64, 80) and frame["depth"].dtype == np.float32
    assert frame["normal"].shape == (64, 80, 3)
    assert frame["costs"].shape == (5,) and frame["safe"].dtype == bool
    labels = ds.field("label")
    assert labels.min() >= 0 and labels.max() <= 4
    np.testing.assert_array_equal(labels, ds.field("costs").argmin(1))
    # windows of 3 consecutive steps, each window from one world
    step, window = ds.field("step"), ds.field("window")
    np.testing.assert_array_equal(step, np.tile([0, 1, 2], 16))
    for w in np.unique(window):
        assert len(np.unique(ds.field("world_seed")[window == w])) == 1
    assert set(ds.families()) == {"corridor", "office", "clutter"}


def test_stored_labels_are_the_labeller_on_stored_depth(dataset) -> None:
    ds = FrameDataset.open(dataset)
    k = ds.meta["intrinsics"]
    labeller = Labeller(Intrinsics(k["fx"], k["fy"], k["cx"], k["cy"]), CostParams.authors())
    labels = labeller(ds.field("depth"))
    np.testing.assert_array_equal(labels.label, ds.field("label"))
    np.testing.assert_allclose(labels.costs, ds.field("costs"), rtol=1e-6)


def test_window_steps_follow_the_physics(dataset) -> None:
    ds = FrameDataset.open(dataset)
    pose = ds.field("pose")
    step = ds.field("step")
    moved = np.linalg.norm(pose[1:, :2] - pose[:-1, :2], axis=1)[step[1:] > 0]
    np.testing.assert_allclose(moved, 0.5, atol=0.02)  # the commit length


def test_stored_actions_fly_each_window_frame_to_the_next(dataset) -> None:
    """A window is a real flight: from a frame's stored pose, its stored action, flown as the
    collector flies it, lands on the next frame's pose; a window's last frame has none (-1)."""
    from rlnav.sim.physics import Simulator

    ds = FrameDataset.open(dataset)
    pose, step, action = ds.field("pose"), ds.field("step"), ds.field("action")
    seeds = ds.field("world_seed")
    assert action.dtype == np.int64
    np.testing.assert_array_equal(action[step == 2], -1)
    assert set(action[step < 2].tolist()) <= set(range(5)) and len(set(action.tolist())) > 2
    for i in np.flatnonzero(step < 2)[:12]:
        world = generate_world(load_family(SMALL.family), int(seeds[i]))
        sim = Simulator(world)
        sim.reset(pose[i].astype(np.float64))
        sim.fly(DEFAULT_PRIMITIVES, int(action[i]), SMALL.commit_length)
        np.testing.assert_allclose(sim.pose, pose[i + 1], atol=1e-3)


def test_same_seed_same_dataset_and_resume(dataset, tmp_path) -> None:
    again = tmp_path / "b"
    collect(SMALL, again, console=QUIET)
    # Interrupt: lose shard 2 and leave a half-written temporary shard behind.
    shutil.rmtree(again / "shard-00002")
    (again / ".shard-00003.abc.rlnav-tmp").mkdir()
    with pytest.raises(DatasetError, match="--resume"):
        collect(SMALL, again, console=QUIET)
    collect(SMALL, again, resume=True, console=QUIET)
    a, b = FrameDataset.open(dataset), FrameDataset.open(again)
    for field in FIELDS:
        np.testing.assert_array_equal(a.field(field), b.field(field))
    assert not list(again.glob(".shard-*"))


def test_resume_with_other_settings_is_refused(dataset, tmp_path) -> None:
    copy = tmp_path / "c"
    shutil.copytree(dataset, copy)
    other = CollectConfig("mixed", "train", frames=48, seed=4, window=3, frames_per_shard=12)
    with pytest.raises(DatasetError, match="key 'collect' differs"):
        collect(other, copy, resume=True, console=QUIET)


def test_not_a_dataset(tmp_path) -> None:
    with pytest.raises(DatasetError, match=r"no meta\.json"):
        FrameDataset.open(tmp_path)


def _open_world():
    """A plain clutter world with nothing in it but its outer walls, 1 m ahead of a pose."""
    world = generate_world(load_family("clutter"), 0)
    walls = tuple(p for p, m in zip(world.obstacles, world.materials, strict=True) if m == 0)
    from dataclasses import replace

    return replace(world, obstacles=walls, materials=np.zeros(len(walls)))


@pytest.mark.parametrize(("gap", "safe", "safe2m"), [(1.5, False, False), (2.4, False, True)])
def test_safety_known_answers(gap, safe, safe2m) -> None:
    """A box ahead at ``gap`` m from the robot's centre blocks straight (within 2 m or not)."""
    from dataclasses import replace

    world = _open_world()
    pose = np.array([3.0, 0.0, 0.0])
    near_face = 3.0 + gap + 0.26  # the disc touches the box at distance gap
    blocker = box((near_face + 0.5, 0.0), (0.5, 0.3))
    world = replace(
        world, obstacles=(*world.obstacles, blocker), materials=np.append(world.materials, 1)
    )
    s, s2 = primitive_safety(world, pose, DEFAULT_PRIMITIVES)
    assert s[Primitive.STRAIGHT] == safe and s2[Primitive.STRAIGHT] == safe2m
    assert s[Primitive.LEFT_TURN] and s[Primitive.RIGHT_TURN]  # a 0.6 m box: turns pass it


def test_stats_table_plot_and_advice(dataset, tmp_path) -> None:
    stats = dataset_stats(FrameDataset.open(dataset))
    assert sum(stats["overall"]) == pytest.approx(100.0)
    assert set(stats["per_family"]) <= {"corridor", "office", "clutter"}
    assert sum(stats["frames_per_family"].values()) == 48
    assert plot_stats(stats, tmp_path / "d.png").stat().st_size > 0
    assert sum(NYU_DISTRIBUTION.values()) == pytest.approx(99.99, abs=0.02)
    skewed = {
        **stats,
        "overall": [40.0, 5.0, 10.0, 5.0, 40.0],
        "flip_augmented": [40.0, 5.0, 10.0, 5.0, 40.0],
    }
    lines = advice(skewed)
    assert lines[0].startswith("skewed") and any("open space" in x for x in lines)
    lopsided = {
        **stats,
        "overall": [35.0, 25.0, 20.0, 15.0, 5.0],
        "flip_augmented": [20.0, 20.0, 20.0, 20.0, 20.0],
    }
    assert any("flip" in x for x in advice(lopsided))
