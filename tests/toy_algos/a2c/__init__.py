"""A toy algorithm: stable-baselines3's A2C on the nav env, added as a user adds one.

This one package and the recipe ``tests/toy_algos/a2c.yaml`` are all it takes; one line
registers it (``register_algo("a2c", "tests.toy_algos.a2c")``, or an entry point in the
``rlnav.algos`` group). Then ``rlnav train --algo a2c``, ``rlnav eval RUN``, ``load_policy``
and the tables know it. It reuses PPO's features extractor (any registered backbone) and its
:class:`~rlnav.algos.ppo.policy.SB3Policy` adapter, as an SB3 algorithm with an actor-critic
would.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from rich.console import Console

from rlnav.agents.base import Policy
from rlnav.core.settings import setting
from rlnav.runs.recipe import load_recipe, recipe_of_record, train_command

RECIPE = Path(__file__).resolve().parent.parent / "a2c.yaml"
NET_ARCH = {"net_arch": {"pi": [16], "vf": [16]}}


@dataclass(frozen=True)
class A2CConfig:
    """Settings of an A2C run (``tests/toy_algos/a2c.yaml``)."""

    family: str = "corridor"
    image_size: list[int] = field(default_factory=lambda: [32, 40])
    num_worlds: int = setting(4, 1, 10**6)
    total_timesteps: int = setting(40, 1, 10**9)
    n_steps: int = setting(8, 1, 1 << 16)
    learning_rate: float = setting(7e-4, 1e-8, 1.0)
    features_dim: int = setting(16, 4, 4096)


def config_class() -> type:
    return A2CConfig


def load_config(path: Path | None = None, overrides: dict[str, Any] | None = None) -> A2CConfig:
    return load_recipe(A2CConfig, path or RECIPE, overrides)


def default_out(backbone: str, cfg: A2CConfig, seed: int) -> Path:
    return Path(f"runs/a2c/{backbone}-seed{seed}")


def _env(cfg: A2CConfig, backbone: str) -> dict[str, Any]:
    from rlnav.perception.registry import get_backbone

    return {
        "family": cfg.family,
        "split": "train",
        "task": "route",
        "obs_keys": list(get_backbone(backbone).obs_keys),
        "goal": True,
        "size": list(cfg.image_size),
        "num_worlds": cfg.num_worlds,
    }


def _actor_critic(record: dict[str, Any]) -> tuple[Any, tuple[str, ...]]:
    """A fresh actor-critic of a run's settings, and the env keys it reads."""
    import gymnasium as gym
    from stable_baselines3.common.policies import MultiInputActorCriticPolicy

    from rlnav.algos.ppo.model import policy_kwargs, sb3_space
    from rlnav.sim.env import NavEnv

    env = NavEnv(**record["env"])
    space = env.observation_space
    env.close()
    assert isinstance(space, gym.spaces.Dict)
    kwargs = policy_kwargs(NET_ARCH, record["backbone"], record["recipe"]["features_dim"])
    policy = MultiInputActorCriticPolicy(
        sb3_space(space), gym.spaces.Discrete(5), lambda _: 0.0, **kwargs
    )
    return policy, tuple(space.spaces)


def train_run(
    backbone: str, seed: int, out: Path, cfg: A2CConfig, resume: bool, console: Console
) -> None:
    from safetensors.torch import save_file
    from stable_baselines3 import A2C
    from stable_baselines3.common.env_util import make_vec_env

    from rlnav.algos.ppo.model import policy_kwargs
    from rlnav.core.files import atomic_write
    from rlnav.core.torch_setup import machine_provenance, torch_settings
    from rlnav.runs.schema import base_record, finished_before
    from rlnav.sim.env import NavEnv

    if finished_before(out, "a2c", backbone, seed, asdict(cfg), resume):
        return
    env = _env(cfg, backbone)
    with torch_settings(1, deterministic=True):
        venv = make_vec_env(NavEnv, n_envs=1, seed=seed, env_kwargs=env)
        model = A2C(
            "MultiInputPolicy",
            venv,
            n_steps=cfg.n_steps,
            learning_rate=cfg.learning_rate,
            policy_kwargs=policy_kwargs(NET_ARCH, backbone, cfg.features_dim),
            seed=seed,
            device="cpu",
        )
        model.learn(cfg.total_timesteps)
        venv.close()
    out.mkdir(parents=True, exist_ok=True)
    state = model.policy.state_dict()  # shared extractors: one copy of each tensor per name
    tensors = {f"policy.{k}": v.detach().clone().contiguous() for k, v in state.items()}
    save_file(tensors, str(out / "model.safetensors"))
    command = train_command("a2c", backbone, seed, out, cfg, load_config())
    record = base_record(
        "a2c", backbone, seed, asdict(cfg), machine_provenance(), command, env=env
    )
    record["finished"] = True
    atomic_write(out / "config.json", json.dumps(record, indent=2).encode())
    console.print(f"a2c: {cfg.total_timesteps} steps, weights in {out}")


def load_run(run: Path, record: dict[str, Any]) -> Policy:
    from rlnav.algos.ppo.policy import SB3Policy, prefixed
    from rlnav.runs.schema import load_weights

    recipe_of_record(A2CConfig, record, run / "config.json")  # types and ranges
    policy, obs_keys = _actor_critic(record)
    policy.load_state_dict(prefixed(load_weights(run), "policy."))
    policy.set_training_mode(False)
    size = record["env"]["size"]
    return SB3Policy(policy, obs_keys, None, (size[0], size[1]), f"a2c {record['backbone']}")


def row_algo(record: dict[str, Any]) -> str:
    return "a2c"
