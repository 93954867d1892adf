"""A route: the centreline of free space from a start to an end, with arc length s."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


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
        return float(np.arctan2(d[1], d[0]))

    def project(
        self, p: np.ndarray, s_hint: float | None = None, window: tuple[float, float] = (-2.0, 3.0)
    ) -> tuple[float, float]:
        """Arc length of the closest route point to ``p`` and the distance to it (m).

        With ``s_hint`` only segments overlapping ``[s_hint + window[0], s_hint + window[1]]``
        are searched, so the projection cannot jump to a part of the route behind a wall.
        """
        a, b = self.points[:-1], self.points[1:]
        ab = b - a
        seg_len2 = np.maximum((ab**2).sum(1), 1e-12)
        lam = np.clip(((p - a) * ab).sum(1) / seg_len2, 0.0, 1.0)
        dist = np.linalg.norm(a + lam[:, None] * ab - p, axis=1)
        if s_hint is not None:
            lo, hi = s_hint + window[0], s_hint + window[1]
            outside = (self.cumulative[1:] < lo) | (self.cumulative[:-1] > hi)
            if not outside.all():
                dist = np.where(outside, np.inf, dist)
        i = int(np.argmin(dist))
        return float(self.cumulative[i] + lam[i] * np.sqrt(seg_len2[i])), float(dist[i])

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
        return Route(self.points @ matrix.T + offset)
