"""Shared fixtures: every registered env id, found from Gymnasium's registry."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from hypothesis import settings

import rlnav

# The property tests draw the same examples on every run (CI and the reliability table reproduce).
settings.register_profile("rlnav", derandomize=True, database=None)
settings.load_profile("rlnav")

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


@pytest.fixture(scope="session")
def direct_rgb_run(tmp_path_factory):
    """A tiny finished supervised direct-RGB run at 32x40 (features_dim 16), for PPO and BC
    runs that start from or freeze its backbone."""
    from rich.console import Console

    from rlnav.algos.supervised.config import load_config
    from rlnav.algos.supervised.train import train_supervised
    from rlnav.data.collect import CollectConfig, collect

    quiet = Console(quiet=True)
    root = tmp_path_factory.mktemp("direct-rgb-run")
    for split, n, seed in (("train", 32, 0), ("val", 16, 1)):
        collect(
            CollectConfig("corridor", split, n, seed, height=32, width=40),
            root / split,
            console=quiet,
        )
    cfg = load_config(
        overrides={
            "epochs": 1,
            "batch_size": 16,
            "features_dim": 16,
            "train_data": str(root / "train"),
            "val_data": str(root / "val"),
            "reproducible": False,
        }
    )
    return train_supervised("direct-rgb", 0, root / "run", cfg, console=quiet)


def pytest_sessionfinish(session, exitstatus) -> None:
    """With RLNAV_RELIABILITY_OUT=PATH: the reliability table's counts (tests/reliability.py).
    Under pytest-xdist each worker leaves its counts beside PATH and the controller adds them."""
    import os
    from pathlib import Path

    from tests.reliability import merge_parts, write_part

    path = os.environ.get("RLNAV_RELIABILITY_OUT")
    if not path:
        return
    worker = getattr(session.config, "workerinput", {}).get("workerid")
    if worker is not None:
        write_part(Path(path), worker)
    else:
        merge_parts(Path(path))
