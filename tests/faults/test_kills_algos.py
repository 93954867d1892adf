"""SIGKILL of behaviour cloning and PPO training at seeded random moments, then ``--resume``."""

import csv
import json

import pytest
import torch
from rich.console import Console
from safetensors.torch import load_file

from rlnav.cli import main

from .kill import kill_and_check, moments, rlnav, temporaries, timed

pytestmark = pytest.mark.expensive
QUIET = Console(quiet=True)


def _sets(**settings) -> tuple[str, ...]:
    return tuple(a for k, v in settings.items() for a in ("--set", f"{k}={v}"))


def test_bc_training_killed_at_random_moments_resumes_to_the_same_weights(tmp_path) -> None:
    from rlnav.demos import DemoSpec, record_demos

    spec = DemoSpec(family="corridor", episodes=4, seed=3, size=(32, 40))
    demos = record_demos(spec, tmp_path / "demos", console=QUIET)
    base = ("train", "--algo", "bc", "--backbone", "direct-rgb", "--seed", "3")
    base += _sets(dataset=demos, steps=32, batch_size=16, eval_freq=16, eval_episodes=1)
    base += _sets(features_dim=16, head_hidden=8)
    whole = timed((*base, "--out", str(tmp_path / "whole")))
    out = tmp_path / "killed"
    for after in moments(3, 5.0, whole, 1):  # one kill: each training costs CI seconds
        kill_and_check(
            "SIGKILL of rlnav train --algo bc", (*base, "--out", str(out), "--resume"), out, after
        )
    done = rlnav(*base, "--out", str(out), "--resume")
    assert done.returncode == 0, done.stderr
    for part in ("pretrained_model", "checkpoints/last/pretrained_model"):
        a = load_file(str(tmp_path / "whole" / part / "model.safetensors"))
        b = load_file(str(out / part / "model.safetensors"))
        assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a), part
    assert json.loads((out / "config.json").read_text())["finished"]
    assert temporaries(out) == []


def _curve(run) -> list[dict[str, str]]:
    with (run / "evaluations.csv").open() as f:
        return list(csv.DictReader(f))


def test_ppo_training_killed_at_random_moments_resumes_and_finishes(tmp_path, capsys) -> None:
    """PPO resumes from its last evaluation's weights and optimiser with fresh episodes (SB3's
    env and rollout state are not saved), so only the curve up to the first kill is the
    uninterrupted run's; the run finishes with every evaluation, nothing half-written."""
    base = ("train", "--algo", "ppo", "--backbone", "direct-rgb", "--seed", "1")
    base += _sets(n_envs=2, vec_env="subproc", n_steps=16, batch_size=16, n_epochs=2)
    base += _sets(total_timesteps=64, eval_freq=32, eval_episodes=1, features_dim=16)
    base += _sets(image_size="[32,40]", max_steps=8)
    whole = timed((*base, "--out", str(tmp_path / "whole")))
    out = tmp_path / "killed"
    kept: list[dict[str, str]] = []
    for after in moments(5, 5.0, whole, 1):
        kill_and_check(
            "SIGKILL of rlnav train --algo ppo", (*base, "--out", str(out), "--resume"), out, after
        )
        if (out / "evaluations.csv").is_file() and not kept:
            kept = _curve(out)  # written before any resume
    done = rlnav(*base, "--out", str(out), "--resume")
    assert done.returncode == 0, done.stderr
    record = json.loads((out / "config.json").read_text())
    assert record["finished"] and record["timesteps"] == 64
    curve, reference = _curve(out), _curve(tmp_path / "whole")
    assert [int(r["timesteps"]) for r in curve] == [32, 64]
    same = ("timesteps", "success", "route_progress")
    for got, want in zip(kept, reference, strict=False):
        assert [got[k] for k in same] == [want[k] for k in same]
    assert temporaries(out) == []
    # the finished run is left as it is only when asked for again with the same settings
    assert main([*base, "--out", str(out), "--resume"]) == 0
    assert main([*base, "--out", str(out), "--resume", "--set", "learning_rate=1e-3"]) == 2
    assert main([*base, "--out", str(out)]) == 2
    err = capsys.readouterr().err.splitlines()
    assert "other settings (learning_rate)" in err[-2] and "already there" in err[-1]
