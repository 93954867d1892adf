"""PPO's ``--resume`` continues exactly: stopped after an evaluation, it ends with the
uninterrupted run's weights and learning curve, for plain, windowed, recurrent and frozen runs."""

import csv
import json

import pytest
import torch
from safetensors.torch import load_file

from rlnav.algos.ppo import train as ppo
from rlnav.algos.ppo.config import load_config
from rlnav.algos.ppo.train import train_ppo
from rlnav.runs import RunError
from tests.reliability import tally
from tests.test_ppo import QUIET, TINY

# two rollouts of 2 envs x 16 steps, an evaluation after each; episodes of up to 11 steps, so a
# rollout ends inside an episode that the resume has to fly again
BUDGET = {**TINY, "total_timesteps": 64, "max_steps": 11, "reproducible": True}


class Stopped(Exception):
    """Stands for the process dying right after the first evaluation's checkpoint."""


def _stop_after_first_checkpoint(monkeypatch) -> None:
    save = ppo.PPOTrainer._save_last

    def save_then_stop(self, tensors, timesteps):
        save(self, tensors, timesteps)
        if timesteps == 32:
            raise Stopped

    monkeypatch.setattr(ppo.PPOTrainer, "_save_last", save_then_stop)


def learning_curve(run) -> list[dict[str, str]]:
    with (run / "evaluations.csv").open() as f:
        return [{k: v for k, v in row.items() if k != "wall_s"} for row in csv.DictReader(f)]


def same_tensors(a, b) -> bool:
    a, b = load_file(str(a)), load_file(str(b))
    return a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)


def _last(run):
    state = json.loads((run / "last" / "state.json").read_text())
    return run / "last" / state["checkpoint"]


@pytest.mark.parametrize(
    "settings",
    [
        {},
        {"frames": 3, "fusion": "stack"},
        {"recurrent": "lstm"},
        {"frames": 3, "fusion": "late", "backbone_mode": "frozen"},
    ],
    ids=["plain", "stack", "lstm", "frozen-late"],
)
def test_resume_after_an_evaluation_ends_with_the_uninterrupted_weights(
    settings, direct_rgb_run, tmp_path, monkeypatch
) -> None:
    if settings.get("backbone_mode") == "frozen":
        settings = {**settings, "init_from": str(direct_rgb_run)}
    cfg = load_config(overrides={**BUDGET, **settings})
    whole = train_ppo("direct-rgb", 5, tmp_path / "whole", cfg, console=QUIET)
    with monkeypatch.context() as m:
        _stop_after_first_checkpoint(m)
        with pytest.raises(Stopped):
            train_ppo("direct-rgb", 5, tmp_path / "stopped", cfg, console=QUIET)
    stopped = tmp_path / "stopped"
    saved = json.loads((_last(stopped) / "rollout.json").read_text())
    assert any(env["actions"] for env in saved["envs"]), "no episode to fly again: a weak test"
    train_ppo("direct-rgb", 5, stopped, cfg, resume=True, console=QUIET)
    assert same_tensors(whole / "model.safetensors", stopped / "model.safetensors")
    assert same_tensors(
        _last(whole) / "weights.safetensors", _last(stopped) / "weights.safetensors"
    )
    assert learning_curve(stopped) == learning_curve(whole) and len(learning_curve(whole)) == 2
    assert [p.name for p in (stopped / "last").iterdir()] == [
        p.name for p in (whole / "last").iterdir()
    ]


def test_a_replay_that_does_not_come_back_is_refused(tmp_path, monkeypatch) -> None:
    """If the saved episode does not lead to the saved observation (another world code, a
    nondeterministic env), the resume says so instead of continuing from somewhere else."""
    cfg = load_config(overrides=BUDGET)
    with monkeypatch.context() as m:
        _stop_after_first_checkpoint(m)
        with pytest.raises(Stopped):
            train_ppo("direct-rgb", 5, tmp_path / "run", cfg, console=QUIET)
    record = _last(tmp_path / "run") / "rollout.json"
    saved = json.loads(record.read_text())
    moved = next(env for env in saved["envs"] if env["actions"])
    moved["actions"][0] = (moved["actions"][0] + 2) % 5
    record.write_text(json.dumps(saved))
    with pytest.raises(RunError, match="did not come back to its saved observation"):
        train_ppo("direct-rgb", 5, tmp_path / "run", cfg, resume=True, console=QUIET)


def test_a_bad_state_file_is_refused_and_loses_no_checkpoint(tmp_path, monkeypatch) -> None:
    """``--resume`` checks ``last/state.json`` and the rollout record before it removes or reads
    anything: a name outside ``last/``, garbage, a missing key or a rollout record of the wrong
    shape is one line, and the real checkpoint is still there afterwards (and then resumes)."""
    cfg = load_config(overrides=BUDGET)
    run = tmp_path / "run"
    with monkeypatch.context() as m:
        _stop_after_first_checkpoint(m)
        with pytest.raises(Stopped):
            train_ppo("direct-rgb", 5, run, cfg, console=QUIET)
    state_path = run / "last" / "state.json"
    good = state_path.read_text()
    real = _last(run)
    files = sorted(p.name for p in real.iterdir())
    outside = tmp_path / "outside"
    outside.mkdir()
    for bad, message in [
        ({"checkpoint": "../../outside"}, "must name a folder of last/"),
        ({"checkpoint": str(outside)}, "must name a folder of last/"),
        ({"checkpoint": "999999999999"}, "which is not a folder there"),
        ({"timesteps": "32"}, "'timesteps' must be a whole number"),
        ({"history": [1, 2]}, "'history.0' must be an evaluation row"),
        ({"best": [1]}, "'best' must be null"),
    ]:
        state_path.write_text(json.dumps({**json.loads(good), **bad}))
        tally("files", "a PPO run's last/state.json or rollout record tampered", "tried")
        with pytest.raises(RunError, match=message):
            train_ppo("direct-rgb", 5, run, cfg, resume=True, console=QUIET)
        assert sorted(p.name for p in real.iterdir()) == files
        tally("files", "a PPO run's last/state.json or rollout record tampered", "refused")
    state_path.write_text("{not json")
    with pytest.raises(RunError, match="not valid JSON"):
        train_ppo("direct-rgb", 5, run, cfg, resume=True, console=QUIET)
    state_path.write_text(good)
    rollout = real / "rollout.json"
    saved = rollout.read_text()
    for text in ("[1, 2]", json.dumps({**json.loads(saved), "numpy_rng": [1]})):
        rollout.write_text(text)
        with pytest.raises(RunError, match=r"rollout\.json"):
            train_ppo("direct-rgb", 5, run, cfg, resume=True, console=QUIET)
        assert sorted(p.name for p in real.iterdir()) == files
    rollout.write_text(saved)
    train_ppo("direct-rgb", 5, run, cfg, resume=True, console=QUIET)
    assert json.loads((run / "config.json").read_text())["finished"]


def test_the_restored_observation_keeps_sb3s_memory_layout() -> None:
    """SB3's image transpose hands PPO a channels-last view of a channels-first array; the
    resume restored a contiguous copy, on which a convolution rounds otherwise, so the first
    update after a resume differed in the last bits (seen with MKL's COMPATIBLE branch)."""
    import numpy as np

    from rlnav.algos.ppo.resume import _axes_order, _in_axes_order

    nhwc = np.arange(2 * 32 * 40 * 3, dtype=np.uint8).reshape(2, 32, 40, 3)
    view = np.transpose(nhwc, (0, 3, 1, 2))  # what VecTransposeImage gives
    saved = np.ascontiguousarray(view)  # what safetensors keeps
    assert saved.strides != view.strides
    back = _in_axes_order(saved, _axes_order(view))
    assert back.strides == view.strides and np.array_equal(back, view)
    plain = np.zeros((2, 2), np.float32)
    assert _in_axes_order(plain, _axes_order(plain)) is plain
    assert _in_axes_order(plain, None) is plain
