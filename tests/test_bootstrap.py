import numpy as np
import pytest
from scipy import stats

from rlnav.eval.bootstrap import (
    bootstrap_interval,
    bootstrap_intervals,
    intervals_overlap,
    mean_of,
    ratio_of,
)
from rlnav.eval.summary import markdown_table, separated_pairs


def test_constant_results_have_no_width() -> None:
    cells = {"success": np.ones((3, 10))}
    assert bootstrap_interval(cells, mean_of("success")) == (1.0, 1.0, 1.0)


def test_one_seed_matches_scipys_percentile_bootstrap() -> None:
    x = np.random.default_rng(0).random(40)
    est, lo, hi = bootstrap_interval({"v": x[None]}, mean_of("v"), n_boot=4000)
    ref = stats.bootstrap((x,), np.mean, n_resamples=4000, method="percentile", random_state=1)
    assert est == pytest.approx(x.mean())
    assert lo == pytest.approx(ref.confidence_interval.low, abs=0.01)
    assert hi == pytest.approx(ref.confidence_interval.high, abs=0.01)


def test_seed_to_seed_spread_widens_the_interval() -> None:
    rng = np.random.default_rng(1)
    worlds = rng.random(25)
    same = np.tile(worlds, (3, 1))
    spread = same + np.array([[-0.2], [0.0], [0.2]])  # seeds differ systematically
    _, lo_a, hi_a = bootstrap_interval({"v": same}, mean_of("v"))
    _, lo_b, hi_b = bootstrap_interval({"v": spread}, mean_of("v"))
    assert hi_b - lo_b > 1.5 * (hi_a - lo_a)


def test_collision_rate_is_a_ratio_of_sums() -> None:
    cells = {"collided": np.array([[1.0, 0.0, 1.0]]), "distance_m": np.array([[2.0, 10.0, 8.0]])}
    est, lo, hi = bootstrap_interval(cells, ratio_of("collided", "distance_m", 100.0))
    assert est == pytest.approx(100.0 * 2 / 20) and lo <= est <= hi


def test_separated_pairs_and_table() -> None:
    def row(policy, success):
        return {
            "family": "corridor",
            "task": "route",
            "policy": policy,
            "episodes": 10,
            "train_seeds": [0],
            "latency_ms_median": 1.0,
            "latency_ms_p95": 2.0,
            "success": success,
            "route_progress": [0.5, 0.4, 0.6],
            "collisions_per_100m": [1.0, 0.5, 1.5],
        }

    rows = [row("a", [0.9, 0.8, 1.0]), row("b", [0.2, 0.1, 0.3]), row("c", [0.85, 0.6, 0.95])]
    assert separated_pairs(rows) == [
        "corridor (route), success: a 0.90 > b 0.20",
        "corridor (route), success: c 0.85 > b 0.20",
    ]
    assert intervals_overlap((0.9, 0.8, 1.0), (0.85, 0.6, 0.95))
    text = markdown_table(rows, "rlnav compare", ["success", "route_progress"])
    assert "| corridor | route | a | 1 | 10 | 0.90 [0.80, 1.00] | 0.50 [0.40, 0.60] |" in text
    assert "- corridor (route), success" in text


def _replicates_one_by_one(cells, statistic, n_boot, seed):
    """The definition: each replicate's grid gathered and the statistic called on it."""
    rng = np.random.default_rng(seed)
    n_seeds, n_worlds = next(iter(cells.values())).shape
    reps = []
    for _ in range(n_boot):
        s = rng.integers(n_seeds, size=n_seeds)
        w = rng.integers(n_worlds, size=n_worlds)
        reps.append(statistic({k: v[np.ix_(s, w)] for k, v in cells.items()}))
    alpha = (1.0 - 0.95) / 2
    low, high = np.quantile(reps, [alpha, 1.0 - alpha])
    return statistic(cells), float(low), float(high)


@pytest.mark.parametrize("shape", [(1, 1), (1, 7), (1, 40), (3, 25), (5, 213), (2, 1000)])
def test_all_replicates_at_once_equal_the_one_by_one_definition_bit_for_bit(shape) -> None:
    """Intervals are computed on every replicate at once (50x faster than gathering each):
    the numbers must not change, so the committed summaries stay what they are."""
    rng = np.random.default_rng(shape[1])
    cells = {
        "v": rng.random(shape) * 30.0,
        "hit": (rng.random(shape) < 0.3).astype(float),
        "m": rng.random(shape) * (rng.random(shape) < 0.5),
    }
    stats_ = {"mean": mean_of("v"), "ratio": ratio_of("hit", "m", 100.0),
              "plain": lambda c: float(np.median(c["v"]))}  # no batched form: called per grid
    got = bootstrap_intervals(cells, stats_, n_boot=300, seed=3)
    for name, stat in stats_.items():
        assert got[name] == _replicates_one_by_one(cells, stat, 300, 3), name
