"""Aggregates the RL field expects (Agarwal et al. 2021, the ``rliable`` package's definitions)
and paired differences on the same episodes.

- :func:`iqm`: the interquartile mean of a (runs, tasks) score matrix, the middle 50% of all
  scores (``rliable.metrics.aggregate_iqm``: ``scipy.stats.trim_mean(scores, 0.25, None)``);
  :func:`stratified_iqm` adds rliable's stratified bootstrap interval (runs resampled within
  each task). Here a run is a training seed, a task a family, a score a success rate.
- :func:`probability_of_improvement`: P(X > Y) per task, a Mann-Whitney statistic over the two
  sets of runs (ties count a half), averaged over tasks
  (``rliable.metrics.probability_of_improvement``).
- :func:`paired_difference`: policy A minus policy B on the same test episodes, with a
  bootstrap that resamples the shared episodes once for both (and each policy's training seeds
  on their own): the luck of the worlds cancels, so the interval is narrower than two
  separate ones would suggest.

``tests/test_suite.py`` checks the first two against ``rliable`` itself (a development
dependency; rlnav does not import it).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from scipy import stats

from rlnav.eval.bootstrap import CONFIDENCE, N_BOOT
from rlnav.eval.closed_loop import EpisodeRecord


def iqm(scores: np.ndarray) -> float:
    """The interquartile mean of every score in ``scores`` (runs, tasks)."""
    return float(stats.trim_mean(np.asarray(scores, float), proportiontocut=0.25, axis=None))


def stratified_iqm(
    scores: np.ndarray, n_boot: int = N_BOOT, seed: int = 0, confidence: float = CONFIDENCE
) -> tuple[float, float, float]:
    """(IQM, low, high): the percentile interval of a stratified bootstrap, each task's runs
    resampled with replacement on their own."""
    scores = np.asarray(scores, float)
    runs, tasks = scores.shape
    rng = np.random.default_rng(seed)
    reps = np.empty(n_boot)
    for b in range(n_boot):
        idx = rng.integers(runs, size=(runs, tasks))
        reps[b] = iqm(np.take_along_axis(scores, idx, axis=0))
    alpha = (1.0 - confidence) / 2
    low, high = np.quantile(reps, [alpha, 1.0 - alpha])
    return iqm(scores), float(low), float(high)


def probability_of_improvement(x: np.ndarray, y: np.ndarray) -> float:
    """P(X > Y): per task (column), the share of (x run, y run) pairs where x's score is the
    higher (ties a half), averaged over tasks. ``x`` (n, tasks), ``y`` (m, tasks)."""
    x, y = np.asarray(x, float), np.asarray(y, float)
    if x.shape[1] != y.shape[1]:
        raise ValueError(f"x has {x.shape[1]} tasks, y {y.shape[1]}")
    per_task = []
    for t in range(x.shape[1]):
        a, b = x[:, t][:, None], y[:, t][None, :]
        per_task.append(float(np.mean((a > b) + 0.5 * (a == b))))
    return float(np.mean(per_task))


def seed_grid(
    records: Sequence[EpisodeRecord], metric: str
) -> tuple[list[int], list[tuple[int, int]], np.ndarray]:
    """(training seeds, episodes as (world, start), values (seeds, episodes)) of one policy's
    records on one family and task; every seed must have flown every episode."""
    seeds = sorted({r.train_seed for r in records})
    episodes = sorted({(r.world_seed, r.start_seed) for r in records})
    grid = np.full((len(seeds), len(episodes)), np.nan)
    for r in records:
        grid[seeds.index(r.train_seed), episodes.index((r.world_seed, r.start_seed))] = float(
            getattr(r, metric)
        )
    if np.isnan(grid).any():
        raise ValueError("every training seed must fly the same episodes")
    return seeds, episodes, grid


def paired_difference(
    a: Sequence[EpisodeRecord],
    b: Sequence[EpisodeRecord],
    metric: str = "success",
    n_boot: int = N_BOOT,
    seed: int = 0,
    confidence: float = CONFIDENCE,
) -> tuple[float, float, float]:
    """(mean of A - mean of B, low, high) over the same episodes (see module doc)."""
    _, ea, ga = seed_grid(a, metric)
    _, eb, gb = seed_grid(b, metric)
    if ea != eb:
        raise ValueError("a paired comparison needs both policies on the same episodes")
    rng = np.random.default_rng(seed)
    n_eps, na, nb = len(ea), ga.shape[0], gb.shape[0]
    reps = np.empty(n_boot)
    for k in range(n_boot):
        w = rng.integers(n_eps, size=n_eps)
        sa, sb = rng.integers(na, size=na), rng.integers(nb, size=nb)
        reps[k] = np.mean(ga[sa][:, w]) - np.mean(gb[sb][:, w])
    alpha = (1.0 - confidence) / 2
    low, high = np.quantile(reps, [alpha, 1.0 - alpha])
    return float(np.mean(ga) - np.mean(gb)), float(low), float(high)
