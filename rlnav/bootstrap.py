"""95% bootstrap intervals for closed-loop results over test worlds and training seeds.

Results form a grid: every training seed of a policy flies the same test worlds, so a cell is
(seed, world). One bootstrap replicate resamples the seeds with replacement and, independently,
the worlds with replacement (a two-way bootstrap of the crossed design), and recomputes the
statistic on the resampled grid; the interval is the 2.5th and 97.5th percentile of the
replicates (the percentile method). With one seed it is the ordinary bootstrap over worlds.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

Statistic = Callable[[dict[str, np.ndarray]], float]
N_BOOT = 2000
CONFIDENCE = 0.95


def mean_of(key: str) -> Statistic:
    """The statistic: the mean of one field over the grid."""
    return lambda cells: float(np.mean(cells[key]))


def ratio_of(numerator: str, denominator: str, scale: float = 1.0) -> Statistic:
    """The statistic: ``scale * sum(numerator) / sum(denominator)`` (0 where the sum is 0)."""

    def stat(cells: dict[str, np.ndarray]) -> float:
        total = float(np.sum(cells[denominator]))
        return scale * float(np.sum(cells[numerator])) / total if total > 0 else 0.0

    return stat


def bootstrap_interval(
    cells: dict[str, np.ndarray],
    statistic: Statistic,
    n_boot: int = N_BOOT,
    seed: int = 0,
    confidence: float = CONFIDENCE,
) -> tuple[float, float, float]:
    """(estimate, low, high) of ``statistic`` on ``cells``: arrays (seeds, worlds) of one shape.

    The estimate is the statistic on the whole grid; low and high bound the ``confidence``
    percentile interval of ``n_boot`` two-way replicates drawn from ``seed``.
    """
    shapes = {a.shape for a in cells.values()}
    if len(shapes) != 1 or len(next(iter(shapes))) != 2:
        raise ValueError(f"cells must be arrays of one (seeds, worlds) shape, got {shapes}")
    n_seeds, n_worlds = next(iter(shapes))
    estimate = statistic(cells)
    rng = np.random.default_rng(seed)
    reps = np.empty(n_boot)
    for b in range(n_boot):
        s = rng.integers(n_seeds, size=n_seeds)
        w = rng.integers(n_worlds, size=n_worlds)
        reps[b] = statistic({k: v[np.ix_(s, w)] for k, v in cells.items()})
    alpha = (1.0 - confidence) / 2
    low, high = np.quantile(reps, [alpha, 1.0 - alpha])
    return estimate, float(low), float(high)


def intervals_overlap(a: tuple[float, float, float], b: tuple[float, float, float]) -> bool:
    """Whether two (estimate, low, high) intervals overlap: then the difference is no finding."""
    return a[1] <= b[2] and b[1] <= a[2]
