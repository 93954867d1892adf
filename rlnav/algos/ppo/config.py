"""The PPO recipe (``policies/ppo.yaml``), SB3's names where SB3 has one."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from rlnav.algos.ppo.model import policy_kwargs
from rlnav.core.settings import setting
from rlnav.data.window import MAX_FRAMES
from rlnav.perception.fusion import FUSIONS
from rlnav.perception.registry import MODES, get_backbone
from rlnav.runs.recipe import load_recipe, recipes_dir
from rlnav.runs.schema import RunError
from rlnav.sim.settings import MAX_EPISODE_STEPS, MAX_IMAGE_PX, TASKS
from rlnav.world.config import MAX_SEED

RECURRENT = ("none", "lstm")  # lstm: sb3-contrib's RecurrentPPO over the whole episode


@dataclass(frozen=True)
class PPOConfig:
    """Settings of a PPO run (``policies/ppo.yaml``); SB3's names where SB3 has one."""

    family: str = "corridor"
    # handed to NavEnv (env_kwargs): declared with the env's own choices and bounds
    task: str = setting("route", choices=TASKS)
    goal: bool = True
    image_size: list[int] = setting([64, 80], 8, MAX_IMAGE_PX, "[height, width], px", length=2)
    num_worlds: int = setting(0, 0, MAX_SEED)  # 0: every world of the train split
    max_steps: int = setting(0, 0, MAX_EPISODE_STEPS)  # 0: the env's default
    n_envs: int = setting(4, 1, 64)
    vec_env: str = setting("subproc", choices=("subproc", "dummy"))
    total_timesteps: int = setting(100_000, 1, 10**9)
    learning_rate: float = setting(3e-4, 1e-8, 1.0)
    n_steps: int = setting(256, 2, 1 << 20)
    batch_size: int = setting(256, 2, 1 << 20)
    n_epochs: int = setting(4, 1, 1000)
    gamma: float = setting(0.99, 0.0, 1.0)
    gae_lambda: float = setting(0.95, 0.0, 1.0)
    clip_range: float = setting(0.2, 0.0, 10.0)
    ent_coef: float = setting(0.01, 0.0, 10.0)
    vf_coef: float = setting(0.5, 0.0, 10.0)
    max_grad_norm: float = setting(0.5, 0.0, 1000.0)
    features_dim: int = setting(256, 4, 65536)
    policy_kwargs: dict[str, Any] = field(
        default_factory=lambda: {"net_arch": {"pi": [64], "vf": [64]}}
    )
    backbone_mode: str = setting("scratch", choices=MODES)
    init_from: str = ""
    eval_freq: int = setting(10_000, 0, 10**9)  # env steps between evaluations; 0: at the end
    eval_episodes: int = setting(10, 1, 100000)
    # Multi-frame fusion (rlnav.algos.ppo.model.NavExtractor): windows of `frames` observations
    # (rlnav.data.window.frame_history) fused by none|stack|late|gru, the fusion module
    # supervised and BC use. `recurrent: lstm` is another model: sb3-contrib's RecurrentPPO,
    # one observation a step and an LSTM state over the whole episode (frames 1, fusion none).
    frames: int = setting(1, 1, MAX_FRAMES)
    fusion: str = setting("none", choices=FUSIONS)
    recurrent: str = setting("none", choices=RECURRENT)
    threads: int = setting(1, 1, 256)
    reproducible: bool = True


def load_config(path: Path | None = None, overrides: dict[str, Any] | None = None) -> PPOConfig:
    """The recipe from ``path`` (default ``policies/ppo.yaml``)."""
    source = path or recipes_dir("policies") / "ppo.yaml"
    cfg = load_recipe(PPOConfig, source, overrides)
    try:
        policy_kwargs(cfg.policy_kwargs, "", cfg.features_dim)
    except ValueError as exc:
        raise RunError(f"{source}: {exc}") from None
    if cfg.recurrent == "lstm" and (cfg.frames != 1 or cfg.fusion != "none"):
        raise RunError(
            f"{source}: key 'recurrent' = 'lstm' with frames {cfg.frames}, fusion "
            f"{cfg.fusion}: the LSTM reads one frame a step and spans the episode, so frames "
            "must be 1 and fusion none"
        )
    return cfg


def current_recipe(recipe: dict[str, Any]) -> dict[str, Any]:
    """A PPO run's recipe as this version names it: runs recorded before ``recurrent``
    existed called RecurrentPPO ``fusion: gru``; that is ``recurrent: lstm``, fusion none
    (``fusion: gru`` beside a ``recurrent`` key is the window GRU every algo has)."""
    if recipe.get("fusion") == "gru" and "recurrent" not in recipe:
        return {**recipe, "fusion": "none", "recurrent": "lstm"}
    return recipe


def env_kwargs(cfg: PPOConfig, backbone: str, split: str = "train") -> dict[str, Any]:
    """The NavEnv settings a run trains (split train) or validates (split val) in."""
    kwargs: dict[str, Any] = {
        "family": cfg.family,
        "split": split,
        "task": cfg.task,
        "obs_keys": list(get_backbone(backbone).obs_keys),
        "goal": cfg.goal,
        "size": list(cfg.image_size),
    }
    if cfg.num_worlds and split == "train":
        kwargs["num_worlds"] = cfg.num_worlds
    if cfg.max_steps:
        kwargs["max_steps"] = cfg.max_steps
    return kwargs
