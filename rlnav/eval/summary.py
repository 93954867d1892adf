"""Aggregates of closed-loop episodes with 95% bootstrap intervals, and their tables.

Intervals come from :func:`rlnav.eval.bootstrap.bootstrap_intervals`: a two-way resampling over test
worlds and, when a policy has several training seeds, over those seeds.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from operator import attrgetter
from typing import Any

import numpy as np

from rlnav.eval.bootstrap import (
    Statistic,
    bootstrap_intervals,
    intervals_overlap,
    mean_of,
    ratio_of,
)
from rlnav.eval.closed_loop import EpisodeRecord

CELL_FIELDS = (
    "success", "collided", "route_progress", "spl", "distance_m", "mean_clearance_m",
    "min_clearance_m",
)
METRICS: dict[str, Statistic] = {
    "success": mean_of("success"),
    "route_progress": mean_of("route_progress"),
    "spl": mean_of("spl"),
    "collisions_per_100m": ratio_of("collided", "distance_m", 100.0),
    "distance_m": mean_of("distance_m"),
    "mean_clearance_m": mean_of("mean_clearance_m"),
    "min_clearance_m": mean_of("min_clearance_m"),
}
LABELS = {
    "success": ("success", 2),
    "route_progress": ("route progress", 2),
    "spl": ("SPL", 2),
    "collisions_per_100m": ("collisions / 100 m", 1),
    "distance_m": ("distance m", 1),
    "mean_clearance_m": ("mean clearance m", 2),
    "min_clearance_m": ("min clearance m", 2),
}


def episode_cells(
    label: str,
    episodes: Sequence[EpisodeRecord],
    values: dict[str, Callable[[EpisodeRecord], float]],
) -> dict[str, np.ndarray]:
    """One policy's episodes as the bootstrap's grids: for each of ``values`` an array
    (training seeds, worlds) of what it gives each episode, seeds and (world, start) pairs in
    sorted order. A cell flown twice, or a seed that did not fly every world, is a ValueError
    naming ``label``."""
    seeds = sorted({e.train_seed for e in episodes})
    worlds = sorted({(e.world_seed, e.start_seed) for e in episodes})
    cells = {k: np.full((len(seeds), len(worlds)), np.nan) for k in values}
    filled = np.zeros((len(seeds), len(worlds)), bool)
    for e in episodes:
        i, j = seeds.index(e.train_seed), worlds.index((e.world_seed, e.start_seed))
        if filled[i, j]:
            raise ValueError(
                f"{label}: two episodes of training seed {e.train_seed} in "
                f"world {e.world_seed} from start {e.start_seed}; was a policy given twice?"
            )
        filled[i, j] = True
        for k, value in values.items():
            cells[k][i, j] = float(value(e))
    if any(np.isnan(c).any() for c in cells.values()):
        raise ValueError(f"{label}: every training seed must fly the same episodes")
    return cells


def summarise(episodes: Sequence[EpisodeRecord], n_boot: int = 2000) -> list[dict[str, Any]]:
    """Per (family, task, policy): every metric as [estimate, low, high], plus decision latency
    (median and 95th percentile over all decisions, ms), episodes and training seeds."""
    rows = []
    keys = sorted({(e.family, e.task, e.policy) for e in episodes})
    for family, task, policy in keys:
        sel = [e for e in episodes if (e.family, e.task, e.policy) == (family, task, policy)]
        recipes = sorted({e.recipe for e in sel})
        if len(recipes) > 1:
            raise ValueError(
                f"{family}/{task}/{policy}: episodes of policies of other recipes "
                f"({', '.join(recipes)}) under one label; they would pool into one row"
            )
        seeds = sorted({e.train_seed for e in sel})
        cells = episode_cells(
            f"{family}/{task}/{policy}", sel, {k: attrgetter(k) for k in CELL_FIELDS}
        )
        lat = np.concatenate([e.latencies_ms for e in sel])
        row: dict[str, Any] = {
            "family": family,
            "task": task,
            "policy": policy,
            "algo": sel[0].algo,
            "backbone": sel[0].backbone,
            "fusion": sel[0].fusion,
            "recipe": recipes[0],
            "train_seeds": [s for s in seeds if s >= 0],
            "episodes": len(sel),
        }
        for name, interval in bootstrap_intervals(cells, METRICS, n_boot=n_boot).items():
            row[name] = [float(v) for v in interval]
        row["latency_ms_median"] = float(np.median(lat))
        row["latency_ms_p95"] = float(np.percentile(lat, 95))
        rows.append(row)
    return rows


def cell(value: Sequence[float], digits: int) -> str:
    """``estimate [low, high]``."""
    est, lo, hi = value
    return f"{est:.{digits}f} [{lo:.{digits}f}, {hi:.{digits}f}]"


def markdown_table(
    rows: Sequence[dict[str, Any]], command: str, metrics: Sequence[str] | None = None
) -> str:
    """The summary as Markdown, estimate [95% interval] per metric, then the separated pairs."""
    metrics = list(metrics or LABELS)
    head = ["family", "task", "policy", "seeds", "episodes"]
    head += [LABELS[m][0] for m in metrics] + ["latency ms (median / p95)"]
    lines = [
        f"`{command}`; each cell: estimate [95% bootstrap interval over test worlds and training"
        " seeds]",
        "",
        "| " + " | ".join(head) + " |",
        "|" + "---|" * len(head),
    ]
    for r in rows:
        cells = [r["family"], r["task"], r["policy"], str(len(r["train_seeds"]) or "-")]
        cells.append(str(r["episodes"]))
        cells += [cell(r[m], LABELS[m][1]) for m in metrics]
        cells.append(f"{r['latency_ms_median']:.2f} / {r['latency_ms_p95']:.2f}")
        lines.append("| " + " | ".join(cells) + " |")
    lines += ["", "Differences outside the intervals (the two 95% intervals do not overlap):", ""]
    lines += [f"- {text}" for text in separated_pairs(rows)] or ["- none"]
    lines += [
        "",
        "Every other difference in the table lies inside the intervals and is not a finding.",
    ]
    return "\n".join(lines) + "\n"


def separated_pairs(
    rows: Sequence[dict[str, Any]],
    metrics: Sequence[str] = ("success", "route_progress", "collisions_per_100m"),
) -> list[str]:
    """Per family, task and metric, the pairs of policies whose 95% intervals do not overlap."""
    out = []
    for family, task in sorted({(r["family"], r.get("task", "route")) for r in rows}):
        sel = [r for r in rows if r["family"] == family and r.get("task", "route") == task]
        for key in metrics:
            label = LABELS[key][0]
            for i, a in enumerate(sel):
                for b in sel[i + 1 :]:
                    if not intervals_overlap(tuple(a[key]), tuple(b[key])):
                        hi, lo = (a, b) if a[key][0] > b[key][0] else (b, a)
                        out.append(
                            f"{family} ({task}), {label}: {hi['policy']} {hi[key][0]:.2f} > "
                            f"{lo['policy']} {lo[key][0]:.2f}"
                        )
    return out
