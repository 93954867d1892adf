"""Pictures of closed-loop episodes: top-down trajectories and first-person MP4s."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from rlnav.core.files import replacing
from rlnav.eval.closed_loop import EpisodeRecord
from rlnav.sim.viz import save_figure
from rlnav.world.config import load_family
from rlnav.world.families import generate_world

MAX_PANELS = 4  # episodes shown per family


def trajectories_figure(
    episodes: Sequence[EpisodeRecord], path: Path, per_family: int = MAX_PANELS
) -> Path:
    """One row per (family, task), one panel per episode (its world drawn from above), every
    policy's trajectory on it; a circle marks a success, a cross a failure. Policies are drawn
    widest first, each on top of the ones before: two that fly one path show as a thin line
    inside a wide one, not one hiding the other."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Polygon

    groups = sorted({(e.family, e.task) for e in episodes})
    policies = sorted({e.policy for e in episodes})
    colours = {p: plt.get_cmap("tab10")(i % 10) for i, p in enumerate(policies)}
    widths = {p: 1.0 + 3.0 * (len(policies) - 1 - i) / max(1, len(policies) - 1)
              for i, p in enumerate(policies)}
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
            for e in sorted(sel, key=lambda e: policies.index(e.policy)):
                xy = np.asarray(e.trajectory)
                z = 2 + policies.index(e.policy)
                ax.plot(xy[:, 0], xy[:, 1], color=colours[e.policy], lw=widths[e.policy],
                        solid_capstyle="butt", zorder=z)
                ax.plot(*xy[-1], "o" if e.success else "x", color=colours[e.policy],
                        ms=3 + widths[e.policy], zorder=z)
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
        len(families), len(metrics),
        figsize=(4.2 * len(metrics), (0.28 * n_pol + 0.9) * len(families) + 0.3),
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


MAX_EVALUATIONS_BYTES = 64 << 20


def _curve_record(run: Path) -> tuple[dict[str, Any], Any]:
    """A PPO or BC run's record and its recipe, checked as ``rlnav eval`` checks them (types
    and ranges; a backbone that is registered or names ``package.module:Class``)."""
    from rlnav.perception.registry import known_backbones
    from rlnav.runs.recipe import recipe_of_record
    from rlnav.runs.schema import RunError, read_record

    record = read_record(run, finished=False)
    path = run / "config.json"
    from rlnav.algos.registry import get_algo

    if record["algo"] == "supervised":  # its metrics.csv is per epoch, offline
        raise RunError(f"{path}: a {record['algo']} run has no learning curve (PPO or BC)")
    config_class = get_algo(record["algo"]).config_class()
    backbone = record["backbone"]
    if backbone not in known_backbones() and ":" not in backbone:
        raise RunError(f"{path}: key 'backbone' = {backbone[:80]!r} is not a known backbone "
                       f"({', '.join(known_backbones())}) or package.module:Class")
    return record, recipe_of_record(config_class, record, path)


def read_evaluations(path: Path) -> list[dict[str, float]]:
    """The rows of a run's ``evaluations.csv`` (a header, then one evaluation per line), every
    cell a number (NaN allowed: PPO's reward before a first episode; the plotted columns are
    checked finite by the plot); a ValueError names the file, the line and the column."""
    import csv

    if not path.is_file() or path.is_symlink():
        raise ValueError(f"{path}: no such file (is it a PPO or BC run?)")
    if path.stat().st_size > MAX_EVALUATIONS_BYTES:
        raise ValueError(f"{path}: larger than {MAX_EVALUATIONS_BYTES:,} bytes")
    try:
        text = path.read_bytes().decode("utf-8")
    except UnicodeDecodeError:
        raise ValueError(f"{path}: not UTF-8 text (expected a CSV file)") from None
    reader = csv.reader(text.splitlines())
    header = next(reader, None)
    if not header or len(set(header)) != len(header):
        raise ValueError(f"{path}: expected a header of distinct column names")
    rows = []
    for line, cells in enumerate(reader, start=2):
        if len(cells) != len(header):
            raise ValueError(f"{path}: line {line} has {len(cells)} cells; the header has "
                             f"{len(header)}")
        row = {}
        for name, cell in zip(header, cells, strict=True):
            try:
                row[name] = float(cell)
            except ValueError:
                raise ValueError(f"{path}: line {line}, column {name!r} = {cell[:40]!r}; "
                                 "expected a number") from None
        rows.append(row)
    return rows


def _finite_column(path: Path, rows: list[dict[str, float]], name: str) -> np.ndarray:
    """Column ``name`` of ``rows`` (from :func:`read_evaluations`), every value finite."""
    import math

    if rows and name not in rows[0]:
        raise ValueError(f"{path}: no {name!r} column")
    bad = next((i for i, r in enumerate(rows) if not math.isfinite(r[name])), None)
    if bad is not None:
        raise ValueError(f"{path}: line {bad + 2}, column {name!r} is not a finite number")
    return np.array([r[name] for r in rows])


def learning_curves(
    runs: Sequence[Path], path: Path, metric: str = "success", x: str = "steps"
) -> Path:
    """Validation ``metric`` against env steps (PPO), optimiser steps (BC) or, with
    ``x="round"``, DAgger rounds (the evaluation ending each) from each run's
    ``evaluations.csv``, one line
    per run, grouped by (family, backbone, mode) with the mean over seeds drawn bold."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    groups: dict[str, list[tuple[np.ndarray, np.ndarray]]] = {}
    xlabels: set[str] = set()
    for run in runs:
        record, recipe = _curve_record(Path(run))
        rows = read_evaluations(Path(run) / "evaluations.csv")
        if not rows:
            raise ValueError(f"{run}/evaluations.csv: no evaluation yet (a header only)")
        if x == "round":  # DAgger: the evaluation that ends each round
            if not rows or "round" not in rows[0]:
                raise ValueError(f"{run}/evaluations.csv: no 'round' column (not a BC run)")
            nxt = [r["round"] for r in rows[1:]] + [None]
            rows = [r for r, after in zip(rows, nxt, strict=True) if after != r["round"]]
            xkey = "round"
        else:
            xkey = "timesteps" if rows and "timesteps" in rows[0] else "step"  # PPO / BC
        xs = _finite_column(Path(run) / "evaluations.csv", rows, xkey)
        y = _finite_column(Path(run) / "evaluations.csv", rows, metric)
        algo = record["algo"] + ("+dagger" if getattr(recipe, "dagger_rounds", 0) else "")
        env = record.get("env")
        family = getattr(recipe, "family", None) or (env.get("family") if isinstance(env, dict)
                                                     else None)
        if not isinstance(family, str):
            raise ValueError(f"{run}/config.json: key 'env.family' = {family!r}; expected a name")
        label = f"{family[:40]}: {algo} {record['backbone']} {recipe.backbone_mode}"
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
