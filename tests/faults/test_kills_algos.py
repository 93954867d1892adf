"""SIGKILL of behaviour cloning and PPO training at seeded random moments, then ``--resume``."""

import json
import signal

import pytest
from rich.console import Console

from rlnav.cli import main
from tests.test_ppo_resume import learning_curve, same_tensors

from .kill import kill_and_check, moments, rlnav, temporaries, timed, timed_after

pytestmark = pytest.mark.expensive
QUIET = Console(quiet=True)


def _sets(**settings) -> tuple[str, ...]:
    return tuple(a for k, v in settings.items() for a in ("--set", f"{k}={v}"))


def test_bc_training_killed_at_random_moments_resumes_to_the_same_weights(tmp_path) -> None:
    from rlnav.demos.record import DemoSpec, record_demos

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
        weights = f"{part}/model.safetensors"
        assert same_tensors(tmp_path / "whole" / weights, out / weights), part
    assert json.loads((out / "config.json").read_text())["finished"]
    assert temporaries(out) == []


FIRST = "whole/last/state.json"  # the first checkpoint of the uninterrupted run


def test_ppo_training_killed_at_random_moments_resumes_to_the_same_weights(
    tmp_path, capsys
) -> None:
    """PPO's resume continues from its last evaluation's weights, optimiser, envs' episodes,
    observation and generators (rlnav.algos.ppo.resume), so it ends where the uninterrupted run
    does: same weights, same learning curve; nothing half-written on the way."""
    base = ("train", "--algo", "ppo", "--backbone", "direct-rgb", "--seed", "1")
    base += _sets(n_envs=2, vec_env="subproc", n_steps=16, batch_size=16, n_epochs=2)
    base += _sets(total_timesteps=64, eval_freq=32, eval_episodes=1, features_dim=16)
    # one kill at a random moment after the first checkpoint, so the resume has one to use
    tail = timed_after((*base, "--out", str(tmp_path / "whole")), tmp_path / FIRST)
    # a seeded fraction of the reference run's tail; a killed run that still finished first (the
    # load changed between the two runs) is tried again, in a fresh folder, at half the moment
    after = 0.8 * tail * moments(5, 0.0, 1.0, 1)[0]
    for attempt in range(3):
        out = tmp_path / f"killed{attempt}"
        args = (*base, "--out", str(out), "--resume")
        code = kill_and_check(
            "SIGKILL of rlnav train --algo ppo", args, out, after, since=out / "last" / "state.json"
        )
        if code == -signal.SIGKILL:
            break
        after /= 2
    assert code == -signal.SIGKILL, "every run finished before its kill: a weak test"
    done = rlnav(*base, "--out", str(out), "--resume")
    assert done.returncode == 0, done.stderr
    record = json.loads((out / "config.json").read_text())
    assert record["finished"] and record["timesteps"] == 64
    assert learning_curve(out) == learning_curve(tmp_path / "whole")
    assert [int(r["timesteps"]) for r in learning_curve(out)] == [32, 64]
    assert same_tensors(tmp_path / "whole" / "model.safetensors", out / "model.safetensors")
    last = out / "last" / json.loads((out / "last" / "state.json").read_text())["checkpoint"]
    assert same_tensors(
        tmp_path / "whole" / "last" / last.name / "weights.safetensors",
        last / "weights.safetensors",
    )
    assert temporaries(out) == []
    # the finished run is left as it is only when asked for again with the same settings
    assert main([*base, "--out", str(out), "--resume"]) == 0
    assert main([*base, "--out", str(out), "--resume", "--set", "learning_rate=1e-3"]) == 2
    assert main([*base, "--out", str(out)]) == 2
    err = capsys.readouterr().err.splitlines()
    assert "other settings (learning_rate)" in err[-2] and "already there" in err[-1]
