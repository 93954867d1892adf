"""Pictures of closed-loop episodes: top-down trajectories and first-person MP4s."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from rlnav.eval.closed_loop import EpisodeRecord
from rlnav.files import replacing
from rlnav.viz import save_figure
from rlnav.world.config import load_family
from rlnav.world.families import generate_world

MAX_PANELS = 4  # episodes shown per family


def trajectories_figure(
    episodes: Sequence[EpisodeRecord], path: Path, per_family: int = MAX_PANELS
) -> Path:
    """One row per (family, task), one panel per episode (its world drawn from above), every
    policy's trajectory on it; a circle marks a success, a cross a failure."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Polygon

    groups = sorted({(e.family, e.task) for e in episodes})
    policies = sorted({e.policy for e in episodes})
    colours = {p: plt.get_cmap("tab10")(i % 10) for i, p in enumerate(policies)}
    cols = min(per_family, max(e.episode for e in episodes) + 1)
    fig, axes = plt.subplots(
        len(groups), cols, figsize=(3.2 * cols, 3.0 * len(groups)), dpi=110, squeeze=False
    )
    for row, (family, task) in enumerate(groups):
        config = load_family(family)
        for col in range(cols):
            ax = axes[row][col]
            sel = [e for e in episodes if (e.family, e.task, e.episode) == (family, task, col)]
            ax.set_axis_off()
            if not sel:
                continue
            world = generate_world(config, sel[0].world_seed)
            for poly in world.obstacles:
                ax.add_patch(Polygon(poly, closed=True, color="0.3", lw=0))
            ax.plot(*world.route.points.T, color="0.75", lw=1.0, ls="--")
            for e in sel:
                xy = np.asarray(e.trajectory)
                ax.plot(xy[:, 0], xy[:, 1], color=colours[e.policy], lw=1.0, alpha=0.8)
                ax.plot(*xy[-1], "o" if e.success else "x", color=colours[e.policy], ms=5)
            ax.set_aspect("equal")
            ax.autoscale_view()
            ax.set_title(f"{family} {task}, world {sel[0].world_seed}", fontsize=8)
    handles = [plt.Line2D([], [], color=colours[p], label=p) for p in policies]
    fig.legend(handles=handles, loc="lower center", ncol=min(5, len(policies)), fontsize=8)
    fig.tight_layout(rect=(0, 0.06, 1, 1))
    save_figure(fig, path)
    return path


def write_mp4(frames: Sequence[np.ndarray], path: Path, fps: int = 4) -> Path:
    """RGB frames (H, W, 3) uint8 -> an H.264 MP4 in yuv420p (plays in common players), via
    the ffmpeg that imageio-ffmpeg ships. Sizes are padded to even numbers (yuv420p needs it)."""
    import imageio_ffmpeg

    if not frames:
        raise ValueError("write_mp4: no frames")
    h, w = frames[0].shape[:2]
    eh, ew = h + h % 2, w + w % 2
    with replacing(path, ".mp4") as tmp:
        writer = imageio_ffmpeg.write_frames(
            str(tmp), (ew, eh), fps=fps, codec="libx264", pix_fmt_out="yuv420p",
            macro_block_size=1, ffmpeg_log_level="error",
        )
        writer.send(None)
        for f in frames:
            padded = np.zeros((eh, ew, 3), np.uint8)
            padded[:h, :w] = f
            writer.send(np.ascontiguousarray(padded))
        writer.close()
    return path


def interval_plot(
    rows: Sequence[dict], path: Path, metrics: Sequence[str] = ("success", "route_progress")
) -> Path:
    """One panel per (family, metric): every policy's estimate and 95% interval as a dot and a
    line, policies sorted by their first metric, so that overlapping intervals are seen."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    families = sorted({r["family"] for r in rows})
    n_pol = max(len([r for r in rows if r["family"] == f]) for f in families)
    fig, axes = plt.subplots(
        len(families), len(metrics), figsize=(4.2 * len(metrics), 0.28 * n_pol + 1.2),
        dpi=120, squeeze=False,
    )
    for i, family in enumerate(families):
        mine = sorted((r for r in rows if r["family"] == family), key=lambda r: r[metrics[0]][0])
        y = np.arange(len(mine))
        for j, metric in enumerate(metrics):
            ax = axes[i][j]
            vals = np.array([r[metric] for r in mine], dtype=float)
            ax.errorbar(
                vals[:, 0], y, xerr=np.abs(vals[:, 1:] - vals[:, :1]).T, fmt="o", ms=4,
                capsize=2,
            )
            ax.set_yticks(y, [f"{r['policy']} (n={r['episodes']})" for r in mine], fontsize=7)
            ax.set_xlim(-0.02, 1.02)
            ax.grid(axis="x", alpha=0.3)
            ax.set_title(f"{family}: {metric.replace('_', ' ')}", fontsize=9)
    fig.suptitle("Closed loop on test worlds (95% intervals over worlds and training seeds)",
                 fontsize=9)
    fig.tight_layout()
    save_figure(fig, path)
    return path


def metric_bars(rows: Sequence[dict], path: Path, metric: str, ylabel: str) -> Path:
    """Bar chart of one summary metric per family and policy, with its 95% interval."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    families = sorted({r["family"] for r in rows})
    policies = sorted({r["policy"] for r in rows})
    fig, ax = plt.subplots(figsize=(9, 3.4), dpi=120)
    width = 0.8 / len(policies)
    for k, policy in enumerate(policies):
        vals = np.array(
            [
                next((r[metric] for r in rows if r["family"] == f and r["policy"] == policy),
                     [np.nan] * 3)
                for f in families
            ]
        )
        err = np.abs(vals[:, 1:] - vals[:, :1]).T
        ax.bar(
            np.arange(len(families)) + k * width, vals[:, 0], width, yerr=err, capsize=2,
            label=policy,
        )
    ax.set_xticks(np.arange(len(families)) + width * (len(policies) - 1) / 2, families)
    ax.set_ylabel(f"{ylabel} (95% interval)")
    if metric in ("success", "route_progress", "spl"):
        ax.set_ylim(0, 1)
    ax.set_title("Closed loop on test worlds")
    ax.legend(loc="center left", bbox_to_anchor=(1.01, 0.5), fontsize=8)
    fig.tight_layout()
    save_figure(fig, path)
    return path


def learning_curves(
    runs: Sequence[Path], path: Path, metric: str = "success", x: str = "steps"
) -> Path:
    """Validation ``metric`` against env steps (PPO), optimiser steps (BC) or, with
    ``x="round"``, DAgger rounds (the evaluation ending each) from each run's
    ``evaluations.csv``, one line
    per run, grouped by (family, backbone, mode) with the mean over seeds drawn bold."""
    import csv
    import json

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    groups: dict[str, list[tuple[np.ndarray, np.ndarray]]] = {}
    xlabels: set[str] = set()
    for run in runs:
        record = json.loads((Path(run) / "config.json").read_text())
        with (Path(run) / "evaluations.csv").open() as f:
            rows = list(csv.DictReader(f))
        if x == "round":  # DAgger: the evaluation that ends each round
            if not rows or "round" not in rows[0]:
                raise ValueError(f"{run}/evaluations.csv: no 'round' column (not a BC run)")
            nxt = [r["round"] for r in rows[1:]] + [None]
            rows = [r for r, after in zip(rows, nxt, strict=True) if after != r["round"]]
            xkey = "round"
        else:
            xkey = "timesteps" if rows and "timesteps" in rows[0] else "step"  # PPO / BC
        xs = np.array([float(r[xkey]) for r in rows])
        y = np.array([float(r[metric]) for r in rows])
        recipe = record["recipe"]
        family = recipe.get("family") or record["env"].get("family", "?")
        algo = record["algo"] + ("+dagger" if recipe.get("dagger_rounds") else "")
        label = f"{family}: {algo} {record['backbone']} {recipe['backbone_mode']}"
        xlabels.add({"timesteps": "env steps", "step": "optimiser steps"}.get(xkey, "DAgger round"))
        groups.setdefault(label, []).append((xs, y))
    fig, ax = plt.subplots(figsize=(7, 3.6), dpi=120)
    for i, (label, curves) in enumerate(sorted(groups.items())):
        colour = plt.get_cmap("tab10")(i % 10)
        for xs, y in curves:
            ax.plot(xs, y, color=colour, alpha=0.35, lw=1, marker="o" if x == "round" else None)
        n = min(len(xs) for xs, _ in curves)
        mean = np.mean([y[:n] for _, y in curves], axis=0)
        ax.plot(curves[0][0][:n], mean, color=colour, lw=2, label=f"{label} ({len(curves)} seeds)")
    ax.set_xlabel(" / ".join(sorted(xlabels)) or "steps")
    ax.set_ylabel(f"validation {metric.replace('_', ' ')}")
    ax.set_ylim(-0.02, 1.02)
    ax.legend(fontsize=7, loc="upper left")
    fig.tight_layout()
    save_figure(fig, path)
    return path
