"""``rlnav train --algo ppo``: modes, checkpoints that act as the live model, resume."""

import numpy as np
import pytest
import torch
from rich.console import Console

from rlnav.algos.ppo.config import load_config
from rlnav.algos.ppo.policy import SB3Policy
from rlnav.algos.ppo.train import train_ppo
from rlnav.cli import main
from rlnav.runs import RunError, load_policy, read_record
from rlnav.runs.schema import load_weights
from rlnav.sim.env import NavEnv

QUIET = Console(quiet=True)
SIZE = [32, 40]
TINY = {
    "n_envs": 2,
    "vec_env": "dummy",
    "n_steps": 16,
    "batch_size": 16,
    "n_epochs": 2,
    "total_timesteps": 32,
    "eval_freq": 32,
    "eval_episodes": 1,
    "features_dim": 16,
    "image_size": SIZE,
    "max_steps": 8,
    "reproducible": False,
}


@pytest.fixture(scope="module")
def two_stage_run(tmp_path_factory):
    """A tiny supervised two-stage run to start PPO's backbone from."""
    from rlnav.algos.supervised.config import load_config as sup_config
    from rlnav.algos.supervised.train import train_supervised
    from rlnav.data.collect import CollectConfig, collect

    root = tmp_path_factory.mktemp("init")
    for split, n, seed in (("train", 32, 0), ("val", 16, 1)):
        collect(CollectConfig("corridor", split, n, seed, height=SIZE[0], width=SIZE[1]),
                root / split, console=QUIET)
    cfg = sup_config(overrides={
        "epochs": 1, "stage1_epochs": 1, "batch_size": 16, "features_dim": 16,
        "train_data": str(root / "train"), "val_data": str(root / "val"), "reproducible": False,
    })
    return train_supervised("two-stage", 0, root / "run", cfg, console=QUIET)


def _observations(n: int = 6):
    env = NavEnv("corridor", split="test", obs_keys=["rgb"], goal=True, size=SIZE)
    obs, _ = env.reset(seed=1)
    seq = [obs]
    for a in (2, 1, 3, 2, 0)[: n - 1]:
        obs, *_ = env.step(a)
        seq.append(obs)
    return seq


def _backbone_weights(tensors: dict, prefix: str) -> dict:
    return {k[len(prefix):]: v for k, v in tensors.items() if k.startswith(prefix)}


@pytest.mark.expensive
@pytest.mark.parametrize("mode", ["scratch", "finetune", "frozen"])
def test_each_mode_checkpoint_loads_and_acts_as_the_live_model(mode, two_stage_run,
                                                               tmp_path) -> None:
    from rlnav.algos.ppo.train import PPOTrainer

    cfg = load_config(overrides={**TINY, "backbone_mode": mode,
                                 "init_from": "" if mode == "scratch" else str(two_stage_run)})
    out = train_ppo("two-stage", 0, tmp_path / mode, cfg, console=QUIET)
    record = read_record(out)
    assert record["algo"] == "ppo" and record["recipe"]["backbone_mode"] == mode
    loaded = load_policy(out)
    assert isinstance(loaded, SB3Policy) and set(loaded.obs_keys) == {"rgb", "goal"}
    # The live model of a rebuilt trainer with the best weights acts as the loaded policy does.
    trainer = PPOTrainer("two-stage", 0, tmp_path / "rebuilt", cfg, QUIET)
    trainer.build()
    tensors = load_weights(out)
    trainer.model.policy.load_state_dict(_backbone_weights(tensors, "policy."))
    if trainer.frozen is not None:
        trainer.frozen.load_state_dict(_backbone_weights(tensors, "backbone."))
    live = trainer.policy()
    trainer.venv.close()
    seq = _observations()
    assert [loaded.act(o, {}) for o in seq] == [live.act(o, {}) for o in seq]
    with torch.inference_mode():
        a, b = (
            p.policy.get_distribution(p.policy.obs_to_tensor(p.policy_obs(seq[0]))[0])
            for p in (loaded, live)
        )
    torch.testing.assert_close(a.distribution.logits, b.distribution.logits)
    # the crash figures' predicted depth comes from the run's own two-stage backbone: the
    # supervised run's, unchanged, when frozen (to float rounding: the two load paths differ)
    from rlnav.eval.crashes import predicted_depth

    depth = predicted_depth(loaded, seq[0]["rgb"])
    assert depth is not None and depth.shape == tuple(SIZE)
    start = predicted_depth(load_policy(two_stage_run), seq[0]["rgb"])
    assert np.allclose(depth, start, rtol=1e-5, atol=0) == (mode == "frozen")


@pytest.mark.expensive
def test_frozen_keeps_the_backbone_and_finetune_changes_it(two_stage_run, tmp_path) -> None:
    init = _backbone_weights(load_weights(two_stage_run), "backbone.")
    frozen = train_ppo("two-stage", 0, tmp_path / "frozen", load_config(overrides={
        **TINY, "backbone_mode": "frozen", "init_from": str(two_stage_run)}), console=QUIET)
    kept = _backbone_weights(load_weights(frozen), "backbone.")
    assert kept.keys() == init.keys()
    for k in init:
        torch.testing.assert_close(kept[k], init[k], rtol=0, atol=0)
    tuned = train_ppo("two-stage", 0, tmp_path / "finetune", load_config(overrides={
        **TINY, "backbone_mode": "finetune", "init_from": str(two_stage_run),
        "learning_rate": 1e-2}), console=QUIET)
    after = _backbone_weights(load_weights(tuned), "policy.features_extractor.backbone.")
    assert after.keys() == init.keys()
    changed = [k for k in init if not torch.equal(after[k], init[k])]
    assert changed, "finetune must update the backbone"


def test_recipe_holds_nested_policy_kwargs_and_rejects_unknown_ones(tmp_path) -> None:
    cfg = load_config(overrides={"policy_kwargs": {"net_arch": [32, 32], "activation_fn": "relu"}})
    assert cfg.policy_kwargs["net_arch"] == [32, 32]
    with pytest.raises(RunError, match="policy_kwargs: key 'features_extractor_class'"):
        load_config(overrides={"policy_kwargs": {"features_extractor_class": "x"}})
    with pytest.raises(Exception, match="expected a mapping"):
        load_config(overrides={"policy_kwargs": "big"})
    with pytest.raises(RunError, match="needs init_from"):
        train_ppo("two-stage", 0, tmp_path / "x", load_config(overrides={
            **TINY, "backbone_mode": "frozen"}), console=QUIET)


def test_cli_train_ppo_bad_setting_is_one_line(tmp_path, capsys) -> None:
    code = main(["train", "--algo", "ppo", "--backbone", "nature-cnn", "--out",
                 str(tmp_path / "r"), "--set", "n_envs=0"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and "n_envs" in err[0]


def test_corrupt_ppo_checkpoint_is_a_one_line_error(tmp_path) -> None:
    cfg = load_config(overrides={**TINY, "n_envs": 1, "total_timesteps": 16, "n_steps": 16,
                                 "eval_freq": 16})
    out = train_ppo("direct-rgb", 0, tmp_path / "r", cfg, console=QUIET)
    assert main(["curves", str(out), "--out", str(tmp_path / "curves.png")]) == 0
    assert (tmp_path / "curves.png").stat().st_size > 0
    (out / "model.safetensors").write_bytes(b"\x00" * 64)
    with pytest.raises(RunError, match=r"model\.safetensors"):
        load_policy(out)
    obs = _observations(1)[0]
    assert np.asarray(obs["goal"]).shape == (2,)


def test_zero_cost_env_has_rlnavs_spaces() -> None:
    from rlnav.bench.learn import ZeroCostEnv

    kwargs = {"family": "corridor", "obs_keys": ["rgb"], "goal": True, "size": SIZE}
    zero, nav = ZeroCostEnv(**kwargs), NavEnv(**kwargs)
    assert zero.observation_space == nav.observation_space
    obs, _ = zero.reset(seed=0)
    assert zero.observation_space.contains(obs)


@pytest.mark.expensive
def test_tensorboard_holds_every_evaluation_at_its_step(tmp_path) -> None:
    """Issue 25: the eval scalars went through SB3's logger, which wrote them at its next
    dump: each stamped one rollout late, the last evaluation never, a run of one evaluation
    none. TensorBoard must hold evaluations.csv's points, at their timesteps."""
    import csv

    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    cfg = load_config(overrides={**TINY, "total_timesteps": 96, "eval_freq": 32})
    run = train_ppo("direct-rgb", 0, tmp_path / "run", cfg, console=QUIET)
    with (run / "evaluations.csv").open() as f:
        curve = [(int(r["timesteps"]), float(r["success"]), float(r["route_progress"]))
                 for r in csv.DictReader(f)]
    assert len(curve) >= 3
    points: dict[int, list[float]] = {}
    for events in sorted((run / "tb").rglob("events.out.tfevents.*")):
        acc = EventAccumulator(str(events))
        acc.Reload()
        for tag in ("eval/success", "eval/route_progress"):
            if tag in acc.Tags()["scalars"]:
                for e in acc.Scalars(tag):
                    points.setdefault(e.step, []).append(e.value)
    assert sorted(points) == [t for t, *_ in curve]
    for t, success, progress in curve:
        assert points[t] == pytest.approx([success, progress])


@pytest.mark.expensive
def test_sb3_model_zip_holds_the_best_weights(tmp_path) -> None:
    """Issue 25: ``sb3_model.zip`` held the last weights while ``model.safetensors`` held the
    best, so ``PPO.load`` + ``evaluate_policy`` evaluated another policy than ``rlnav eval``."""
    from stable_baselines3 import PPO

    cfg = load_config(overrides={**TINY, "total_timesteps": 96, "eval_freq": 32})
    run = train_ppo("direct-rgb", 0, tmp_path / "run", cfg, console=QUIET)
    best = load_weights(run)
    sb3 = PPO.load(run / "sb3_model.zip", device="cpu").policy.state_dict()
    assert sb3.keys() == {k.removeprefix("policy.") for k in best}
    for k, v in sb3.items():
        assert torch.equal(v, best[f"policy.{k}"]), k
