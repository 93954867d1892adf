"""One frame window for every algo: the same frames, the same padding, in all three paths."""

import numpy as np
import pytest
from rich.console import Console

from rlnav.data.format import FIELDS, FORMAT, VERSION, FrameDataset, write_meta, write_shard
from rlnav.data.window import (
    dataset_windows,
    delta_indices,
    delta_timestamps,
    frame_history,
    window_rows,
)
from rlnav.sim.primitives import DEFAULT_PRIMITIVES

QUIET = Console(quiet=True)
K = 3


def test_window_rows_clamp_to_the_episode_start_and_say_so() -> None:
    rows, pad = window_rows(np.array([10, 11, 12, 13, 20]), np.array([10, 10, 10, 10, 19]), 3)
    assert rows.tolist() == [[10, 10, 10], [10, 10, 11], [10, 11, 12], [11, 12, 13], [19, 19, 20]]
    assert pad.tolist() == [
        [True, True, False],
        [True, False, False],
        [False, False, False],
        [False, False, False],
        [True, False, False],
    ]
    assert delta_indices(1) == [0] and delta_indices(4) == [-3, -2, -1, 0]
    assert delta_timestamps(["a"], 3, 2.0) == {"a": [-1.0, -0.5, 0.0]}
    with pytest.raises(ValueError, match=r"frames must be in \[1, 16\]"):
        delta_indices(0)


def _frame_dataset(root, rgb: np.ndarray, episode: np.ndarray, step: np.ndarray) -> FrameDataset:
    # a FrameDataset holding given frames, the other fields filler
    n, (h, w) = len(rgb), rgb.shape[1:3]
    arrays = {
        "rgb": rgb,
        "depth": np.ones((n, h, w), np.float32),
        "normal": np.zeros((n, h, w, 3), np.float32),
        "costs": np.zeros((n, 5), np.float32),
        "label": np.zeros(n, np.int64),
        "safe": np.ones((n, 5), bool),
        "safe2m": np.ones((n, 5), bool),
        "pose": np.zeros((n, 3), np.float32),
        "world_seed": np.zeros(n, np.int64),
        "family": np.zeros(n, np.int16),
        "window": episode.astype(np.int64),
        "step": step.astype(np.int64),
    }
    assert set(arrays) == set(FIELDS)
    root.mkdir()
    meta = {
        "format": FORMAT,
        "version": VERSION,
        "families": ["corridor"],
        "primitives": list(DEFAULT_PRIMITIVES.names),
        "intrinsics": {"fx": w / 2, "fy": w / 2, "cx": w / 2, "cy": h / 2},
        "camera": {"height": h, "width": w},
    }
    write_meta(root, meta)
    write_shard(root, 0, arrays)
    return FrameDataset.open(root)


@pytest.mark.expensive  # records demos
def test_one_recorded_episode_gives_the_same_windows_in_all_three_paths(tmp_path) -> None:
    """Demos recorded by the expert, read as LeRobot windows (BC's path); the same episodes
    flown again through the PPO wrapper; their frames stored as a collected dataset and read
    as supervised windows: every window identical, padded at each episode's start alike."""
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    from rlnav.demos.record import REPO_ID, DemoSpec, demo_env, fps, record_demos

    spec = DemoSpec(family="corridor", episodes=2, seed=5, size=(16, 20))
    root = record_demos(spec, tmp_path / "demos", console=QUIET)
    env = demo_env(spec)
    key = "observation.images.rgb"
    lerobot = LeRobotDataset(
        REPO_ID,
        root=root,
        video_backend="pyav",
        delta_timestamps=delta_timestamps([key], K, fps(env)),
    )
    items = [lerobot[i] for i in range(len(lerobot))]
    bc = np.stack([np.asarray(it[key]) for it in items])  # (n, K, 3, H, W) float in [0, 1]
    bc_pad = np.stack([np.asarray(it[f"{key}_is_pad"]) for it in items])
    episode = np.array([int(it["episode_index"]) for it in items])
    step = np.array([int(it["frame_index"]) for it in items])
    assert bc_pad.any() and not bc_pad.all()

    stacked = frame_history(env, K)
    ppo = []
    for ep in np.unique(episode):
        rows = np.flatnonzero(episode == ep)
        first = items[rows[0]]
        obs, _ = stacked.reset(
            seed=int(first["start_seed"]), options={"world_seed": int(first["world_seed"])}
        )
        for r in rows:
            ppo.append(obs["rgb"])
            obs, *_ = stacked.step(int(items[r]["action"]))
    ppo_float = np.stack(ppo).transpose(0, 1, 4, 2, 3).astype(np.float32) / 255.0
    np.testing.assert_array_equal(ppo_float, bc)

    newest = np.stack(ppo)[:, -1]  # each frame once, as a collected dataset stores it
    ds = _frame_dataset(tmp_path / "frames", newest, episode, step)
    rows, pad = dataset_windows(ds, np.arange(len(ds)), K)
    np.testing.assert_array_equal(pad, bc_pad)
    np.testing.assert_array_equal(ds.field("rgb")[rows], np.stack(ppo))


def test_a_flip_mirrors_every_frame_of_a_window_and_the_label_once() -> None:
    from rlnav.data.batch import to_batch

    rng = np.random.default_rng(0)
    n, h, w = 4, 6, 8
    arrays = {
        "rgb": rng.integers(0, 255, (n, K, h, w, 3)).astype(np.uint8),
        "depth": rng.random((n, K, h, w), np.float32),
        "normal": rng.random((n, K, h, w, 3), np.float32),
        "goal": rng.random((n, K, 2), np.float32),
        "label": np.array([0, 1, 3, 2]),
    }
    flip = np.array([True, False, True, False])
    obs, label = to_batch(arrays, flip)
    plain, _ = to_batch(arrays)
    assert label.tolist() == [4, 1, 1, 2]  # once: 0 -> 4, 3 -> 1
    for i in range(n):
        for k in range(K):  # every frame of a flipped window, none of the others
            rgb, ref = obs["rgb"][i, k].numpy(), plain["rgb"][i, k].numpy()
            np.testing.assert_array_equal(rgb, ref[:, ::-1] if flip[i] else ref)
            depth, ref_d = obs["depth"][i, k].numpy(), plain["depth"][i, k].numpy()
            np.testing.assert_array_equal(depth, ref_d[:, ::-1] if flip[i] else ref_d)
            normal, ref_n = obs["normal"][i, k].numpy(), plain["normal"][i, k].numpy()
            want = ref_n[:, ::-1] * np.array([-1.0, 1.0, 1.0], np.float32) if flip[i] else ref_n
            np.testing.assert_array_equal(normal, want)
            sign = -1.0 if flip[i] else 1.0
            np.testing.assert_array_equal(
                obs["goal"][i, k].numpy(), plain["goal"][i, k].numpy() * [1.0, sign]
            )
