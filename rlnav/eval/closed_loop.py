"""Closed-loop evaluation of :class:`rlnav.agents.Policy` objects on fixed test episodes.

Episode ``i`` of a family flies world ``first + i`` of the split (wrapping around) from start seed
``seed + i``, for every policy alike, so that differences between policies are differences of
policy, not of luck. Nothing here imports training code.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from rlnav.agents.base import PRIVILEGED_KEY, Policy
from rlnav.sim.env import NavEnv


@dataclass(frozen=True)
class PolicyKey:
    """What a result belongs to: (algo, backbone, fusion, seed, recipe); seed -1 for reference
    policies, which have no training seed. ``recipe``: a short hash of what it was trained
    with, less the seed (:func:`rlnav.eval.identity.recipe_hash`); training seeds pool into
    one row only when all but the seed are equal. ``tag``: shown after the label when two
    policies of one label differ in recipe (set by :func:`rlnav.eval.identity.keyed`)."""

    algo: str
    backbone: str = "-"
    fusion: str = "none"
    seed: int = -1
    recipe: str = "-"
    tag: str = ""

    @property
    def label(self) -> str:
        """A short name for tables: ``algo`` or ``algo backbone`` (+ fusion when not none)."""
        parts = [self.algo] + ([self.backbone] if self.backbone != "-" else [])
        parts += [f"+{self.fusion}"] if self.fusion != "none" else []
        return " ".join(parts + ([f"[{self.tag}]"] if self.tag else []))


@dataclass
class EpisodeRecord:
    """One closed-loop episode (a line of ``episodes.jsonl``). Distances in metres."""

    family: str
    task: str
    split: str
    algo: str
    backbone: str
    fusion: str
    train_seed: int
    policy: str
    episode: int
    world_seed: int
    start_seed: int
    success: bool
    collided: bool
    route_progress: float
    spl: float
    distance_m: float
    steps: int
    mean_clearance_m: float
    min_clearance_m: float
    latency_ms_median: float
    latency_ms_p95: float
    latencies_ms: list[float] = field(repr=False)
    trajectory: list[list[float]] = field(repr=False)  # (x, y) after each step, mm-rounded
    recipe: str = "-"  # the policy's recipe hash (PolicyKey.recipe); "-" in older files

    def to_json(self) -> dict[str, Any]:
        """The record as plain JSON types."""
        return asdict(self)


@dataclass(frozen=True)
class EvalSpec:
    """Which episodes: family, task, split, how many and the first start seed."""

    family: str
    task: str = "route"
    split: str = "test"
    episodes: int = 10
    seed: int = 0

    def __post_init__(self) -> None:
        if self.episodes < 1:
            raise ValueError(f"episodes must be >= 1, got {self.episodes}")


def env_for(policy: Policy, spec: EvalSpec, **env_kwargs: Any) -> NavEnv:
    """The env a policy needs: its observation keys (as a Dict), ``goal`` when it reads it, and
    its image size (``policy.image_size`` when the policy has one)."""
    keys = [k for k in policy.obs_keys if k != "goal"] or ["rgb"]
    kwargs: dict[str, Any] = {
        "family": spec.family,
        "split": spec.split,
        "task": spec.task,
        "obs_keys": keys,
        "goal": "goal" in policy.obs_keys,
    }
    size = getattr(policy, "image_size", None)
    if size is not None:
        kwargs["size"] = tuple(size)
    kwargs.update(env_kwargs)
    return NavEnv(**kwargs)


def run_episode(
    env: NavEnv,
    policy: Policy,
    world_seed: int,
    start_seed: int,
    on_step: Callable[[NavEnv], None] | None = None,
) -> tuple[dict[str, Any], list[float], list[float], list[list[float]]]:
    """Fly one episode; returns (last info, clearances, decision latencies ms, trajectory)."""
    obs, info = env.reset(seed=start_seed, options={"world_seed": world_seed})
    policy.reset(start_seed)
    clearances = [float(info["clearance"])]
    latencies: list[float] = []
    traj = [[round(float(v), 3) for v in env.pose[:2]]]
    distance = 0.0
    if on_step is not None:
        on_step(env)
    while True:
        if policy.privileged:
            info = {**info, PRIVILEGED_KEY: env.privileged_view()}
        t0 = time.perf_counter()
        action = policy.act(obs, info)
        latencies.append((time.perf_counter() - t0) * 1e3)
        obs, _, terminated, truncated, info = env.step(action)
        distance += float(info["distance"])
        clearances.append(max(0.0, float(info["clearance"])))
        traj.append([round(float(v), 3) for v in env.pose[:2]])
        if on_step is not None:
            on_step(env)
        if terminated or truncated:
            info["distance_total"] = distance
            return info, clearances, latencies, traj


def evaluate_policy(
    policy: Policy,
    key: PolicyKey,
    spec: EvalSpec,
    env: NavEnv | None = None,
    progress: Callable[[], None] | None = None,
) -> list[EpisodeRecord]:
    """Every episode of ``spec`` with ``policy``; the same episodes for every policy."""
    return evaluate_episodes(policy, key, spec, range(spec.episodes), env, progress)


def evaluate_episodes(
    policy: Policy,
    key: PolicyKey,
    spec: EvalSpec,
    episodes: Sequence[int],
    env: NavEnv | None = None,
    progress: Callable[[], None] | None = None,
) -> list[EpisodeRecord]:
    """Episodes ``episodes`` (indices into ``spec``'s) with ``policy``. An episode's numbers
    depend only on its index (world and start seed) and the policy, not on which other episodes
    the env flew before, so episodes may be split between processes."""
    env = env or env_for(policy, spec)
    first, n_worlds = env.seeds.start, len(env.seeds)
    out = []
    for i in episodes:
        world_seed, start_seed = first + i % n_worlds, spec.seed + i
        info, clear, lat, traj = run_episode(env, policy, world_seed, start_seed)
        route_len = float(info["route_length"])
        distance = float(info["distance_total"])
        success = bool(info["is_success"])
        out.append(
            EpisodeRecord(
                family=spec.family,
                task=spec.task,
                split=spec.split,
                algo=key.algo,
                backbone=key.backbone,
                fusion=key.fusion,
                train_seed=key.seed,
                policy=key.label,
                episode=i,
                world_seed=world_seed,
                start_seed=start_seed,
                success=success,
                collided=bool(info["collided"]),
                route_progress=float(info["route_progress"]),
                spl=spl(success, route_len, distance),
                distance_m=distance,
                steps=len(lat),
                mean_clearance_m=float(np.mean(clear)),
                min_clearance_m=float(np.min(clear)),
                latency_ms_median=float(np.median(lat)),
                latency_ms_p95=float(np.percentile(lat, 95)),
                latencies_ms=[round(v, 4) for v in lat],
                trajectory=traj,
                recipe=key.recipe,
            )
        )
        if progress is not None:
            progress()
    return out


def spl(success: bool, shortest_m: float, flown_m: float) -> float:
    """Success weighted by path length (Anderson et al. 2018): S * l / max(l, p), with the
    route's length as the shortest path l."""
    if not success:
        return 0.0
    return float(shortest_m / max(shortest_m, flown_m, 1e-9))


def evaluate_all(
    policies: Sequence[tuple[PolicyKey, Policy]],
    specs: Sequence[EvalSpec],
    progress: Callable[[], None] | None = None,
) -> list[EpisodeRecord]:
    """Every policy on every spec (family x task); one env per (policy, spec)."""
    out: list[EpisodeRecord] = []
    for spec in specs:
        for key, policy in policies:
            out += evaluate_policy(policy, key, spec, progress=progress)
    return out
