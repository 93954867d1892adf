"""A PPO run's actor-critic as a :class:`rlnav.agents.Policy`, and its loader."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import torch
from stable_baselines3.common.policies import ActorCriticPolicy
from torch import Tensor, nn

from rlnav.algos.ppo.model import (
    NavExtractor,
    windowed,
)
from rlnav.data.batch import obs_to_tensors
from rlnav.perception.registry import Backbone
from rlnav.runs.schema import (
    RunError,
)


class SB3Policy:
    """An SB3 actor-critic acting deterministically (argmax) on raw env observations.

    A windowed run (``frames`` > 1) steps its extractor's fusion in closed loop
    (:class:`rlnav.perception.fusion.FusionStep`, padded at the start as ``frame_history``
    pads observations), so the backbone runs once per observation; a recurrent run
    (``recurrent``) carries its LSTM state from step to step. :meth:`reset` forgets both at an
    episode start.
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
        self._step = None
        if frames > 1:
            extractor = policy.pi_features_extractor
            assert isinstance(extractor, NavExtractor)
            self._step = extractor.window_fusion.stepper()
        self._state: Any = None
        self._start = True

    def reset(self, seed: int | None = None) -> None:
        if self._step is not None:
            self._step.reset()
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
        assert self._step is not None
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
            fused = extractor.output(self._step.push(feats, extractor.extra(goal)))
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
        if self._step is not None:
            return int(self._windowed_logits(obs).argmax(1)[0])
        return int(self._logits(obs).argmax(1)[0])


def prefixed(tensors: dict[str, Any], prefix: str) -> dict[str, Any]:
    """The entries of ``tensors`` under ``prefix``, with the prefix removed (a PPO run's
    ``model.safetensors`` holds ``policy.*`` and, if frozen, ``backbone.*``)."""
    return {k[len(prefix) :]: v for k, v in tensors.items() if k.startswith(prefix)}


def load_ppo_policy(run: Path, record: dict[str, Any]) -> SB3Policy:
    """A finished PPO run's policy from ``model.safetensors`` and ``config.json`` (no pickle:
    the SB3 zip beside it is for SB3 users and is never read here)."""
    from rlnav.algos.ppo.config import PPOConfig, current_recipe
    from rlnav.algos.ppo.model import build_policy
    from rlnav.runs.load import check_parameters
    from rlnav.runs.recipe import recipe_of_record
    from rlnav.runs.schema import load_weights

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
    recipe = current_recipe(record["recipe"])
    fusion, frames = str(recipe.get("fusion", "none")), int(recipe.get("frames", 1))
    return SB3Policy(
        policy,
        obs_keys,
        frozen,
        (int(size[0]), int(size[1])),
        name,
        frames=frames if windowed(fusion, frames) else 1,
        recurrent=recipe.get("recurrent") == "lstm",
    )
