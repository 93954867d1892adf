"""Supervised training on windows: each fusion trains, loads, and acts in closed loop exactly
as its network does offline on the padded windows of the same observations."""

import numpy as np
import pytest
import torch
from rich.console import Console

from rlnav.algos.supervised.config import load_config
from rlnav.algos.supervised.train import train_supervised
from rlnav.data.batch import obs_to_tensors, to_batch
from rlnav.data.collect import CollectConfig, collect
from rlnav.data.format import DatasetError, FrameDataset
from rlnav.data.window import frame_history, take_windows
from rlnav.eval.closed_loop import EvalSpec, PolicyKey, env_for
from rlnav.eval.offline import evaluate_run
from rlnav.eval.run import resolve
from rlnav.perception.fusion import FUSIONS

pytestmark = pytest.mark.expensive  # trains
QUIET = Console(quiet=True)
K = 3


@pytest.fixture(scope="module")
def windows(tmp_path_factory):
    root = tmp_path_factory.mktemp("windows")
    for split, n, seed in (("train", 48, 0), ("val", 24, 1)):
        collect(CollectConfig("mixed", split, n, seed, window=K), root / split, console=QUIET)
    return root


def _cfg(root, **kw):
    return load_config(
        overrides={
            "epochs": 1,
            "stage1_epochs": 1,
            "batch_size": 16,
            "train_data": str(root / "train"),
            "val_data": str(root / "val"),
            "features_dim": 16,
            "frames": K,
            "reproducible": False,
            **kw,
        }
    )


@pytest.mark.parametrize(
    ("backbone", "fusion"), [("direct-rgb", f) for f in FUSIONS] + [("two-stage", "gru")]
)
def test_fused_run_trains_loads_and_acts_as_its_windows(windows, tmp_path, backbone, fusion):
    run = train_supervised(
        backbone, 0, tmp_path / "run", _cfg(windows, fusion=fusion), console=QUIET
    )
    key, policy = resolve(str(run))
    assert key == PolicyKey("supervised", backbone, f"{fusion}/{K}", 0, key.recipe)
    assert policy.n_obs_steps == K
    env = env_for(policy, EvalSpec("corridor", episodes=1))
    stacked = frame_history(env_for(policy, EvalSpec("corridor", episodes=1)), K)  # as windows
    online, offline = [], []
    for episode in range(2):  # the policy's window restarts with each episode
        obs, _ = env.reset(seed=episode)
        window, _ = stacked.reset(seed=episode)
        policy.reset(episode)
        for _ in range(4):
            online.append(policy.logits(obs))
            keys = policy.obs_keys
            batch = obs_to_tensors({k: np.asarray(window[k])[None] for k in keys})
            with torch.inference_mode():
                offline.append(policy.model(batch))
            action = int(online[-1].argmax(1)[0])
            obs, *_ = env.step(action)
            window, *_ = stacked.step(action)
    torch.testing.assert_close(torch.cat(online), torch.cat(offline), rtol=1e-4, atol=1e-5)
    # eval-offline scores the run on windows of the val frames, label the newest frame's
    result = evaluate_run(str(run), windows / "val", split="val")
    val = FrameDataset.open(windows / "val")
    arrays = take_windows(val, np.arange(len(val)), ("rgb", "depth", "normal", "label"), K)
    obs, label = to_batch(arrays)
    with torch.inference_mode():
        pred = policy.model(obs).argmax(1)
    assert result["variant"] == f"{backbone} {fusion}/{K}"
    assert result["accuracy"] == float((pred == label).numpy().mean())


def test_windows_longer_than_the_collected_ones_are_refused(windows, tmp_path):
    with pytest.raises(DatasetError, match=r"'collect.window' = 3, but frames=4 needs windows"):
        train_supervised("direct-rgb", 0, tmp_path / "run", _cfg(windows, frames=4), console=QUIET)
    single = tmp_path / "single"
    collect(CollectConfig("mixed", "val", 12, 2), single, console=QUIET)
    run = train_supervised("direct-rgb", 0, tmp_path / "ok", _cfg(windows), console=QUIET)
    with pytest.raises(DatasetError, match=r"single/meta.json: key 'collect.window' = 1"):
        evaluate_run(str(run), single, split="val")
