"""The supervised recipe (``policies/supervised.yaml``): the paper's training settings."""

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
class SupervisedConfig:
    """Hyperparameters (``policies/supervised.yaml``)."""

    epochs: int = setting(12, 1, 100000)
    stage1_epochs: int = setting(12, 0, 100000)
    batch_size: int = setting(64, 1, 65536)
    lr: float = setting(1e-3, 1e-7, 1.0)
    weight_decay: float = setting(1e-4, 0.0, 1.0)
    flip: bool = True
    features_dim: int = setting(256, 4, 65536)
    threads: int = setting(2, 1, 256)
    train_data: str = "data/mixed-train"
    val_data: str = "data/mixed-val"
    family: str = "mixed"
    train_frames: int = setting(6000, 1, 10**9)
    val_frames: int = setting(1000, 1, 10**9)
    data_seed: int = setting(0, 0, 2**31)
    # Start from another finished run's backbone: "scratch" ignores init_from; "finetune" trains
    # the whole loaded chain end to end; "frozen" trains the linear head only (a probe).
    backbone_mode: str = setting("scratch", choices=MODES)
    init_from: str = ""
    # The route task: the classifier reads the goal observation, and the label adds the cost
    # label's goal term with this weight (0: the paper's label). Needs datasets with `goal`.
    goal: bool = False
    goal_weight: float = setting(0.0, 0.0, 100.0)
    # Multi-frame fusion: windows of `frames` frames (rlnav.data.window; the datasets must be
    # collected with windows at least that long) fused by `fusion` (rlnav.perception.fusion).
    frames: int = setting(1, 1, MAX_FRAMES)
    fusion: str = setting("none", choices=FUSIONS)
    # Weights that do not depend on the CPU (rlnav.core.torch_setup); about 2x slower to train.
    reproducible: bool = True


def load_config(
    path: Path | None = None, overrides: dict[str, Any] | None = None
) -> SupervisedConfig:
    """The recipe from ``path`` (default ``policies/supervised.yaml``)."""
    return load_recipe(
        SupervisedConfig, path or recipes_dir("policies") / "supervised.yaml", overrides
    )
