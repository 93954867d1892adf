"""A route: the centreline of free space from a start to an end, with arc length s."""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field

import numpy as np

from rlnav.core.libm import apply_2x2

GOAL_AHEAD_M = 2.0  # the goal points at the route this far ahead of the robot's projection
GOAL_MAX_M = 20.0  # upper bound of the goal distance


@dataclass(frozen=True)
class Route:
    """A polyline centreline through free space.

    Attributes:
        points: vertices (M, 2) in metres, start first, end last.
    """

    points: np.ndarray
    cumulative: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        pts = np.asarray(self.points, dtype=np.float64)
        if pts.ndim != 2 or pts.shape[1] != 2 or len(pts) < 2:
            raise ValueError(f"Route: points must have shape (M>=2, 2), got {pts.shape}")
        seg = np.linalg.norm(np.diff(pts, axis=0), axis=1)
        object.__setattr__(self, "points", pts)
        object.__setattr__(self, "cumulative", np.concatenate([[0.0], np.cumsum(seg)]))

    @property
    def length(self) -> float:
        """Total arc length in metres."""
        return float(self.cumulative[-1])

    def point_at(self, s: float | np.ndarray) -> np.ndarray:
        """Position (..., 2) at arc length ``s`` (m), clipped to the route."""
        s_arr = np.clip(np.asarray(s, dtype=np.float64), 0.0, self.length)
        x = np.interp(s_arr, self.cumulative, self.points[:, 0])
        y = np.interp(s_arr, self.cumulative, self.points[:, 1])
        return np.stack([x, y], axis=-1)

    def heading_at(self, s: float) -> float:
        """Direction (rad) of the route's segment at arc length ``s``."""
        i = int(
            np.clip(np.searchsorted(self.cumulative, s, side="right") - 1, 0, len(self.points) - 2)
        )
        d = self.points[i + 1] - self.points[i]
        return math.atan2(float(d[1]), float(d[0]))

    def project(
        self, p: np.ndarray, s_hint: float | None = None, window: tuple[float, float] = (-2.0, 3.0)
    ) -> tuple[float, float]:
        """Arc length of the closest route point to ``p`` and the distance to it (m).

        With ``s_hint`` only segments overlapping ``[s_hint + window[0], s_hint + window[1]]``
        are searched, so the projection cannot jump to a part of the route behind a wall.
        """
        # Plain floats: a route has a few segments, and numpy's per-call overhead was most of a
        # step's projection. The operations are the vectorised formula's, in the same order.
        px, py = float(p[0]), float(p[1])
        segments = self._segments
        candidates = range(len(segments))
        if s_hint is not None:
            lo, hi = s_hint + window[0], s_hint + window[1]
            inside = [j for j, seg in enumerate(segments) if not (seg[5] < lo or seg[4] > hi)]
            if inside:
                candidates = inside  # type: ignore[assignment]
        best, best_j, best_lam = math.inf, -1, 0.0
        for j in candidates:
            ax, ay, abx, aby, _, _, len2 = segments[j]
            lam = min(1.0, max(0.0, ((px - ax) * abx + (py - ay) * aby) / len2))
            dx, dy = ax + lam * abx - px, ay + lam * aby - py
            d = math.sqrt(dx * dx + dy * dy)
            if d < best or best_j < 0:
                best, best_j, best_lam = d, j, lam
        seg = segments[best_j]
        return float(seg[4] + best_lam * math.sqrt(seg[6])), best

    @functools.cached_property
    def _segments(self) -> list[tuple[float, float, float, float, float, float, float]]:
        """Per segment: start x, y; direction x, y; arc length at start and end; squared
        length (at least 1e-12)."""
        a, b = self.points[:-1], self.points[1:]
        ab = b - a
        len2 = np.maximum((ab**2).sum(1), 1e-12)
        return list(
            zip(
                a[:, 0].tolist(),
                a[:, 1].tolist(),
                ab[:, 0].tolist(),
                ab[:, 1].tolist(),
                self.cumulative[:-1].tolist(),
                self.cumulative[1:].tolist(),
                len2.tolist(),
                strict=True,
            )
        )

    def project_many(
        self, p: np.ndarray, s_hint: float, window: tuple[float, float] = (-2.0, 3.0)
    ) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`project` for many points (N, 2) with one ``s_hint``: arc lengths and
        distances, each (N,)."""
        a, b = self.points[:-1], self.points[1:]
        lo, hi = s_hint + window[0], s_hint + window[1]
        keep = ~((self.cumulative[1:] < lo) | (self.cumulative[:-1] > hi))
        if not keep.any():
            keep[:] = True
        a, b, start = a[keep], b[keep], self.cumulative[:-1][keep]
        ab = b - a
        seg_len2 = np.maximum((ab**2).sum(1), 1e-12)
        rel = p[:, None, :] - a[None]
        lam = np.clip((rel * ab[None]).sum(-1) / seg_len2, 0.0, 1.0)  # (N, M)
        dist = np.linalg.norm(rel - lam[..., None] * ab[None], axis=-1)
        i = np.argmin(dist, axis=1)
        rows = np.arange(len(p))
        return start[i] + lam[rows, i] * np.sqrt(seg_len2[i]), dist[rows, i]

    def transformed(self, matrix: np.ndarray, offset: np.ndarray) -> Route:
        """The route under p -> matrix @ p + offset."""
        return Route(apply_2x2(self.points, matrix.T) + offset)


def goal_vector(route: Route, s: float, pose: np.ndarray) -> np.ndarray:
    """The ``goal`` observation: (distance m, bearing rad, left positive) from ``pose`` = (x, y,
    heading) to the route point ``GOAL_AHEAD_M`` beyond arc length ``s`` (the robot's projection
    on the route), float32 (2,); the distance is capped at ``GOAL_MAX_M``."""
    x, y, heading = (float(v) for v in pose[:3])
    target = route.point_at(s + GOAL_AHEAD_M)
    dx, dy = float(target[0] - x), float(target[1] - y)
    bearing = math.atan2(dy, dx) - heading
    bearing = (bearing + math.pi) % (2 * math.pi) - math.pi
    return np.array([min(math.hypot(dx, dy), GOAL_MAX_M), bearing], np.float32)
