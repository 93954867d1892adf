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
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor, MlpExtractor
from stable_baselines3.common.vec_env import VecTransposeImage
from torch import Tensor, nn

from rlnav.data.batch import obs_to_tensors, scaled_goal
from rlnav.perception.registry import Backbone, get_backbone

ACTIVATIONS = {"tanh": nn.Tanh, "relu": nn.ReLU}
#: PPO fusions over a frame window; ``gru`` is recurrent instead (sb3-contrib's RecurrentPPO).
PPO_WINDOW_FUSIONS = ("none", "stack", "late")
LSTM_HIDDEN = 128  # the recurrent fusion's state size (FusedClassifier's GRU has 128 too)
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
    not treat a 4-axis Box as an image); the backbone runs on each frame and ``fusion`` joins
    the K feature vectors (oldest first) with the newest goal:

    - ``none``: the newest frame's features, (B, F + 2);
    - ``stack``: the K feature vectors concatenated, (B, K * F + 2);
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
        if fusion not in PPO_WINDOW_FUSIONS:
            raise ValueError(
                f"fusion {fusion!r} over a window; choose from {', '.join(PPO_WINDOW_FUSIONS)}"
            )
        self.has_goal = "goal" in observation_space.spaces
        self.fusion, self.frames = fusion, frames
        precomputed = "features" in observation_space.spaces
        dim = features_dim
        if precomputed:
            dim = int(observation_space.spaces["features"].shape[-1])  # type: ignore[index]
        extra = 2 if self.has_goal else 0
        out = {"none": dim + extra, "stack": frames * dim + extra, "late": frames * (dim + extra)}
        super().__init__(observation_space, out[fusion] if frames > 1 else dim + extra)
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

    def fuse(self, features: Tensor, goal: Tensor | None) -> Tensor:
        """Per-frame features (B, K, F), oldest first, and the newest goal (B, 2) -> the
        extractor's output (see the class doc)."""
        k = features.shape[1]
        if k != self.frames and not (self.fusion == "none" and k == 1):  # none: newest alone
            raise ValueError(f"expected {self.frames} frames, got {k}")
        g = [scaled_goal(goal)] if self.has_goal and goal is not None else []
        if self.fusion == "none":
            return torch.cat([features[:, -1], *g], dim=1)
        if self.fusion == "stack":
            return torch.cat([features.flatten(1), *g], dim=1)
        each = [x[:, None].expand(-1, k, -1) for x in g]
        return torch.cat([features, *each], dim=2).flatten(1)

    def forward(self, obs: dict[str, Tensor]) -> Tensor:
        if self.frames == 1:
            feats = self.frame_features(obs)
            if self.has_goal:
                feats = torch.cat([feats, scaled_goal(obs["goal"])], dim=1)
            return feats
        keys = ["features"] if self.backbone is None else list(self.backbone.obs_keys)
        if self.fusion == "none":  # the newest frame only: the backbone sees it alone
            obs = {**obs, **{key: obs[key][:, -1:] for key in keys}}
        b, k = obs[keys[0]].shape[:2]
        flat = {key: obs[key].reshape(b * k, *obs[key].shape[2:]) for key in keys}
        if "rgb" in flat:  # SB3 scales image spaces only, and a window is not one
            flat["rgb"] = flat["rgb"] / 255.0
        feats = self.frame_features(flat).reshape(b, k, -1)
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
    raw: dict[str, Any], backbone: str, features_dim: int, fusion: str = "none", frames: int = 1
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
    if fusion == "gru":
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
    """Whether a PPO run observes windows of ``frames`` frames (``gru`` observes one frame and
    remembers the episode in its recurrent state instead)."""
    return frames > 1 and fusion != "gru"


def policy_class(fusion: str, frames: int) -> type[ActorCriticPolicy]:
    """The SB3 policy of a fusion: ``gru`` sb3-contrib's recurrent actor-critic (an LSTM over
    the per-step features, its state carried across steps and reset at episode starts: sb3-
    contrib has no GRU cell), ``late`` over a window :class:`LateFusionPolicy`, else SB3's."""
    if fusion == "gru":
        from sb3_contrib.common.recurrent.policies import RecurrentActorCriticPolicy

        return RecurrentActorCriticPolicy
    return LateFusionPolicy if fusion == "late" and frames > 1 else ActorCriticPolicy


class SB3Policy:
    """An SB3 actor-critic acting deterministically (argmax) on raw env observations.

    A windowed run (``frames`` > 1) keeps the per-frame features of the episode's last frames
    (:class:`rlnav.perception.fusion.FeatureWindow`, padded at the start as
    ``frame_history`` pads observations), so the backbone runs once per observation; a
    recurrent run (``recurrent``) carries its LSTM state from step to step. :meth:`reset`
    forgets both at an episode start.
    """

    privileged = False

    def __init__(
        self,
        policy: ActorCriticPolicy,
        obs_keys: tuple[str, ...],
        frozen: Backbone | None = None,
        image_size: tuple[int, int] | None = None,
        name: str = "ppo",
        frames: int = 1,
        recurrent: bool = False,
    ) -> None:
        from rlnav.perception.fusion import FeatureWindow

        self.policy = policy
        self.frozen = frozen
        self.obs_keys = obs_keys
        self.image_size = image_size
        self.name = name
        self.n_obs_steps = frames
        self.recurrent = recurrent
        lstm = getattr(policy, "lstm_actor", None)
        one_layer = isinstance(lstm, nn.LSTM) and lstm.num_layers == 1 and not lstm.bidirectional
        if recurrent and not one_layer:
            raise ValueError("SB3Policy steps a one-layer, one-way LSTM (RecurrentPPO's default)")
        policy.set_training_mode(False)  # once: it walks every module
        self._window = FeatureWindow(frames) if frames > 1 else None
        self._state: Any = None
        self._start = True

    def reset(self, seed: int | None = None) -> None:
        if self._window is not None:
            self._window.reset()
        self._state, self._start = None, True

    def policy_obs(self, obs: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        """One env observation -> the batch of one the actor-critic reads."""
        batch = {k: np.asarray(obs[k])[None] for k in self.obs_keys}
        if self.frozen is None:
            return batch
        images = {k: v for k, v in batch.items() if k != "goal"}
        with torch.inference_mode():
            feats = self.frozen(obs_to_tensors(images)).numpy()
        return {"features": feats} | ({"goal": batch["goal"]} if "goal" in batch else {})

    def _windowed_logits(self, obs: dict[str, np.ndarray]) -> Tensor:
        """Action logits (1, 5) of the newest observation with the kept window's features."""
        assert self._window is not None
        policy = self.policy
        extractor = policy.pi_features_extractor
        assert isinstance(extractor, NavExtractor)
        one = self.policy_obs(obs)
        with torch.inference_mode():
            if self.frozen is not None:
                feats = torch.from_numpy(one["features"])
            else:  # the scaling NavExtractor gives a window's frames
                assert extractor.backbone is not None
                images = {k: one[k] for k in extractor.backbone.obs_keys}
                feats = extractor.frame_features(obs_to_tensors(images))
            goal = torch.from_numpy(np.asarray(one["goal"], np.float32)) if "goal" in one else None
            window = self._window.push(feats)
            fused = extractor.fuse(window, goal)
            return policy.action_net(policy.mlp_extractor.forward_actor(fused))

    def _logits(self, obs: dict[str, np.ndarray]) -> Tensor:
        """Action logits (1, 5) of one observation: the networks SB3's ``predict`` runs, called
        directly (no distribution object, no numpy round trips); a recurrent policy steps its
        LSTM cell from the kept state (zero at an episode's start, as RecurrentPPO's
        ``predict``)."""
        from stable_baselines3.common.policies import BaseModel

        policy = self.policy
        with torch.inference_mode():
            obs_t, _ = policy.obs_to_tensor(self.policy_obs(obs))
            features = BaseModel.extract_features(policy, obs_t, policy.pi_features_extractor)
            if self.recurrent:
                from sb3_contrib.common.recurrent.policies import RecurrentActorCriticPolicy

                assert isinstance(policy, RecurrentActorCriticPolicy)
                lstm = policy.lstm_actor
                if self._state is None or self._start:  # zero at an episode's start
                    zero = torch.zeros(1, lstm.hidden_size)
                    self._state = (zero, zero)
                # one cell step: nn.LSTM's sequence call costs more than the step itself
                names = ("weight_ih", "weight_hh", "bias_ih", "bias_hh")
                w: list[Tensor] = [getattr(lstm, f"{n}_l0") for n in names]
                self._state = torch.lstm_cell(features, self._state, *w)
                latent = self._state[0]
                self._start = False
            else:
                latent = features
            return policy.action_net(policy.mlp_extractor.forward_actor(latent))

    def act(self, obs: Any, info: dict[str, Any]) -> int:
        if self._window is not None:
            return int(self._windowed_logits(obs).argmax(1)[0])
        return int(self._logits(obs).argmax(1)[0])


def prefixed(tensors: dict[str, Any], prefix: str) -> dict[str, Any]:
    """The entries of ``tensors`` under ``prefix``, with the prefix removed (a PPO run's
    ``model.safetensors`` holds ``policy.*`` and, if frozen, ``backbone.*``)."""
    return {k[len(prefix) :]: v for k, v in tensors.items() if k.startswith(prefix)}


def load_ppo_policy(run: Path, record: dict[str, Any]) -> SB3Policy:
    """A finished PPO run's policy from ``model.safetensors`` and ``config.json`` (no pickle:
    the SB3 zip beside it is for SB3 users and is never read here)."""
    from rlnav.algos.ppo import PPOConfig, build_policy
    from rlnav.config import recipe_of_record
    from rlnav.runs.load import check_parameters
    from rlnav.runs.schema import RunError, load_weights

    source = Path(run) / "config.json"
    recipe_of_record(PPOConfig, record, source)  # types and ranges
    weights = load_weights(run)
    unbuildable = (RuntimeError, ValueError, TypeError, KeyError, IndexError)
    try:
        # built on the meta device first: a huge features_dim or net_arch takes no memory
        # (as if trained from scratch: a frozen backbone loads a state, which meta tensors lack;
        # the count is the same backbone and a head at least as large)
        scratch = {**record, "recipe": {**record["recipe"], "backbone_mode": "scratch"}}
        with torch.device("meta"):
            probe = build_policy(scratch)[0]
    except unbuildable as exc:
        first = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise RunError(f"{source}: the recorded settings build no policy ({first[:120]})") from None
    n = sum(p.numel() for p in probe.parameters())
    check_parameters(source, f"PPO {record['backbone']} at {record['env']['size']}", n)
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
    fusion, frames = str(record["recipe"].get("fusion", "none")), int(record.get("frames", 1))
    return SB3Policy(
        policy,
        obs_keys,
        frozen,
        (int(size[0]), int(size[1])),
        name,
        frames=frames if windowed(fusion, frames) else 1,
        recurrent=fusion == "gru",
    )
