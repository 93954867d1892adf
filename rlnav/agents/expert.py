"""The privileged expert: reads the map and the route, searches primitive sequences ahead.

At each step it enumerates every sequence of ``depth`` primitives (5**3 = 125 by default) flown
kinematically from the current pose, scores each by the route progress it makes, the clearance it
keeps and how far it strays from the route, and flies the first primitive of the best one
(receding horizon, re-planned every step as the camera policies are). Clearance comes from a
Euclidean distance transform (scipy) of the world's obstacles rasterised at 4 cm, computed once per
world (:mod:`rlnav.sim.clearance`); moving obstacles are checked at the time the robot would
pass.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass
from typing import Any

import numpy as np

from rlnav.agents.base import PRIVILEGED_KEY
from rlnav.core import libm
from rlnav.sim.clearance import distance_field
from rlnav.sim.env import PrivilegedView
from rlnav.sim.physics import SPEED_M_S
from rlnav.sim.primitives import PrimitiveSet
from rlnav.world.world import ROBOT_RADIUS_M, World

SAMPLES_PER_STEP = 5  # clearance checks along each committed segment


@dataclass(frozen=True)
class ExpertParams:
    """Weights of the expert's score (metres and metres squared).

    Attributes:
        depth: primitives per searched sequence. safety_m: clearance (beyond the robot's
        radius) under which a sample counts as a collision. comfort_m: clearance under which
        the score pays ``clearance_weight`` x shortfall squared. lateral_weight: per metre of
        distance from the route at the sequence's end.
    """

    depth: int = 3
    safety_m: float = 0.06
    comfort_m: float = 0.35
    clearance_weight: float = 6.0
    lateral_weight: float = 0.15


def _compose(pose: np.ndarray, local: np.ndarray) -> np.ndarray:
    """World poses (..., 3) of local poses ``local`` (..., 3) taken from world ``pose`` (..., 3)."""
    c, s = libm.cos(pose[..., 2]), libm.sin(pose[..., 2])
    x = pose[..., 0] + c * local[..., 0] - s * local[..., 1]
    y = pose[..., 1] + s * local[..., 0] + c * local[..., 1]
    return np.stack([x, y, pose[..., 2] + local[..., 2]], axis=-1)


class Expert:
    """Privileged lookahead over primitive sequences (see module doc)."""

    name = "expert"
    obs_keys: tuple[str, ...] = ()
    n_obs_steps = 1
    privileged = True

    def __init__(self, params: ExpertParams | None = None) -> None:
        self.params = params or ExpertParams()
        self._tables: dict[tuple[PrimitiveSet, float], np.ndarray] = {}

    def reset(self, seed: int | None = None) -> None:
        pass

    def _samples(self, primitives: PrimitiveSet, commit: float) -> np.ndarray:
        """Local poses (P, SAMPLES_PER_STEP, 3) along each primitive's first ``commit`` metres."""
        key = (primitives, commit)  # by value: equal sets sample alike
        if key not in self._tables:
            d = np.arange(1, SAMPLES_PER_STEP + 1) * (commit / SAMPLES_PER_STEP)
            self._tables[key] = np.stack([primitives.pose_at(k, d) for k in range(len(primitives))])
        return self._tables[key]

    def act(self, obs: Any, info: dict[str, Any]) -> int:
        view: PrivilegedView = info[PRIVILEGED_KEY]
        return int(self.plan(view)[0])

    def plan(self, view: PrivilegedView) -> tuple[int, ...]:
        """The best sequence of ``depth`` primitives from the view's pose."""
        p = self.params
        n = len(view.primitives)
        table = self._samples(view.primitives, view.commit_length)  # (P, K, 3)
        field = distance_field(view.world)
        seqs = np.array(list(itertools.product(range(n), repeat=p.depth)))  # (S, D)
        pose = np.broadcast_to(view.pose, (len(seqs), 3)).copy()
        first_hit: np.ndarray = np.full(len(seqs), p.depth, np.int64)  # first collision's step
        penalty = np.zeros(len(seqs))
        for step in range(p.depth):
            local = table[seqs[:, step]]  # (S, K, 3)
            world_poses = _compose(pose[:, None, :], local)  # (S, K, 3)
            xy = world_poses[..., :2]
            clear = field(xy) - ROBOT_RADIUS_M
            if view.world.moving:
                t = view.time_s + (step + np.arange(1, local.shape[1] + 1) / local.shape[1]) * (
                    view.commit_length / SPEED_M_S
                )
                clear = np.minimum(clear, self._moving_clearance(view.world, xy, t))
            hit = (clear < p.safety_m).any(axis=1)
            first_hit = np.where(hit & (first_hit == p.depth), step, first_hit)
            penalty += (np.maximum(0.0, p.comfort_m - clear) ** 2).sum(axis=1) / local.shape[1]
            pose = world_poses[:, -1, :]
        route = view.world.route
        s_end, lateral = route.project_many(pose[:, :2], s_hint=view.s)
        progress = s_end - view.s
        score = progress - p.clearance_weight * penalty - p.lateral_weight * lateral
        # A sequence that collides is worse than any that does not; of two that collide, the
        # later collision is better (there is time to turn away after the first step).
        score = np.where(first_hit < p.depth, -100.0 + 10.0 * first_hit + score, score)
        return tuple(int(a) for a in seqs[int(np.argmax(score))])

    @staticmethod
    def _moving_clearance(world: World, xy: np.ndarray, t: np.ndarray) -> np.ndarray:
        """Clearance (m) from moving obstacles (bounded by their circumscribed circle)."""
        out = np.full(xy.shape[:-1], np.inf)
        for m in world.moving:
            centres = np.array([m.position(float(ti)) for ti in t])  # (K, 2)
            reach = float(np.linalg.norm(m.shape, axis=1).max())
            d = np.linalg.norm(xy - centres[None], axis=-1) - reach - ROBOT_RADIUS_M
            out = np.minimum(out, d)
        return out
