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
_CHUNK_CELLS = 1 << 22  # replicate grids gathered at a time: at most 32 MB per field


class MeanOf:
    """The statistic: the mean of one field over the grid."""

    def __init__(self, key: str) -> None:
        self.key = key

    def __call__(self, cells: dict[str, np.ndarray]) -> float:
        return float(np.mean(cells[self.key]))

    def of_replicates(self, grids: dict[str, np.ndarray]) -> np.ndarray:
        """The statistic of each grid in ``grids``: arrays (replicates, seeds, worlds)."""
        return np.mean(grids[self.key], axis=(1, 2))


class RatioOf:
    """The statistic: ``scale * sum(numerator) / sum(denominator)`` (0 where the sum is 0)."""

    def __init__(self, numerator: str, denominator: str, scale: float = 1.0) -> None:
        self.numerator, self.denominator, self.scale = numerator, denominator, scale

    def __call__(self, cells: dict[str, np.ndarray]) -> float:
        total = float(np.sum(cells[self.denominator]))
        return self.scale * float(np.sum(cells[self.numerator])) / total if total > 0 else 0.0

    def of_replicates(self, grids: dict[str, np.ndarray]) -> np.ndarray:
        """The statistic of each grid in ``grids``: arrays (replicates, seeds, worlds)."""
        total = np.sum(grids[self.denominator], axis=(1, 2))
        num = np.sum(grids[self.numerator], axis=(1, 2))
        return np.where(total > 0, self.scale * num / np.where(total > 0, total, 1.0), 0.0)


def mean_of(key: str) -> MeanOf:
    """The statistic: the mean of one field over the grid."""
    return MeanOf(key)


def ratio_of(numerator: str, denominator: str, scale: float = 1.0) -> RatioOf:
    """The statistic: ``scale * sum(numerator) / sum(denominator)`` (0 where the sum is 0)."""
    return RatioOf(numerator, denominator, scale)


def _grid_shape(cells: dict[str, np.ndarray]) -> tuple[int, int]:
    shapes = {a.shape for a in cells.values()}
    if len(shapes) != 1 or len(next(iter(shapes))) != 2:
        raise ValueError(f"cells must be arrays of one (seeds, worlds) shape, got {shapes}")
    n_seeds, n_worlds = next(iter(shapes))
    return n_seeds, n_worlds


def resamples(
    n_seeds: int, n_worlds: int, n_boot: int = N_BOOT, seed: int = 0
) -> tuple[np.ndarray, np.ndarray]:
    """The two-way replicates' indices: seeds (n_boot, n_seeds) and worlds (n_boot, n_worlds),
    drawn with replacement from ``seed``, replicate by replicate (seeds, then worlds)."""
    rng = np.random.default_rng(seed)
    s = np.empty((n_boot, n_seeds), dtype=np.int64)
    w = np.empty((n_boot, n_worlds), dtype=np.int64)
    for b in range(n_boot):
        s[b] = rng.integers(n_seeds, size=n_seeds)
        w[b] = rng.integers(n_worlds, size=n_worlds)
    return s, w


def bootstrap_intervals(
    cells: dict[str, np.ndarray],
    statistics: dict[str, Statistic],
    n_boot: int = N_BOOT,
    seed: int = 0,
    confidence: float = CONFIDENCE,
) -> dict[str, tuple[float, float, float]]:
    """(estimate, low, high) of each of ``statistics`` on ``cells`` (arrays (seeds, worlds) of
    one shape), all from the same ``n_boot`` two-way replicates drawn from ``seed``.

    The estimate is the statistic on the whole grid; low and high bound the ``confidence``
    percentile interval of the replicates. A statistic with an ``of_replicates`` method
    (:class:`MeanOf`, :class:`RatioOf`) is computed on all replicates at once, with the same
    result, bit for bit, as calling it on each.
    """
    n_seeds, n_worlds = _grid_shape(cells)
    s, w = resamples(n_seeds, n_worlds, n_boot, seed)
    reps = {name: np.empty(n_boot) for name in statistics}
    step = max(1, _CHUNK_CELLS // max(1, n_seeds * n_worlds))
    for start in range(0, n_boot, step):
        rows = slice(start, start + step)
        si, wi = s[rows, :, None], w[rows, None, :]
        grids = {k: v[si, wi] for k, v in cells.items()}
        for name, stat in statistics.items():
            batched = getattr(stat, "of_replicates", None)
            if batched is not None:
                reps[name][rows] = batched(grids)
            else:
                reps[name][rows] = [stat({k: g[i] for k, g in grids.items()})
                                    for i in range(len(si))]
    alpha = (1.0 - confidence) / 2
    out = {}
    for name, stat in statistics.items():
        low, high = np.quantile(reps[name], [alpha, 1.0 - alpha])
        out[name] = (stat(cells), float(low), float(high))
    return out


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
    return bootstrap_intervals(cells, {"": statistic}, n_boot, seed, confidence)[""]


def intervals_overlap(a: tuple[float, float, float], b: tuple[float, float, float]) -> bool:
    """Whether two (estimate, low, high) intervals overlap: then the difference is no finding."""
    return a[1] <= b[2] and b[1] <= a[2]
