"""Reference policies that need no learning, for sanity checks and as table baselines.

Each maps ``(env, rng)`` to an action. ``route_follower`` is privileged: it reads the route from
the env (no camera), so it shows what the primitives can do when the way is known.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from rlnav.env import NavEnv
from rlnav.primitives import Primitive

LOOKAHEAD_M = 1.0  # how far along the route the follower aims

ReferencePolicy = Callable[[NavEnv, np.random.Generator], int]


def random_policy(env: NavEnv, rng: np.random.Generator) -> int:
    """Uniformly random primitive (the paper's 'random' row)."""
    return int(rng.integers(env.action_space.n))


def straight_policy(env: NavEnv, rng: np.random.Generator) -> int:
    """Always straight ahead."""
    return int(Primitive.STRAIGHT) if env.action_space.n == 5 else int(env.action_space.n) // 2


def route_follower(env: NavEnv, rng: np.random.Generator) -> int:
    """The primitive whose commit-length end point lands closest to the route 1 m ahead."""
    assert env.world is not None
    x, y, heading = env.pose
    target = env.world.route.point_at(env.route_s + LOOKAHEAD_M)
    c, s = np.cos(heading), np.sin(heading)
    best, best_d = 0, np.inf
    for k in range(len(env.primitives)):
        px, py, _ = env.primitives.pose_at(k, env.commit_length)
        end = np.array([x + c * px - s * py, y + s * px + c * py])
        d = float(np.linalg.norm(end - target))
        if d < best_d:
            best, best_d = k, d
    return best


REFERENCE_POLICIES: dict[str, ReferencePolicy] = {
    "random": random_policy,
    "straight": straight_policy,
    "route-follower (privileged)": route_follower,
}
