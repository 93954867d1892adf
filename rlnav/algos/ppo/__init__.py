"""``ppo``: stable-baselines3's PPO on the nav env, any backbone as its features extractor.

The plugin functions of :mod:`rlnav.algos.registry`; the work is in ``config.py`` (the recipe),
``model.py`` (the actor-critic and its extractors), ``train.py`` (the loop), ``resume.py`` (the
exact-resume state) and ``policy.py`` (the actor-critic as a :class:`rlnav.agents.Policy`).
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from rich.console import Console

    from rlnav.agents.base import Policy
    from rlnav.algos.ppo.config import PPOConfig


def config_class() -> type:
    from rlnav.algos.ppo.config import PPOConfig

    return PPOConfig


def load_config(
    path: Path | None = None, overrides: dict[str, Any] | None = None
) -> PPOConfig:
    from rlnav.algos.ppo.config import load_config as load

    return load(path, overrides)


def default_out(backbone: str, cfg: PPOConfig, seed: int) -> Path:
    return Path(f"runs/ppo/{backbone}-{cfg.backbone_mode}-seed{seed}")


def train_run(
    backbone: str, seed: int, out: Path, cfg: PPOConfig, resume: bool, console: Console
) -> None:
    from rlnav.algos.ppo.train import train_ppo

    train_ppo(backbone, seed, out, cfg, resume=resume, console=console)


def load_run(run: Path, record: dict[str, Any]) -> Policy:
    import torch

    from rlnav.algos.ppo.policy import load_ppo_policy

    with torch.inference_mode():
        return load_ppo_policy(run, record)


def row_algo(record: dict[str, Any]) -> str:
    return "ppo"


def row_fusion(record: dict[str, Any]) -> str:
    """``lstm`` for a recurrent run (RecurrentPPO over the episode; runs recorded before the
    ``recurrent`` key called it ``gru``, which names the window GRU everywhere else)."""
    from rlnav.algos.ppo.config import current_recipe

    recipe = current_recipe(record["recipe"])
    if recipe.get("recurrent") == "lstm":
        return "lstm"
    frames = int(recipe.get("frames", 1))
    return str(recipe.get("fusion", "none")) + (f"/{frames}" if frames > 1 else "")
