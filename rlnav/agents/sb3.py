"""stable-baselines3 policies as :class:`rlnav.agents.Policy`, and their features extractors.

A PPO run's actor-critic reads the observation through :class:`NavExtractor`: a registered
backbone on the images, concatenated with the scaled ``goal`` when the task gives one. With a
frozen backbone, training computes its features once per collected step
(:class:`rlnav.algos.ppo.FrozenFeatures`) and the actor-critic reads ``features`` instead of
images; :class:`SB3Policy` then runs the frozen backbone itself, so that both kinds of run act
on raw env observations.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch
from stable_baselines3.common.policies import ActorCriticPolicy
from stable_baselines3.common.preprocessing import is_image_space, is_image_space_channels_first
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor
from stable_baselines3.common.vec_env import VecTransposeImage
from torch import Tensor, nn

from rlnav.data.batch import obs_to_tensors, scaled_goal
from rlnav.perception.registry import Backbone, get_backbone

ACTIVATIONS = {"tanh": nn.Tanh, "relu": nn.ReLU}
POLICY_KWARGS = ("net_arch", "activation_fn", "ortho_init", "share_features_extractor")


def no_dropout(module: nn.Module) -> None:
    """Set every dropout to 0: PPO's probability ratio needs the network that collected the
    rollout to be the one it updates."""
    for m in module.modules():
        if isinstance(m, nn.Dropout):
            m.p = 0.0


def image_keys(space: gym.spaces.Dict) -> list[str]:
    """The image observations of a Dict space (everything but ``goal`` and ``features``)."""
    return [k for k in space.spaces if k not in ("goal", "features")]


class NavExtractor(BaseFeaturesExtractor):
    """Backbone features of the images (or given ``features``) + the scaled goal, (B, F + 2)."""

    def __init__(
        self, observation_space: gym.spaces.Dict, backbone: str = "", features_dim: int = 256
    ) -> None:
        self.has_goal = "goal" in observation_space.spaces
        precomputed = "features" in observation_space.spaces
        dim = features_dim
        if precomputed:
            dim = int(gym.spaces.flatdim(observation_space.spaces["features"]))
        super().__init__(observation_space, dim + (2 if self.has_goal else 0))
        self.backbone: Backbone | None = None
        if not precomputed:
            keys = image_keys(observation_space)
            images = gym.spaces.Dict({k: observation_space.spaces[k] for k in keys})
            self.backbone = get_backbone(backbone)(images, features_dim)
            no_dropout(self.backbone)

    def forward(self, obs: dict[str, Tensor]) -> Tensor:
        if self.backbone is None:
            feats = obs["features"]
        else:
            feats = self.backbone({k: obs[k] for k in self.backbone.obs_keys})
        if self.has_goal:
            feats = torch.cat([feats, scaled_goal(obs["goal"])], dim=1)
        return feats


def sb3_space(space: gym.spaces.Dict) -> gym.spaces.Dict:
    """The observation space SB3's PPO trains on for an env space: channel-last image Boxes
    transposed, as its automatic ``VecTransposeImage`` does."""
    out: dict[str, gym.spaces.Space] = {}
    for key, sub in space.spaces.items():
        if (
            isinstance(sub, gym.spaces.Box)
            and is_image_space(sub, check_channels=True)
            and not is_image_space_channels_first(sub)
        ):
            out[key] = VecTransposeImage.transpose_space(sub, key)
        else:
            out[key] = sub
    return gym.spaces.Dict(out)


def policy_kwargs(raw: dict[str, Any], backbone: str, features_dim: int) -> dict[str, Any]:
    """A recipe's ``policy_kwargs`` (names only, no classes) -> SB3's, with the extractor."""
    unknown = sorted(set(raw) - set(POLICY_KWARGS))
    if unknown:
        raise ValueError(
            f"policy_kwargs: key {unknown[0]!r} not supported; use {', '.join(POLICY_KWARGS)}"
        )
    out = dict(raw)
    if "activation_fn" in out:
        name = out["activation_fn"]
        if name not in ACTIVATIONS:
            raise ValueError(
                f"policy_kwargs.activation_fn {name!r} not known; use {', '.join(ACTIVATIONS)}"
            )
        out["activation_fn"] = ACTIVATIONS[name]
    out["features_extractor_class"] = NavExtractor
    out["features_extractor_kwargs"] = {"backbone": backbone, "features_dim": features_dim}
    return out


class SB3Policy:
    """An SB3 actor-critic acting deterministically (argmax) on raw env observations."""

    n_obs_steps = 1
    privileged = False

    def __init__(
        self,
        policy: ActorCriticPolicy,
        obs_keys: tuple[str, ...],
        frozen: Backbone | None = None,
        image_size: tuple[int, int] | None = None,
        name: str = "ppo",
    ) -> None:
        self.policy = policy
        self.frozen = frozen
        self.obs_keys = obs_keys
        self.image_size = image_size
        self.name = name

    def reset(self, seed: int | None = None) -> None:
        pass

    def policy_obs(self, obs: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        """One env observation -> the batch of one the actor-critic reads."""
        batch = {k: np.asarray(obs[k])[None] for k in self.obs_keys}
        if self.frozen is None:
            return batch
        images = {k: v for k, v in batch.items() if k != "goal"}
        with torch.inference_mode():
            feats = self.frozen(obs_to_tensors(images)).numpy()
        return {"features": feats} | ({"goal": batch["goal"]} if "goal" in batch else {})

    def act(self, obs: Any, info: dict[str, Any]) -> int:
        action, _ = self.policy.predict(self.policy_obs(obs), deterministic=True)
        return int(np.asarray(action).reshape(-1)[0])


def prefixed(tensors: dict[str, Any], prefix: str) -> dict[str, Any]:
    """The entries of ``tensors`` under ``prefix``, with the prefix removed (a PPO run's
    ``model.safetensors`` holds ``policy.*`` and, if frozen, ``backbone.*``)."""
    return {k[len(prefix) :]: v for k, v in tensors.items() if k.startswith(prefix)}


def load_ppo_policy(run: Path, record: dict[str, Any]) -> SB3Policy:
    """A finished PPO run's policy from ``model.safetensors`` and ``config.json`` (no pickle:
    the SB3 zip beside it is for SB3 users and is never read here)."""
    from rlnav.algos.ppo import build_policy
    from rlnav.runs.schema import RunError, load_weights

    weights = load_weights(run)
    policy, frozen, obs_keys = build_policy(record)
    try:
        policy.load_state_dict(prefixed(weights, "policy."))
        if frozen is not None:
            frozen.load_state_dict(prefixed(weights, "backbone."))
    except RuntimeError as exc:
        first = str(exc).splitlines()[0]
        msg = f"{run}/model.safetensors: does not fit the run's config ({first})"
        raise RunError(msg) from None
    policy.set_training_mode(False)
    size = tuple(record["env"]["size"])
    name = f"ppo {record['backbone']}"
    return SB3Policy(policy, obs_keys, frozen, (int(size[0]), int(size[1])), name)
