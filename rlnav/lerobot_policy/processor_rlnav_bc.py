"""Pre- and post-processors of the ``rlnav_bc`` policy: LeRobot's defaults (rename, batch,
device, normalise with IDENTITY everywhere; unnormalise, to CPU)."""

from __future__ import annotations

from typing import Any

import torch
from lerobot.processor.factory import make_default_pre_post_processors

from rlnav.lerobot_policy.configuration_rlnav_bc import RlnavBCConfig


def make_rlnav_bc_pre_post_processors(
    config: RlnavBCConfig, dataset_stats: dict[str, dict[str, torch.Tensor]] | None = None
) -> tuple[Any, Any]:
    """The (preprocessor, postprocessor) pair LeRobot's factory finds by this name."""
    return make_default_pre_post_processors(config, dataset_stats)
