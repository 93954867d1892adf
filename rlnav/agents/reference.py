"""Policies that need no learning: uniform random, always straight, and the route follower.

``route-follower`` is privileged: it aims at the route 1 m ahead and ignores obstacles, so it
shows what the primitives do when the way is known but nothing is avoided.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from rlnav.agents.base import PRIVILEGED_KEY
from rlnav.sim.env import PrivilegedView

FOLLOW_AHEAD_M = 1.0  # how far along the route the follower aims


class RandomPolicy:
    """A uniformly random primitive (the paper's 'random' row), seeded by ``reset``."""

    name = "random"
    obs_keys: tuple[str, ...] = ()
    n_obs_steps = 1
    privileged = False

    def __init__(self, n_actions: int = 5) -> None:
        self.n_actions = n_actions
        self._rng = np.random.default_rng(0)

    def reset(self, seed: int | None = None) -> None:
        self._rng = np.random.default_rng(seed)

    def act(self, obs: Any, info: dict[str, Any]) -> int:
        return int(self._rng.integers(self.n_actions))


class StraightPolicy:
    """Always the middle primitive: straight ahead."""

    name = "straight"
    obs_keys: tuple[str, ...] = ()
    n_obs_steps = 1
    privileged = False

    def __init__(self, n_actions: int = 5) -> None:
        self.n_actions = n_actions

    def reset(self, seed: int | None = None) -> None:
        pass

    def act(self, obs: Any, info: dict[str, Any]) -> int:
        return self.n_actions // 2


def primitive_end_points(view: PrivilegedView) -> np.ndarray:
    """World (x, y) where each primitive's first ``commit_length`` metres end, (P, 2)."""
    x, y, heading = view.pose
    c, s = math.cos(heading), math.sin(heading)
    ends = np.array(
        [view.primitives.pose_at(k, view.commit_length)[:2] for k in range(len(view.primitives))]
    )
    return np.stack([x + c * ends[:, 0] - s * ends[:, 1], y + s * ends[:, 0] + c * ends[:, 1]], 1)


class RouteFollower:
    """The primitive whose commit-length end lands closest to the route 1 m ahead (privileged,
    blind to obstacles)."""

    name = "route-follower"
    obs_keys: tuple[str, ...] = ()
    n_obs_steps = 1
    privileged = True

    def reset(self, seed: int | None = None) -> None:
        pass

    def act(self, obs: Any, info: dict[str, Any]) -> int:
        view: PrivilegedView = info[PRIVILEGED_KEY]
        target = view.world.route.point_at(view.s + FOLLOW_AHEAD_M)
        return int(np.argmin(np.linalg.norm(primitive_end_points(view) - target, axis=1)))
