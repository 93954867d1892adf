"""PPO with multi-frame fusion: windows in the env's observation space (none, stack, late, gru:
the fusion module supervised and BC use) or a recurrent state across steps (recurrent: lstm,
sb3-contrib's RecurrentPPO)."""

import json
import shutil

import numpy as np
import pytest
import torch

from rlnav.algos.ppo.config import load_config
from rlnav.algos.ppo.model import FrozenFeatures
from rlnav.algos.ppo.policy import SB3Policy
from rlnav.algos.ppo.train import train_ppo
from rlnav.data.batch import obs_to_tensors
from rlnav.data.window import frame_history
from rlnav.runs import RunError, load_policy, read_record
from rlnav.sim.env import NavEnv
from tests.test_ppo import QUIET, SIZE, TINY  # the tiny PPO budget of the single-frame tests

ACTIONS = (2, 1, 3, 2, 0, 2, 4)


def _episode(frames: int):
    """One test episode's observations: single frames and the PPO wrapper's windows."""
    kw = {"family": "corridor", "split": "test", "obs_keys": ["rgb"], "goal": True, "size": SIZE}
    one, win = NavEnv(**kw), frame_history(NavEnv(**kw), frames)
    singles, windows = [one.reset(seed=1)[0]], [win.reset(seed=1)[0]]
    for a in ACTIONS:
        singles.append(one.step(a)[0])
        windows.append(win.step(a)[0])
    return singles, windows


def _logits(policy, obs, state=None, start=True):
    """The actor's logits on one observation batch through SB3's own path."""
    p = policy.policy
    tensors = p.obs_to_tensor({k: np.asarray(v)[None] for k, v in obs.items()})[0]
    with torch.inference_mode():
        if state is None:
            return p.get_distribution(tensors).distribution.logits
        dist, state = p.get_distribution(tensors, state, torch.tensor([float(start)]))
        return dist.distribution.logits, state


@pytest.mark.expensive
@pytest.mark.parametrize("fusion", ["none", "stack", "late", "gru"])
def test_windowed_checkpoint_acts_in_closed_loop_as_on_the_wrappers_windows(
    fusion, tmp_path
) -> None:
    cfg = load_config(overrides={**TINY, "frames": 3, "fusion": fusion})
    out = train_ppo("direct-rgb", 0, tmp_path / fusion, cfg, console=QUIET)
    record = read_record(out)
    assert (record["fusion"], record["frames"]) == (fusion, 3)
    policy = load_policy(out)
    assert isinstance(policy, SB3Policy) and policy.n_obs_steps == 3
    singles, windows = _episode(3)
    for _ in range(2):  # the kept features are forgotten at an episode's start
        policy.reset()
        for single, window in zip(singles, windows, strict=True):
            live = torch.log_softmax(policy._windowed_logits(single), dim=1)  # as Categorical's
            torch.testing.assert_close(live, _logits(policy, window), rtol=1e-5, atol=1e-6)
    # history is read: the same newest frame after other frames gives other logits
    if fusion != "none":
        other = {k: np.stack([v[0]] * 2 + [v[-1]]) for k, v in windows[4].items()}
        assert not torch.allclose(_logits(policy, windows[4]), _logits(policy, other))


@pytest.mark.expensive
def test_lstm_carries_its_state_across_steps_and_resets_it_at_episode_start(tmp_path) -> None:
    cfg = load_config(overrides={**TINY, "recurrent": "lstm"})
    out = train_ppo("direct-rgb", 0, tmp_path / "lstm", cfg, console=QUIET)
    policy = load_policy(out)
    assert isinstance(policy, SB3Policy) and policy.recurrent
    from rlnav.eval.run import run_key

    record = read_record(out)
    assert run_key(record).label == "ppo direct-rgb +lstm"  # not the window GRU's name
    # a run recorded before `recurrent` existed called it fusion gru: it flies as the same model
    old = tmp_path / "old"
    shutil.copytree(out, old)
    legacy = {**record, "fusion": "gru", "recipe": {**record["recipe"], "fusion": "gru"}}
    del legacy["recipe"]["recurrent"]
    (old / "config.json").write_text(json.dumps(legacy))
    assert run_key(read_record(old)).label == "ppo direct-rgb +lstm"
    again = load_policy(old)
    assert isinstance(again, SB3Policy) and again.recurrent
    singles, _ = _episode(1)
    zeros = torch.zeros(policy.policy.lstm_hidden_state_shape)
    state, expected = (zeros, zeros), []
    for i, obs in enumerate(singles):
        logits, state = _logits(policy, obs, state, start=i == 0)
        expected.append(int(logits.argmax(1)[0]))
        if i == len(singles) - 1:  # the state matters: a fresh state gives other logits
            fresh, _ = _logits(policy, obs, state, start=True)
            assert not torch.allclose(logits, fresh)
    for _ in range(2):  # reset forgets the state: the second episode acts as the first
        policy.reset()
        assert [policy.act(o, {}) for o in singles] == expected
    again.reset()
    assert [again.act(o, {}) for o in singles] == expected


def test_ppo_fusion_names_mean_the_models_of_the_other_algos(tmp_path, capsys) -> None:
    """PPO's ``gru`` is the window GRU supervised and BC have (the same WindowFusion); its
    recurrent policy over the episode is ``recurrent: lstm``, which reads one frame a step."""
    from rlnav.algos.ppo.model import NavExtractor, build_policy
    from rlnav.cli import main
    from rlnav.perception.fusion import GRU_HIDDEN, WindowFusion

    cfg = load_config(overrides={"fusion": "gru", "frames": 3})
    assert (cfg.fusion, cfg.frames, cfg.recurrent) == ("gru", 3, "none")
    env = {"family": "corridor", "obs_keys": ["rgb"], "goal": True, "size": list(SIZE)}
    record = {"backbone": "direct-rgb", "env": env, "recipe": {**cfg.__dict__}}
    policy, _, _ = build_policy(record)
    extractor = policy.pi_features_extractor
    assert isinstance(extractor, NavExtractor) and isinstance(extractor.window_fusion, WindowFusion)
    assert extractor.gru is not None and extractor.gru.hidden_size == GRU_HIDDEN
    assert extractor.features_dim == GRU_HIDDEN + 2
    with pytest.raises(RunError, match=r"'recurrent' = 'lstm' with frames 3.*must be 1"):
        load_config(overrides={"recurrent": "lstm", "frames": 3, "fusion": "stack"})
    # --frames and --fusion are --set's shortcuts
    args = ["train", "--algo", "ppo", "--backbone", "direct-rgb", "--out", str(tmp_path / "r")]
    assert main([*args, "--set", "recurrent=lstm", "--fusion", "gru", "--frames", "3"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "'recurrent' = 'lstm'" in err[0]
    assert not (tmp_path / "r").exists()


def test_frozen_feature_windows_equal_the_backbone_on_the_wrappers_windows() -> None:
    from stable_baselines3.common.env_util import make_vec_env

    from rlnav.perception.registry import get_backbone

    kw = {
        "family": "corridor",
        "split": "test",
        "obs_keys": ["rgb"],
        "goal": True,
        "size": SIZE,
        "max_steps": 4,
    }
    venv = make_vec_env(NavEnv, n_envs=2, seed=3, env_kwargs=kw)
    stacked = make_vec_env(
        NavEnv,
        n_envs=2,
        seed=3,
        env_kwargs=kw,
        wrapper_class=frame_history,
        wrapper_kwargs={"frames": 3},
    )
    torch.manual_seed(0)
    space = venv.observation_space
    net = get_backbone("direct-rgb")(type(space)({"rgb": space["rgb"]}), 8).eval()
    frozen = FrozenFeatures(venv, net, frames=3)

    def features(window):
        flat = window["rgb"].reshape(-1, *window["rgb"].shape[2:])
        with torch.inference_mode():
            return net(obs_to_tensors({"rgb": flat})).numpy().reshape(2, 3, -1)

    got, want = frozen.reset(), stacked.reset()
    np.testing.assert_allclose(got["features"], features(want), rtol=1e-5, atol=1e-6)
    ends = 0
    for t in range(10):  # past episode ends (max_steps 4): padded again from the new start
        actions = np.array([2, (t % 5)])
        got, _, dones, infos = frozen.step(actions)
        want, _, dones2, infos2 = stacked.step(actions)
        assert (dones == dones2).all()
        np.testing.assert_allclose(got["features"], features(want), rtol=1e-5, atol=1e-6)
        np.testing.assert_array_equal(got["goal"], want["goal"][:, -1])
        for i in np.flatnonzero(dones):
            ends += 1
            term = {k: v[None] for k, v in infos2[i]["terminal_observation"].items()}
            np.testing.assert_allclose(
                infos[i]["terminal_observation"]["features"],
                features({"rgb": np.repeat(term["rgb"], 2, 0)})[0],
                rtol=1e-5,
                atol=1e-6,
            )
    assert ends >= 2


@pytest.mark.expensive
@pytest.mark.parametrize("fusion", ["stack", "lstm"])
def test_frozen_fused_runs_load_and_act_on_their_features(fusion, direct_rgb_run, tmp_path) -> None:
    frames = 1 if fusion == "lstm" else 3
    cfg = load_config(
        overrides={
            **TINY,
            "frames": frames,
            **({"recurrent": "lstm"} if fusion == "lstm" else {"fusion": fusion}),
            "backbone_mode": "frozen",
            "init_from": str(direct_rgb_run),
        }
    )
    policy = load_policy(train_ppo("direct-rgb", 0, tmp_path / fusion, cfg, console=QUIET))
    assert isinstance(policy, SB3Policy) and policy.frozen is not None
    singles, windows = _episode(frames)
    if fusion == "lstm":
        policy.reset()
        first = [policy.act(o, {}) for o in singles]
        policy.reset()
        assert [policy.act(o, {}) for o in singles] == first
        return
    policy.reset()
    for single, window in zip(singles, windows, strict=True):
        live = torch.log_softmax(policy._windowed_logits(single), dim=1)
        with torch.inference_mode():
            feats = policy.frozen(obs_to_tensors({"rgb": window["rgb"]})).numpy()
        want = _logits(policy, {"features": feats, "goal": window["goal"][-1]})
        torch.testing.assert_close(live, want, rtol=1e-5, atol=1e-6)
