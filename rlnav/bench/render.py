"""The camera's benchmark passes: frames per second from poses along bench worlds' routes, and
building against corridor frames in pairs of passes, in a fresh process where asked.

This module imports no torch, so a process spawned to run :func:`paired_render_ratio` starts in
a few seconds (:func:`in_fresh_process`).
"""

from __future__ import annotations

import dataclasses
import multiprocessing
import time
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor
from typing import Any

import numpy as np

from rlnav.sim.camera import Camera, CameraSpec, Scene
from rlnav.world.config import FamilyConfig, load_family
from rlnav.world.families import generate_world

BENCH_FAMILIES = ("corridor", "office", "clutter")
BENCH_SEEDS = (0, 1, 2, 3)


def timed_rate(fn: Callable[[], int], seconds: float) -> float:
    """Calls ``fn`` (which returns how many items it did) for about ``seconds``; items/s."""
    done, start = 0, time.perf_counter()
    while time.perf_counter() - start < seconds:
        done += fn()
    return done / (time.perf_counter() - start)


def render_rate(height: int, width: int, seconds: float = 1.0) -> Callable[[], float]:
    """A pass that renders RGB + depth + normals from poses along routes of several worlds."""
    return _render_pass(BENCH_FAMILIES, height, width, seconds)[0]


def family_render_rate(
    family: str | FamilyConfig, height: int, width: int, seconds: float = 1.0
) -> tuple[Callable[[], float], float]:
    """A pass rendering RGB + depth + normals from poses along the routes of one family's
    bench worlds (a name or a config), and their mean number of wall edges."""
    return _render_pass((family,), height, width, seconds)


def paired_render_ratio(
    numerator: str | FamilyConfig, denominator: str | FamilyConfig, pairs: int, seconds: float
) -> list[float]:
    """The 64x80 frame rate of ``numerator``'s bench worlds over ``denominator``'s, once per
    pair of ``seconds``-long passes run back to back (which goes first alternates): a ratio
    the machine's drift between passes, which moves single rates by several percent, barely
    moves. The poses are :func:`family_render_rate`'s."""
    top, _ = family_render_rate(numerator, 64, 80, seconds)
    bottom, _ = family_render_rate(denominator, 64, 80, seconds)
    ratios = []
    for i in range(pairs):
        if i % 2:
            a = top()
            b = bottom()
        else:
            b = bottom()
            a = top()
        ratios.append(a / b)
    return ratios


def large_building() -> FamilyConfig:
    """The building family at its largest floor, 8 x 8 rooms (about 1,900 wall edges, five
    times a default building's): what a frame costs as a world grows."""
    config = load_family("building")
    params = dataclasses.replace(config.params, room_columns=(8, 8), room_rows=(8, 8))
    return dataclasses.replace(config, params=params)


def _render_pass(
    families: Sequence[str | FamilyConfig], height: int, width: int, seconds: float
) -> tuple[Callable[[], float], float]:
    # 8 poses along the first 60 m of each bench world's route (a building's first lap), and the
    # worlds' mean edge count
    cam = Camera(CameraSpec(height=height, width=width))
    jobs, edges = [], []
    for family in families:
        config = load_family(family) if isinstance(family, str) else family
        for seed in BENCH_SEEDS:
            world = generate_world(config, seed)
            scene, length = Scene(world), min(world.route.length, 60.0)
            edges.append(len(world.edges))
            for s in np.linspace(0.0, length * 0.9, 8):
                p = world.route.point_at(s)
                jobs.append((scene, np.array([p[0], p[1], world.route.heading_at(float(s))])))
    cam.render(*jobs[0])

    def batch() -> int:
        for scene, pose in jobs:
            cam.render(scene, pose)
        return len(jobs)

    return (lambda: timed_rate(batch, seconds)), float(np.mean(edges))


def in_fresh_process[T](fn: Callable[..., T], *args: Any) -> T:
    """``fn(*args)`` in a Python interpreter started for it (multiprocessing's spawn), which
    inherits this thread's CPU affinity: a process whose compiled kernels and data lie at
    addresses of their own. Timings of the same code moved by a few percent from one process
    to another, more than within one (docs/speed.md), so a ratio meant to hold for any run is
    sampled over several processes. ``fn`` and ``args`` must pickle."""
    with ProcessPoolExecutor(1, mp_context=multiprocessing.get_context("spawn")) as pool:
        return pool.submit(fn, *args).result()
