"""``rlnav bench learn``: PPO throughput per backbone, and what rlnav's env costs PPO.

Each configuration builds PPO exactly as ``rlnav train --algo ppo`` does (policies/ppo.yaml:
4 subprocess envs, 1 torch thread in the learner, 1,024 steps per update, 4 epochs) and times
``updates`` full iterations (collect + train) after one warm-up iteration. The same is timed on
:class:`ZeroCostEnv`, an env with rlnav's observation space that costs nothing to step, so the
ratio is the share of PPO's time rlnav's env takes. Frozen backbones start from their random
initial weights (the speed does not depend on the values).
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from rich.console import Console

from rlnav.sim.env import NavEnv

EPISODE_STEPS = 8  # about a random policy's episode length in rlnav's worlds


class ZeroCostEnv(gym.Env):
    """rlnav's observation and action spaces, a fixed image, nothing simulated."""

    metadata = {"render_modes": []}  # noqa: RUF012 (gymnasium API)

    def __init__(self, **nav_kwargs: Any) -> None:
        template = NavEnv(**nav_kwargs)
        self.observation_space = template.observation_space
        self.action_space = template.action_space
        self._obs = {
            k: np.full(s.shape, 100 if s.dtype == np.uint8 else 0.5, s.dtype)
            for k, s in self.observation_space.spaces.items()  # type: ignore[attr-defined]
        }
        self._t = 0

    def reset(self, *, seed: int | None = None, options: dict | None = None) -> tuple[Any, dict]:
        super().reset(seed=seed)
        self._t = 0
        return dict(self._obs), {}

    def step(self, action: Any) -> tuple[Any, float, bool, bool, dict]:
        self._t += 1
        done = self._t >= EPISODE_STEPS
        return dict(self._obs), 0.0, done, False, {"is_success": False}


CONFIGS = (
    ("nature-cnn", "scratch"),
    ("direct-rgb", "scratch"),
    ("two-stage", "frozen"),
)


def ppo_rate(backbone: str, mode: str, zero_cost: bool, updates: int = 2) -> float:
    """Env steps per second of PPO iterations (collect + train) for one configuration."""
    from rlnav.algos.ppo.config import load_config
    from rlnav.algos.ppo.train import PPOTrainer
    from rlnav.core.torch_setup import torch_settings

    cfg = load_config(overrides={"backbone_mode": mode, "eval_freq": 0, "reproducible": False})
    with torch_settings(cfg.threads, deterministic=False, reproducible=False), \
            tempfile.TemporaryDirectory() as tmp:
        trainer = PPOTrainer(backbone, 0, Path(tmp), cfg, Console(quiet=True))
        start = None
        if mode != "scratch":
            from rlnav.perception.registry import get_backbone

            start = get_backbone(backbone)(None, cfg.features_dim, *cfg.image_size).state_dict()
        trainer.build(ZeroCostEnv if zero_cost else NavEnv, start=start)
        model = trainer.model
        per_update = cfg.n_steps * cfg.n_envs
        try:
            model.learn(per_update)  # warm-up: worker start, first allocations
            t0 = time.perf_counter()
            model.learn(per_update * updates, reset_num_timesteps=False)
            return per_update * updates / (time.perf_counter() - t0)
        finally:
            trainer.venv.close()


def bench_learn(updates: int = 2, console: Console | None = None) -> dict[str, float]:
    """Every configuration on rlnav's env and on the zero-cost env: name -> env steps/s."""
    console = console or Console()
    out = {}
    for backbone, mode in CONFIGS:
        for zero in (False, True):
            name = f"{backbone} {mode} on {'zero-cost env' if zero else 'rlnav env'}"
            out[name] = ppo_rate(backbone, mode, zero, updates)
            console.print(f"  {name}: {out[name]:,.0f} env steps/s")
    return out
