"""``rlnav train --algo ppo``: stable-baselines3's PPO on the nav env, any backbone.

The backbone is the actor-critic's features extractor (:class:`rlnav.algos.ppo.model.NavExtractor`,
with the ``goal`` observation appended when the task gives one) in one of three modes:

- ``scratch``: initialised at random, trained by PPO;
- ``finetune``: initialised from a supervised run (``init_from=RUN``), trained by PPO;
- ``frozen``: initialised from a supervised run and never changed. Its features are computed
  once per collected step by :class:`FrozenFeatures` (a vec-env wrapper) instead of again in
  every PPO epoch, so a frozen two-stage chain costs one forward pass per step.

Rollouts run in ``n_envs`` ``SubprocVecEnv`` workers (or in-process with ``vec_env: dummy``).
Torch runs ``threads`` threads in the learner; the workers use no torch, so threads x learners
stay within the cores (SB3 with 2 torch threads beside 4 workers on 2 cores ran 6-7x slower).
Every ``eval_freq`` steps the policy flies ``eval_episodes`` validation episodes through the
same code as ``rlnav eval``; the best by (success, route progress) is kept. A run folder::

    config.json         the shared run schema (rlnav.runs.schema) + "best" and "timesteps"
    model.safetensors   the best weights: "policy.*" (actor-critic), "backbone.*" (if frozen)
    evaluations.csv     the learning curve: timesteps, validation success and progress, ...
    last/               the last evaluation's weights, optimiser, counters and rollout state
                        (envs, observation, generators): --resume continues exactly from it
    sb3_model.zip       SB3's own save, with the best weights, for SB3 users (pickled; rlnav
                        never reads it; not written for a frozen backbone, whose SB3 model
                        acts on the backbone's features, not on images)
    tb/                 TensorBoard logs (SB3's rollout/ and train/ scalars, eval/)
"""

from __future__ import annotations

import csv
import functools
import json
import re
import shutil
import time
import warnings
from collections.abc import Callable
from dataclasses import asdict
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch
from rich.console import Console
from safetensors.torch import save_file
from stable_baselines3 import PPO
from stable_baselines3.common.callbacks import BaseCallback, CallbackList, ProgressBarCallback
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

from rlnav.algos.ppo.config import PPOConfig, env_kwargs, load_config
from rlnav.algos.ppo.model import (
    FrozenFeatures,
    NavExtractor,
    _frozen_backbone,
    policy_class,
    policy_kwargs,
    windowed,
)
from rlnav.algos.ppo.policy import SB3Policy, prefixed
from rlnav.algos.ppo.resume import EpisodeReplay, restore_rollout_state, save_rollout_state
from rlnav.core.files import atomic_write, read_json, replacing, sweep_temporaries
from rlnav.core.json_values import is_finite
from rlnav.core.torch_setup import torch_settings
from rlnav.data.window import frame_history
from rlnav.eval.closed_loop import EvalSpec, PolicyKey, env_for, evaluate_policy
from rlnav.perception.registry import Backbone, get_backbone
from rlnav.runs.load import start_weights
from rlnav.runs.optimizer_state import check_optimizer_state
from rlnav.runs.recipe import train_command
from rlnav.runs.schema import (
    RunError,
    base_record,
    check_row,
    finished_before,
    load_checkpoint,
)
from rlnav.sim.env import NavEnv, in_one_thread

PREFETCH_WORLDS = 32  # per training worker: about a rollout's resets with an untrained policy


def training_wrappers(env: gym.Env, frames: int = 1) -> gym.Env:
    """What a training env is wrapped in, above SB3's Monitor: the frame history (``frames`` >
    1, images only) and, outermost, the episode record an exact ``--resume`` replays."""
    if frames > 1:
        env = frame_history(env, frames)
    return EpisodeReplay(env)


def _start_backbone(backbone: str, cfg: PPOConfig) -> dict[str, torch.Tensor] | None:
    """The weights ``init_from`` gives the backbone (None when training from scratch)."""
    if cfg.backbone_mode == "scratch":
        return None
    if not cfg.init_from:
        raise RunError(
            f"backbone_mode={cfg.backbone_mode} needs init_from=RUN (a finished supervised run)"
        )
    return start_weights(cfg.init_from, backbone, cfg.features_dim, cfg.image_size)


def weights(model: PPO, frozen: Backbone | None) -> dict[str, torch.Tensor]:
    """What ``model.safetensors`` holds: ``policy.*`` and, if frozen, ``backbone.*``."""
    parts = {"policy": model.policy} | ({"backbone": frozen} if frozen is not None else {})
    out = {}
    for prefix, module in parts.items():
        for k, v in module.state_dict().items():
            out[f"{prefix}.{k}"] = v.detach().clone().contiguous()
    return out


def _save_tensors(tensors: dict[str, torch.Tensor], path: Path) -> None:
    with replacing(path) as tmp:
        save_file(tensors, str(tmp))


def _save_sb3_best(model: PPO, out: Path) -> None:
    """``sb3_model.zip``: SB3's own save of the model with the *best* weights (those of
    ``model.safetensors``), so that ``PPO.load`` + ``evaluate_policy`` evaluate the policy
    ``rlnav eval`` flies; it held the last weights before. Written whole or not at all."""
    from safetensors.torch import load_file

    best = load_file(str(out / "model.safetensors"))
    model.policy.load_state_dict(
        {k.removeprefix("policy."): v for k, v in best.items() if k.startswith("policy.")}
    )
    with replacing(out / "sb3_model.zip") as tmp, tmp.open("wb") as f:
        model.save(f)


class ClosedLoopEval(BaseCallback):
    """Every ``eval_freq`` env steps: validation episodes in closed loop, the learning curve,
    the best weights and the resumable ``last/`` state. It runs at the start of a rollout, that
    is after the previous update, so the weights it scores are the ones it saves."""

    def __init__(self, trainer: PPOTrainer) -> None:
        super().__init__()
        self.t = trainer
        self.next_eval = trainer.next_eval

    def _on_rollout_start(self) -> None:
        if self.t.cfg.eval_freq and self.num_timesteps >= self.next_eval:
            self.t.evaluate(self.num_timesteps)
            while self.next_eval <= self.num_timesteps:
                self.next_eval += self.t.cfg.eval_freq

    def _on_step(self) -> bool:
        return True


class PPOTrainer:
    """One PPO run: builds the envs and the model, trains, evaluates and writes the folder."""

    def __init__(
        self, backbone: str, seed: int, out: Path, cfg: PPOConfig, console: Console
    ) -> None:
        self.backbone, self.seed, self.out, self.cfg = backbone, seed, out, cfg
        self.console = console
        self.history: list[dict[str, Any]] = []
        self.best: tuple[float, float] | None = None
        self.next_eval = cfg.eval_freq or cfg.total_timesteps
        self.t0 = time.perf_counter()
        self.wall_before = 0.0  # seconds spent before a resume

    def build(
        self,
        env_class: Callable[..., gym.Env] = NavEnv,
        start: dict[str, torch.Tensor] | None = None,
    ) -> None:
        """Envs and model. ``env_class`` and ``start`` (the backbone's initial weights, instead
        of ``init_from``'s) are for benchmarks."""
        cfg = self.cfg
        if start is None:
            start = _start_backbone(self.backbone, cfg)
        vec_cls = SubprocVecEnv if cfg.vec_env == "subproc" and cfg.n_envs > 1 else DummyVecEnv
        self.train_env_kwargs = env_kwargs(cfg, self.backbone, "train")
        # Worker processes make worlds ahead while the learner trains: the same worlds, sooner
        # (not recorded: it changes no result). In-process envs would take the learner's GIL.
        prefetch = PREFETCH_WORLDS if vec_cls is SubprocVecEnv else 0
        frozen = cfg.backbone_mode == "frozen"
        # A frozen backbone's features are windowed by FrozenFeatures, images by the env.
        self.window = cfg.frames if windowed(cfg.fusion, cfg.frames) else 1
        stack = self.window > 1 and not frozen
        venv = make_vec_env(
            functools.partial(in_one_thread, env_class),
            n_envs=cfg.n_envs,
            seed=self.seed,
            env_kwargs={**self.train_env_kwargs, "prefetch_worlds": prefetch},
            vec_env_cls=vec_cls,
            monitor_kwargs={"info_keywords": ("is_success",)},
            wrapper_class=training_wrappers,
            wrapper_kwargs={"frames": self.window if stack else 1},
        )
        self.frozen: Backbone | None = None
        if frozen:
            space = venv.observation_space
            assert isinstance(space, gym.spaces.Dict)
            self.frozen = _frozen_backbone(self.backbone, space, cfg.features_dim, start)
            venv = FrozenFeatures(venv, self.frozen, self.window)
        self.venv = venv
        algo: type[PPO] = PPO
        if cfg.recurrent == "lstm":
            from sb3_contrib import RecurrentPPO

            algo = RecurrentPPO  # type: ignore[assignment]
        self.model = algo(
            policy_class(cfg.fusion, self.window, cfg.recurrent == "lstm"),
            venv,
            learning_rate=cfg.learning_rate,
            n_steps=cfg.n_steps,
            batch_size=cfg.batch_size,
            n_epochs=cfg.n_epochs,
            gamma=cfg.gamma,
            gae_lambda=cfg.gae_lambda,
            clip_range=cfg.clip_range,
            ent_coef=cfg.ent_coef,
            vf_coef=cfg.vf_coef,
            max_grad_norm=cfg.max_grad_norm,
            policy_kwargs=policy_kwargs(
                cfg.policy_kwargs,
                self.backbone,
                cfg.features_dim,
                cfg.fusion,
                cfg.frames,
                cfg.recurrent == "lstm",
            ),
            tensorboard_log=str(self.out / "tb"),
            seed=self.seed,
            device="cpu",
            verbose=0,
        )
        extractor = self.model.policy.features_extractor
        if cfg.backbone_mode == "finetune":
            assert isinstance(extractor, NavExtractor) and extractor.backbone is not None
            extractor.backbone.set_mode("finetune", start)

    def policy(self) -> SB3Policy:
        """The live model as an rlnav policy (what ``load_policy`` gives for the saved one)."""
        venv = self.venv.venv if isinstance(self.venv, FrozenFeatures) else self.venv
        env_space = venv.observation_space
        assert isinstance(env_space, gym.spaces.Dict)
        keys = tuple(env_space.spaces)
        size = (int(self.cfg.image_size[0]), int(self.cfg.image_size[1]))
        return SB3Policy(
            self.model.policy,
            keys,
            self.frozen,
            size,
            f"ppo {self.backbone}",
            frames=self.window,
            recurrent=self.cfg.recurrent == "lstm",
        )

    def evaluate(self, timesteps: int) -> dict[str, Any]:
        """Validation episodes now; appends the learning curve, keeps the best and ``last/``."""
        cfg = self.cfg
        spec = EvalSpec(cfg.family, cfg.task, "val", cfg.eval_episodes, seed=10_000)
        policy = self.policy()
        env = env_for(policy, spec, max_steps=cfg.max_steps or None)
        records = evaluate_policy(policy, PolicyKey("ppo", self.backbone), spec, env=env)
        self.model.policy.set_training_mode(False)
        ep_rewards = [e["r"] for e in self.model.ep_info_buffer or ()]
        row = {
            "timesteps": timesteps,
            "success": float(np.mean([r.success for r in records])),
            "route_progress": float(np.mean([r.route_progress for r in records])),
            "collided": float(np.mean([r.collided for r in records])),
            "train_episode_reward": float(np.mean(ep_rewards)) if ep_rewards else float("nan"),
            "wall_s": self.wall_before + time.perf_counter() - self.t0,
        }
        self.history.append(row)
        self._log_eval(row)
        score = (row["success"], row["route_progress"])
        tensors = weights(self.model, self.frozen)
        if self.best is None or score > self.best:
            self.best = score
            _save_tensors(tensors, self.out / "model.safetensors")
            self.best_row = row
        self._save_last(tensors, timesteps)
        self.console.print(
            f"  {timesteps:>9,} steps: val success {row['success']:.2f}, "
            f"progress {row['route_progress']:.2f}, collided {row['collided']:.2f}"
        )
        return row

    def _log_eval(self, row: dict[str, Any]) -> None:
        """The evaluation's scalars in TensorBoard at its own step. Recorded in SB3's logger
        they waited for its next dump: stamped one rollout late, and the last never written."""
        from stable_baselines3.common.logger import TensorBoardOutputFormat

        for fmt in self.model.logger.output_formats:
            if isinstance(fmt, TensorBoardOutputFormat):
                for k in ("success", "route_progress", "collided"):
                    fmt.writer.add_scalar(f"eval/{k}", row[k], row["timesteps"])
                fmt.writer.flush()

    def _save_last(self, tensors: dict[str, torch.Tensor], timesteps: int) -> None:
        # Every file of a checkpoint goes to its own folder last/<timesteps>, then state.json
        # names it (atomically) and the older folders go: a kill anywhere leaves state.json
        # naming a whole checkpoint, never the weights of one and the rollout state of another.
        last = self.out / "last"
        folder = last / f"{timesteps:012d}"
        folder.mkdir(parents=True, exist_ok=True)
        _save_tensors(tensors, folder / "weights.safetensors")
        with replacing(folder / "optimizer.pt") as tmp:
            torch.save(self.model.policy.optimizer.state_dict(), tmp)
        save_rollout_state(self.model, self.venv, folder)
        state = {
            "timesteps": timesteps,
            "checkpoint": folder.name,
            "best": list(self.best) if self.best else None,
            "history": self.history,
            "wall_s": self.history[-1]["wall_s"],
        }
        atomic_write(last / "state.json", json.dumps(state).encode())
        _drop_other_checkpoints(last, folder.name)
        self.write_curve()

    def write_curve(self) -> None:
        """``evaluations.csv`` from the learning curve so far."""
        with replacing(self.out / "evaluations.csv") as tmp, tmp.open("w", newline="") as f:
            writer = csv.DictWriter(f, fieldnames=list(self.history[0]))
            writer.writeheader()
            writer.writerows(self.history)

    def resume(self, state: dict[str, Any]) -> int:
        """Load ``last/`` as ``state`` (its checked ``state.json``, :func:`_read_last_state`)
        names it: weights, optimiser, curve and the rollout state (``ppo_resume``), so the run
        continues as if never stopped. Returns the timesteps already trained."""
        from rlnav.runs.schema import load_weights

        last = self.out / "last"
        folder = last / state["checkpoint"]
        tensors = load_weights(folder, "weights.safetensors")
        try:
            self.model.policy.load_state_dict(prefixed(tensors, "policy."))
        except RuntimeError as exc:
            first = str(exc).splitlines()[0]
            where = folder / "weights.safetensors"
            raise RunError(f"{where}: does not fit the run ({first})") from None
        optim = load_checkpoint(folder / "optimizer.pt", ("state", "param_groups"))
        check_optimizer_state(folder / "optimizer.pt", optim, self.model.policy.optimizer)
        self.model.policy.optimizer.load_state_dict(optim)
        history = self.venv.history if isinstance(self.venv, FrozenFeatures) else None
        restore_rollout_state(self.model, self.venv, folder, history)
        # only now, with every piece of the checkpoint read: the others go
        _drop_other_checkpoints(last, folder.name)
        self.history = state["history"]
        self.best = (float(state["best"][0]), float(state["best"][1])) if state["best"] else None
        if self.best is not None:
            self.best_row = max(self.history, key=lambda r: (r["success"], r["route_progress"]))
        self.wall_before = float(state["wall_s"])
        done = int(state["timesteps"])
        self.model.num_timesteps = done
        self.next_eval = done + (self.cfg.eval_freq or self.cfg.total_timesteps)
        return done


_CHECKPOINT_NAME = re.compile(r"^[0-9]{12}$")


def _read_last_state(path: Path) -> dict[str, Any]:
    """``last/state.json``, checked before anything is loaded or removed: a one-line
    :class:`RunError` names the key that is missing, of the wrong type or names a folder that is
    not one of ``last/``'s own checkpoints."""
    state = read_json(path, RunError, max_bytes=16 << 20)
    if not isinstance(state, dict):
        raise RunError(f"{path}: expected a JSON object")
    if "checkpoint" not in state:
        raise RunError(
            f"{path}: no key 'checkpoint' (written by an older rlnav, without the rollout state "
            "an exact resume needs); start the run again without --resume"
        )
    name = state["checkpoint"]
    if not isinstance(name, str) or not _CHECKPOINT_NAME.match(name):
        raise RunError(f"{path}: key 'checkpoint' must name a folder of last/ (12 digits)")
    folder = path.parent / name
    if folder.is_symlink() or not folder.is_dir():
        raise RunError(f"{path}: key 'checkpoint' names {folder}, which is not a folder there")
    timesteps = state.get("timesteps")
    if not isinstance(timesteps, int) or isinstance(timesteps, bool) or timesteps < 0:
        raise RunError(f"{path}: key 'timesteps' must be a whole number >= 0")
    if int(name) != timesteps:
        raise RunError(f"{path}: key 'timesteps' {timesteps} is not its checkpoint's ({name})")
    best = state.get("best")
    if best is not None and not (
        isinstance(best, list)
        and len(best) == 2
        and all(is_finite(b) and 0.0 <= b <= 1.0 for b in best)
    ):
        raise RunError(f"{path}: key 'best' must be null or [success, progress] in [0, 1]")
    history = state.get("history")
    if not isinstance(history, list):
        raise RunError(f"{path}: key 'history' must be a list of evaluation rows")
    for i, row in enumerate(history):
        check_row(path, f"history.{i}", row, HISTORY_COLUMNS)
    scores = [(r["success"], r["route_progress"]) for r in history]
    if (best is None) != (not scores) or (best is not None and tuple(best) != max(scores)):
        raise RunError(f"{path}: key 'best' is not the best of key 'history'")
    if history and history[-1]["timesteps"] != timesteps:
        raise RunError(f"{path}: key 'timesteps' is not the last evaluation's")
    wall: Any = state.get("wall_s")
    if not is_finite(wall) or wall < 0 or set(state) != set(STATE_KEYS):
        raise RunError(f"{path}: expected keys {', '.join(STATE_KEYS)} with 'wall_s' >= 0")
    return state


STATE_KEYS = ("timesteps", "checkpoint", "best", "history", "wall_s")
HISTORY_COLUMNS = {
    "timesteps": "count",
    "success": "fraction",
    "route_progress": "fraction",
    "collided": "fraction",
    "train_episode_reward": "real",
    "wall_s": "nonnegative",
}


def _drop_other_checkpoints(last: Path, keep: str) -> None:
    """Remove ``last/``'s checkpoint folders and files other than ``keep`` (earlier ones, or a
    later one a kill left before its state.json)."""
    for entry in last.iterdir():
        if entry.name in (keep, "state.json"):
            continue
        if entry.is_dir():
            shutil.rmtree(entry)
        else:
            entry.unlink()


def train_ppo(
    backbone: str,
    seed: int,
    out: Path,
    cfg: PPOConfig,
    resume: bool = False,
    console: Console | None = None,
) -> Path:
    """Train PPO and write the run folder ``out`` (see module doc); returns it."""
    console = console or Console()
    out = Path(out)
    get_backbone(backbone)  # an unknown name fails before anything starts
    if finished_before(out, "ppo", backbone, seed, asdict(cfg), resume):
        console.print(f"{out}: already finished")
        return out
    state = None
    if resume and (out / "last" / "state.json").is_file():
        state = _read_last_state(out / "last" / "state.json")  # checked before anything is built
    out.mkdir(parents=True, exist_ok=True)
    sweep_temporaries(out)  # what a killed earlier run left
    with torch_settings(cfg.threads, deterministic=True, reproducible=cfg.reproducible) as machine:
        trainer = PPOTrainer(backbone, seed, out, cfg, console)
        trainer.build()
        done = trainer.resume(state) if state is not None else 0
        record = base_record(
            "ppo",
            backbone,
            seed,
            asdict(cfg),
            machine,
            train_command("ppo", backbone, seed, out, cfg, load_config()),
            env=trainer.train_env_kwargs,
            datasets={"init_from": cfg.init_from} if cfg.init_from else {},
            fusion=cfg.fusion,
            frames=cfg.frames,
        )
        atomic_write(out / "config.json", json.dumps(record, indent=2).encode())
        if done:
            console.print(f"resuming {out} at {done:,} of {cfg.total_timesteps:,} steps")
        # SB3's own progress bar (what progress_bar=True adds after the callback), closed here
        # when learn() is interrupted: left running, its refresh thread races the next bar's
        # (rich's "deque mutated during iteration" when a run resumes in the same process)
        bar = ProgressBarCallback()
        try:
            remaining = cfg.total_timesteps - done
            if remaining > 0:
                warnings.filterwarnings("ignore", message="rich is experimental")
                trainer.model.learn(
                    remaining,
                    callback=CallbackList([ClosedLoopEval(trainer), bar]),
                    reset_num_timesteps=done == 0,
                    tb_log_name="ppo",
                )
            steps = trainer.model.num_timesteps
            if remaining > 0 or not trainer.history:  # the weights after the last update
                trainer.evaluate(steps)
            trainer.write_curve()  # also after a kill between state.json and the curve
        finally:
            if getattr(bar, "pbar", None) is not None:
                bar.pbar.close()
            trainer.venv.close()
        if trainer.frozen is None:  # a frozen run's SB3 model reads features, not images
            _save_sb3_best(trainer.model, out)
        record.update(
            finished=True,
            timesteps=int(trainer.model.num_timesteps),
            best=trainer.best_row,
            train_wall_s=trainer.history[-1]["wall_s"],
        )
        atomic_write(out / "config.json", json.dumps(record, indent=2).encode())
    console.print(
        f"wrote {out} (best val success {trainer.best_row['success']:.2f} at "
        f"{trainer.best_row['timesteps']:,} steps)"
    )
    return out
