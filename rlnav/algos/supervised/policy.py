"""A trained primitive classifier (supervised cost labels, later BC) as a :class:`Policy`."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import torch

from rlnav.algos.supervised.model import Classifier, build_model_checked
from rlnav.core.settings import bounds
from rlnav.data.batch import obs_to_tensors
from rlnav.perception.fusion import FusedClassifier, FusionStep
from rlnav.perception.registry import (
    PrimitiveClassifier,
)
from rlnav.runs.load import backbones_named_by
from rlnav.runs.schema import RunError, load_weights, read_record
from rlnav.sim.settings import EnvSettings


class ClassifierPolicy:
    """argmax of the classifier's logits on the newest observation (a window of them for a
    multi-frame :class:`FusedClassifier`).

    The env's observation (a dict of arrays, or one image array) goes through
    :func:`rlnav.data.batch.obs_to_tensors`, the conversion the training batches use. A fused
    classifier's backbone runs once per observation: its fusion's closed-loop step
    (:class:`rlnav.perception.fusion.FusionStep`) keeps what it needs of the episode's last
    frames, padded at the start as the training windows are, and :meth:`reset` forgets it.
    """

    privileged = False

    def __init__(
        self, model: PrimitiveClassifier | FusedClassifier, record: dict[str, Any], name: str
    ) -> None:
        self.model = model.eval()
        self.record = record
        self.name = name
        self.obs_keys: tuple[str, ...] = tuple(model.obs_keys)
        self.image_size = tuple(record.get("image_size") or record["env"]["size"])
        self.n_obs_steps = 1
        self._step: FusionStep | None = None
        if isinstance(model, FusedClassifier):
            self.n_obs_steps = model.frames
            self._step = model.window_fusion.stepper()

    def reset(self, seed: int | None = None) -> None:
        if self._step is not None:
            self._step.reset()

    def logits(self, obs: Any) -> torch.Tensor:
        """Logits (1, P) for one observation (the newest of the window, for a fused model)."""
        arrays = obs if isinstance(obs, dict) else {self.obs_keys[0]: obs}
        batch = obs_to_tensors({k: np.asarray(arrays[k])[None] for k in self.obs_keys})
        with torch.inference_mode():
            if self._step is None:
                return self.model(batch)
            model = self.model
            assert isinstance(model, FusedClassifier)
            features = model.backbone(batch)
            return self._step.logits(model.head, features, model.extra(batch.get("goal")))

    def act(self, obs: Any, info: dict[str, Any]) -> int:
        return int(self.logits(obs).argmax(1)[0])


def load_classifier(run: Path) -> tuple[Classifier, dict]:
    """A finished supervised run's classifier (weights from safetensors) and its config."""
    with backbones_named_by(Path(run) / "config.json"):
        return _load_classifier(Path(run))


def _load_classifier(run: Path) -> tuple[Classifier, dict]:
    from rlnav.algos.supervised.config import SupervisedConfig
    from rlnav.runs.recipe import recipe_of_record

    record = read_record(run)
    if record["algo"] != "supervised":
        raise RunError(f"{run}: a {record['algo']} run, not a supervised one")
    source = run / "config.json"
    size = record.get("image_size")
    low, high = bounds(EnvSettings, "size")  # what the env renders
    if not (
        isinstance(size, list)
        and len(size) == 2
        and all(isinstance(v, int) and low <= v <= high for v in size)
    ):
        raise RunError(f"{source}: key 'image_size' = {size!r}; expected [H, W] in {low}..{high}")
    h, w = size
    cfg = recipe_of_record(SupervisedConfig, record, source)  # types and ranges, as a recipe
    model = build_model_checked(
        source, record["backbone"], cfg.features_dim, h, w, cfg.goal, cfg.fusion, cfg.frames
    )
    try:
        model.load_state_dict(load_weights(run))
    except RuntimeError as exc:
        first = str(exc).splitlines()[0]
        msg = f"{run}/model.safetensors: does not fit {record['backbone']} ({first})"
        raise RunError(msg) from None
    model.eval()
    return model, record
