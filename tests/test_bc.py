"""Behaviour cloning with LeRobot: demos as a LeRobotDataset, the rlnav_bc policy, DAgger."""

import json
import os
import re
import shutil
import subprocess
import sys
import warnings

import numpy as np
import pytest
import torch
from rich.console import Console

from rlnav.agents.expert import Expert
from rlnav.algos.bc.config import load_config
from rlnav.algos.bc.train import train_bc
from rlnav.cli import main
from rlnav.demos import record as demos_mod
from rlnav.demos.record import REPO_ID, DemoSpec, demo_env, open_demos, record_demos
from rlnav.runs import RunError, load_policy, read_record
from rlnav.sim.env import NavEnv

pytestmark = pytest.mark.expensive  # every test here records demos or trains
QUIET = Console(quiet=True)
SIZE = (32, 40)
SPEC = DemoSpec(family="corridor", episodes=6, seed=3, size=SIZE)
TINY = {
    "steps": 24,
    "batch_size": 16,
    "eval_freq": 12,
    "eval_episodes": 1,
    "features_dim": 16,
    "head_hidden": 8,
    "reproducible": False,
}


@pytest.fixture(scope="module")
def demos(tmp_path_factory):
    """Six expert episodes in corridor worlds at 32x40."""
    out = tmp_path_factory.mktemp("demos") / "corridor"
    return record_demos(SPEC, out, console=QUIET)


def _frames(root):
    """Every frame of a dataset through LeRobot's own class, as numpy."""
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    ds = LeRobotDataset(REPO_ID, root=root, video_backend="pyav")
    keys = ("episode_index", "action", "flown_action", "pose", "world_seed", "start_seed")
    return ds, {k: np.stack([np.asarray(ds[i][k]) for i in range(len(ds))]) for k in keys}


def test_demos_read_by_lerobot_with_the_expected_features_and_counts(demos):
    ds, cols = _frames(demos)
    assert ds.num_episodes == SPEC.episodes
    assert ds.num_frames == len(ds) == len(cols["action"]) > SPEC.episodes
    for key in ("observation.images.rgb", "observation.goal", "action", "next.reward",
                "next.done", "next.success", "world_seed", "start_seed", "pose"):
        assert key in ds.features, key
    assert tuple(ds.features["observation.images.rgb"]["shape"]) == (32, 40, 3)
    item = ds[0]
    assert item["observation.images.rgb"].shape == (3, 32, 40)
    assert item["task"] == "fly to the end of the route"
    # expert demos: the action stored is the action flown
    assert np.array_equal(cols["action"], cols["flown_action"])
    assert set(np.unique(cols["episode_index"])) == set(range(SPEC.episodes))


def test_demo_actions_replay_the_expert_episode_exactly(demos):
    _, cols = _frames(demos)
    env = demo_env(SPEC)
    for ep in range(SPEC.episodes):
        rows = np.flatnonzero(cols["episode_index"] == ep)
        world, start = int(cols["world_seed"][rows[0]]), int(cols["start_seed"][rows[0]])
        assert (world, start) == SPEC.episode_seeds(env, ep)
        env.reset(seed=start, options={"world_seed": world})
        for r in rows:
            np.testing.assert_allclose(env.pose, cols["pose"][r], atol=1e-5)
            *_, terminated, truncated, _ = env.step(int(cols["action"][r]))
        assert terminated or truncated  # the recorded episode ended where the replay does


def test_data_show_reads_an_episode_as_lerobot_does_and_draws_it(demos, tmp_path, capsys):
    """``rlnav data show`` (what lerobot-dataset-viz leaves out: goal, pose, labels): the
    episode it reads is LeRobot's, frame for frame; a missing episode is one line, exit 2."""
    from PIL import Image

    from rlnav.demos.show import read_episode

    ds, cols = _frames(demos)
    ep = read_episode(demos, 2)
    rows = np.flatnonzero(cols["episode_index"] == 2)
    np.testing.assert_array_equal(ep.pose, cols["pose"][rows])
    np.testing.assert_array_equal(ep.action, cols["action"][rows].ravel())
    seeds = (int(cols["world_seed"][rows[0]]), int(cols["start_seed"][rows[0]]))
    assert (ep.world_seed, ep.start_seed) == seeds
    for t in (0, len(rows) - 1):
        item = ds[int(rows[t])]
        rgb = (item["observation.images.rgb"].permute(1, 2, 0).numpy() * 255).round()
        np.testing.assert_array_equal(ep.rgb[t], rgb.astype(np.uint8))
        np.testing.assert_allclose(ep.goal[t], item["observation.goal"].numpy())
    out = tmp_path / "episode.png"
    assert main(["data", "show", str(demos), "--episode", "2", "--out", str(out)]) == 0
    assert Image.open(out).size[0] >= 1000
    assert main(["data", "show", str(demos), "--episode", "6"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "no episode 6; it holds episodes 0 to 5" in err[0], err


def test_interrupted_recording_resumes_to_the_same_dataset(demos, tmp_path, monkeypatch):
    monkeypatch.setattr(demos_mod, "CHUNK_EPISODES", 2)
    real = demos_mod._record_chunk
    calls = []

    def dies_on_second_chunk(spec, root, episodes, on_episode):
        calls.append(root.name)
        if len(calls) == 2:
            raise KeyboardInterrupt
        real(spec, root, episodes, on_episode)

    monkeypatch.setattr(demos_mod, "_record_chunk", dies_on_second_chunk)
    out = tmp_path / "demos"
    with pytest.raises(KeyboardInterrupt):
        record_demos(SPEC, out, console=QUIET)
    assert not out.exists()  # nothing half-written under the final name
    monkeypatch.setattr(demos_mod, "_record_chunk", real)
    record_demos(SPEC, out, console=QUIET)
    assert not out.with_name("demos.partial").exists()
    # the three chunks keep a data file each (merging them into one file is quadratic) and
    # read back as the one-chunk recording does: every frame, image and index
    assert len(list((out / "data").rglob("*.parquet"))) == 3
    assert len(list((demos / "data").rglob("*.parquet"))) == 1
    ds_a, a = _frames(demos)
    ds_b, b = _frames(out)
    for k in a:
        assert np.array_equal(a[k], b[k]), k
    for i in range(len(ds_a)):
        x, y = ds_a[i], ds_b[i]
        assert x.keys() == y.keys()
        for k in x:
            assert np.array_equal(np.asarray(x[k]), np.asarray(y[k])), (i, k)


def _obs_sequence(n: int = 6):
    env = NavEnv("corridor", split="test", obs_keys=["rgb"], goal=True, size=SIZE)
    obs, _ = env.reset(seed=4)
    seq = [obs]
    for a in (2, 1, 3, 2, 0)[: n - 1]:
        obs, *_ = env.step(a)
        seq.append(obs)
    return seq


@pytest.fixture(scope="module")
def bc_run(demos, tmp_path_factory):
    """A tiny run through the command line, ``rlnav train --algo bc``."""
    out = tmp_path_factory.mktemp("bc") / "run"
    sets = [f"{k}={str(v).lower() if isinstance(v, bool) else v}" for k, v in TINY.items()]
    args = ["train", "--algo", "bc", "--backbone", "direct-rgb", "--seed", "0", "--out", str(out),
            "--set", f"dataset={demos}"]
    for kv in sets:
        args += ["--set", kv]
    assert main(args) == 0
    return out


def test_bc_checkpoint_is_lerobot_and_acts_as_load_policy(bc_run):
    from rlnav.lerobot_policy.modeling_rlnav_bc import RlnavBCPolicy

    record = read_record(bc_run)
    assert record["algo"] == "bc" and record["finished"]
    ckpt = bc_run / "pretrained_model"
    for name in ("config.json", "model.safetensors", "train_config.json",
                 "policy_preprocessor.json", "policy_postprocessor.json"):
        assert (ckpt / name).is_file(), name
    assert (bc_run / "checkpoints" / "last" / "training_state").is_dir()
    native = RlnavBCPolicy.from_pretrained(ckpt)  # LeRobot's own loader
    policy = load_policy(bc_run)
    assert policy.obs_keys == ("rgb", "goal")
    from rlnav.algos.bc.policy import lerobot_batch

    for obs in _obs_sequence():
        keys = policy.obs_keys
        batch = lerobot_batch({k: np.asarray(obs[k])[None] for k in keys}, keys)
        with torch.inference_mode():
            want = int(native.select_action(batch)[0, 0])
        assert policy.act(obs, {}) == want
        assert torch.equal(policy.logits(obs), native.logits(batch))
    rows = (bc_run / "evaluations.csv").read_text().splitlines()
    assert rows[0].startswith("step,round,episodes,frames,success")
    assert [r.split(",")[0] for r in rows[1:]] == ["12", "24"]


def test_bc_training_changes_weights_and_lowers_the_loss(demos, tmp_path):
    cfg = load_config(overrides={**TINY, "dataset": str(demos), "steps": 60, "eval_freq": 0,
                                 "lr": 3e-3})
    out = train_bc("direct-rgb", 1, tmp_path / "run", cfg, console=QUIET)
    from rlnav.algos.bc.train import BCTrainer

    fresh = BCTrainer("direct-rgb", 1, tmp_path / "other", cfg, QUIET)
    fresh.build()
    fresh.load_frames()
    batch = fresh.pre(fresh.frames.batch(torch.arange(fresh.frames.n)))
    with torch.no_grad():
        before = float(fresh.policy.forward(batch)[0])
        trained = load_policy(out).policy  # type: ignore[attr-defined]
        after = float(trained.forward(batch)[0])
    assert after < before - 0.1, (before, after)


def test_bc_resume_after_an_interruption_gives_the_same_weights(demos, tmp_path, monkeypatch):
    from safetensors.torch import load_file

    import rlnav.algos.bc.train as bc

    cfg = load_config(overrides={**TINY, "dataset": str(demos), "reproducible": True})
    whole = train_bc("direct-rgb", 2, tmp_path / "whole", cfg, console=QUIET)
    real = bc.BCTrainer.evaluate

    def dies_after_first(self, writer):
        row = real(self, writer)
        if self.step == 12:
            raise KeyboardInterrupt
        return row

    monkeypatch.setattr(bc.BCTrainer, "evaluate", dies_after_first)
    with pytest.raises(KeyboardInterrupt):
        train_bc("direct-rgb", 2, tmp_path / "cut", cfg, console=QUIET)
    monkeypatch.setattr(bc.BCTrainer, "evaluate", real)
    with pytest.raises(RunError, match="--resume"):
        train_bc("direct-rgb", 2, tmp_path / "cut", cfg, console=QUIET)
    other = load_config(overrides={**TINY, "dataset": str(demos), "lr": 0.01, "reproducible": True})
    with pytest.raises(RunError, match="lr"):
        train_bc("direct-rgb", 2, tmp_path / "cut", other, resume=True, console=QUIET)
    train_bc("direct-rgb", 2, tmp_path / "cut", cfg, resume=True, console=QUIET)
    last = ("checkpoints", "last", "pretrained_model", "model.safetensors")
    a = load_file(str(whole.joinpath(*last)))
    b = load_file(str((tmp_path / "cut").joinpath(*last)))
    assert a.keys() == b.keys()
    for k in a:
        assert torch.equal(a[k], b[k]), k
    assert read_record(tmp_path / "cut")["steps"] == 24


def test_a_kill_just_after_the_checkpoint_link_resumes_the_whole_history(
    demos, tmp_path, monkeypatch
):
    """The resumable state used to be written beside the checkpoint, after ``last`` was
    linked: a kill in between resumed step 12's checkpoint with step 6's history, and the run
    ended one evaluation short. It is now inside the checkpoint, linked with it."""
    import csv

    import rlnav.algos.bc.train as bc

    cfg = load_config(
        overrides={**TINY, "dataset": str(demos), "reproducible": True, "eval_freq": 6}
    )
    whole = train_bc("direct-rgb", 2, tmp_path / "whole", cfg, console=QUIET)
    real = bc.BCTrainer._write_evaluations

    def killed_at_12(self):
        if self.step == 12:
            raise KeyboardInterrupt  # after the link, before anything else is written
        real(self)

    monkeypatch.setattr(bc.BCTrainer, "_write_evaluations", killed_at_12)
    with pytest.raises(KeyboardInterrupt):
        train_bc("direct-rgb", 2, tmp_path / "cut", cfg, console=QUIET)
    monkeypatch.setattr(bc.BCTrainer, "_write_evaluations", real)
    train_bc("direct-rgb", 2, tmp_path / "cut", cfg, resume=True, console=QUIET)
    learned = ("step", "round", "episodes", "frames", "success", "route_progress", "train_loss")

    def rows(run):
        with (run / "evaluations.csv").open() as f:
            return [{k: r[k] for k in learned} for r in csv.DictReader(f)]

    assert len(rows(whole)) == 4 and rows(tmp_path / "cut") == rows(whole)
    best = [{k: read_record(run)["best"][k] for k in learned} for run in (tmp_path / "cut", whole)]
    assert best[0] == best[1]


def test_frozen_bc_leaves_the_backbone_unchanged_and_finetune_changes_it(demos, tmp_path):
    """A frozen two-stage backbone from a supervised run stays byte-identical under BC; a
    fine-tuned one starts from it and changes."""
    from safetensors.torch import load_file

    from rlnav.algos.supervised.config import load_config as sup_config
    from rlnav.algos.supervised.policy import load_classifier
    from rlnav.algos.supervised.train import train_supervised
    from rlnav.data.collect import CollectConfig, collect

    for split, n, seed in (("train", 32, 0), ("val", 16, 1)):
        collect(CollectConfig("corridor", split, n, seed, height=SIZE[0], width=SIZE[1]),
                tmp_path / split, console=QUIET)
    sup = train_supervised("two-stage", 0, tmp_path / "sup", sup_config(overrides={
        "epochs": 1, "stage1_epochs": 1, "batch_size": 16, "features_dim": 16,
        "train_data": str(tmp_path / "train"), "val_data": str(tmp_path / "val"),
        "reproducible": False,
    }), console=QUIET)
    cfg = load_config(overrides={**TINY, "dataset": str(demos), "backbone_mode": "frozen",
                                 "init_from": str(sup)})
    out = train_bc("two-stage", 0, tmp_path / "bc", cfg, console=QUIET)
    start = load_classifier(sup)[0].backbone.state_dict()
    saved = load_file(str(out / "pretrained_model" / "model.safetensors"))
    for k, v in start.items():
        assert torch.equal(saved[f"backbone.{k}"], v), k
    with warnings.catch_warnings(record=True) as caught:  # quietly: no per-tensor warnings
        warnings.simplefilter("always")
        assert load_policy(out).name == "bc two-stage"
    assert not [w for w in caught if "meta parameter" in str(w.message)]
    # the run loads from its own weights: its init_from run may be moved or gone
    from rlnav.eval.crashes import predicted_depth  # the crash figures' predicted depth

    rgb = np.random.default_rng(0).integers(0, 256, (*SIZE, 3), dtype=np.uint8)
    moved = sup.with_name("sup-moved")
    sup.rename(moved)
    alone = predicted_depth(load_policy(out), rgb)
    moved.rename(sup)
    np.testing.assert_array_equal(alone, predicted_depth(load_policy(out), rgb))
    np.testing.assert_allclose(predicted_depth(load_policy(out), rgb),
                               predicted_depth(load_policy(sup), rgb), rtol=1e-5)
    cfg = load_config(overrides={**TINY, "dataset": str(demos), "backbone_mode": "finetune",
                                 "init_from": str(sup), "lr": 3e-3})
    out = train_bc("two-stage", 0, tmp_path / "bc-finetune", cfg, console=QUIET)
    saved = load_file(str(out / "pretrained_model" / "model.safetensors"))
    assert any(not torch.equal(saved[f"backbone.{k}"], v) for k, v in start.items())
    # one check of the run every algo starts from (issue 24: three checks, three exception
    # types; BC's read the tensors without the finite check and took NaN weights)
    from safetensors.torch import save_file

    from rlnav.algos.ppo.config import load_config as ppo_config
    from rlnav.algos.ppo.train import train_ppo

    nan = tmp_path / "nan"
    shutil.copytree(sup, nan)
    weights = load_file(str(nan / "model.safetensors"))
    first = next(k for k in weights if k.startswith("backbone."))
    weights[first] = torch.full_like(weights[first], float("nan"))
    save_file(weights, str(nan / "model.safetensors"))
    unfinished = tmp_path / "unfinished"
    shutil.copytree(sup, unfinished)
    record = json.loads((unfinished / "config.json").read_text())
    (unfinished / "config.json").write_text(json.dumps({**record, "finished": False}))
    sup_data = {"train_data": str(tmp_path / "train"), "val_data": str(tmp_path / "val"),
                "epochs": 1, "stage1_epochs": 1, "batch_size": 16, "features_dim": 16,
                "reproducible": False}
    trainers = {
        "supervised": lambda start, out: train_supervised("two-stage", 0, out, sup_config(
            overrides={**sup_data, "backbone_mode": "frozen", "init_from": str(start)}), QUIET),
        "bc": lambda start, out: train_bc("two-stage", 0, out, load_config(overrides={
            **TINY, "dataset": str(demos), "backbone_mode": "frozen",
            "init_from": str(start)}), console=QUIET),
        "ppo": lambda start, out: train_ppo("two-stage", 0, out, ppo_config(overrides={
            "image_size": list(SIZE), "features_dim": 16, "backbone_mode": "frozen",
            "init_from": str(start), "total_timesteps": 8, "n_steps": 8, "batch_size": 8,
            "n_envs": 1, "vec_env": "dummy", "reproducible": False}), console=QUIET),
    }
    for start, said in ((nan, "holds NaN or inf"), (unfinished, "has not finished")):
        for algo, train in trainers.items():
            with pytest.raises(RunError, match=rf"init_from=|{start}") as exc:
                train(start, tmp_path / f"{algo}-{start.name}")
            assert said in str(exc.value), (algo, str(exc.value))
            assert not (tmp_path / f"{algo}-{start.name}" / "model.safetensors").exists()


def test_one_dagger_round_adds_expert_labelled_episodes(demos, tmp_path):
    cfg = load_config(overrides={**TINY, "dataset": str(demos), "dagger_rounds": 1,
                                 "dagger_episodes": 2, "dagger_steps": 12})
    out = train_bc("direct-rgb", 0, tmp_path / "run", cfg, console=QUIET)
    assert open_demos(demos).meta.total_episodes == SPEC.episodes  # the user's demos untouched
    ds, cols = _frames(out / "dataset")
    assert ds.num_episodes == SPEC.episodes + 2
    new = cols["episode_index"] >= SPEC.episodes
    # the new episodes were flown by the policy; the expert's label is stored as the action
    env, expert = demo_env(SPEC), Expert()
    from rlnav.agents.base import PRIVILEGED_KEY

    for ep in (SPEC.episodes, SPEC.episodes + 1):
        rows = np.flatnonzero(cols["episode_index"] == ep)
        obs, info = env.reset(seed=int(cols["start_seed"][rows[0]]),
                              options={"world_seed": int(cols["world_seed"][rows[0]])})
        for r in rows:
            label = expert.act(obs, {**info, PRIVILEGED_KEY: env.privileged_view()})
            assert label == int(cols["action"][r])
            obs, _, _, _, info = env.step(int(cols["flown_action"][r]))
    assert new.sum() > 0
    assert open_demos(out / "dagger" / "round-1").meta.total_episodes == 2
    rows = (out / "evaluations.csv").read_text().splitlines()
    assert rows[-1].split(",")[1] == "1"  # the last evaluation is after round 1


def test_dagger_resume_after_a_round_gives_the_same_weights(demos, tmp_path, monkeypatch):
    """Killed after its first DAgger round's training, a run resumes to the uninterrupted
    run's weights, reusing the round's recorded episodes."""
    from safetensors.torch import load_file

    import rlnav.algos.bc.train as bc

    cfg = load_config(overrides={**TINY, "dataset": str(demos), "dagger_rounds": 2,
                                 "dagger_episodes": 1, "dagger_steps": 12, "eval_freq": 0,
                                 "reproducible": True})
    whole = train_bc("direct-rgb", 3, tmp_path / "whole", cfg, console=QUIET)
    real = bc.BCTrainer.evaluate

    def dies_after_round_one(self, writer):
        row = real(self, writer)
        if self.round == 1:
            raise KeyboardInterrupt
        return row

    monkeypatch.setattr(bc.BCTrainer, "evaluate", dies_after_round_one)
    with pytest.raises(KeyboardInterrupt):
        train_bc("direct-rgb", 3, tmp_path / "cut", cfg, console=QUIET)
    monkeypatch.setattr(bc.BCTrainer, "evaluate", real)
    assert (tmp_path / "cut" / "dagger" / "round-1").is_dir()
    assert not (tmp_path / "cut" / "dagger" / "round-2").exists()
    train_bc("direct-rgb", 3, tmp_path / "cut", cfg, resume=True, console=QUIET)
    last = ("checkpoints", "last", "pretrained_model", "model.safetensors")
    a, b = load_file(str(whole.joinpath(*last))), load_file(str((tmp_path / "cut").joinpath(*last)))
    for k in a:
        assert torch.equal(a[k], b[k]), k
    assert open_demos(tmp_path / "cut" / "dataset").meta.total_episodes == SPEC.episodes + 2


def test_the_policy_mirrors_in_forward_as_rlnav_mirrors_its_batches(demos, tmp_path):
    """lerobot-train's recipe is rlnav's (issue 24, defect 9): in training mode the policy's
    forward mirrors each sample with probability 1/2 from torch's generator, exactly as
    rlnav's trainer mirrors the batches it builds; rlnav's trainer turns the policy's off."""
    from rlnav.algos.bc.train import BCTrainer
    from rlnav.lerobot_policy.modeling_rlnav_bc import mirrored

    cfg = load_config(overrides={**TINY, "dataset": str(demos)})
    trainer = BCTrainer("direct-rgb", 0, tmp_path / "run", cfg, QUIET)
    trainer.build()
    trainer.load_frames()
    policy = trainer.policy
    assert policy.config.flip_augmentation and not policy.mirror_in_forward
    idx = torch.arange(12)
    plain = trainer.pre(trainer.frames.batch(idx))
    flip = torch.rand(12, generator=torch.Generator().manual_seed(1)) < 0.5
    assert bool(flip.any()) and not bool(flip.all())
    # rlnav's batches mirrored where flip is: the function the policy's forward uses
    own = trainer.pre(trainer.frames.batch(idx, flip))
    mine = mirrored(plain, flip, 5)
    assert own.keys() == mine.keys()
    assert all(torch.equal(v, mine[k]) if torch.is_tensor(v) else v == mine[k]
               for k, v in own.items())
    # known answers: width reversed, bearing negated, primitive k -> 4 - k, the rest untouched
    rgb, goal, action = (plain[k] for k in ("observation.images.rgb", "observation.goal", "action"))
    assert torch.equal(mine["observation.images.rgb"][flip], rgb[flip].flip(-1))
    assert torch.equal(mine["observation.goal"][flip][:, 1], -goal[flip][:, 1])
    action = action.reshape(-1)
    assert torch.equal(mine["action"].reshape(-1)[flip], 4 - action[flip])
    assert torch.equal(mine["observation.images.rgb"][~flip], rgb[~flip])
    assert torch.equal(mirrored(mine, flip, 5)["action"].reshape(-1), action)
    # in lerobot-train the policy mirrors itself: the same loss as on the mirrored batch (the
    # generator advanced by the same draw, so that any dropout draws the same masks)
    def loss(batch, mirror: bool):
        policy.mirror_in_forward = mirror
        torch.manual_seed(7)
        if not mirror:
            drawn = torch.rand(12) < 0.5
            batch = batch(drawn) if callable(batch) else batch
        with torch.no_grad():
            return policy.forward(batch)[0]

    policy.train()
    inside = loss(plain, True)
    assert torch.equal(inside, loss(lambda drawn: mirrored(plain, drawn, 5), False))
    assert not torch.equal(inside, loss(plain, False))  # it did mirror some samples
    policy.eval()
    assert torch.equal(loss(plain, True), loss(plain, False))  # not outside training


def test_the_policy_config_is_derived_from_the_recipe_and_lerobot_train_defaults_are_its():
    """rlnav_bc's config comes from the BC recipe through one table (POLICY_FIELDS), and the
    defaults lerobot-train gets are those of the packaged recipe, so that the unmodified
    lerobot-train trains rlnav's recipe."""
    import dataclasses

    from rlnav.algos.bc.config import POLICY_FIELDS, policy_config
    from rlnav.lerobot_policy import RlnavBCConfig

    recipe = load_config()
    lerobot_defaults = {f.name: f.default for f in dataclasses.fields(RlnavBCConfig)}
    for key, field in POLICY_FIELDS.items():
        assert getattr(recipe, key) == lerobot_defaults[field], (key, field)
    custom = load_config(overrides={"features_dim": 32, "flip": False, "lr": 3e-3,
                                    "frames": 3, "fusion": "gru", "head_hidden": 0})
    made = policy_config(custom, "direct-rgb", 700)
    assert (made.features_dim, made.flip_augmentation, made.optimizer_lr, made.n_obs_steps,
            made.fusion, made.head_hidden) == (32, False, 3e-3, 3, "gru", 0)
    assert (made.backbone, made.scheduler_decay_steps, made.push_to_hub) == (
        "direct-rgb", 700, False)


def test_lerobot_train_trains_the_same_policy_and_rlnav_flies_it(demos, tmp_path):
    """The unmodified ``lerobot-train`` with rlnav installed; the checkpoint goes through
    ``load_policy`` and ``rlnav eval``."""
    out = tmp_path / "lerobot"
    exe = shutil.which("lerobot-train", path=os.path.dirname(sys.executable))
    assert exe is not None
    cmd = [exe, "--policy.discover_packages_path=rlnav.lerobot_policy", "--policy.type=rlnav_bc",
           "--policy.backbone=direct-rgb", "--policy.features_dim=16", "--policy.device=cpu",
           "--policy.push_to_hub=false", f"--dataset.repo_id={REPO_ID}",
           f"--dataset.root={demos}", f"--output_dir={out}", "--steps=4", "--batch_size=4",
           "--save_freq=2", "--num_workers=0", "--wandb.enable=false"]
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=300,
                          env={**os.environ, "HF_HUB_OFFLINE": "1"})
    assert done.returncode == 0, done.stderr[-2000:]
    ckpt = out / "checkpoints" / "last" / "pretrained_model"
    policy = load_policy(ckpt)
    from rlnav.algos.bc.policy import lerobot_batch
    from rlnav.lerobot_policy.modeling_rlnav_bc import RlnavBCPolicy

    native = RlnavBCPolicy.from_pretrained(ckpt)
    for obs in _obs_sequence():
        keys = policy.obs_keys
        batch = lerobot_batch({k: np.asarray(obs[k])[None] for k in keys}, keys)
        with torch.inference_mode():
            assert policy.act(obs, {}) == int(native.select_action(batch)[0, 0])
    assert main(["eval", str(ckpt), "--family", "corridor", "--episodes", "1",
                 "--out", str(tmp_path / "eval")]) == 0
    line = json.loads((tmp_path / "eval" / "episodes.jsonl").read_text().splitlines()[0])
    assert line["algo"] == "bc" and line["backbone"] == "direct-rgb"
    # rlnav's closed-loop model selection over lerobot-train's checkpoints (steps 2 and 4)
    assert main(["select-checkpoint", str(out), "--episodes", "2", "--fast"]) == 0
    chosen = json.loads((out / "rlnav_selection.json").read_text())
    assert [r["step"] for r in chosen["checkpoints"]] == [2, 4]
    assert chosen["validation"] == {"family": "corridor", "task": "route", "split": "val",
                                    "episodes": 2, "seed": 10_000}
    scores = [(r["success"], r["route_progress"]) for r in chosen["checkpoints"]]
    first_best = scores.index(max(scores))  # the earliest of the best, as rlnav's BC keeps
    assert chosen["best"]["step"] == [2, 4][first_best]
    assert chosen["best"]["path"] == str(out / "checkpoints" / f"{chosen['best']['step']:06d}"
                                         / "pretrained_model")


def test_corrupt_demos_and_checkpoints_give_one_line_errors(demos, bc_run, tmp_path, capsys):
    broken = tmp_path / "broken"
    shutil.copytree(demos, broken)
    parquet = next((broken / "data").rglob("*.parquet"))
    parquet.write_bytes(parquet.read_bytes()[:100])
    code = main(["train", "--algo", "bc", "--backbone", "direct-rgb", "--out",
                 str(tmp_path / "r1"), "--set", f"dataset={broken}"])
    err = capsys.readouterr().err
    assert code == 2 and "Traceback" not in err and len(err.strip().splitlines()) == 1
    assert str(broken) in err
    code = main(["train", "--algo", "bc", "--backbone", "direct-rgb", "--out",
                 str(tmp_path / "r2"), "--set", f"dataset={tmp_path / 'nothing'}"])
    err = capsys.readouterr().err
    assert code == 2 and "rlnav_demos.json" in err and len(err.strip().splitlines()) == 1
    run = tmp_path / "run"
    shutil.copytree(bc_run, run, symlinks=True)
    weights = run / "pretrained_model" / "model.safetensors"
    weights.write_bytes(weights.read_bytes()[:200])
    code = main(["eval", str(run), "--family", "corridor", "--episodes", "1",
                 "--out", str(tmp_path / "ev")])
    err = capsys.readouterr().err
    assert code == 2 and "Traceback" not in err and len(err.strip().splitlines()) == 1
    assert "pretrained_model" in err


def test_bench_bc_reports_both_ways(demos, capsys):
    assert main(["bench", "bc", "--demos", str(demos), "--steps", "2", "--batch-size", "8"]) == 0
    out = capsys.readouterr().out
    for key in ("direct-rgb scratch: rlnav samples/s", "two-stage frozen: lerobot data-wait share",
                "rlnav / lerobot samples/s"):
        assert key in out, key


def test_depth_and_normal_demos_train_an_oracle_bc_policy(tmp_path):
    """--images rgb,depth,normal stores the true geometry; a backbone reading it trains on it
    and flies with it."""
    spec = DemoSpec(family="corridor", episodes=1, seed=5, size=SIZE,
                    images=("rgb", "depth", "normal"))
    root = record_demos(spec, tmp_path / "demos", console=QUIET)
    ds = open_demos(root)
    item = ds[0]
    assert tuple(item["observation.depth"].shape) == (32, 40, 1)
    assert tuple(item["observation.normal"].shape) == (32, 40, 3)
    env = demo_env(spec)
    world, start = int(item["world_seed"]), int(item["start_seed"])
    obs, _ = env.reset(seed=start, options={"world_seed": world})
    np.testing.assert_allclose(item["observation.depth"].numpy(), obs["depth"], atol=1e-6)
    cfg = load_config(overrides={**TINY, "dataset": str(root), "eval_freq": 0})
    out = train_bc("oracle", 0, tmp_path / "run", cfg, console=QUIET)
    policy = load_policy(out)
    assert set(policy.obs_keys) == {"depth", "normal", "goal"}
    assert policy.act(obs, {}) in range(5)


def test_a_processor_file_naming_code_runs_nothing(bc_run, tmp_path, capsys):
    """A shared BC run whose preprocessor names ``os.system``, or a class of a module planted on
    the path whose import has a side effect, is refused before anything is imported or called:
    one line, exit 2, no file made (``rlnav eval``'s own entry point, in this process)."""
    planted = tmp_path / "planted"
    (planted / "evilpkg").mkdir(parents=True)
    (planted / "evilpkg" / "__init__.py").write_text("")
    marker = tmp_path / "IMPORTED"
    (planted / "evilpkg" / "mod.py").write_text(
        f"open({str(marker)!r}, 'w').close()\nclass Net:\n    pass\n"
    )
    pwned = tmp_path / "PWNED"
    run = tmp_path / "shared"
    shutil.copytree(bc_run, run)
    pre = run / "pretrained_model" / "policy_preprocessor.json"
    good = pre.read_text()

    def plant(step):
        record = json.loads(good)
        record["steps"].insert(0, step)
        pre.write_text(json.dumps(record))

    plant({"class": "os.system", "config": {"command": f"touch {pwned}"}})
    code = main(["eval", str(run), "--family", "corridor", "--episodes", "1",
                 "--out", str(tmp_path / "ev")])
    err = capsys.readouterr().err
    assert code == 2 and "Traceback" not in err and len(err.strip().splitlines()) == 1
    assert "policy_preprocessor.json: step 0: key 'class' is not allowed" in err
    assert not pwned.exists()
    plant({"class": "evilpkg.mod:Net", "config": {}})
    sys.path.insert(0, str(planted))
    try:
        with pytest.raises(RunError, match="key 'class' is not allowed"):
            load_policy(run)
    finally:
        sys.path.remove(str(planted))
        sys.modules.pop("evilpkg", None)
    assert not marker.exists() and "evilpkg.mod" not in sys.modules


def test_demo_seeds_fly_other_worlds() -> None:
    """A known answer (issue 24): ``--seed S`` started at world S, so seeds 0 and 1 shared 199
    of 200 worlds. Seed 0 keeps its worlds (the committed demos'); other seeds draw theirs."""
    env = NavEnv(family="corridor", split="train", size=SIZE)
    worlds = {
        s: {DemoSpec("corridor", episodes=200, seed=s).episode_seeds(env, i)[0] for i in range(200)}
        for s in range(4)
    }
    assert worlds[0] == set(range(env.seeds.start, env.seeds.start + 200))
    for a in range(4):
        for b in range(a + 1, 4):
            assert len(worlds[a] & worlds[b]) <= 2, (a, b)
    env.close()


def test_a_lerobot_checkpoint_is_keyed_by_its_fusion_seed_and_recipe(demos, tmp_path) -> None:
    """A known answer (issue 24): a LeRobot checkpoint folder was keyed ``fusion none, seed -1``
    whatever it was trained with, so two stack/3 checkpoints of seeds 0 and 1 merged into one
    mislabelled row."""
    from rlnav.eval.run import resolve_all

    cfg = load_config(overrides={**TINY, "dataset": str(demos), "steps": 2, "eval_freq": 0,
                                 "fusion": "stack", "frames": 3})
    runs = [train_bc("direct-rgb", s, tmp_path / f"s{s}", cfg, console=QUIET) for s in (0, 1)]
    keys = [k for k, _ in resolve_all([str(r / "pretrained_model") for r in runs])]
    assert [(k.fusion, k.seed) for k in keys] == [("stack/3", 0), ("stack/3", 1)]
    assert keys[0].recipe == keys[1].recipe and keys[0].label == keys[1].label


def test_a_bc_run_records_its_demos_content_hash(demos, tmp_path) -> None:
    """Issue 24: a run's provenance is the content it trained on. The hash changes with one
    byte of one image and not with the dataset's place."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    from rlnav.data.format import DatasetError
    from rlnav.demos.content import CONTENT_FILE, demos_content_hash, verify_content

    copy = shutil.copytree(demos, tmp_path / "copy")
    assert demos_content_hash(copy) == demos_content_hash(demos)
    assert verify_content(demos) == (demos_content_hash(demos), True)  # written at recording
    path = next((copy / "data").rglob("*.parquet"))
    table = pq.read_table(path)
    images = table.column("observation.images.rgb").to_pylist()
    png = bytearray(images[0]["bytes"])
    png[-20] ^= 1  # inside the last chunk's data: the image decodes to other pixels or fails
    images[0] = {"bytes": bytes(png), "path": None}
    i = table.schema.get_field_index("observation.images.rgb")
    field = table.schema.field(i)
    pq.write_table(table.set_column(i, field, pa.array(images, field.type)), path)
    assert demos_content_hash(copy) != demos_content_hash(demos)
    # the hash written at recording finds the changed file, in training and in `data verify`
    with pytest.raises(DatasetError, match=rf"^{re.escape(str(path))}: differs from the recording"):
        verify_content(copy)
    changed = load_config(overrides={**TINY, "dataset": str(copy), "steps": 1, "eval_freq": 0})
    with pytest.raises(DatasetError, match="differs from the recording"):
        train_bc("direct-rgb", 0, tmp_path / "changed", changed, console=QUIET)
    assert main(["data", "verify", str(copy)]) == 2
    assert main(["data", "verify", str(demos)]) == 0
    (copy / "meta" / CONTENT_FILE).unlink()  # a change meant: hashed as it is, nothing compared
    assert verify_content(copy) == (demos_content_hash(copy), False)
    cfg = load_config(overrides={**TINY, "dataset": str(demos), "steps": 1, "eval_freq": 0})
    run = train_bc("direct-rgb", 0, tmp_path / "run", cfg, console=QUIET)
    assert read_record(run)["datasets"]["demos"]["content_sha256"] == demos_content_hash(demos)
    assert verify_content(demos)[1]  # LeRobot's reading wrote nothing into the dataset


def _edit_dataset(*args: str) -> None:
    """LeRobot's own ``lerobot-edit-dataset``, unmodified, in a subprocess."""
    exe = shutil.which("lerobot-edit-dataset", path=os.path.dirname(sys.executable))
    assert exe is not None
    done = subprocess.run([exe, *args], capture_output=True, text=True, timeout=300,
                          env={**os.environ, "HF_HUB_OFFLINE": "1"})
    assert done.returncode == 0, done.stderr[-2000:]


def test_lerobot_edit_dataset_copies_keep_the_spec_and_train(demos, tmp_path) -> None:
    """Issue 25: LeRobot's tools drop ``meta/rlnav_demos.json``; the spec rides in the
    ``action`` feature's ``info``, which they keep, so their copies train and a changed copy
    of either is refused."""
    from dataclasses import replace

    from rlnav.data.format import DatasetError
    from rlnav.demos.schema import load_demo_spec

    kept = tmp_path / "kept"
    _edit_dataset(f"--repo_id={REPO_ID}", f"--root={demos}", "--new_repo_id=rlnav/kept",
                  f"--new_root={kept}", "--operation.type=delete_episodes",
                  "--operation.episode_indices=[0, 2]")
    assert not (kept / "meta" / "rlnav_demos.json").exists()
    assert not (kept / "meta" / "rlnav_content.json").exists()  # hashed as it is, not compared
    assert load_demo_spec(kept) == replace(SPEC, episodes=SPEC.episodes - 2)
    _, cols = _frames(kept)
    _, original = _frames(demos)
    assert set(cols["world_seed"].ravel()) == set(original["world_seed"].ravel()) - {
        int(original["world_seed"][original["episode_index"] == e][0]) for e in (0, 2)}
    cfg = load_config(overrides={**TINY, "dataset": str(kept), "steps": 2, "eval_freq": 0})
    run = train_bc("direct-rgb", 0, tmp_path / "run", cfg, console=QUIET)
    assert read_record(run)["datasets"]["demos"]["episodes"] == SPEC.episodes - 2
    # the split's parts merged back by LeRobot hold every episode again
    parts = tmp_path / "parts"
    _edit_dataset(f"--repo_id={REPO_ID}", f"--root={demos}", f"--new_root={parts}",
                  "--operation.type=split", '--operation.splits={"a": [0, 1, 2], "b": [3, 4, 5]}')
    merged = tmp_path / "merged"
    _edit_dataset("--new_repo_id=rlnav/merged", f"--new_root={merged}", "--operation.type=merge",
                  "--operation.repo_ids=['rlnav/a', 'rlnav/b']",
                  f"--operation.roots=['{parts / 'a'}', '{parts / 'b'}']")
    assert load_demo_spec(merged) == SPEC
    # the two copies of the spec must agree where both are present
    info = demos / "meta" / "info.json"
    changed = tmp_path / "changed"
    shutil.copytree(demos, changed)
    record = json.loads(info.read_text())
    record["features"]["action"]["info"]["rlnav_demos"]["task"] = "roam"
    (changed / "meta" / "info.json").write_text(json.dumps(record))
    with pytest.raises(DatasetError, match=r"info.json: its carried spec says task = 'roam'"):
        load_demo_spec(changed)


def test_a_family_file_comes_back_from_the_carried_spec(tmp_path) -> None:
    """Demos recorded in a family file of one's own: LeRobot's copy lacks ``meta/family.yaml``;
    rlnav writes it back, byte for byte, from the text ``info.json`` carries."""
    import yaml

    from rlnav.demos.schema import FAMILY_FILE, load_demo_spec
    from rlnav.world.config import envs_dir

    family = tmp_path / "wide.yaml"
    spec = yaml.safe_load((envs_dir() / "corridor.yaml").read_text())
    spec["params"]["width_m"] = [2.4, 2.6]
    family.write_text(yaml.safe_dump(spec))
    root = record_demos(DemoSpec(family=str(family), episodes=2, size=SIZE), tmp_path / "d",
                        console=QUIET)
    copy = tmp_path / "copy"
    _edit_dataset(f"--repo_id={REPO_ID}", f"--root={root}", "--new_repo_id=rlnav/copy",
                  f"--new_root={copy}", "--operation.type=delete_episodes",
                  "--operation.episode_indices=[0]")
    assert not (copy / "meta" / FAMILY_FILE).exists()
    got = load_demo_spec(copy)
    assert got.family == str(copy / "meta" / FAMILY_FILE) and got.episodes == 1
    assert (copy / "meta" / FAMILY_FILE).read_bytes() == family.read_bytes()
    (copy / "meta" / FAMILY_FILE).write_text(family.read_text() + "\n# changed\n")
    with pytest.raises(Exception, match="not the family file"):
        load_demo_spec(copy)


def test_the_best_camera_recipe_trains_in_a_tiny_budget(demos, tmp_path) -> None:
    """policies/bc-dagger-2000.yaml (issue 28's best camera-only recipe) trains through
    ``rlnav train --recipe`` with its budgets cut down, records the recipe's own settings for
    everything not cut, runs its DAgger round and flies through load_policy."""
    import dataclasses

    from rlnav.runs.recipe import recipes_dir

    recipe_file = recipes_dir("policies") / "bc-dagger-2000.yaml"
    recipe, plain = load_config(recipe_file), load_config()
    assert recipe.dagger_rounds > 0 and recipe.backbone_mode == "scratch"
    # kept uncut, so that a run of policies/bc.yaml instead would be told apart
    assert recipe.dagger_steps != plain.dagger_steps
    cut = {"steps": 12, "batch_size": 16, "eval_freq": 0, "eval_episodes": 1,
           "dagger_rounds": 1, "dagger_episodes": 1}
    out = tmp_path / "best"
    args = ["train", "--algo", "bc", "--backbone", "direct-rgb", "--seed", "0", "--out",
            str(out), "--recipe", str(recipe_file), "--set", f"dataset={demos}"]
    for key, value in cut.items():
        args += ["--set", f"{key}={value}"]
    assert main(args) == 0
    record = read_record(out)
    assert record["finished"]
    want = dataclasses.asdict(load_config(recipe_file, {**cut, "dataset": str(demos)}))
    for key, value in want.items():
        if key != "dataset":
            assert record["recipe"][key] == value, key
    assert open_demos(out / "dagger" / "round-1").meta.total_episodes == 1
    policy = load_policy(out)
    assert policy.act(_obs_sequence(1)[0], {}) in range(5)
    # the recipe's note flies the final policy: the last checkpoint, after the DAgger round
    final = out / "checkpoints" / "last" / "pretrained_model"
    assert read_record(out)["steps"] == cut["steps"] + recipe.dagger_steps
    assert load_policy(final).act(_obs_sequence(1)[0], {}) in range(5)
