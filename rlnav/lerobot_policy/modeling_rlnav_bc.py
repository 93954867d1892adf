"""rlnav's five-primitive classifier as a LeRobot ``PreTrainedPolicy`` (type ``rlnav_bc``).

LeRobot has no discrete-action policy; this one reads LeRobot batches (``observation.images.rgb``
as (B, 3, H, W) floats in [0, 1], ``observation.goal`` (B, 2), ``action`` (B,) or (B, 1) int64
primitive indices), runs a registered rlnav backbone, appends the scaled goal and classifies the
primitives with cross-entropy. ``select_action`` returns the argmax as (B, 1) int64.

With ``n_obs_steps`` K > 1 a training batch holds windows (``observation.*`` (B, K, ...), as
LeRobot's ``delta_timestamps`` give them, oldest first); the backbone runs on each frame, the
fusion (rlnav.perception.fusion) joins the K feature vectors with the newest goal and the head
classifies the newest frame's action. ``select_action`` takes one new frame per call, as
LeRobot's policies do, and keeps the features of the episode's last K frames (padded at the
start with the first frame's, as the dataset windows are); ``reset`` forgets them.
"""

from __future__ import annotations

import contextlib
import io
from pathlib import Path
from typing import Any

import torch
import torch.nn.functional as F
from lerobot.configs.types import FeatureType
from lerobot.policies.pretrained import PreTrainedPolicy
from torch import Tensor, nn

from rlnav.data.batch import scaled_goal
from rlnav.lerobot_policy.configuration_rlnav_bc import (
    FEATURE_OF,
    GOAL_KEY,
    IMAGE_KEY,
    RlnavBCConfig,
)
from rlnav.perception.fusion import WindowFusion, head_inputs, make_gru
from rlnav.perception.registry import Backbone, get_backbone

FEATURES_KEY = "observation.features"  # a frozen backbone's features, when precomputed


def mirrored(batch: dict[str, Tensor], flip: Tensor, n_primitives: int) -> dict[str, Tensor]:
    """A LeRobot training batch with the samples where ``flip`` (B,) is True mirrored left to
    right, the flip augmentation of every rlnav algo: images (and windows of them) reversed along
    their width, the normals' x negated, the goal's bearing negated and primitive k replaced by
    ``n_primitives - 1 - k`` (rlnav's primitive sets are mirror-symmetric, leftmost first). The
    other samples, and the input tensors, are unchanged. ``action`` holds one primitive a sample
    in any layout ((B,), (B, 1), or (1, B) after LeRobot's processor)."""
    if not bool(flip.any()):
        return batch
    out = dict(batch)
    if IMAGE_KEY in out:  # (B, [K,] 3, H, W)
        rgb = out[IMAGE_KEY].clone()
        rgb[flip] = rgb[flip].flip(-1)
        out[IMAGE_KEY] = rgb
    for name in ("depth", "normal", "map"):  # (B, [K,] H, W, C)
        key = FEATURE_OF[name]
        if key in out:
            v = out[key].clone()
            v[flip] = v[flip].flip(-2)
            if name == "normal":
                v[flip, ..., 0] *= -1.0
            out[key] = v
    if GOAL_KEY in out:
        goal = out[GOAL_KEY].clone()
        goal[flip, ..., 1] *= -1.0
        out[GOAL_KEY] = goal
    action = out["action"].reshape(-1).clone()  # one primitive a sample: (B,), (B, 1) or (1, B)
    action[flip] = n_primitives - 1 - action[flip]
    out["action"] = action.reshape(out["action"].shape)
    return out


def image_hw(config: RlnavBCConfig) -> tuple[int, int]:
    """(height, width) of the backbone's first image feature: VISUAL features are (C, H, W),
    float array features (depth, normal, map) (H, W, C)."""
    key = FEATURE_OF[get_backbone(config.backbone).obs_keys[0]]
    ft = (config.input_features or {})[key]
    shape = tuple(ft.shape)
    return (shape[1], shape[2]) if ft.type is FeatureType.VISUAL else (shape[0], shape[1])


class RlnavBCPolicy(PreTrainedPolicy):
    """Backbone features (+ scaled goal) -> MLP head -> logits over the primitives."""

    config_class = RlnavBCConfig
    name = "rlnav_bc"

    def __init__(self, config: RlnavBCConfig, **kwargs: Any) -> None:
        super().__init__(config)
        config.validate_features()
        self.config: RlnavBCConfig = config
        h, w = image_hw(config)
        self.backbone: Backbone = get_backbone(config.backbone)(
            features_dim=config.features_dim, height=h, width=w
        )
        self.use_goal = bool(config.use_goal and GOAL_KEY in (config.input_features or {}))
        self.frames, self.fusion = config.n_obs_steps, config.fusion
        # lerobot-train mirrors in forward; rlnav's own trainer mirrors its batches before
        # (seeded per step, a frozen backbone's features precomputed for both) and turns it off
        self.mirror_in_forward = config.flip_augmentation
        self.gru = make_gru(self.fusion, config.features_dim, config.gru_hidden)
        self.window_fusion = WindowFusion(self.fusion, self.frames, self.gru)
        dim = head_inputs(
            self.fusion,
            self.frames,
            config.features_dim,
            2 if self.use_goal else 0,
            config.gru_hidden,
        )
        self._step = self.window_fusion.stepper()
        if config.head_hidden:
            self.head: nn.Module = nn.Sequential(
                nn.Linear(dim, config.head_hidden),
                nn.ReLU(),
                nn.Linear(config.head_hidden, config.n_primitives),
            )
        else:
            self.head = nn.Linear(dim, config.n_primitives)
        if config.backbone_mode != "scratch":
            # A checkpoint being loaded brings its own weights; only a new run reads init_from.
            state = self.backbone.state_dict()
            if config.pretrained_path is None:
                state = backbone_weights(config)
            self.backbone.set_mode(config.backbone_mode, state)

    def get_optim_params(self) -> Any:
        return [p for p in self.parameters() if p.requires_grad]

    def reset(self) -> None:
        """Forget the episode's frames (call at every episode start)."""
        self._step.reset()

    def rlnav_obs(self, batch: dict[str, Tensor]) -> dict[str, Tensor]:
        """The backbone's inputs from a LeRobot batch (rlnav key -> tensor)."""
        # NHWC activations run these small convolutions 2-3x faster on a CPU; the weights stay
        # contiguous (LeRobot saves the optimiser state with safetensors, which needs that).
        out = {}
        for k in self.backbone.obs_keys:
            x = batch[FEATURE_OF[k]]
            if x.dim() == 4 and x.shape[1] in (1, 3):
                x = x.contiguous(memory_format=torch.channels_last)
            out[k] = x
        return out

    def features(self, batch: dict[str, Tensor]) -> Tensor:
        """Backbone features (B, features_dim) of single frames, or the batch's precomputed
        ones (frozen)."""
        if FEATURES_KEY in batch and self.backbone.mode == "frozen":
            return batch[FEATURES_KEY]
        return self.backbone(self.rlnav_obs(batch))

    def window_features(self, batch: dict[str, Tensor]) -> Tensor:
        """Per-frame features (B, K, features_dim) of a batch of windows (K = n_obs_steps;
        single frames when K is 1; the newest frame's (B, 1, F) for ``none``)."""
        if self.frames == 1:
            return self.features(batch)[:, None]
        if FEATURES_KEY in batch and self.backbone.mode == "frozen":
            return batch[FEATURES_KEY]
        keys = [FEATURE_OF[k] for k in self.backbone.obs_keys]
        return self.window_fusion.frame_features(self.features, batch, keys)

    def _extra(self, goal: Tensor | None) -> list[Tensor]:
        if not self.use_goal:
            return []
        assert goal is not None
        return [scaled_goal((goal[:, -1] if goal.dim() == 3 else goal).float())]

    def logits(self, batch: dict[str, Tensor]) -> Tensor:
        """Logits (B, n_primitives) of a training batch (windows when n_obs_steps > 1)."""
        extra = self._extra(batch.get(GOAL_KEY))
        return self.window_fusion.logits(self.head, self.window_features(batch), extra)

    def step_logits(self, batch: dict[str, Tensor]) -> Tensor:
        """Logits (1, n_primitives) in closed loop: one new frame (1, ...), the kept
        features of the episode's earlier frames (the backbone runs on the new frame only)."""
        if self.frames == 1:
            return self.logits(batch)
        return self._step.logits(self.head, self.features(batch), self._extra(batch.get(GOAL_KEY)))

    def forward(self, batch: dict[str, Tensor]) -> tuple[Tensor, dict[str, Any]]:
        """Cross-entropy of a training batch; in training mode with ``flip_augmentation`` each
        sample is mirrored with probability 1/2 first (:func:`mirrored`; torch's global generator,
        which ``lerobot-train`` seeds and saves in its training state)."""
        if self.training and self.mirror_in_forward and FEATURES_KEY not in batch:
            action = batch["action"]  # one primitive a sample, whatever its layout
            flip = torch.rand(action.numel(), device=action.device) < 0.5
            batch = mirrored(batch, flip, self.config.n_primitives)
        logits = self.logits(batch)
        target = batch["action"].reshape(-1).long()
        loss = F.cross_entropy(logits, target, label_smoothing=self.config.label_smoothing)
        accuracy = (logits.argmax(1) == target).float().mean()
        return loss, {"accuracy": float(accuracy)}

    @torch.no_grad()
    def predict_action_chunk(self, batch: dict[str, Tensor], **kwargs: Any) -> Tensor:
        return self.select_action(batch)[:, None]

    @torch.no_grad()
    def select_action(self, batch: dict[str, Tensor], **kwargs: Any) -> Tensor:
        return self.step_logits(batch).argmax(1, keepdim=True)

    @classmethod
    def from_pretrained(cls, pretrained_name_or_path: str | Path, **kwargs: Any) -> RlnavBCPolicy:
        """LeRobot's loader, strict (every tensor must fit) and without re-reading ``init_from``."""
        config = kwargs.pop("config", None)
        if config is None:
            config = RlnavBCConfig.from_pretrained(pretrained_name_or_path)
        if config.pretrained_path is None:
            config.pretrained_path = Path(pretrained_name_or_path)
        kwargs.setdefault("strict", True)
        with contextlib.redirect_stdout(io.StringIO()):  # LeRobot prints where it loads from
            return super().from_pretrained(pretrained_name_or_path, config=config, **kwargs)


def backbone_weights(config: RlnavBCConfig) -> dict[str, Tensor]:
    """The backbone weights of ``config.init_from``, a finished rlnav supervised run folder,
    checked against the config's backbone, feature size and image size
    (:func:`rlnav.runs.load.start_weights`, which every algo starts from; its RunError is a
    ValueError, as LeRobot's factories expect)."""
    from rlnav.runs.load import start_weights

    return start_weights(config.init_from, config.backbone, config.features_dim, image_hw(config))
