"""``rlnav train --algo bc``: behaviour cloning of the expert with LeRobot, optionally DAgger.

The policy is LeRobot's ``rlnav_bc`` (:mod:`rlnav.lerobot_policy`), built by LeRobot's
``make_policy`` from the demo dataset's features, with its pre/post-processors, its optimiser and
scheduler presets (``make_optimizer_and_scheduler``) and its checkpoint layout
(``save_checkpoint``: ``config.json`` + ``model.safetensors`` + ``train_config.json`` + processor
files, and ``training_state/``). Frames are read once through ``LeRobotDataset`` (PNG decoding
would otherwise cost most of each step) and kept as uint8 tensors; with a frozen backbone its
features are computed once per frame (and per mirrored frame) instead of in every step.

With ``dagger_rounds: R`` each round flies the current policy in ``dagger_episodes`` train
episodes it has not seen, the privileged expert labels every visited observation, the labelled
episodes become a LeRobot dataset of their own (``dagger/round-K``, so that a round costs seconds
instead of a merge of the whole dataset) and training continues ``dagger_steps`` steps on the
demos and every round so far. At the end the demos and the rounds are merged into one LeRobot
dataset, ``dataset/``: the demos with the DAgger episodes appended.

A run folder::

    config.json          the shared run schema (rlnav.runs.schema) + best, steps, rounds
    pretrained_model/    the best checkpoint on validation worlds (LeRobot layout)
    checkpoints/         LeRobot's <step>/{pretrained_model, training_state}, and last;
                         each with rlnav_state.json, the history --resume continues
    evaluations.csv      step, round, episodes, frames, validation success, progress, loss
    dataset/             demos + DAgger episodes (DAgger runs, written at the end)
    dagger/round-K/      the episodes round K added (a LeRobot dataset)
    tb/                  TensorBoard: train/loss, train/accuracy, train/lr, eval/*, data-wait
"""

from __future__ import annotations

import csv
import json
import shutil
import time
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np
import torch
from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

from rlnav.algos.bc.config import BCConfig, load_config, policy_config
from rlnav.algos.bc.select import validation_spec
from rlnav.core.files import (
    atomic_write,
    read_json,
    replacing,
    sweep_temporaries,
    temporary_beside,
)
from rlnav.core.torch_setup import torch_settings
from rlnav.data.format import DatasetError
from rlnav.data.window import delta_indices, window_rows
from rlnav.demos.content import verify_content
from rlnav.demos.record import (
    REPO_ID,
    DemoSpec,
    fly_labelled,
    merge_datasets,
    open_demos,
    write_episodes,
)
from rlnav.demos.schema import load_demo_spec, missing_spec
from rlnav.eval.closed_loop import PolicyKey, env_for, evaluate_policy
from rlnav.lerobot_policy.modeling_rlnav_bc import FEATURES_KEY, mirrored
from rlnav.perception.registry import get_backbone
from rlnav.runs.recipe import train_command
from rlnav.runs.schema import RunError, base_record, check_row, finished_before
from rlnav.sim.primitives import DEFAULT_PRIMITIVES

BEST = "pretrained_model"


class FrameCache:
    """A demo dataset's frames read once through ``LeRobotDataset``: uint8 images, goals,
    actions; ``batch(idx, flip)`` rebuilds LeRobot's float features exactly, as windows of
    the policy's ``n_obs_steps`` frames where it reads several (the frames LeRobot's
    ``delta_timestamps`` give, clamped to the episode, with their ``*_is_pad`` masks)."""

    def __init__(
        self, root: Path, keys: tuple[str, ...], policy_cfg: Any = None, ds: Any = None
    ) -> None:
        # Opening a LeRobotDataset costs about 2 s (its metadata goes through the datasets
        # library), so an open one (``ds``, without frame windows) is reused.
        ds = ds if ds is not None else open_demos(root)
        self.window = 1
        if policy_cfg is not None:  # LeRobot's frame windows (none while n_obs_steps is 1)
            from lerobot.datasets.factory import resolve_delta_timestamps

            delta = resolve_delta_timestamps(policy_cfg, ds.meta) or {}
            offsets = {tuple(round(t * ds.meta.fps) for t in v) for v in delta.values()}
            if delta and offsets != {tuple(delta_indices(policy_cfg.n_obs_steps))}:
                raise DatasetError(f"{root}: LeRobot windows {delta} are not one frame apart")
            self.window = int(policy_cfg.n_obs_steps)
        meta = ds.meta
        self.keys, self.n = keys, len(ds)
        arrays: dict[str, list[Any]] = {
            "rgb": [],
            "depth": [],
            "normal": [],
            "map": [],
            "goal": [],
            "action": [],
            "start": [],
        }
        t0 = time.perf_counter()
        for i in range(self.n):
            item = ds[i]
            arrays["rgb"].append((item["observation.images.rgb"] * 255.0).round().to(torch.uint8))
            for k in ("depth", "normal", "map"):
                if k in keys:
                    arrays[k].append(item[f"observation.{k}"])
            arrays["goal"].append(item["observation.goal"])
            arrays["action"].append(item["action"].reshape(()))
            arrays["start"].append(torch.tensor(i - int(item["frame_index"])))
        self.read_s = time.perf_counter() - t0
        self.episodes = int(meta.total_episodes)
        self.data = {k: torch.stack(v) for k, v in arrays.items() if v}
        self.features: dict[bool, torch.Tensor] = {}

    @classmethod
    def join(cls, parts: list[FrameCache]) -> FrameCache:
        """The frames of ``parts`` in order, as one cache (features too, when all have them)."""
        out = cls.__new__(cls)
        out.keys, out.n, out.window = parts[0].keys, sum(p.n for p in parts), parts[0].window
        out.episodes = sum(p.episodes for p in parts)
        out.read_s = sum(p.read_s for p in parts)
        out.data = {k: torch.cat([p.data[k] for p in parts]) for k in parts[0].data}
        offsets = np.cumsum([0] + [p.n for p in parts[:-1]])
        out.data["start"] = torch.cat(
            [p.data["start"] + int(o) for p, o in zip(parts, offsets, strict=True)]
        )
        out.features = {}
        if all(p.features for p in parts):
            out.features = {f: torch.cat([p.features[f] for p in parts]) for f in parts[0].features}
        return out

    def window_rows(
        self, idx: torch.Tensor, frames: int | None = None
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """The rows (B, K) of the windows ending at rows ``idx`` (B,), oldest first, clamped
        to each episode's first frame, and the pad mask (B, K) (K = ``frames``, default the
        policy's window)."""
        k = frames or self.window
        rows, pad = window_rows(idx.numpy(), self.data["start"][idx].numpy(), k)
        return torch.from_numpy(rows), torch.from_numpy(pad)

    def batch(
        self, idx: torch.Tensor, flip: torch.Tensor | None = None, frames: int | None = None
    ) -> dict[str, torch.Tensor]:
        """LeRobot features for rows ``idx``, mirrored where ``flip`` is True: windows of
        ``frames`` frames (default the policy's; observation.* (B, K, ...) and their
        ``*_is_pad``) when more than one, else single frames; ``action`` the newest frame's."""
        k = frames or self.window
        rows, pad = self.window_rows(idx, k) if k > 1 else (idx, None)
        rgb = self.data["rgb"][rows].float() / 255.0
        goal = self.data["goal"][rows].clone()
        action = self.data["action"][idx].clone()
        out: dict[str, torch.Tensor] = {}
        extra = {
            k: self.data[k][rows].clone() for k in ("depth", "normal", "map") if k in self.data
        }
        out["observation.images.rgb"] = rgb
        for key, v in extra.items():
            out[f"observation.{key}"] = v
        out["observation.goal"], out["action"] = goal, action
        if flip is not None:  # the augmentation lerobot-train applies in the policy's forward
            out = mirrored(out, flip, len(DEFAULT_PRIMITIVES))
        if pad is not None:
            for name in [n for n in out if n.startswith("observation.")]:
                out[f"{name}_is_pad"] = pad
        return out


class BCTrainer:
    """One BC run (see module doc)."""

    def __init__(
        self, backbone: str, seed: int, out: Path, cfg: BCConfig, console: Console
    ) -> None:
        self.backbone, self.seed, self.out, self.cfg, self.console = (
            backbone,
            seed,
            out,
            cfg,
            console,
        )
        self.demos = Path(cfg.dataset)
        spec = load_demo_spec(self.demos)
        if spec is None:
            raise DatasetError(missing_spec(self.demos))
        self.spec = spec
        self.keys = tuple(get_backbone(backbone).obs_keys)
        self.history: list[dict[str, Any]] = []
        self.best: tuple[float, float] | None = None
        self.best_row: dict[str, Any] = {}
        self.step, self.round = 0, 0
        self.data_wait_s = self.compute_s = 0.0
        self.wall_before = 0.0
        self.t0 = time.perf_counter()

    @property
    def total_steps(self) -> int:
        return self.cfg.steps + self.cfg.dagger_rounds * self.cfg.dagger_steps

    def roots(self) -> list[Path]:
        """The datasets training reads now: the demos, then each DAgger round so far."""
        return [self.demos] + [self.out / "dagger" / f"round-{r}" for r in range(1, self.round + 1)]

    def build(self) -> None:
        """The LeRobot policy, processors, optimiser and scheduler, and the train config."""
        from lerobot.configs.default import DatasetConfig
        from lerobot.configs.train import TrainPipelineConfig
        from lerobot.optim.factory import make_optimizer_and_scheduler
        from lerobot.policies.factory import make_policy, make_pre_post_processors

        cfg = self.cfg
        try:
            self.policy_cfg = policy_config(cfg, self.backbone, self.total_steps)
        except ValueError as exc:
            raise RunError(f"bc recipe: {exc}") from None
        self.demos_ds = open_demos(self.demos)
        meta = self.demos_ds.meta
        try:
            self.policy = make_policy(self.policy_cfg, ds_meta=meta)
            self.policy.mirror_in_forward = False  # sample() mirrors, seeded per step
        except ValueError as exc:
            msg = str(exc)
            raise RunError(msg if msg.startswith("init_from") else f"{self.demos}: {msg}") from None
        self.pre, self.post = make_pre_post_processors(self.policy_cfg, dataset_stats=meta.stats)
        self.train_cfg = TrainPipelineConfig(
            dataset=DatasetConfig(repo_id=REPO_ID, root=str(self.demos)),
            policy=self.policy_cfg,
            output_dir=self.out,
            seed=self.seed,
            num_workers=0,
            batch_size=cfg.batch_size,
            steps=self.total_steps,
            save_freq=cfg.eval_freq or self.total_steps,
            optimizer=self.policy_cfg.get_optimizer_preset(),
            scheduler=self.policy_cfg.get_scheduler_preset(),
        )
        self.optimizer, self.scheduler = make_optimizer_and_scheduler(self.train_cfg, self.policy)

    def load_frames(self) -> None:
        """Read the training frames of every root not read yet (and a frozen backbone's
        features of them, per root in blocks of 256 from its first frame: the same floats
        whether a run was resumed or not)."""
        cached: list[FrameCache] = getattr(self, "parts", [])
        for root in self.roots()[len(cached) :]:
            ds = self.demos_ds if root == self.demos else None
            part = FrameCache(root, self.keys, self.policy_cfg, ds)
            if self.policy.backbone.mode == "frozen":
                self._features(part)
            cached.append(part)
        self.parts = cached
        self.frames = FrameCache.join(cached)

    def _features(self, part: FrameCache) -> None:
        for flipped in (False, True) if self.cfg.flip else (False,):
            feats = []
            with torch.inference_mode():
                for start in range(0, part.n, 256):
                    idx = torch.arange(start, min(start + 256, part.n))
                    flip = torch.full((len(idx),), flipped)
                    one = part.batch(idx, flip, frames=1)  # per frame; windows gather them
                    feats.append(self.policy.features(self.pre(one)))
            part.features[flipped] = torch.cat(feats)

    def sample(self, step: int) -> dict[str, torch.Tensor]:
        """The batch of ``step``: a seeded permutation per epoch, flips seeded per step, so a
        resumed run sees the batches an uninterrupted one would."""
        n, b = self.frames.n, min(self.cfg.batch_size, self.frames.n)
        per_epoch = max(1, n // b)
        epoch, k = divmod(step, per_epoch)
        gen = torch.Generator().manual_seed(self.seed * 1_000_003 + epoch + 7919 * self.round)
        idx = torch.randperm(n, generator=gen)[k * b : (k + 1) * b]
        flip = None
        if self.cfg.flip:
            flip = torch.rand(len(idx), generator=torch.Generator().manual_seed(step)) < 0.5
        batch = self.frames.batch(idx, flip)
        if self.frames.features:
            f = flip if flip is not None else torch.zeros(len(idx), dtype=torch.bool)
            rows = self.frames.window_rows(idx)[0] if self.frames.window > 1 else idx
            mask = f.reshape(-1, *([1] * rows.dim()))  # (B, 1) or (B, 1, 1)
            feats = torch.where(
                mask,
                self.frames.features.get(True, self.frames.features[False])[rows],
                self.frames.features[False][rows],
            )
            batch[FEATURES_KEY] = feats
        return batch

    def train_steps(self, until: int, progress: Any, task: Any, writer: Any) -> None:
        """Optimiser steps up to global step ``until``, evaluating every ``eval_freq``."""
        cfg = self.cfg
        self.policy.train()
        while self.step < until:
            t0 = time.perf_counter()
            batch = self.pre(self.sample(self.step))
            t1 = time.perf_counter()
            loss, out = self.policy.forward(batch)
            self.optimizer.zero_grad()
            loss.backward()
            torch.nn.utils.clip_grad_norm_(
                self.policy.get_optim_params(), self.train_cfg.optimizer.grad_clip_norm
            )
            self.optimizer.step()
            if self.scheduler is not None:
                self.scheduler.step()
            t2 = time.perf_counter()
            self.data_wait_s += t1 - t0
            self.compute_s += t2 - t1
            self.step += 1
            self.last_loss, self.last_acc = float(loss.detach()), out["accuracy"]
            if self.step % 25 == 0:
                writer.add_scalar("train/loss", self.last_loss, self.step)
                writer.add_scalar("train/accuracy", self.last_acc, self.step)
                writer.add_scalar("train/lr", self.optimizer.param_groups[0]["lr"], self.step)
                writer.add_scalar("train/data_wait_share", self.data_share(), self.step)
            progress.advance(task)
            speed = progress.tasks[0].speed
            progress.update(task, rate=f"{speed * cfg.batch_size:,.0f} samples/s" if speed else "")
            if cfg.eval_freq and self.step % cfg.eval_freq == 0 and self.step < until:
                self.evaluate(writer)
                self.policy.train()

    def data_share(self) -> float:
        total = self.data_wait_s + self.compute_s
        return self.data_wait_s / total if total else 0.0

    def live_policy(self) -> Any:
        from rlnav.algos.bc.policy import LeRobotPolicy

        return LeRobotPolicy(self.policy, self.pre, f"bc {self.backbone}")

    def evaluate(self, writer: Any) -> dict[str, Any]:
        """Validation episodes now; the learning curve, the best checkpoint, a resumable one."""
        from lerobot.common.train_utils import (
            get_step_checkpoint_dir,
            save_checkpoint,
            update_last_checkpoint,
        )

        policy = self.live_policy()
        spec = validation_spec(self.spec.family, self.spec.task, self.cfg.eval_episodes)
        records = evaluate_policy(
            policy, PolicyKey("bc", self.backbone), spec, env=env_for(policy, spec)
        )
        row = {
            "step": self.step,
            "round": self.round,
            "episodes": self.frames.episodes,
            "frames": self.frames.n,
            "success": float(np.mean([r.success for r in records])),
            "route_progress": float(np.mean([r.route_progress for r in records])),
            "collided": float(np.mean([r.collided for r in records])),
            "train_loss": self.last_loss,
            "train_accuracy": self.last_acc,
            "samples_per_s": self.step
            * self.cfg.batch_size
            / max(1e-9, self.data_wait_s + self.compute_s),
            "data_wait_share": self.data_share(),
            "wall_s": self.wall_before + time.perf_counter() - self.t0,
        }
        self.history.append(row)
        for k in ("success", "route_progress", "collided"):
            writer.add_scalar(f"eval/{k}", row[k], self.step)
        ckpt = get_step_checkpoint_dir(self.out, self.total_steps, self.step)
        tmp = temporary_beside(ckpt)
        shutil.rmtree(tmp, ignore_errors=True)
        save_checkpoint(
            tmp,
            self.step,
            self.train_cfg,
            self.policy,
            self.optimizer,
            self.scheduler,
            self.pre,
            self.post,
        )
        score = (row["success"], row["route_progress"])
        improved = self.best is None or score > self.best
        if improved:
            self.best, self.best_row = score, row
        # The state goes inside the checkpoint, so that `last` names both at once: with it
        # beside (state.json), a kill between the link and its write resumed the checkpoint
        # with the history one evaluation short.
        atomic_write(tmp / STATE_FILE, json.dumps(self._state()).encode())
        shutil.rmtree(ckpt, ignore_errors=True)
        tmp.rename(ckpt)
        if improved:
            _replace_dir(ckpt / "pretrained_model", self.out / BEST)
        update_last_checkpoint(ckpt)
        for old in (self.out / "checkpoints").iterdir():  # keep the newest only
            if old.name not in (ckpt.name, "last") and not old.is_symlink():
                shutil.rmtree(old, ignore_errors=True)
        self._write_evaluations()
        self.console.print(
            f"  step {self.step:>6,} round {self.round}: val success {row['success']:.2f}, "
            f"progress {row['route_progress']:.2f}, loss {row['train_loss']:.3f}"
        )
        return row

    def _state(self) -> dict[str, Any]:
        """What --resume continues from besides LeRobot's checkpoint (:data:`STATE_KEYS`)."""
        return {
            "step": self.step,
            "round": self.round,
            "best": list(self.best) if self.best else None,
            "best_row": self.best_row,
            "history": self.history,
            "data_wait_s": self.data_wait_s,
            "compute_s": self.compute_s,
            "wall_s": self.history[-1]["wall_s"] if self.history else 0.0,
        }

    def _write_evaluations(self) -> None:
        """``evaluations.csv`` from the history so far."""
        with replacing(self.out / "evaluations.csv") as tmp, tmp.open("w", newline="") as f:
            writer = csv.DictWriter(f, fieldnames=list(self.history[0]))
            writer.writeheader()
            writer.writerows(self.history)

    def resume(self) -> None:
        """Continue from the last LeRobot checkpoint and the state saved in it."""
        from lerobot.common.train_utils import load_training_state
        from safetensors import SafetensorError
        from safetensors.torch import load_model

        from rlnav.lerobot_policy.training_state import check_training_state

        checkpoints = (self.out / "checkpoints").resolve()
        last = (self.out / "checkpoints" / "last").resolve()
        if last.parent != checkpoints or not last.is_dir():
            raise RunError(
                f"{self.out / 'checkpoints' / 'last'}: must be one of the run's own checkpoints "
                f"(it leads to {last})"
            )
        inside = self.out / "checkpoints" / "last" / STATE_FILE
        # runs written before the state moved into the checkpoint keep it beside: state.json
        state = _read_bc_state(inside if inside.exists() else self.out / "state.json")
        check_training_state(last, self.optimizer, self.scheduler)
        try:
            load_model(
                self.policy, str(last / "pretrained_model" / "model.safetensors"), strict=True
            )
            step, self.optimizer, self.scheduler = load_training_state(
                last, self.optimizer, self.scheduler
            )
        except (OSError, ValueError, RuntimeError, KeyError, TypeError, SafetensorError) as exc:
            first = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
            raise RunError(f"{last}: the checkpoint does not read back ({first[:120]})") from None
        if inside.exists() and state["step"] != int(step):
            raise RunError(
                f"{inside}: key 'step' = {state['step']}, but the checkpoint it is in was saved "
                f"at step {int(step)}"
            )
        self.step, self.round = int(step), int(state["round"])
        self.history, self.best_row = state["history"], state["best_row"]
        self.best = (float(state["best"][0]), float(state["best"][1])) if state["best"] else None
        self.data_wait_s, self.compute_s = state["data_wait_s"], state["compute_s"]
        self.wall_before = float(state["wall_s"])

    def dagger_round(self, r: int) -> None:
        """Round ``r``: the policy flies new train episodes, the expert labels them, they
        become ``dagger/round-r`` (written once; a resumed run reads it back) and join the
        training frames."""
        from rlnav.agents.expert import Expert
        from rlnav.demos.record import demo_env

        root = self.out / "dagger" / f"round-{r}"
        if not root.is_dir():
            spec = DemoSpec(
                **{**asdict(self.spec), "episodes": self.cfg.dagger_episodes, "offset": 100_000 * r}
            )
            env, expert, actor = demo_env(spec), Expert(), self.live_policy()
            episodes = [
                fly_labelled(env, expert, *spec.episode_seeds(env, i), actor=actor)
                for i in range(spec.episodes)
            ]
            env.close()
            root.parent.mkdir(parents=True, exist_ok=True)
            write_episodes(root, episodes, spec)
            frames = [f for e in episodes for f in e]
            agree = float(np.mean([f["action"][0] == f["flown_action"][0] for f in frames]))
            self.console.print(
                f"  DAgger round {r}: {len(episodes)} episodes, {len(frames)} frames labelled "
                f"(the policy agreed with the expert on {agree:.0%})"
            )
        self.load_frames()

    def merge_rounds(self) -> None:
        """``dataset/``: the demos with every round's episodes appended (one LeRobot dataset)."""
        if self.cfg.dagger_rounds and not (self.out / "dataset").is_dir():
            merge_datasets(self.roots(), self.out / "dataset", self.spec)


def _read_bc_state(path: Path) -> dict[str, Any]:
    """A BC run's ``state.json``, checked: one-line RunErrors name the key."""
    state = read_json(path, RunError, max_bytes=16 << 20)
    if not isinstance(state, dict) or set(state) != set(STATE_KEYS):
        got = sorted(state) if isinstance(state, dict) else type(state).__name__
        raise RunError(f"{path}: expected an object with keys {', '.join(STATE_KEYS)}, got {got}")
    for key in ("step", "round"):
        if isinstance(state[key], bool) or not isinstance(state[key], int) or state[key] < 0:
            raise RunError(f"{path}: key {key!r} = {state[key]!r}; expected a whole number >= 0")
    for key in ("data_wait_s", "compute_s", "wall_s"):
        value = state[key]
        if isinstance(value, bool) or not isinstance(value, int | float) or not 0 <= value < 1e12:
            raise RunError(f"{path}: key {key!r} = {value!r}; expected seconds >= 0")
    if not isinstance(state["history"], list):
        raise RunError(f"{path}: key 'history' must be a list of evaluation rows")
    for i, row in enumerate(state["history"]):
        check_row(path, f"history.{i}", row, HISTORY_COLUMNS)
    if state["best_row"] != {}:
        check_row(path, "best_row", state["best_row"], HISTORY_COLUMNS)
    best = state["best"]
    if best is not None and not (
        isinstance(best, list)
        and len(best) == 2
        and all(isinstance(b, int | float) and not isinstance(b, bool) for b in best)
        and all(0 <= b <= 1 for b in best)
    ):
        raise RunError(f"{path}: key 'best' must be null or [success, progress] in [0, 1]")
    return state


STATE_FILE = "rlnav_state.json"  # in each checkpoint folder, beside LeRobot's own
STATE_KEYS = ("step", "round", "best", "best_row", "history", "data_wait_s", "compute_s", "wall_s")
HISTORY_COLUMNS = {
    "step": "count",
    "round": "count",
    "episodes": "count",
    "frames": "count",
    "success": "fraction",
    "route_progress": "fraction",
    "collided": "fraction",
    "train_loss": "real",
    "train_accuracy": "real",
    "samples_per_s": "nonnegative",
    "data_wait_share": "real",
    "wall_s": "nonnegative",
}


def _replace_dir(src: Path, dst: Path) -> None:
    """Copy folder ``src`` to ``dst``, replacing it only once the copy is complete."""
    tmp = temporary_beside(dst)
    shutil.rmtree(tmp, ignore_errors=True)
    shutil.copytree(src, tmp)
    old = temporary_beside(dst, "old")
    shutil.rmtree(old, ignore_errors=True)
    if dst.exists():
        dst.rename(old)
    tmp.rename(dst)
    shutil.rmtree(old, ignore_errors=True)


def train_bc(
    backbone: str,
    seed: int,
    out: Path,
    cfg: BCConfig,
    resume: bool = False,
    console: Console | None = None,
) -> Path:
    """Train BC (and DAgger rounds) and write the run folder ``out`` (see module doc)."""
    from torch.utils.tensorboard import SummaryWriter

    console = console or Console()
    out = Path(out)
    get_backbone(backbone)
    if not cfg.dataset:
        raise RunError(
            "bc recipe: key 'dataset' is empty; give --set dataset=DIR (from `rlnav data demos`)"
        )
    if finished_before(out, "bc", backbone, seed, asdict(cfg), resume):
        console.print(f"{out}: already finished")
        return out
    with torch_settings(cfg.threads, deterministic=True, reproducible=cfg.reproducible) as machine:
        torch.manual_seed(seed)
        trainer = BCTrainer(backbone, seed, out, cfg, console)
        trainer.build()  # checks the demos and any init_from run before out is made
        out.mkdir(parents=True, exist_ok=True)
        sweep_temporaries(out)  # what a killed earlier run left
        if resume and ((out / "checkpoints" / "last").exists() or (out / "state.json").exists()):
            trainer.resume()
        trainer.t0 = time.perf_counter()
        record = base_record(
            "bc",
            backbone,
            seed,
            asdict(cfg),
            machine,
            train_command("bc", backbone, seed, out, cfg, load_config()),
            env={
                "family": trainer.spec.family,
                "task": trainer.spec.task,
                "size": list(trainer.spec.size),
                "obs_keys": list(trainer.keys),
                "goal": cfg.use_goal,
            },
            fusion=cfg.fusion,
            frames=cfg.frames,
            datasets={
                "demos": {
                    "path": str(trainer.demos),
                    "episodes": int(trainer.demos_ds.meta.total_episodes),
                    # the recording's hash, or a one-line error naming a file changed since
                    "content_sha256": verify_content(trainer.demos)[0],
                }
            }
            | ({"init_from": cfg.init_from} if cfg.init_from else {}),
        )
        atomic_write(out / "config.json", json.dumps(record, indent=2).encode())
        trainer.load_frames()
        if trainer.step:
            console.print(f"resuming {out} at step {trainer.step:,} of {trainer.total_steps:,}")
        columns = (
            TextColumn("[bold]bc"),
            BarColumn(),
            MofNCompleteColumn(),
            TextColumn("{task.fields[rate]}"),
            TimeRemainingColumn(),
        )
        writer = SummaryWriter(str(out / "tb"))
        try:
            with Progress(*columns, console=console) as progress:
                task = progress.add_task(
                    "bc", total=trainer.total_steps, completed=trainer.step, rate=""
                )
                for r in range(trainer.round, cfg.dagger_rounds + 1):
                    if r > trainer.round:
                        trainer.round = r
                        trainer.dagger_round(r)
                    until = cfg.steps + r * cfg.dagger_steps
                    if trainer.step < until:
                        trainer.train_steps(until, progress, task, writer)
                        trainer.evaluate(writer)
        finally:
            writer.close()
        trainer.merge_rounds()
        record.update(
            finished=True,
            steps=trainer.step,
            rounds=cfg.dagger_rounds,
            best=trainer.best_row,
            train_wall_s=trainer.history[-1]["wall_s"],
            samples_per_s=trainer.history[-1]["samples_per_s"],
            data_wait_share=trainer.data_share(),
            frames_read_s=trainer.frames.read_s,
        )
        atomic_write(out / "config.json", json.dumps(record, indent=2).encode())
    console.print(
        f"wrote {out} (best val success {trainer.best_row['success']:.2f} at step "
        f"{trainer.best_row['step']:,}, round {trainer.best_row['round']})"
    )
    return out
