"""``rlnav data stats``: the paper's label-distribution table, per family, beside NYUv2's."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from rich.console import Console
from rich.table import Table

from rlnav.data.format import FrameDataset
from rlnav.sim.primitives import DEFAULT_PRIMITIVES
from rlnav.sim.viz import save_figure

# The authors' NYUv2 labels (1,449 frames), the paper's table, in primitive order (%).
NYU_DISTRIBUTION = {
    "left_turn": 20.70,
    "left_forward": 17.05,
    "straight": 22.15,
    "right_forward": 18.01,
    "right_turn": 22.08,
}
SKEW_THRESHOLD_PCT = 10.0  # a class this far from uniform (20%) counts as skewed


def distribution(labels: np.ndarray, n_classes: int = 5) -> np.ndarray:
    """Percentage per class."""
    if len(labels) == 0:
        return np.zeros(n_classes)
    return np.bincount(labels, minlength=n_classes)[:n_classes] / len(labels) * 100.0


def dataset_stats(ds: FrameDataset) -> dict:
    """Overall and per-family label distribution (%), safe rates, and the flip-balanced one."""
    labels = ds.field("label").astype(np.int64)
    family = ds.field("family").astype(np.int64)
    safe = ds.field("safe")
    names = ds.families() or ["all"]
    overall = distribution(labels)
    return {
        "frames": len(labels),
        "overall": overall.tolist(),
        "flip_augmented": ((overall + overall[::-1]) / 2).tolist(),
        "per_family": {
            n: distribution(labels[family == i]).tolist()
            for i, n in enumerate(names)
            if (family == i).any()
        },
        "frames_per_family": {n: int((family == i).sum()) for i, n in enumerate(names)},
        "label_safe": float(safe[np.arange(len(labels)), labels].mean()),
        "any_safe": float(safe.any(axis=1).mean()),
        "random_safe": float(safe.mean()),
    }


def advice(stats: dict) -> list[str]:
    """What to do about a skewed distribution (never hidden)."""
    overall = np.array(stats["overall"])
    worst = int(np.argmax(np.abs(overall - 20.0)))
    if abs(overall[worst] - 20.0) < SKEW_THRESHOLD_PCT:
        return [f"balanced: every class within {SKEW_THRESHOLD_PCT:g} points of 20%"]
    out = [f"skewed: {DEFAULT_PRIMITIVES.names[worst]} is {overall[worst]:.1f}% (uniform: 20%)"]
    sym = np.array(stats["flip_augmented"])
    if np.abs(overall - overall[::-1]).max() > 2.0:
        out.append(
            "remedy: horizontal-flip augmentation (label k -> 4-k) gives "
            + ", ".join(f"{v:.1f}" for v in sym)
            + " %"
        )
    if overall[2] > 20.0 + SKEW_THRESHOLD_PCT:
        out.append(
            "remedy: sample poses that face obstacles more often (wider "
            "heading_spread_deg or lateral_m in collect) or rebalance by class weights"
        )
    elif overall[0] + overall[4] > 40.0 + SKEW_THRESHOLD_PCT:
        out.append(
            "remedy: sample poses that face open space (narrower heading_spread_deg) "
            "or rebalance by class weights"
        )
    return out


def print_stats(stats: dict, console: Console) -> None:
    """The paper's table, the per-family breakdown and the safe rates."""
    table = Table(title=f"label distribution (%), {stats['frames']} frames")
    table.add_column("primitive")
    table.add_column("this dataset")
    for fam in stats["per_family"]:
        table.add_column(fam)
    table.add_column("NYUv2 (authors)")
    for k, name in enumerate(DEFAULT_PRIMITIVES.names):
        table.add_row(
            name,
            f"{stats['overall'][k]:.2f}",
            *(f"{v[k]:.2f}" for v in stats["per_family"].values()),
            f"{NYU_DISTRIBUTION[name]:.2f}",
        )
    console.print(table)
    console.print(
        f"safe: the label's primitive {stats['label_safe']:.1%}, a random primitive "
        f"{stats['random_safe']:.1%}, at least one {stats['any_safe']:.1%}"
    )
    for line in advice(stats):
        console.print(line)


def plot_stats(stats: dict, path: Path) -> Path:
    """Bar chart: this dataset (and each family) beside NYUv2's distribution."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = list(DEFAULT_PRIMITIVES.names)
    series = {
        "this dataset": stats["overall"],
        **stats["per_family"],
        "NYUv2 (authors)": [NYU_DISTRIBUTION[n] for n in names],
    }
    if len(stats["per_family"]) == 1:
        series.pop(next(iter(stats["per_family"])))
    fig, ax = plt.subplots(figsize=(7.5, 3.4), dpi=120)
    width = 0.8 / len(series)
    for i, (label, values) in enumerate(series.items()):
        ax.bar(np.arange(5) + i * width, values, width, label=label)
    ax.set_xticks(
        np.arange(5) + width * (len(series) - 1) / 2, [n.replace("_", " ") for n in names]
    )
    ax.axhline(20.0, color="grey", lw=0.8, ls="--")
    ax.set_ylabel("% of frames")
    ax.set_title("Cost-label distribution")
    ax.legend(fontsize=8)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    return save_figure(fig, path)
