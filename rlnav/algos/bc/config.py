"""The BC recipe (``policies/bc.yaml``)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

from rlnav.core.settings import setting
from rlnav.data.window import MAX_FRAMES
from rlnav.perception.fusion import FUSIONS
from rlnav.perception.registry import MODES
from rlnav.runs.recipe import load_recipe, recipes_dir


@dataclass(frozen=True)
class BCConfig:
    """Settings of a BC run (``policies/bc.yaml``)."""

    dataset: str = ""  # a demo dataset from `rlnav data demos` (required)
    backbone_mode: str = setting("scratch", choices=MODES)
    init_from: str = ""  # a finished supervised run (finetune, frozen)
    features_dim: int = setting(256, 4, 65536)
    head_hidden: int = setting(64, 0, 65536)
    use_goal: bool = True
    steps: int = setting(1500, 1, 10**8)
    batch_size: int = setting(64, 1, 1 << 16)
    lr: float = setting(1e-3, 1e-8, 1.0)
    weight_decay: float = setting(1e-4, 0.0, 1.0)
    warmup_steps: int = setting(50, 0, 10**8)
    label_smoothing: float = setting(0.0, 0.0, 0.99)
    flip: bool = True  # mirror images, negate the goal bearing, action k -> 4 - k
    eval_freq: int = setting(500, 0, 10**8)  # steps between validation evaluations; 0: at the end
    eval_episodes: int = setting(10, 1, 100000)
    dagger_rounds: int = setting(0, 0, 100)
    dagger_episodes: int = setting(50, 1, 100000)
    dagger_steps: int = setting(500, 1, 10**8)
    # Multi-frame fusion: windows of `frames` demo frames (LeRobot's delta_timestamps; one
    # decision apart) joined by `fusion` (rlnav.perception.fusion).
    frames: int = setting(1, 1, MAX_FRAMES)
    fusion: str = setting("none", choices=FUSIONS)
    threads: int = setting(2, 1, 256)
    reproducible: bool = True


def load_config(path: Path | None = None, overrides: dict[str, Any] | None = None) -> BCConfig:
    """The recipe from ``path`` (default ``policies/bc.yaml``)."""
    return load_recipe(BCConfig, path or recipes_dir("policies") / "bc.yaml", overrides)


#: The recipe's settings that are the rlnav_bc LeRobot policy's (recipe key -> policy config
#: field): the policy config of a run is derived from the recipe through this table alone.
POLICY_FIELDS = {
    "features_dim": "features_dim",
    "backbone_mode": "backbone_mode",
    "init_from": "init_from",
    "head_hidden": "head_hidden",
    "use_goal": "use_goal",
    "label_smoothing": "label_smoothing",
    "flip": "flip_augmentation",
    "frames": "n_obs_steps",
    "fusion": "fusion",
    "lr": "optimizer_lr",
    "weight_decay": "optimizer_weight_decay",
    "warmup_steps": "scheduler_warmup_steps",
}


def policy_config(cfg: BCConfig, backbone: str, total_steps: int) -> Any:
    """The ``RlnavBCConfig`` a BC run trains (the recipe's :data:`POLICY_FIELDS`, the backbone,
    the cosine schedule over the run's ``total_steps``, on the CPU, never pushed); a bad value
    is a ValueError from the config's own checks."""
    from rlnav.lerobot_policy import RlnavBCConfig

    return RlnavBCConfig(
        backbone=backbone,
        scheduler_decay_steps=total_steps,
        device="cpu",
        push_to_hub=False,
        **{field: getattr(cfg, key) for key, field in POLICY_FIELDS.items()},
    )
