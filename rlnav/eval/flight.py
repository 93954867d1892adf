"""The paper's flight test: roam flights' metrics and the flight table beside the paper's row.

The paper flew its two-stage policy in the untextured willowgarage building until the first
collision and reported the distance flown (264.8 m on average), the distance kept from
obstacles (0.98 m) and the time to predict (38.5 ms, a GTX 980 Ti). rlnav's ``roam`` task in
``building`` worlds flies the same test: up to 1,000 steps (500 m), ended by the first
collision. Per flight, from its episode record and its world:

- ``distance_m``: metres flown before the first collision (the whole flight if none);
- ``hit_limit``: 1 if it flew every step without a collision;
- ``mean_clearance_m`` / ``min_clearance_m``: the robot's edge to the nearest obstacle, after
  each step, averaged / at its least (add the robot's radius, 0.26 m, for its centre);
- ``narrowest_gap_m``: the narrowest free width across the direction of flight that the flight
  passed (doors, corridors; :func:`narrowest_gap`);
- ``coverage_m2``: the area of the distinct 1 m cells it flew through (a flight that circles
  in one room covers little however far it flies).

:func:`flight_rows` gives each policy's means with 95% intervals over test worlds and training
seeds (the bootstrap of every rlnav table), the median distance and the decision latency.
"""

from __future__ import annotations

import csv
import io
import json
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from rlnav.core.files import atomic_write
from rlnav.eval.bootstrap import bootstrap_intervals, mean_of
from rlnav.eval.closed_loop import EpisodeRecord
from rlnav.eval.summary import episode_cells
from rlnav.world.geometry import ray_hit_distances
from rlnav.world.world import World

#: The paper's "Quadrotor simulation flight" row (two-stage policy, willowgarage, untextured).
PAPER_FLIGHT = {"distance_m": 264.8, "clearance_m": 0.98, "latency_ms": 38.5}
SAMPLE_M = 0.03  # spacing of the points a flight is checked at: several inside any wall's door
COVER_CELL_M = 1.0  # side of the cells coverage counts
RAY_CAP_M = 10.0  # a ray that meets nothing counts as this far
METRICS = (
    "distance_m",
    "hit_limit",
    "mean_clearance_m",
    "min_clearance_m",
    "narrowest_gap_m",
    "coverage_m2",
)


def flight_samples(
    trajectory: np.ndarray, spacing: float = SAMPLE_M
) -> tuple[np.ndarray, np.ndarray]:
    """Points every ``spacing`` metres along a trajectory's polyline (N, 2), and the unit
    direction of flight at each (N, 2). A trajectory that does not move gives no points."""
    xy = np.asarray(trajectory, dtype=np.float64).reshape(-1, 2)
    step = np.diff(xy, axis=0)
    length = np.sqrt(step[:, 0] * step[:, 0] + step[:, 1] * step[:, 1])
    moving = length > 1e-9
    points, directions = [], []
    for a, d, n in zip(xy[:-1][moving], step[moving], length[moving], strict=True):
        k = max(1, int(np.ceil(n / spacing)))
        f = (np.arange(k) + 0.5) / k
        points.append(a[None] + f[:, None] * d[None])
        directions.append(np.broadcast_to(d / n, (k, 2)))
    if not points:
        return np.zeros((0, 2)), np.zeros((0, 2))
    return np.concatenate(points), np.concatenate(directions)


def ray_distances(origins: np.ndarray, directions: np.ndarray, edges: np.ndarray) -> np.ndarray:
    """Distance (m) from each origin (N, 2) along its unit direction (N, 2) to the first of
    ``edges`` (E, 4: x0, y0, x1, y1), capped at :data:`RAY_CAP_M`."""
    return np.minimum(ray_hit_distances(origins, directions, edges), RAY_CAP_M)


def narrowest_gap(world: World, trajectory: np.ndarray) -> float:
    """The narrowest free width (m) a flight passed: at points every :data:`SAMPLE_M` along it,
    the distance to the static obstacles to the left plus to the right, across the direction of
    flight; the least of them (:data:`RAY_CAP_M` x 2 for a flight that did not move)."""
    points, directions = flight_samples(trajectory)
    if len(points) == 0:
        return 2 * RAY_CAP_M
    left = np.stack([-directions[:, 1], directions[:, 0]], axis=1)
    widths = ray_distances(points, left, world.edges) + ray_distances(points, -left, world.edges)
    return float(widths.min())


def coverage_m2(trajectory: np.ndarray) -> float:
    """The area (m^2) of the distinct :data:`COVER_CELL_M` cells a flight's path crossed (its
    points after each step, and every :data:`SAMPLE_M` between them)."""
    xy = np.asarray(trajectory, dtype=np.float64).reshape(-1, 2)
    points = np.concatenate([xy, flight_samples(xy)[0]])
    cells = np.unique(np.floor(points / COVER_CELL_M).astype(np.int64), axis=0)
    return float(len(cells)) * COVER_CELL_M**2


def flight_metrics(record: EpisodeRecord, world: World) -> dict[str, float]:
    """One roam flight's numbers (see module doc) from its record and its world."""
    trajectory = np.asarray(record.trajectory, dtype=np.float64)
    return {
        "distance_m": float(record.distance_m),
        "hit_limit": float(record.success and not record.collided),
        "mean_clearance_m": float(record.mean_clearance_m),
        "min_clearance_m": float(record.min_clearance_m),
        "narrowest_gap_m": narrowest_gap(world, trajectory),
        "coverage_m2": coverage_m2(trajectory),
    }


def flight_rows(
    episodes: Sequence[EpisodeRecord], worlds: dict[tuple[str, int], World], n_boot: int = 2000
) -> list[dict[str, Any]]:
    """Per (family, policy), ranked by mean distance: every metric's mean as [estimate, low,
    high] (95%, over worlds and training seeds), the median and longest distance, the least
    clearance and narrowest gap of all its flights, and the median decision latency (ms).
    ``worlds`` maps (family, world seed) to the world each flight flew in."""
    rows = []
    for family, policy in sorted({(e.family, e.policy) for e in episodes}):
        sel = [e for e in episodes if (e.family, e.policy) == (family, policy)]
        tasks = {e.task for e in sel}
        if tasks != {"roam"}:
            raise ValueError(f"{family}/{policy}: flights are roam episodes, got {sorted(tasks)}")
        metrics = {id(e): flight_metrics(e, worlds[(e.family, e.world_seed)]) for e in sel}
        cells = episode_cells(
            f"{family}/roam/{policy}", sel, {k: _lookup(metrics, k) for k in METRICS}
        )
        row: dict[str, Any] = {
            "family": family,
            "policy": policy,
            "algo": sel[0].algo,
            "backbone": sel[0].backbone,
            "flights": len(sel),
            "train_seeds": sorted({e.train_seed for e in sel if e.train_seed >= 0}),
        }
        for name, interval in bootstrap_intervals(
            cells, {k: mean_of(k) for k in METRICS}, n_boot=n_boot
        ).items():
            row[name] = [float(v) for v in interval]
        distances = np.array([metrics[id(e)]["distance_m"] for e in sel])
        row["median_distance_m"] = float(np.median(distances))
        row["longest_m"] = float(distances.max())
        row["least_clearance_m"] = float(min(metrics[id(e)]["min_clearance_m"] for e in sel))
        row["narrowest_passed_m"] = float(min(metrics[id(e)]["narrowest_gap_m"] for e in sel))
        row["latency_ms_median"] = float(np.median(np.concatenate([e.latencies_ms for e in sel])))
        rows.append(row)
    rows.sort(key=lambda r: (r["family"], -r["distance_m"][0], r["policy"]))
    return rows


def _lookup(
    metrics: dict[int, dict[str, float]], name: str
) -> Callable[[EpisodeRecord], float]:
    """An episode -> its ``name`` in ``metrics`` (keyed by the record's id)."""
    return lambda e: metrics[id(e)][name]


def _interval(v: Sequence[float], digits: int) -> str:
    return f"{v[0]:.{digits}f} [{v[1]:.{digits}f}, {v[2]:.{digits}f}]"


def flight_markdown(rows: Sequence[dict[str, Any]]) -> str:
    """The flight table with the paper's row on top (what each column means: module doc)."""
    head = (
        "| policy | flights | distance m (mean) | median m | longest m | flew 500 m | "
        "mean clearance m | least clearance m | narrowest gap passed m | coverage m² | "
        "ms/decision |"
    )
    lines = [head, "|" + "---|" * 11]
    p = PAPER_FLIGHT
    lines.append(
        f"| paper: two-stage, willowgarage | - | {p['distance_m']} | - | - | - | "
        f"{p['clearance_m']} (from obstacles) | - | 0.78 (door) | - | {p['latency_ms']} (GPU) |"
    )
    for r in rows:
        lines.append(
            f"| {r['policy']} | {r['flights']} | {_interval(r['distance_m'], 1)} | "
            f"{r['median_distance_m']:.1f} | {r['longest_m']:.1f} | "
            f"{_interval(r['hit_limit'], 2)} | {_interval(r['mean_clearance_m'], 2)} | "
            f"{r['least_clearance_m']:.2f} | {_interval(r['narrowest_gap_m'], 2)} | "
            f"{_interval(r['coverage_m2'], 0)} | {r['latency_ms_median']:.2f} |"
        )
    return "\n".join(lines) + "\n"


def write_flight_table(out: Path, rows: Sequence[dict[str, Any]]) -> list[Path]:
    """``flight.md``, ``flight.csv`` and ``flight.json`` in ``out`` (each written atomically)."""
    out = Path(out)
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(
        [
            "family",
            "policy",
            "flights",
            *(f"{m}{s}" for m in METRICS for s in ("", "_low", "_high")),
            "median_distance_m",
            "longest_m",
            "least_clearance_m",
            "narrowest_passed_m",
            "latency_ms_median",
        ]
    )
    for r in rows:
        writer.writerow(
            [
                r["family"],
                r["policy"],
                r["flights"],
                *(f"{v:.6g}" for m in METRICS for v in r[m]),
                *(
                    f"{r[k]:.6g}"
                    for k in (
                        "median_distance_m",
                        "longest_m",
                        "least_clearance_m",
                        "narrowest_passed_m",
                        "latency_ms_median",
                    )
                ),
            ]
        )
    paths = [out / "flight.md", out / "flight.csv", out / "flight.json"]
    atomic_write(paths[0], flight_markdown(rows).encode())
    atomic_write(paths[1], buf.getvalue().encode())
    atomic_write(
        paths[2], json.dumps({"paper": PAPER_FLIGHT, "rows": list(rows)}, indent=1).encode()
    )
    return paths


def flights_figure(
    episodes: Sequence[EpisodeRecord], worlds: dict[tuple[str, int], World], path: Path
) -> Path:
    """Top views of the longest and the shortest flight of every policy, over their
    building's map (a circle: the flight flew to the limit; a cross: it ended in a collision)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Polygon

    from rlnav.sim.viz import save_figure

    policies = sorted({e.policy for e in episodes})
    fig, axes = plt.subplots(
        len(policies), 2, figsize=(8.0, 3.4 * len(policies)), dpi=110, squeeze=False
    )
    for row, policy in enumerate(policies):
        sel = sorted((e for e in episodes if e.policy == policy), key=lambda e: e.distance_m)
        for col, (what, e) in enumerate((("longest", sel[-1]), ("shortest", sel[0]))):
            ax = axes[row][col]
            world = worlds[(e.family, e.world_seed)]
            for poly in world.obstacles:
                ax.add_patch(Polygon(poly, closed=True, color="0.3", lw=0))
            xy = np.asarray(e.trajectory)
            ax.plot(xy[:, 0], xy[:, 1], color="tab:red", lw=1.2)
            ax.plot(*xy[0], "o", color="tab:green", ms=4)
            ax.plot(*xy[-1], "x" if e.collided else "o", color="tab:red", ms=6)
            ax.set_aspect("equal")
            ax.autoscale_view()
            ax.set_axis_off()
            ax.set_title(
                f"{policy}: {what}, {e.distance_m:.1f} m (world {e.world_seed})", fontsize=8
            )
    fig.tight_layout()
    save_figure(fig, path)
    return path
