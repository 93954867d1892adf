"""A trained primitive classifier (supervised cost labels, later BC) as a :class:`Policy`."""

from __future__ import annotations

from typing import Any

import numpy as np
import torch

from rlnav.data.batch import obs_to_tensors
from rlnav.perception.registry import PrimitiveClassifier


class ClassifierPolicy:
    """argmax of the classifier's logits on the newest observation.

    The env's observation (a dict of arrays, or one image array) goes through
    :func:`rlnav.data.batch.obs_to_tensors`, the conversion the training batches use.
    """

    n_obs_steps = 1
    privileged = False

    def __init__(self, model: PrimitiveClassifier, record: dict[str, Any], name: str) -> None:
        self.model = model.eval()
        self.record = record
        self.name = name
        self.obs_keys: tuple[str, ...] = tuple(model.obs_keys)
        self.image_size = tuple(record.get("image_size") or record["env"]["size"])

    def reset(self, seed: int | None = None) -> None:
        pass

    def logits(self, obs: Any) -> torch.Tensor:
        """Logits (1, P) for one observation."""
        arrays = obs if isinstance(obs, dict) else {self.obs_keys[0]: obs}
        batch = {k: np.asarray(arrays[k])[None] for k in self.obs_keys}
        with torch.inference_mode():
            return self.model(obs_to_tensors(batch))

    def act(self, obs: Any, info: dict[str, Any]) -> int:
        return int(self.logits(obs).argmax(1)[0])
