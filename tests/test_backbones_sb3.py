"""Every backbone sizes itself from the observation space stable-baselines3 hands it."""

import gymnasium as gym
import numpy as np
import pytest
import torch
from stable_baselines3 import PPO

from rlnav.perception.registry import get_backbone, image_size
from rlnav.sim.env import NavEnv

DICT_KEYS = {
    "two-stage": ["rgb"],
    "two-stage-depth": ["rgb"],
    "direct-rgb": ["rgb"],
    "direct-rgb-aux": ["rgb"],
    "nature-cnn": ["rgb"],
    "oracle": ["depth", "normal"],
}


def _ppo(backbone: str, obs_keys, size) -> PPO:
    env = NavEnv("corridor", obs_keys=obs_keys, size=size, max_steps=20)
    policy = "MultiInputPolicy" if isinstance(obs_keys, list) else "CnnPolicy"
    return PPO(
        policy,
        env,
        n_steps=16,
        batch_size=8,
        n_epochs=1,
        seed=0,
        device="cpu",
        policy_kwargs={
            "features_extractor_class": get_backbone(backbone),
            "features_extractor_kwargs": {"features_dim": 16},
        },
    )


@pytest.mark.expensive
@pytest.mark.parametrize("size", [(48, 64), (64, 80)])
@pytest.mark.parametrize("backbone", sorted(DICT_KEYS))
def test_every_backbone_trains_with_sb3_ppo(backbone, size) -> None:
    torch.set_num_threads(1)
    model = _ppo(backbone, DICT_KEYS[backbone], size)
    assert (model.policy.features_extractor.height, model.policy.features_extractor.width) == size
    model.learn(16)
    obs = model.env.reset()
    action, _ = model.predict(obs, deterministic=True)
    assert action.shape == (1,) and 0 <= int(action[0]) < 5


@pytest.mark.expensive
@pytest.mark.parametrize("backbone", ["two-stage", "direct-rgb", "nature-cnn"])
def test_rgb_backbones_take_the_default_single_image_observation(backbone) -> None:
    torch.set_num_threads(1)
    model = _ppo(backbone, "rgb", (48, 64))  # obs_keys="rgb": one Box, as gym.make gives
    model.learn(16)
    assert model.policy.features_extractor.height == 48


def test_a_backbone_refuses_a_space_without_its_keys() -> None:
    space = gym.spaces.Dict({"rgb": gym.spaces.Box(0, 255, (48, 64, 3), np.uint8)})
    with pytest.raises(ValueError, match=r"reads depth, normal.*missing depth, normal"):
        get_backbone("oracle")(space, features_dim=8)
    depth_box = gym.spaces.Box(0.0, 10.0, (48, 64, 1), np.float32)
    with pytest.raises(ValueError, match=r"is 'depth'"):
        get_backbone("direct-rgb")(depth_box, features_dim=8)


def test_image_size_reads_either_layout() -> None:
    assert image_size(gym.spaces.Box(0, 255, (3, 48, 64), np.uint8)) == (48, 64)
    assert image_size(gym.spaces.Box(0, 255, (48, 64, 3), np.uint8)) == (48, 64)
    assert image_size(gym.spaces.Box(0.0, 1.0, (48, 64, 1), np.float32)) == (48, 64)
