"""stable-baselines3 policies as :class:`rlnav.agents.Policy`, and their features extractors.

A PPO run's actor-critic reads the observation through :class:`NavExtractor`: a registered
backbone on the images, concatenated with the scaled ``goal`` when the task gives one. With a
frozen backbone, training computes its features once per collected step
(:class:`rlnav.algos.ppo.model.FrozenFeatures`) and the actor-critic reads ``features`` instead of
images; :class:`SB3Policy` then runs the frozen backbone itself, so that both kinds of run act
on raw env observations.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
import torch
from stable_baselines3.common.policies import ActorCriticPolicy
from stable_baselines3.common.preprocessing import is_image_space, is_image_space_channels_first
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor, MlpExtractor
from stable_baselines3.common.vec_env import (
    VecEnv,
    VecEnvWrapper,
    VecTransposeImage,
)
from torch import Tensor, nn

from rlnav.data.batch import obs_to_tensors, scaled_goal
from rlnav.data.window import frame_history
from rlnav.perception.fusion import FUSIONS, GRU_HIDDEN, WindowFusion, head_inputs, make_gru
from rlnav.perception.registry import Backbone, get_backbone
from rlnav.sim.env import NavEnv

ACTIVATIONS = {"tanh": nn.Tanh, "relu": nn.ReLU}
LSTM_HIDDEN = GRU_HIDDEN  # ``recurrent: lstm``'s state size, as the window GRU's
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


def frame_space(space: gym.spaces.Box) -> gym.spaces.Box:
    """One frame's space of a window space (K, ...) (the first axis dropped)."""
    return gym.spaces.Box(space.low[0], space.high[0], space.shape[1:], space.dtype)


class NavExtractor(BaseFeaturesExtractor):
    """Backbone features of the images (or given ``features``) + the scaled goal, (B, F + 2).

    With ``frames`` K > 1 every observation key holds a window (B, K, ...) from
    :func:`rlnav.data.window.frame_history` (images as floats 0..255, channels last: SB3 does
    not treat a 4-axis Box as an image); the backbone runs on each frame and the fusion
    (:class:`rlnav.perception.fusion.WindowFusion`, the one supervised and BC use) joins the
    K feature vectors (oldest first) with the newest goal:

    - ``none``: the newest frame's features, (B, F + 2);
    - ``stack``: the K feature vectors concatenated, (B, K * F + 2);
    - ``gru``: the last state of a GRU over the K feature vectors, (B, 128 + 2);
    - ``late``: each frame's features with the goal, (B, K * (F + 2)), for
      :class:`LateFusionPolicy`, which runs the policy and value heads on each frame and
      averages their outputs.
    """

    def __init__(
        self,
        observation_space: gym.spaces.Dict,
        backbone: str = "",
        features_dim: int = 256,
        fusion: str = "none",
        frames: int = 1,
    ) -> None:
        if fusion not in FUSIONS:
            raise ValueError(f"fusion {fusion!r} not known; choose from {', '.join(FUSIONS)}")
        self.has_goal = "goal" in observation_space.spaces
        self.frames = frames
        precomputed = "features" in observation_space.spaces
        dim = features_dim
        if precomputed:
            dim = int(observation_space.spaces["features"].shape[-1])  # type: ignore[index]
        extra = 2 if self.has_goal else 0
        joined = head_inputs(fusion, frames, dim, extra)
        super().__init__(observation_space, joined * frames if fusion == "late" else joined)
        self.fusion = fusion
        self.gru = make_gru(fusion, dim)
        self.window_fusion = WindowFusion(fusion, frames, self.gru)
        self.backbone: Backbone | None = None
        if not precomputed:
            keys = image_keys(observation_space)
            one = {k: observation_space.spaces[k] for k in keys}
            if frames > 1:
                one = {k: frame_space(v) for k, v in one.items()}  # type: ignore[arg-type]
            self.backbone = get_backbone(backbone)(gym.spaces.Dict(one), features_dim)
            no_dropout(self.backbone)

    def frame_features(self, obs: dict[str, Tensor]) -> Tensor:
        """Backbone features (N, F) of single frames as SB3 hands them (or ``features``)."""
        if self.backbone is None:
            return obs["features"]
        return self.backbone({k: obs[k] for k in self.backbone.obs_keys})

    def extra(self, goal: Tensor | None) -> list[Tensor]:
        """The inputs beside the features: the newest goal (B, 2), scaled, when the task gives
        one."""
        return [scaled_goal(goal)] if self.has_goal and goal is not None else []

    def output(self, joined: Tensor) -> Tensor:
        """The fusion's head input -> the extractor's output: ``late``'s (B, K, D) flattened
        to (B, K * D) (SB3 hands features on as one vector; :class:`LateFusionPolicy` splits
        them again)."""
        return joined.flatten(1) if joined.dim() == 3 else joined

    def fuse(self, features: Tensor, goal: Tensor | None) -> Tensor:
        """Per-frame features (B, K, F), oldest first, and the newest goal (B, 2) -> the
        extractor's output (see the class doc)."""
        return self.output(self.window_fusion.join(features, self.extra(goal)))

    def forward(self, obs: dict[str, Tensor]) -> Tensor:
        if self.frames == 1:
            return self.fuse(self.frame_features(obs)[:, None], obs.get("goal"))
        keys = ["features"] if self.backbone is None else list(self.backbone.obs_keys)

        def encode(flat: dict[str, Tensor]) -> Tensor:
            if "rgb" in flat:  # SB3 scales image spaces only, and a window is not one
                flat = {**flat, "rgb": flat["rgb"] / 255.0}
            return self.frame_features(flat)

        feats = self.window_fusion.frame_features(encode, obs, keys)
        goal = obs.get("goal") if self.has_goal else None
        if goal is not None and goal.dim() == 3:  # a window of goals: the newest is read
            goal = goal[:, -1]
        return self.fuse(feats, goal)


class _PerFrame(nn.Module):
    """SB3's MlpExtractor applied to each frame of a late-fusion input (B, K * D)."""

    def __init__(self, inner: nn.Module, frames: int) -> None:
        super().__init__()
        self.inner, self.frames = inner, frames
        self.latent_dim_pi = inner.latent_dim_pi
        self.latent_dim_vf = inner.latent_dim_vf

    def _frames(self, x: Tensor) -> Tensor:
        return x.reshape(x.shape[0] * self.frames, -1)

    def forward(self, x: Tensor) -> tuple[Tensor, Tensor]:
        return self.inner(self._frames(x))

    def forward_actor(self, x: Tensor) -> Tensor:
        return self.inner.forward_actor(self._frames(x))  # type: ignore[operator]

    def forward_critic(self, x: Tensor) -> Tensor:
        return self.inner.forward_critic(self._frames(x))  # type: ignore[operator]


class _FrameMean(nn.Module):
    """A head on per-frame latents (B * K, d) -> its outputs averaged over the K frames."""

    def __init__(self, inner: nn.Module, frames: int) -> None:
        super().__init__()
        self.inner, self.frames = inner, frames

    def forward(self, x: Tensor) -> Tensor:
        y = self.inner(x)
        return y.reshape(-1, self.frames, y.shape[-1]).mean(dim=1)


class LateFusionPolicy(ActorCriticPolicy):
    """SB3's actor-critic whose policy and value networks run on each frame of a window
    (:class:`NavExtractor` with ``fusion="late"``): the K action logits and values are
    averaged (the paper's late fusion, per frame). Same parameters as one frame's network."""

    def __init__(self, *args: Any, frames: int = 1, **kwargs: Any) -> None:
        self.frames = frames
        super().__init__(*args, **kwargs)

    def _build_mlp_extractor(self) -> None:
        one = MlpExtractor(
            self.features_dim // self.frames,
            net_arch=self.net_arch,
            activation_fn=self.activation_fn,
            device=self.device,
        )
        self.mlp_extractor = _PerFrame(one, self.frames)  # type: ignore[assignment]

    def _build(self, lr_schedule: Any) -> None:
        super()._build(lr_schedule)
        # wrapping adds no parameters, so the optimiser built above holds them all
        self.action_net = _FrameMean(self.action_net, self.frames)
        self.value_net = _FrameMean(self.value_net, self.frames)  # type: ignore[assignment]

    def _get_constructor_parameters(self) -> dict[str, Any]:
        return super()._get_constructor_parameters() | {"frames": self.frames}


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


def policy_kwargs(
    raw: dict[str, Any],
    backbone: str,
    features_dim: int,
    fusion: str = "none",
    frames: int = 1,
    recurrent: bool = False,
) -> dict[str, Any]:
    """A recipe's ``policy_kwargs`` (names only, no classes) -> SB3's, with the extractor and
    the fusion of ``frames`` frames (see :func:`policy_class`)."""
    unknown = sorted(set(raw) - set(POLICY_KWARGS))
    if unknown:
        raise ValueError(
            f"policy_kwargs: key {unknown[0]!r} not supported; use {', '.join(POLICY_KWARGS)}"
        )
    _check_policy_kwargs(raw)
    out = dict(raw)
    if "activation_fn" in out:
        name = out["activation_fn"]
        if name not in ACTIVATIONS:
            raise ValueError(
                f"policy_kwargs.activation_fn {name!r} not known; use {', '.join(ACTIVATIONS)}"
            )
        out["activation_fn"] = ACTIVATIONS[name]
    window = frames if windowed(fusion, frames) else 1
    out["features_extractor_class"] = NavExtractor
    out["features_extractor_kwargs"] = {
        "backbone": backbone,
        "features_dim": features_dim,
        "fusion": fusion if window > 1 else "none",
        "frames": window,
    }
    if fusion == "late" and window > 1:
        out["frames"] = window
    if recurrent:
        out["lstm_hidden_size"] = LSTM_HIDDEN
    return out


def _layers(value: Any) -> bool:
    return isinstance(value, list) and all(
        isinstance(n, int) and not isinstance(n, bool) and 1 <= n <= 65536 for n in value
    )


def _check_policy_kwargs(raw: dict[str, Any]) -> None:
    """A ValueError unless every value is one SB3 uses as rlnav passes it (SB3 ignores many
    wrong ones silently: a ``net_arch`` dict with other keys than pi/vf, a string for a bool)."""
    arch = raw.get("net_arch", [])
    if not (
        _layers(arch)
        or (
            isinstance(arch, dict)
            and set(arch) <= {"pi", "vf"}
            and all(map(_layers, arch.values()))
        )
    ):
        raise ValueError(
            f"policy_kwargs.net_arch = {arch!r}; expected a list of layer widths (1..65536) or "
            "{pi: [...], vf: [...]}"
        )
    for key in ("ortho_init", "share_features_extractor"):
        if key in raw and not isinstance(raw[key], bool):
            raise ValueError(f"policy_kwargs.{key} = {raw[key]!r}; expected true or false")


def windowed(fusion: str, frames: int) -> bool:
    """Whether a PPO run observes windows of ``frames`` frames (a recurrent one observes one
    frame and remembers the episode in its state instead: frames is 1)."""
    return frames > 1


def policy_class(fusion: str, frames: int, recurrent: bool = False) -> type[ActorCriticPolicy]:
    """The SB3 policy: with ``recurrent`` sb3-contrib's recurrent actor-critic (an LSTM over
    the per-step features, its state carried across steps and reset at episode starts), for
    ``late`` over a window :class:`LateFusionPolicy`, else SB3's."""
    if recurrent:
        from sb3_contrib.common.recurrent.policies import RecurrentActorCriticPolicy

        return RecurrentActorCriticPolicy
    return LateFusionPolicy if fusion == "late" and frames > 1 else ActorCriticPolicy


def features_space(space: gym.spaces.Dict, dim: int, frames: int = 1) -> gym.spaces.Dict:
    """What a frozen-backbone actor-critic reads: ``features`` (dim,), or a window of them
    (frames, dim), and the env's newest ``goal``."""
    shape = (frames, dim) if frames > 1 else (dim,)
    members: dict[str, gym.spaces.Space] = {
        "features": gym.spaces.Box(-np.inf, np.inf, shape, np.float32)
    }
    if "goal" in space.spaces:
        members["goal"] = space.spaces["goal"]
    return gym.spaces.Dict(members)


class FrozenFeatures(VecEnvWrapper):
    """Replaces the images of every observation by a frozen backbone's features, computed once
    per step for all envs: ``{"features": (F,), "goal": (2,)}``. With ``frames`` K > 1 it
    keeps each env's last K features, ``features`` (K, F) oldest first, padded at an
    episode's start with its first frame's (the rule of ``frame_history``, on features)."""

    def __init__(self, venv: VecEnv, backbone: Backbone, frames: int = 1) -> None:
        self.backbone = backbone.eval()
        self.frames = frames
        space = venv.observation_space
        assert isinstance(space, gym.spaces.Dict)
        self.keys = image_keys(space)
        self.history = np.zeros((venv.num_envs, frames, backbone.features_dim), np.float32)
        super().__init__(
            venv, observation_space=features_space(space, backbone.features_dim, frames)
        )

    def convert(self, obs: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        """A batch of env observations -> features (and goal)."""
        with torch.inference_mode():
            feats = self.backbone(obs_to_tensors({k: obs[k] for k in self.keys})).numpy()
        out = {"features": feats}
        if "goal" in obs:
            out["goal"] = np.asarray(obs["goal"], np.float32)
        return out

    def reset(self) -> Any:
        out = self.convert(self.venv.reset())  # type: ignore[arg-type]
        if self.frames > 1:
            self.history[:] = out["features"][:, None]
            out["features"] = self.history.copy()
        return out

    def step_wait(self) -> Any:
        obs, rewards, dones, infos = self.venv.step_wait()
        out = self.convert(obs)  # type: ignore[arg-type]
        for i, info in enumerate(infos):  # PPO bootstraps truncated episodes from the last one
            if "terminal_observation" in info:
                last = {k: v[None] for k, v in info["terminal_observation"].items()}
                term = {k: v[0] for k, v in self.convert(last).items()}
                if self.frames > 1:
                    term["features"] = np.concatenate([self.history[i, 1:], term["features"][None]])
                info["terminal_observation"] = term
        if self.frames > 1:
            self.history[:, :-1] = self.history[:, 1:].copy()
            self.history[:, -1] = out["features"]
            self.history[dones] = out["features"][dones][:, None]  # a new episode starts full
            out["features"] = self.history.copy()
        return out, rewards, dones, infos


def _frozen_backbone(
    backbone: str, space: gym.spaces.Dict, features_dim: int, state: dict | None
) -> Backbone:
    images = gym.spaces.Dict({k: space.spaces[k] for k in image_keys(space)})
    net = get_backbone(backbone)(images, features_dim)
    net.set_mode("frozen", state if state is not None else net.state_dict())
    return net


def build_policy(
    record: dict[str, Any],
) -> tuple[ActorCriticPolicy, Backbone | None, tuple[str, ...]]:
    """A PPO run's actor-critic (and frozen backbone) with fresh weights, from its config:
    (policy, frozen backbone or None, the env observation keys it reads)."""
    from rlnav.algos.ppo.config import current_recipe

    recipe, backbone = current_recipe(record["recipe"]), record["backbone"]
    fusion, frames = str(recipe.get("fusion", "none")), int(recipe.get("frames", 1))
    recurrent = recipe.get("recurrent", "none") == "lstm"
    window = frames if windowed(fusion, frames) else 1
    if not isinstance(record.get("env"), dict):
        raise ValueError("key 'env' must be a JSON object of NavEnv settings")
    env = NavEnv(**record["env"])
    space = env.observation_space
    if not isinstance(space, gym.spaces.Dict):
        raise ValueError("key 'env' must give NavEnv's dict observations")
    frozen = None
    if recipe["backbone_mode"] == "frozen":
        frozen = _frozen_backbone(backbone, space, recipe["features_dim"], None)
        policy_space: gym.spaces.Space = features_space(space, frozen.features_dim, window)
    elif window > 1:
        policy_space = frame_history(env, window).observation_space
    else:
        policy_space = sb3_space(space)
    env.close()
    kwargs = policy_kwargs(
        recipe["policy_kwargs"], backbone, recipe["features_dim"], fusion, frames, recurrent
    )
    policy = policy_class(fusion, window, recurrent)(
        policy_space, gym.spaces.Discrete(5), lambda _: 0.0, **kwargs
    )
    return policy, frozen, tuple(space.spaces)
