"""Shared fixtures: every registered env id, found from Gymnasium's registry."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import rlnav

ENV_IDS = sorted(k for k in gym.registry if k.startswith("rlnav/"))


def free_poses(world, n: int, rng: np.random.Generator, min_clearance: float = 0.35):
    """Poses along the route (jittered) whose disc clears every obstacle by ``min_clearance``."""
    from rlnav.world.geometry import point_segment_distance

    edges = world.edges
    poses = []
    for _ in range(50 * n):
        s = rng.uniform(0, world.route.length)
        p = world.route.point_at(s) + rng.normal(0, 0.15, 2)
        d = point_segment_distance(p[None], edges[:, :2], edges[:, 2:]).min()
        if d > min_clearance:
            heading = world.route.heading_at(float(s)) + rng.uniform(-0.8, 0.8)
            poses.append(np.array([p[0], p[1], heading]))
        if len(poses) == n:
            break
    return poses


@pytest.fixture(scope="session")
def env_ids() -> list[str]:
    assert set(ENV_IDS) == set(rlnav.ENV_IDS.values())
    return ENV_IDS
