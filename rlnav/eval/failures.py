"""Where and why episodes fail: each failed episode's cause, from its record and its world.

A collision's cause is what the robot touched, found from the world (generated again from the
episode's family and seed) and the episode's last position, where the flight stopped at the
contact: the nearest static obstacle and the nearest point on it. A wall touched at a corner
that juts into free space (free on more than half of a small circle around it: a door frame,
an alcove's opening, a wall's end) is a ``wall corner``, else a ``wall face`` (the inside
corner where two walls meet is one); furniture is a ``box`` (four sides) or a
``pillar`` (a many-sided polygon); nothing static within reach means a ``moving obstacle``.
An episode that ended without a collision and without success ran out of steps: ``lost route``
where the robot had left the route by then (its last position more than
:data:`LOST_OFF_ROUTE_M` from the route, or its arc length along the route, tracked as the env
tracks it, at least :data:`LOST_BACK_M` short of the farthest it had reached: it turned back),
else ``timeout`` (still on the route, too slow or dithering).
"""

from __future__ import annotations

import json
import math
from collections import Counter
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from rlnav.core.files import atomic_write
from rlnav.eval.closed_loop import EpisodeRecord
from rlnav.world.appearance import WALL_MATERIAL
from rlnav.world.config import load_family
from rlnav.world.families import generate_world
from rlnav.world.geometry import point_in_polygon, point_segment_distance
from rlnav.world.world import ROBOT_RADIUS_M, World

CAUSES = (
    "wall face", "wall corner", "box", "pillar", "moving obstacle", "lost route", "timeout",
)
CORNER_M = 0.03  # the nearest point this close to a polygon's vertex touches the corner
REACH_M = 0.10  # a static obstacle farther than the robot's radius plus this was not touched
LOST_OFF_ROUTE_M = 1.5  # a timed-out robot farther than this from the route had left it
LOST_BACK_M = 2.0  # ... as had one this far behind the farthest arc length it had reached


def collision_cause(world: World, x: float, y: float) -> str:
    """What a robot whose flight stopped at (x, y) m touched (see module doc)."""
    edges = world.edges
    if not len(edges):
        return "moving obstacle"
    p = np.array([x, y])
    a, b = edges[:, :2], edges[:, 2:]
    distance = point_segment_distance(p, a, b)
    k = int(np.argmin(distance))  # the first of equals: polygons and edges in world order
    if float(distance[k]) > ROBOT_RADIUS_M + REACH_M:
        return "moving obstacle"
    i = int(np.repeat(np.arange(len(world.obstacles)), [len(q) for q in world.obstacles])[k])
    poly = world.obstacles[i]
    if int(world.materials[i]) != WALL_MATERIAL:
        return "box" if len(poly) == 4 else "pillar"
    # the nearest point on that edge, in plain floats (np.dot would call BLAS)
    ax, ay, bx, by = (float(v) for v in edges[k])
    ex, ey = bx - ax, by - ay
    lam = min(1.0, max(0.0, ((x - ax) * ex + (y - ay) * ey) / max(ex * ex + ey * ey, 1e-18)))
    qx, qy = ax + lam * ex, ay + lam * ey
    for v in poly:
        vx, vy = float(v[0]), float(v[1])
        if math.hypot(qx - vx, qy - vy) <= CORNER_M:
            return "wall corner" if _free_share(world, vx, vy) > 0.6 else "wall face"
    return "wall face"


def _free_share(world: World, x: float, y: float, radius: float = 0.02, n: int = 24) -> float:
    """The share of a small circle around (x, y) outside every obstacle: about 3/4 at a corner
    the robot can hit from two sides (a door frame, an opening's edge), 1/2 on a face, 1/4 in
    the inside corner where two walls meet."""
    free = 0
    for k in range(n):
        t = 2.0 * math.pi * (k + 0.5) / n
        q = np.array([x + radius * math.cos(t), y + radius * math.sin(t)])
        free += not any(point_in_polygon(q, poly) for poly in world.obstacles)
    return free / n


def left_route(world: World, trajectory: Sequence[Sequence[float]]) -> bool:
    """Whether a flight's positions (x, y) m, one per decision, end off the route (see module
    doc). The arc length is the env's: each position projected near the one before."""
    if not trajectory:
        return False
    route = world.route
    s, _ = route.project(np.asarray(trajectory[0][:2], float), s_hint=0.0)
    farthest, off = s, 0.0
    for point in trajectory[1:]:
        s, off = route.project(np.asarray(point[:2], float), s_hint=s)
        farthest = max(farthest, s)
    return off > LOST_OFF_ROUTE_M or s <= farthest - LOST_BACK_M


def episode_cause(record: EpisodeRecord, world: World | None = None) -> str | None:
    """The cause of a failed episode (one of :data:`CAUSES`), None for a success."""
    if record.success:
        return None
    if not record.trajectory:  # no position recorded (older files)
        return "wall face" if record.collided else "timeout"
    world = world or generate_world(load_family(record.family), record.world_seed)
    if not record.collided:
        return "lost route" if left_route(world, record.trajectory) else "timeout"
    x, y = record.trajectory[-1][:2]
    return collision_cause(world, float(x), float(y))


def failure_rows(
    episodes: Sequence[EpisodeRecord], world_of: Callable[[str, int], World] | None = None
) -> list[dict[str, Any]]:
    """Per (family, policy): episodes, failures, each cause's count, the route progress at which
    failures happened (mean) and, by cause, each failure's route progress; policies in the
    order first seen. ``world_of(family,
    seed)`` gives an episode's world (default: generated from the family file)."""
    world_of = world_of or (lambda family, seed: generate_world(load_family(family), seed))
    worlds: dict[tuple[str, int], World] = {}
    groups: dict[tuple[str, str], list[tuple[EpisodeRecord, str | None]]] = {}
    for e in episodes:
        cause = None
        if not e.success:
            key = (e.family, e.world_seed)
            if key not in worlds:
                worlds[key] = world_of(e.family, e.world_seed)
            cause = episode_cause(e, worlds.get(key))
        groups.setdefault((e.family, e.policy), []).append((e, cause))
    rows = []
    for (family, policy), members in groups.items():
        failed = [(e, c) for e, c in members if c is not None]
        counts = Counter(c for _, c in failed)
        rows.append({
            "family": family,
            "policy": policy,
            "episodes": len(members),
            "failures": len(failed),
            "causes": {c: counts.get(c, 0) for c in CAUSES},
            "progress_at_failure": (
                sum(e.route_progress for e, _ in failed) / len(failed) if failed else None
            ),
            # where along the route each failure happened, by cause (the figure's histogram)
            "progress_by_cause": {
                c: [round(e.route_progress, 3) for e, k in failed if k == c]
                for c in CAUSES if counts.get(c)
            },
        })
    return rows


def write_failures(episodes: Sequence[EpisodeRecord], out: Path) -> dict[str, Path]:
    """``failures.json``, ``failures.md`` and ``failures.png`` (each policy's failures by cause,
    per family) in ``out``."""
    rows = failure_rows(episodes)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    atomic_write(out / "failures.json", json.dumps(rows, indent=2).encode())
    lines = [
        "| family | policy | failures | " + " | ".join(CAUSES) + " | progress at failure |",
        "|---|---|---|" + "---|" * len(CAUSES) + "---|",
    ]
    for r in rows:
        share = f"{r['failures']}/{r['episodes']}"
        progress = "-" if r["progress_at_failure"] is None else f"{r['progress_at_failure']:.2f}"
        lines.append(
            f"| {r['family']} | {r['policy']} | {share} | "
            + " | ".join(str(r["causes"][c]) for c in CAUSES)
            + f" | {progress} |"
        )
    atomic_write(out / "failures.md", ("\n".join(lines) + "\n").encode())
    return {"json": out / "failures.json", "md": out / "failures.md",
            "png": failures_figure(rows, out / "failures.png")}


def failures_figure(rows: Sequence[dict[str, Any]], path: Path) -> Path:
    """One column per family: each policy's share of episodes failed, by cause (stacked), and
    below, where along the route the learned policies' failures happened (the references
    left out), by cause (a stacked histogram of route progress)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from rlnav.sim.viz import save_figure

    families = list(dict.fromkeys(r["family"] for r in rows))
    from rlnav.agents import REFERENCE_NAMES

    fig, axes = plt.subplots(
        2, len(families), figsize=(4.6 * len(families), 6.8), squeeze=False, sharey="row",
        height_ratios=(3, 2),
    )
    colours = plt.get_cmap("tab10")
    bins = np.linspace(0.0, 1.0, 11)
    for ax, below, family in zip(axes[0], axes[1], families, strict=True):
        sel = [r for r in rows if r["family"] == family]
        bottom = [0.0] * len(sel)
        for k, cause in enumerate(CAUSES):
            share = [r["causes"][cause] / r["episodes"] for r in sel]
            ax.bar(range(len(sel)), share, bottom=bottom, color=colours(k), label=cause)
            bottom = [b + s for b, s in zip(bottom, share, strict=True)]
        ax.set_xticks(range(len(sel)), [r["policy"] for r in sel], rotation=60, ha="right",
                      fontsize=7)
        ax.set_title(family, fontsize=9)
        ax.set_ylim(0, 1)
        learned = [r for r in sel if r["policy"] not in REFERENCE_NAMES]
        stacks = [
            [p for r in learned for p in r.get("progress_by_cause", {}).get(cause, [])]
            for cause in CAUSES
        ]
        below.hist(stacks, bins=bins, stacked=True, color=[colours(k) for k in range(len(CAUSES))])
        below.set_xlabel("route progress at the failure (learned policies)", fontsize=8)
    axes[0][0].set_ylabel("share of episodes failed")
    axes[1][0].set_ylabel("failed episodes")
    handles, labels = axes[0][0].get_legend_handles_labels()
    ncol = min(len(CAUSES), 3 * len(families))  # one family's panel holds three names a row
    fig.legend(handles, labels, loc="upper center", ncol=ncol, fontsize=8)
    fig.tight_layout(rect=(0, 0, 1, 1 - 0.3 * -(-len(CAUSES) // ncol) / 6.8))
    return save_figure(fig, path)
