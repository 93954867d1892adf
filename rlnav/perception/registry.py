"""Backbones: a name -> a module that turns observations into a feature vector.

Each backbone declares the observation keys it needs, its feature size and optional auxiliary
losses, and is a stable-baselines3 ``BaseFeaturesExtractor`` (so PPO can use it as its features
extractor). Built-ins register themselves; a user's backbone registers through the Python entry
point group ``rlnav.backbones`` or is named directly as ``package.module:Class``.

A name read from a file (a run's ``config.json``, a LeRobot checkpoint's config) is resolved
inside :func:`names_from_files`: registered names and installed entry points as always, but a
``package.module:Class`` only when that module is already imported or the name is listed in
the environment variable ``RLNAV_TRUSTED_BACKBONES`` (comma-separated). Loading a run never
imports code that the run names.
"""

from __future__ import annotations

import contextlib
import importlib
import importlib.metadata
import os
import sys
from collections.abc import Callable, Iterator
from contextvars import ContextVar
from pathlib import Path
from typing import ClassVar

import gymnasium as gym
import numpy as np
import torch
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor, NatureCNN
from torch import Tensor, nn

from rlnav.data.batch import scaled_goal
from rlnav.perception.losses import normal_loss, scale_invariant_depth_loss
from rlnav.perception.nets import DepthNormalNet, PathNet, decode_geometry
from rlnav.sim.clearance import MAP_CLIP_M

ENTRY_POINT_GROUP = "rlnav.backbones"
MODES = ("scratch", "finetune", "frozen")
MAX_DEPTH_M = 10.0  # depth inputs are divided by this
_REGISTRY: dict[str, type[Backbone]] = {}
TRUSTED_ENV = "RLNAV_TRUSTED_BACKBONES"
_NAMES_FROM: ContextVar[Path | None] = ContextVar("rlnav_backbone_names_from", default=None)


class UntrustedBackboneError(KeyError):
    """A file names a ``package.module:Class`` backbone that rlnav will not import."""

    def __str__(self) -> str:
        return str(self.args[0])


@contextlib.contextmanager
def names_from_files(source: Path) -> Iterator[None]:
    """Within it, backbone names come from ``source`` (a file): :func:`get_backbone` imports
    no module a name points to (see the module doc)."""
    token = _NAMES_FROM.set(Path(source))
    try:
        yield
    finally:
        _NAMES_FROM.reset(token)


def register_backbone(name: str) -> Callable[[type[Backbone]], type[Backbone]]:
    """Class decorator: make a backbone available under ``name``."""

    def wrap(cls: type[Backbone]) -> type[Backbone]:
        cls.name = name
        _REGISTRY[name] = cls
        return cls

    return wrap


def known_backbones() -> list[str]:
    """Built-in and entry-point backbone names."""
    eps = importlib.metadata.entry_points(group=ENTRY_POINT_GROUP)
    return sorted(set(_REGISTRY) | {ep.name for ep in eps})


def get_backbone(name: str) -> type[Backbone]:
    """The backbone class for a registered name, an entry point or ``package.module:Class``."""
    if name in _REGISTRY:
        return _REGISTRY[name]
    for ep in importlib.metadata.entry_points(group=ENTRY_POINT_GROUP):
        if ep.name == name:
            return _checked(ep.load(), name)
    if ":" in name:
        module, _, attr = name.partition(":")
        source = _NAMES_FROM.get()
        trusted = {n.strip() for n in os.environ.get(TRUSTED_ENV, "").split(",")}
        if source is not None and module not in sys.modules and name not in trusted:
            raise UntrustedBackboneError(
                f"{source}: key 'backbone' = {name!r} names a module to import, and rlnav "
                f"imports no code a file names; import {module} first, register it as an "
                f"entry point, or list {name} in {TRUSTED_ENV}"
            )
        try:
            return _checked(getattr(importlib.import_module(module), attr), name)
        except (ImportError, AttributeError) as exc:
            raise KeyError(f"backbone {name!r} could not be imported: {exc}") from None
    raise KeyError(
        f"unknown backbone {name!r}; known: {', '.join(known_backbones())} "
        "(or give package.module:Class)"
    )


def _checked(obj: object, name: str) -> type[Backbone]:
    if not (isinstance(obj, type) and issubclass(obj, Backbone)):
        raise KeyError(f"backbone {name!r} is {obj!r}, not a subclass of rlnav Backbone")
    return obj


def _space(keys: tuple[str, ...], height: int, width: int) -> gym.spaces.Dict:
    boxes: dict[str, gym.spaces.Space] = {
        "rgb": gym.spaces.Box(0, 255, (height, width, 3), np.uint8),
        "depth": gym.spaces.Box(0.0, MAX_DEPTH_M, (height, width, 1), np.float32),
        "normal": gym.spaces.Box(-1.0, 1.0, (height, width, 3), np.float32),
        "map": gym.spaces.Box(0.0, MAP_CLIP_M, (height, width, 1), np.float32),
    }
    return gym.spaces.Dict({k: boxes[k] for k in keys})


def to_chw(x: Tensor, channels: int) -> Tensor:
    """(B, H, W, C), (B, C, H, W) or (B, H, W) -> (B, C, H, W) float."""
    if x.dim() == 3:
        x = x.unsqueeze(-1)
    if x.shape[1] == channels and x.shape[-1] != channels:
        return x.float()
    return x.permute(0, 3, 1, 2).float()


def image_size(space: gym.spaces.Space) -> tuple[int, int]:
    """(height, width) of an image Box, channels last (H, W, C) or first (C, H, W)."""
    if not isinstance(space, gym.spaces.Box) or len(space.shape) not in (2, 3):
        raise ValueError(f"expected an image Box of shape (H, W, C) or (C, H, W), got {space}")
    shape = space.shape
    if len(shape) == 2:
        return int(shape[0]), int(shape[1])
    if shape[0] in (1, 3) and shape[-1] not in (1, 3):
        return int(shape[1]), int(shape[2])
    return int(shape[0]), int(shape[1])


def _box_key(space: gym.spaces.Box) -> str:
    """Which observation a single image Box is: uint8 3-channel rgb, 1-channel depth, normal."""
    channels = min(space.shape[0], space.shape[-1]) if len(space.shape) == 3 else 1
    if space.dtype == np.uint8:
        return "rgb"
    return "depth" if channels == 1 else "normal"


class Backbone(BaseFeaturesExtractor):
    """Base class: observations -> features (B, features_dim).

    Observations are a dict of float tensors: ``rgb`` in [0, 1], ``depth`` in metres, ``normal``
    unit vectors, channels last (B, H, W, C) or first (as stable-baselines3 hands image spaces);
    a backbone reading one key also takes that image alone, as a tensor (an env whose
    observation is one image Box).

    The image size comes from ``observation_space`` when one is given (stable-baselines3 passes
    the env's, a Dict or a single image Box), else from ``height`` and ``width``.

    A subclass declares ``obs_keys``, creates its layers in ``build()`` (``self.features_dim``,
    ``self.height`` and ``self.width`` are set by then) and implements ``forward``.

    Attributes:
        name: registry name. obs_keys: the observation keys it reads.
    """

    name: ClassVar[str] = ""
    obs_keys: ClassVar[tuple[str, ...]] = ()
    # whether end-to-end supervised training adds ``aux_losses`` to the classifier's loss
    # (two-stage backbones train theirs in a phase of their own instead)
    joint_aux: ClassVar[bool] = False

    def __init__(
        self,
        observation_space: gym.spaces.Space | None = None,
        features_dim: int = 256,
        height: int = 64,
        width: int = 80,
    ) -> None:
        if observation_space is None:
            observation_space = _space(self.obs_keys, height, width)
        elif isinstance(observation_space, gym.spaces.Dict):
            missing = [k for k in self.obs_keys if k not in observation_space.spaces]
            if missing:
                raise ValueError(
                    f"backbone {self.name!r} reads {', '.join(self.obs_keys)}; the observation "
                    f"space has {', '.join(observation_space.spaces)} "
                    f"(missing {', '.join(missing)})"
                )
            height, width = image_size(observation_space.spaces[self.obs_keys[0]])
        else:
            key = _box_key(observation_space)  # type: ignore[arg-type]
            if self.obs_keys != (key,):
                raise ValueError(
                    f"backbone {self.name!r} reads {', '.join(self.obs_keys)}; a single image "
                    f"observation {observation_space} is {key!r} (use a Dict observation)"
                )
            height, width = image_size(observation_space)
        super().__init__(observation_space, features_dim)
        self.height, self.width = height, width
        self.mode = "scratch"
        self.build()

    def __call__(self, obs: dict[str, Tensor] | Tensor, *args: object, **kwargs: object) -> Tensor:
        if isinstance(obs, Tensor):
            if len(self.obs_keys) != 1:
                raise ValueError(f"backbone {self.name!r} needs a dict of {self.obs_keys}")
            obs = {self.obs_keys[0]: obs}
        return super().__call__(obs, *args, **kwargs)

    def build(self) -> None:
        """Create the layers (subclasses); ``features_dim``, ``height`` and ``width`` are set."""

    def aux_losses(self, obs: dict[str, Tensor], targets: dict[str, Tensor]) -> dict[str, Tensor]:
        """Auxiliary losses (e.g. depth and normals); none by default."""
        return {}

    def features_and_aux(
        self, obs: dict[str, Tensor], targets: dict[str, Tensor]
    ) -> tuple[Tensor, dict[str, Tensor]]:
        """Features (B, features_dim) and the auxiliary losses against ``targets`` (true
        ``depth`` and ``normal``); a backbone whose two share layers overrides this to run
        them once."""
        return self(obs), self.aux_losses(obs, targets)

    def set_mode(self, mode: str, state: dict[str, Tensor] | None = None) -> None:
        """``scratch`` (as initialised), ``finetune`` (load ``state``, train) or ``frozen``
        (load ``state``, no gradients, eval mode)."""
        if mode not in MODES:
            raise ValueError(f"mode {mode!r} not known; choose from {', '.join(MODES)}")
        if mode != "scratch":
            if state is None:
                raise ValueError(f"mode {mode!r} needs weights to start from")
            self.load_state_dict(state)
        for p in self.parameters():
            p.requires_grad_(mode != "frozen")
        if mode == "frozen":
            self.eval()
        self.mode = mode

    def train(self, mode: bool = True) -> Backbone:
        return super().train(mode and self.mode != "frozen")


def geometry_losses(
    log_depth: Tensor, normal: Tensor | None, targets: dict[str, Tensor]
) -> dict[str, Tensor]:
    """Stage 1's losses of predicted log depth (B, H, W) and normals (B, H, W, 3; None: depth
    only) against the true ``depth`` and ``normal`` of ``targets``, any layout."""
    depth = to_chw(targets["depth"], 1)[:, 0]
    out = {"depth": scale_invariant_depth_loss(log_depth, depth)}
    if normal is not None:
        out["normal"] = normal_loss(normal, to_chw(targets["normal"], 3).permute(0, 2, 3, 1))
    return out


def _depth3(depth: Tensor) -> Tensor:
    """Depth (metres) -> the three replicated channels stage 2 reads, scaled to ~[0, 1]."""
    return (to_chw(depth, 1) / MAX_DEPTH_M).clamp(0.0, 1.0).expand(-1, 3, -1, -1)


@register_backbone("oracle")
class OracleBackbone(Backbone):
    """Stage 2 alone, on true depth and normals (the upper bound)."""

    obs_keys: ClassVar[tuple[str, ...]] = ("depth", "normal")

    def build(self) -> None:
        self.stage2 = PathNet(2, self.height, self.width, features_dim=self.features_dim)

    def from_geometry(self, depth: Tensor, normal: Tensor) -> Tensor:
        """Features from depth (metres) and normals, any layout."""
        return self.stage2(_depth3(depth), to_chw(normal, 3))

    def forward(self, obs: dict[str, Tensor]) -> Tensor:
        return self.from_geometry(obs["depth"], obs["normal"])


@register_backbone("two-stage")
class TwoStageBackbone(OracleBackbone):
    """The paper's chain: stage 1 predicts depth and normals from RGB, stage 2 the primitive.

    ``aux_losses`` are stage 1's losses against the true depth and normals.
    """

    obs_keys: ClassVar[tuple[str, ...]] = ("rgb",)
    uses_normals = True

    def build(self) -> None:
        super().build()
        self.stage1 = DepthNormalNet(self.height, self.width)
        if not self.uses_normals:
            self.stage2 = PathNet(1, self.height, self.width, features_dim=self.features_dim)

    def predict_geometry(self, rgb: Tensor) -> tuple[Tensor, Tensor]:
        """(depth (B, H, W) metres, normal (B, H, W, 3)) from RGB."""
        log_depth, normal = self.stage1(to_chw(rgb, 3))
        return log_depth.exp().clamp(0.05, MAX_DEPTH_M), normal

    def from_geometry(self, depth: Tensor, normal: Tensor) -> Tensor:
        if self.uses_normals:
            return super().from_geometry(depth, normal)
        return self.stage2(_depth3(depth))

    def forward(self, obs: dict[str, Tensor]) -> Tensor:
        depth, normal = self.predict_geometry(obs["rgb"])
        return self.from_geometry(depth, normal)

    def aux_losses(self, obs: dict[str, Tensor], targets: dict[str, Tensor]) -> dict[str, Tensor]:
        log_depth, normal = self.stage1(to_chw(obs["rgb"], 3))
        return geometry_losses(log_depth, normal if self.uses_normals else None, targets)


@register_backbone("two-stage-depth")
class TwoStageDepthBackbone(TwoStageBackbone):
    """The chain with depth only: stage 2 has one branch and no normals."""

    uses_normals = False


@register_backbone("direct-rgb")
class DirectRGBBackbone(Backbone):
    """The baseline: the AlexNet-style stage-2 network on raw RGB, one branch."""

    obs_keys: ClassVar[tuple[str, ...]] = ("rgb",)

    def build(self) -> None:
        self.net = PathNet(1, self.height, self.width, features_dim=self.features_dim)

    def forward(self, obs: dict[str, Tensor]) -> Tensor:
        return self.net(to_chw(obs["rgb"], 3))


@register_backbone("direct-rgb-aux")
class DirectRGBAuxBackbone(DirectRGBBackbone):
    """Direct RGB with depth and normals as auxiliary targets, as Mirowski et al. ("Learning
    to navigate in complex environments", ICLR 2017) predicted depth beside the policy: a
    small head on the network's third convolution (H/8 x W/8) predicts coarse log depth and
    normals, and their losses (stage 1's, against the true ones) join the classifier's loss,
    weighted 1, when it trains end to end (``rlnav train --algo supervised``). The features
    are direct RGB's, from the same layers: the head is not run to decide, so a decision costs
    what direct RGB's does. BC and PPO train it as direct RGB, without the head."""

    joint_aux = True

    def build(self) -> None:
        super().build()
        self.geometry = nn.Sequential(
            nn.Conv2d(self.net.branch_channels, 32, 3, 1, 1),
            nn.ReLU(inplace=True),
            nn.Conv2d(32, 4, 3, 1, 1),
        )

    def _conv3_and_aux(
        self, obs: dict[str, Tensor], targets: dict[str, Tensor]
    ) -> tuple[Tensor, dict[str, Tensor]]:
        rgb = to_chw(obs["rgb"], 3)
        conv3 = self.net.branches[0](rgb)
        size = (int(rgb.shape[-2]), int(rgb.shape[-1]))
        log_depth, normal = decode_geometry(self.geometry(conv3), size)
        return conv3, geometry_losses(log_depth, normal, targets)

    def features_and_aux(
        self, obs: dict[str, Tensor], targets: dict[str, Tensor]
    ) -> tuple[Tensor, dict[str, Tensor]]:
        conv3, aux = self._conv3_and_aux(obs, targets)
        return self.net.fc(self.net.trunk(conv3)), aux

    def aux_losses(self, obs: dict[str, Tensor], targets: dict[str, Tensor]) -> dict[str, Tensor]:
        return self._conv3_and_aux(obs, targets)[1]


@register_backbone("privileged-map")
class PrivilegedMapBackbone(Backbone):
    """The privileged-state policy's backbone: the expert's own input, learned. It reads the
    ``map`` observation (the static obstacles' clearance around the robot, metres, robot at
    the bottom centre; :func:`rlnav.sim.clearance.egocentric_map`), not the camera, through
    the stage-2 network with one branch; with the goal observation beside it (the algos add
    it) it sees what the expert plans from, less the moving obstacles. A ceiling for every
    algo: what it fails, deciding fails, not seeing."""

    obs_keys: ClassVar[tuple[str, ...]] = ("map",)

    def build(self) -> None:
        self.net = PathNet(1, self.height, self.width, features_dim=self.features_dim)

    def forward(self, obs: dict[str, Tensor]) -> Tensor:
        clearance = (to_chw(obs["map"], 1) / MAP_CLIP_M).clamp(0.0, 1.0)
        return self.net(clearance.expand(-1, 3, -1, -1))


@register_backbone("nature-cnn")
class NatureCNNBackbone(Backbone):
    """stable-baselines3's NatureCNN (Mnih et al. 2015) on RGB, for the RL side."""

    obs_keys: ClassVar[tuple[str, ...]] = ("rgb",)

    def build(self) -> None:
        box = gym.spaces.Box(0, 255, (3, self.height, self.width), np.uint8)
        self.net = NatureCNN(box, features_dim=self.features_dim)

    def forward(self, obs: dict[str, Tensor]) -> Tensor:
        return self.net(to_chw(obs["rgb"], 3))


class PrimitiveClassifier(nn.Module):
    """A backbone and a linear five-way head: observations -> logits (B, n_primitives).

    With ``goal`` the head also reads the ``goal`` observation (B, 2) (distance m, bearing rad,
    scaled by :func:`rlnav.data.batch.scaled_goal`) beside the backbone's features, so that the
    classifier can follow a route (the ``route`` task's cost label with a goal term).
    """

    def __init__(self, backbone: Backbone, n_primitives: int = 5, goal: bool = False) -> None:
        super().__init__()
        self.backbone = backbone
        self.goal = goal
        self.head = nn.Linear(backbone.features_dim + (2 if goal else 0), n_primitives)
        # NHWC activations: measured 2-3x faster for these small convolutions on a CPU.
        self.to(memory_format=torch.channels_last)  # type: ignore[call-overload]

    @property
    def obs_keys(self) -> tuple[str, ...]:
        """The observation keys the classifier reads: the backbone's, then ``goal`` if used."""
        return tuple(self.backbone.obs_keys) + (("goal",) if self.goal else ())

    def _head(self, features: Tensor, goal: Tensor | None) -> Tensor:
        if not self.goal:
            return self.head(features)
        if goal is None:
            raise KeyError("this classifier reads the 'goal' observation; none was given")
        return self.head(torch.cat([features, scaled_goal(goal)], dim=1))

    def forward(self, obs: dict[str, Tensor]) -> Tensor:
        return self._head(self.backbone(obs), obs.get("goal"))

    def logits_and_aux(self, obs: dict[str, Tensor]) -> tuple[Tensor, dict[str, Tensor]]:
        """Logits and the backbone's auxiliary losses against ``obs``'s own true ``depth``
        and ``normal`` (a training batch holds both)."""
        features, aux = self.backbone.features_and_aux(obs, obs)
        return self._head(features, obs.get("goal")), aux

    def from_geometry(
        self, depth: Tensor, normal: Tensor, goal: Tensor | None = None
    ) -> Tensor:
        """Logits from given depth and normals (stage 2 alone; two-stage backbones only), and
        the goal (B, 2) when the classifier reads it."""
        features = self.backbone.from_geometry(depth, normal)  # type: ignore[operator]
        return self._head(features, goal)


def build_classifier(
    backbone: str,
    features_dim: int = 256,
    height: int = 64,
    width: int = 80,
    goal: bool = False,
) -> PrimitiveClassifier:
    """A five-way classifier on the named backbone for (height, width) images (reading the
    ``goal`` observation beside the image when ``goal``)."""
    cls = get_backbone(backbone)
    return PrimitiveClassifier(
        cls(features_dim=features_dim, height=height, width=width), goal=goal
    )
