"""BC with multi-frame fusion: LeRobot windows (delta_timestamps), four fusions, closed loop."""

import numpy as np
import pytest
import torch
from rich.console import Console

from rlnav.algos.bc.config import load_config
from rlnav.algos.bc.policy import LeRobotPolicy, lerobot_batch
from rlnav.algos.bc.train import FrameCache, train_bc
from rlnav.demos.record import REPO_ID, DemoSpec, demo_env, record_demos
from rlnav.runs import load_policy, read_record

pytestmark = pytest.mark.expensive  # every test here records demos or trains
QUIET = Console(quiet=True)
SIZE = (32, 40)
SPEC = DemoSpec(family="corridor", episodes=4, seed=5, size=SIZE)
TINY = {
    "steps": 16,
    "batch_size": 16,
    "eval_freq": 0,
    "eval_episodes": 1,
    "features_dim": 16,
    "head_hidden": 8,
    "frames": 3,
    "reproducible": False,
}


@pytest.fixture(scope="module")
def demos(tmp_path_factory):
    out = tmp_path_factory.mktemp("demos") / "corridor"
    return record_demos(SPEC, out, console=QUIET)


def test_frame_cache_windows_are_lerobots_delta_timestamps_windows(demos) -> None:
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    from rlnav.lerobot_policy import RlnavBCConfig

    cfg = RlnavBCConfig(backbone="direct-rgb", n_obs_steps=3, device="cpu")
    keys = ("observation.images.rgb", "observation.goal")
    delta = {k: [i / 2 for i in cfg.observation_delta_indices] for k in keys}  # fps 2
    ds = LeRobotDataset(REPO_ID, root=demos, delta_timestamps=delta, video_backend="pyav")
    cache = FrameCache(demos, ("rgb",), cfg)
    idx = torch.arange(len(ds))
    got = cache.batch(idx)
    starts = 0
    for i in range(len(ds)):
        item = ds[i]
        for k in keys:
            torch.testing.assert_close(got[k][i], item[k].float(), atol=1 / 510, rtol=0)
            assert torch.equal(got[f"{k}_is_pad"][i], item[f"{k}_is_pad"])
        assert int(got["action"][i]) == int(item["action"].reshape(()))
        starts += bool(item["observation.goal_is_pad"].any())
    assert starts >= 2 * SPEC.episodes  # two padded windows at every episode's start
    # a flip mirrors every frame of the window and maps the action once
    flipped = cache.batch(idx[:4], torch.ones(4, dtype=torch.bool))
    torch.testing.assert_close(
        flipped["observation.images.rgb"], got["observation.images.rgb"][:4].flip(-1)
    )
    assert torch.equal(flipped["observation.goal"][..., 1], -got["observation.goal"][:4, :, 1])
    assert torch.equal(flipped["action"], 4 - got["action"][:4])


def _episode_obs():
    env = demo_env(SPEC)
    obs, _ = env.reset(seed=11)
    seq = [obs]
    for a in (2, 1, 3, 2, 0, 2):
        obs, *_ = env.step(a)
        seq.append(obs)
    return seq


@pytest.mark.parametrize("fusion", ["none", "stack", "late", "gru"])
def test_each_fusion_checkpoint_acts_in_closed_loop_as_on_padded_windows(
    fusion, demos, tmp_path
) -> None:
    cfg = load_config(overrides={**TINY, "dataset": str(demos), "fusion": fusion})
    out = train_bc("direct-rgb", 0, tmp_path / fusion, cfg, console=QUIET)
    record = read_record(out)
    assert (record["fusion"], record["frames"]) == (fusion, 3)
    policy = load_policy(out)
    assert isinstance(policy, LeRobotPolicy) and policy.n_obs_steps == 3
    net = policy.policy
    seq = _episode_obs()
    keys = policy.obs_keys
    offline = []
    for t in range(len(seq)):  # the padded window ending at t, through the training path
        frames = [seq[max(0, t + d)] for d in (-2, -1, 0)]
        window = {k: np.stack([f[k] for f in frames]) for k in keys}
        batch = {k: v[None] for k, v in lerobot_batch(window, keys).items()}
        with torch.inference_mode():
            offline.append(net.logits(policy.preprocessor(batch)))
    for _ in range(2):  # the kept features are forgotten at an episode's start
        policy.reset()
        for t, obs in enumerate(seq):
            torch.testing.assert_close(policy.logits(obs), offline[t], rtol=1e-5, atol=1e-6)
    if fusion != "none":  # history is read: older frames change the logits
        frames = [seq[0], seq[0], seq[5]]
        window = {k: np.stack([f[k] for f in frames]) for k in keys}
        batch = {k: v[None] for k, v in lerobot_batch(window, keys).items()}
        with torch.inference_mode():
            assert not torch.allclose(net.logits(policy.preprocessor(batch)), offline[5])


def test_frozen_windows_gather_each_frames_features_flipped_with_it(
    demos, direct_rgb_run, tmp_path
) -> None:
    from rlnav.algos.bc.train import BCTrainer
    from rlnav.lerobot_policy.modeling_rlnav_bc import FEATURES_KEY

    cfg = load_config(
        overrides={
            **TINY,
            "dataset": str(demos),
            "fusion": "stack",
            "backbone_mode": "frozen",
            "init_from": str(direct_rgb_run),
        }
    )
    trainer = BCTrainer("direct-rgb", 0, tmp_path / "run", cfg, QUIET)
    trainer.build()
    trainer.load_frames()
    batch = trainer.sample(3)
    assert batch[FEATURES_KEY].shape == (16, 3, 16)
    windows = {k: v for k, v in batch.items() if k != FEATURES_KEY}
    with torch.inference_mode():
        want = trainer.policy.window_features(trainer.pre(windows))
    torch.testing.assert_close(batch[FEATURES_KEY], want, rtol=1e-5, atol=1e-5)
    # and the frozen run trains, loads and flies its window
    out = train_bc("direct-rgb", 0, tmp_path / "frozen", cfg, console=QUIET)
    policy = load_policy(out)
    policy.reset()
    assert all(0 <= policy.act(o, {}) < 5 for o in _episode_obs())
