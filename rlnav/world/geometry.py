"""Small vectorised 2-D geometry helpers (metres)."""

from __future__ import annotations

import math

import numba
import numpy as np

from rlnav.core.libm import dot2, norm2


def point_segment_distance(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Distance from points ``p`` (..., 2) to segments ``a``-``b`` (..., 2), broadcast."""
    ab = b - a
    lam = np.clip(((p - a) * ab).sum(-1) / np.maximum((ab * ab).sum(-1), 1e-18), 0.0, 1.0)
    return np.linalg.norm(a + lam[..., None] * ab - p, axis=-1)


def segments_intersect(a: np.ndarray, b: np.ndarray, c: np.ndarray, d: np.ndarray) -> np.ndarray:
    """Whether segments a-b and c-d cross (broadcast over leading axes)."""

    def cross(o: np.ndarray, p: np.ndarray, q: np.ndarray) -> np.ndarray:
        return (p[..., 0] - o[..., 0]) * (q[..., 1] - o[..., 1]) - (p[..., 1] - o[..., 1]) * (
            q[..., 0] - o[..., 0]
        )

    d1, d2 = cross(c, d, a), cross(c, d, b)
    d3, d4 = cross(a, b, c), cross(a, b, d)
    return (d1 * d2 < 0) & (d3 * d4 < 0)


def segment_set_distance(p: np.ndarray, q: np.ndarray) -> float:
    """Smallest distance between two sets of segments, rows (ax, ay, bx, by): (N, 4), (M, 4)."""
    pa, pb = p[:, None, :2], p[:, None, 2:]
    qa, qb = q[None, :, :2], q[None, :, 2:]
    if segments_intersect(pa, pb, qa, qb).any():
        return 0.0
    return float(
        min(
            point_segment_distance(pa, qa, qb).min(),
            point_segment_distance(pb, qa, qb).min(),
            point_segment_distance(qa, pa, pb).min(),
            point_segment_distance(qb, pa, pb).min(),
        )
    )


def ray_hit_distances(
    origins: np.ndarray, directions: np.ndarray, edges: np.ndarray, from_origin: bool = True
) -> np.ndarray:
    """Distance (m) from each origin (N, 2) along its unit direction (N, 2) to the first of
    ``edges`` (E, 4: ax, ay, bx, by), inf where a ray meets none. A hit at the origin itself
    counts unless ``from_origin`` is False; a ray parallel to an edge does not meet it."""
    out = np.full(len(origins), np.inf)
    if not len(edges):
        return out
    a, e = edges[None, :, :2], edges[None, :, 2:] - edges[None, :, :2]
    for start in range(0, len(origins), 512):  # (512, E) at a time
        o = origins[start : start + 512, None, :]
        d = directions[start : start + 512, None, :]
        denom = d[..., 0] * e[..., 1] - d[..., 1] * e[..., 0]
        w = a - o
        with np.errstate(divide="ignore", invalid="ignore"):
            t = (w[..., 0] * e[..., 1] - w[..., 1] * e[..., 0]) / denom
            lam = (w[..., 0] * d[..., 1] - w[..., 1] * d[..., 0]) / denom
        ahead = t >= 0 if from_origin else t > 0
        hit = (np.abs(denom) > 1e-12) & ahead & (lam >= 0) & (lam <= 1)
        out[start : start + 512] = np.where(hit, t, np.inf).min(axis=1)
    return out


def polygon_edges(poly: np.ndarray) -> np.ndarray:
    """Edges of a closed polygon (k, 2) as rows (ax, ay, bx, by), (k, 4)."""
    return np.concatenate([poly, np.concatenate([poly[1:], poly[:1]])], axis=1)


def polyline_edges(points: np.ndarray) -> np.ndarray:
    """Edges of an open polyline (m, 2) as rows (ax, ay, bx, by), (m - 1, 4)."""
    return np.concatenate([points[:-1], points[1:]], axis=1)


def point_in_polygon(p: np.ndarray, poly: np.ndarray) -> bool:
    """Whether point ``p`` (2,) lies inside the convex counter-clockwise polygon ``poly``."""
    e = np.concatenate([poly[1:], poly[:1]]) - poly
    w = p - poly
    return bool(((e[:, 0] * w[:, 1] - e[:, 1] * w[:, 0]) >= 0).all())


def polygon_route_distance(poly: np.ndarray, route_points: np.ndarray) -> float:
    """Distance from a convex polygon to a polyline (0 if they touch or the route is inside)."""
    if point_in_polygon(route_points[0], poly):
        return 0.0
    return segment_set_distance(polygon_edges(poly), polyline_edges(route_points))


def polygon_route_distance_small(poly: np.ndarray, route: np.ndarray) -> float:
    """:func:`polygon_route_distance` for one small polygon (k, 2) and polyline (m, 2), compiled:
    the same float operations in the same order, so the same result, without numpy's per-call
    overhead."""
    return float(_polygon_route_distance(poly, route))


@numba.njit(cache=True, nogil=True)
def polygon_inside_rect(poly: np.ndarray, x0: float, x1: float, y0: float, y1: float) -> bool:
    """Whether every vertex of ``poly`` (k, 2) lies strictly inside x0 < x < x1, y0 < y < y1
    (compiled; callable from Python and from compiled code)."""
    for i in range(poly.shape[0]):
        x, y = poly[i, 0], poly[i, 1]
        if not (x > x0 and x < x1 and y > y0 and y < y1):
            return False
    return True


@numba.njit(cache=True, nogil=True)
def _point_segment(px: float, py: float, ax: float, ay: float, bx: float, by: float) -> float:
    # point_segment_distance for one point and segment: the same float operations
    ex, ey = bx - ax, by - ay
    lam = ((px - ax) * ex + (py - ay) * ey) / max(ex * ex + ey * ey, 1e-18)
    lam = min(1.0, max(0.0, lam))
    dx, dy = ax + lam * ex - px, ay + lam * ey - py
    return math.sqrt(dx * dx + dy * dy)


@numba.njit(cache=True, nogil=True)
def _cross(ox: float, oy: float, px: float, py: float, qx: float, qy: float) -> float:
    return (px - ox) * (qy - oy) - (py - oy) * (qx - ox)


@numba.njit(cache=True, nogil=True)
def _polygon_route_distance(pts: np.ndarray, route: np.ndarray) -> float:
    k, m = pts.shape[0], route.shape[0]
    rx, ry = route[0, 0], route[0, 1]
    inside = True
    for i in range(k):
        j = (i + 1) % k
        ax, ay, bx, by = pts[i, 0], pts[i, 1], pts[j, 0], pts[j, 1]
        if (bx - ax) * (ry - ay) - (by - ay) * (rx - ax) < 0:
            inside = False
            break
    if inside:
        return 0.0
    for i in range(k):
        ax, ay, bx, by = pts[i, 0], pts[i, 1], pts[(i + 1) % k, 0], pts[(i + 1) % k, 1]
        for j in range(m - 1):
            cx, cy, dx, dy = route[j, 0], route[j, 1], route[j + 1, 0], route[j + 1, 1]
            d1, d2 = _cross(cx, cy, dx, dy, ax, ay), _cross(cx, cy, dx, dy, bx, by)
            d3, d4 = _cross(ax, ay, bx, by, cx, cy), _cross(ax, ay, bx, by, dx, dy)
            if d1 * d2 < 0 and d3 * d4 < 0:
                return 0.0
    best = math.inf
    for i in range(k):
        ax, ay, bx, by = pts[i, 0], pts[i, 1], pts[(i + 1) % k, 0], pts[(i + 1) % k, 1]
        for j in range(m - 1):
            cx, cy, dx, dy = route[j, 0], route[j, 1], route[j + 1, 0], route[j + 1, 1]
            best = min(
                best,
                _point_segment(ax, ay, cx, cy, dx, dy),
                _point_segment(bx, by, cx, cy, dx, dy),
                _point_segment(cx, cy, ax, ay, bx, by),
                _point_segment(dx, dy, ax, ay, bx, by),
            )
    return best


@numba.njit(cache=True, nogil=True)
def polygon_clear_of_route(pts: np.ndarray, route: np.ndarray, clearance: float) -> bool:
    """Whether the convex polygon ``pts`` (k, 2) lies at least ``clearance`` m from the polyline
    ``route`` (m, 2), decided by cheap bounds where they suffice: the polygon lies within its
    circumradius of its vertex centroid, and the centroid lies inside it, so the centroid's
    distance to the route bounds the polygon's from above, and that distance minus the
    circumradius bounds it from below; the exact distance settles the rest. Compiled:
    rejection sampling asks it for every candidate, on a few vertices each."""
    k = pts.shape[0]
    cx = 0.0
    cy = 0.0
    for i in range(k):
        cx += pts[i, 0]
        cy += pts[i, 1]
    cx /= k
    cy /= k
    reach = 0.0
    for i in range(k):
        reach = max(reach, math.hypot(pts[i, 0] - cx, pts[i, 1] - cy))
    d_centre = math.inf
    for j in range(route.shape[0] - 1):
        ax, ay = route[j, 0], route[j, 1]
        ex, ey = route[j + 1, 0] - ax, route[j + 1, 1] - ay
        lam = ((cx - ax) * ex + (cy - ay) * ey) / max(ex * ex + ey * ey, 1e-18)
        lam = min(1.0, max(0.0, lam))
        d_centre = min(d_centre, math.hypot(ax + lam * ex - cx, ay + lam * ey - cy))
    slack = 1e-9  # leave the borderline to the exact test
    if d_centre < clearance - slack:
        return False
    if d_centre - reach > clearance + slack:
        return True
    return _polygon_route_distance(pts, route) >= clearance


def offset_polyline(points: np.ndarray, offset: float) -> np.ndarray:
    """The polyline shifted ``offset`` m to its left (negative: right), with mitred joins."""
    d = np.diff(points, axis=0)
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    n = np.stack([-d[:, 1], d[:, 0]], axis=1)  # left normals per segment
    out = np.empty_like(points)
    out[0] = points[0] + offset * n[0]
    out[-1] = points[-1] + offset * n[-1]
    for i in range(1, len(points) - 1):
        m = n[i - 1] + n[i]
        m /= norm2(m)
        out[i] = points[i] + offset * m / dot2(m, n[i])
    return out
