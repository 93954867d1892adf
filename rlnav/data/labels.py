"""The paper's cost label: from a depth image, the primitive with the lowest obstacle-plus-
smoothness cost (Yang et al., section "Create Dataset"; docs/design.md, "Primitives and the cost
label").

Depth image + pinhole intrinsics -> point cloud -> for every sampled point of every primitive the
distance to the nearest obstacle point (scipy's KD-tree: the same distance a distance transform of
the occupied voxels gives) -> one cost per primitive -> argmin. numpy and scipy only: it knows
nothing of the env, so real RGB-D frames are labelled by the same code.

Two cost variants:

``paper`` — the equations as printed, with ``d_max = 3.5 m``::

    J(xi)    = f_obst(xi) + w f_smooth(xi)
    f_obst   = integral_0^1 c_obs(xi(t)) |xi'(t)| dt,   c_obs = max(0, d_max - d)^2
    f_smooth = 1/2 integral_0^1 |xi'(t)|^2 dt            (equal for equal-length paths)

``authors`` (default) — what the authors' released label code (shichaoy/depth_to_pathlabel) does
instead: the obstacle cost is the *mean* of ``c_obs`` over the path's
points with ``d_max = 3.6 m``, a point within 0.1 m of an obstacle is a collision, distances come
from the cloud quantised to 2 cm voxels; each image's obstacle costs are min-normalised to
[0, 1] (minus the image's cheapest, over what is left of the cap d_max^2) with colliding
primitives, past the cap, set to 10 (rlnav's tie-break scales that by 1 + the share of
the path still ahead where it first collides, so that of two colliding paths the one that hits
sooner ranks worse); smoothness is the sum of squared second differences of
the sampled path (an acceleration cost), scaled to about [0, 1]; ``J = obst + 0.6 smooth``. The
smoothness scale is an affine map of the squared second differences fitted to the offsets the
authors' set produces (0.16 for straight, 0.52 for the sharp turns after the 0.6 weight); the
forward turns then get 0.22 (authors: 0.20).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from scipy.spatial import cKDTree

from rlnav.core import libm
from rlnav.sim.primitives import DEFAULT_PRIMITIVES, PrimitiveSet

COLLISION_COST = 10.0  # authors: a normalised obstacle cost for a colliding primitive
# Authors' smoothness after the affine fit (see module doc): straight and sharp-turn values / 0.6.
_SMOOTH_STRAIGHT = 0.16 / 0.6
_SMOOTH_SHARP = 0.52 / 0.6


@dataclass(frozen=True)
class Intrinsics:
    """Pinhole intrinsics in pixels (pixel centres at integer + 0.5 as the renderer uses)."""

    fx: float
    fy: float
    cx: float
    cy: float

    @staticmethod
    def from_matrix(k: np.ndarray) -> Intrinsics:
        """From a 3x3 camera matrix."""
        return Intrinsics(float(k[0, 0]), float(k[1, 1]), float(k[0, 2]), float(k[1, 2]))

    def scaled(self, sx: float, sy: float) -> Intrinsics:
        """For an image resized by ``sx`` horizontally and ``sy`` vertically."""
        return Intrinsics(self.fx * sx, self.fy * sy, self.cx * sx, self.cy * sy)

    def cropped(self, x0: float, y0: float) -> Intrinsics:
        """For an image cropped to start at pixel (x0, y0)."""
        return Intrinsics(self.fx, self.fy, self.cx - x0, self.cy - y0)


@dataclass(frozen=True)
class CostParams:
    """Parameters of the cost label (see module doc).

    Attributes:
        variant: "paper" or "authors".
        d_max: distance (m) beyond which an obstacle costs nothing.
        smooth_weight: w, the weight of the smoothness term.
        collision_distance: (authors) a path point closer than this (m) collides.
        voxel_size: (authors) the cloud is quantised to voxels of this side (m); 0 = raw.
        start_offset: the paths start this far (m) ahead of the camera.
        max_range: depths beyond this (m), zero or NaN are unknown, never obstacles.
        goal_weight: weight of the optional goal term (the ``route`` task): each primitive
            pays ``goal_weight * (angle between its end point and the goal bearing / pi)^2``.
            0 (the default) is the paper's label, untouched.
    """

    variant: Literal["paper", "authors"] = "authors"
    d_max: float = 3.6
    smooth_weight: float = 0.6
    collision_distance: float = 0.1
    voxel_size: float = 0.02
    start_offset: float = 0.1
    max_range: float = 10.0
    goal_weight: float = 0.0

    def __post_init__(self) -> None:
        if self.variant not in ("paper", "authors"):
            raise ValueError(
                f"CostParams: variant {self.variant!r} not known; use 'paper' or 'authors'"
            )
        if self.d_max <= 0 or self.max_range <= 0:
            raise ValueError(
                f"CostParams: d_max ({self.d_max}) and max_range "
                f"({self.max_range}) must be positive"
            )

    @staticmethod
    def paper() -> CostParams:
        """The printed equations, NYU setting d_max = 3.5 m (w = 1; it cannot matter)."""
        return CostParams(
            variant="paper", d_max=3.5, smooth_weight=1.0, collision_distance=0.0, voxel_size=0.0
        )

    @staticmethod
    def authors() -> CostParams:
        """The authors' released code (the default)."""
        return CostParams()

    @staticmethod
    def named(name: str) -> CostParams:
        """``paper`` or ``authors``; anything else is an error listing both."""
        if name == "paper":
            return CostParams.paper()
        if name == "authors":
            return CostParams.authors()
        raise ValueError(f"unknown cost variant {name!r}; known: authors, paper")


@dataclass(frozen=True)
class Labels:
    """Labels of a batch of frames.

    Attributes:
        costs: (N, P) float64 total cost per primitive (lower is better).
        label: (N,) int64 argmin of ``costs``.
        obstacle: (N, P) obstacle term; smooth: (P,) weighted smoothness term.
        min_distance: (N, P) smallest obstacle distance along each path, metres (inf: none).
    """

    costs: np.ndarray
    label: np.ndarray
    obstacle: np.ndarray
    smooth: np.ndarray
    min_distance: np.ndarray


@dataclass
class Labeller:
    """Labels depth images with the paper's cost (see module doc).

    Args:
        intrinsics: the depth camera's pinhole intrinsics (pixels).
        params: the cost variant and its parameters.
        primitives: the primitive set (default: the authors' five).
        n_points: samples per path (the authors use 28).
    """

    intrinsics: Intrinsics
    params: CostParams = field(default_factory=CostParams)
    primitives: PrimitiveSet = DEFAULT_PRIMITIVES
    n_points: int = 28

    def __post_init__(self) -> None:
        pts = self.primitives.sample(self.n_points)  # (P, n, 2) robot frame: x fwd, y left
        # Camera frame (OpenCV): x right = -y_robot, y down = 0 (camera height), z = x + offset.
        self.path_points = np.stack(
            [-pts[..., 1], np.zeros_like(pts[..., 0]), pts[..., 0] + self.params.start_offset],
            axis=-1,
        )  # (P, n, 3)
        flat = self.path_points.reshape(-1, 3)
        self._box_lo, self._box_hi = flat.min(axis=0), flat.max(axis=0)
        seg = np.linalg.norm(np.diff(pts, axis=1), axis=-1)  # (P, n-1)
        # Arc-length weight per point (trapezoid rule) for the paper's line integral.
        w = np.zeros(pts.shape[:2])
        w[:, :-1] += seg / 2
        w[:, 1:] += seg / 2
        self._ds = w
        self.smooth = self._smoothness(pts)  # (P,) weighted

    def _smoothness(self, pts: np.ndarray) -> np.ndarray:
        lengths = np.array([self.primitives.length(k) for k in range(len(self.primitives))])
        if self.params.variant == "paper":
            return self.params.smooth_weight * 0.5 * lengths**2  # |xi'(t)| = L for t in [0, 1]
        raw = (np.diff(pts, 2, axis=1) ** 2).sum(axis=(1, 2))
        ref = DEFAULT_PRIMITIVES.sample(self.n_points)
        sharp = float((np.diff(ref, 2, axis=1) ** 2).sum(axis=(1, 2)).max())
        scaled = _SMOOTH_STRAIGHT + (_SMOOTH_SHARP - _SMOOTH_STRAIGHT) * raw / sharp
        return self.params.smooth_weight * scaled

    def point_cloud(self, depth: np.ndarray) -> np.ndarray:
        """Back-project one (H, W) depth image (m) to (M, 3) camera-frame points.

        Unknown pixels (zero, NaN, beyond ``max_range``) give no point. Points that cannot be
        the nearest to any path point are left out (see the comment inside).
        """
        depth = np.asarray(depth, dtype=np.float64)
        if depth.ndim == 3 and depth.shape[-1] == 1:
            depth = depth[..., 0]
        if depth.ndim != 2:
            raise ValueError(f"depth must be (H, W), got shape {depth.shape}")
        h = depth.shape[0]
        with np.errstate(invalid="ignore"):
            valid = np.isfinite(depth) & (depth > 0) & (depth <= self.params.max_range)
        k = self.intrinsics
        z_key = depth
        if self.params.voxel_size > 0:
            z_key = np.floor(np.where(valid, depth, 0.0) / self.params.voxel_size)
        # The paths lie at camera height (y = 0), so of two pixels in one column with equal depth
        # (equal x and z) only the one nearer the centre row can be a nearest point: drop the
        # other. Exact, and it turns a wall's column of pixels into one point.
        row_y = np.abs(np.arange(h) + 0.5 - k.cy)
        same = (z_key[:-1] == z_key[1:]) & valid[:-1] & valid[1:]  # (H-1, W): row i and i+1
        lower_nearer = (row_y[1:] <= row_y[:-1])[:, None]
        inward = np.zeros_like(valid)
        inward[:-1] |= same & lower_nearer  # drop row i, row i+1 is as near the centre
        inward[1:] |= same & ~lower_nearer  # drop row i+1, row i is nearer
        v, u = np.nonzero(valid & ~inward)
        z = depth[v, u]
        pts = np.stack([(u + 0.5 - k.cx) * z / k.fx, (v + 0.5 - k.cy) * z / k.fy, z], axis=1)
        return pts

    def distances(self, cloud: np.ndarray) -> np.ndarray:
        """Distance (m) from every path point to the nearest cloud point, (P, n); inf if none."""
        if self.params.voxel_size > 0:
            vs = self.params.voxel_size
            cloud = (np.floor(cloud / vs) + 0.5) * vs  # voxel centres (idempotent)
        # Points farther than d_max from the paths' bounding box cannot change any cost.
        gap = np.maximum(np.maximum(self._box_lo - cloud, cloud - self._box_hi), 0.0)
        cloud = cloud[(gap**2).sum(axis=1) < self.params.d_max**2]
        if len(cloud) == 0:
            return np.full(self.path_points.shape[:2], np.inf)
        tree = cKDTree(cloud, leafsize=128, balanced_tree=False, compact_nodes=False)
        d, _ = tree.query(self.path_points.reshape(-1, 3), distance_upper_bound=self.params.d_max)
        return d.reshape(self.path_points.shape[:2])

    def cloud_safety(
        self, cloud: np.ndarray, radius: float, horizon: float = 2.0, step: float = 0.02
    ) -> tuple[np.ndarray, np.ndarray]:
        """(safe (P,), safe within ``horizon`` m (P,)) judged from a camera-frame point cloud.

        The disc of ``radius`` m at camera height, every ``step`` m along each path, must keep
        more than ``radius`` from every point of the cloud (what the frame itself shows: used
        for real RGB-D frames, whose world geometry is unknown).
        """
        n = len(self.primitives)
        if len(cloud) == 0:
            return np.ones(n, bool), np.ones(n, bool)
        tree = cKDTree(cloud, leafsize=128, balanced_tree=False, compact_nodes=False)
        safe, safe_h = np.ones(n, bool), np.ones(n, bool)
        for k in range(n):
            arc = np.arange(0.0, self.primitives.length(k) + 1e-9, step)
            p = self.primitives.pose_at(k, arc)
            pts = np.stack([-p[:, 1], np.zeros(len(arc)), p[:, 0] + self.params.start_offset], 1)
            d, _ = tree.query(pts, distance_upper_bound=radius)
            blocked = d <= radius
            safe[k] = not blocked.any()
            safe_h[k] = not blocked[arc <= horizon].any()
        return safe, safe_h

    def costs_from_distances(self, d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(obstacle term (P,), total cost (P,)) from per-point distances (P, n)."""
        p = self.params
        c_obs = np.maximum(0.0, p.d_max - np.minimum(d, p.d_max)) ** 2
        if p.variant == "paper":
            obstacle = (c_obs * self._ds).sum(axis=1)
        else:
            raw = c_obs.mean(axis=1)
            collides = (d < p.collision_distance).any(axis=1)
            # Min-normalised to [0, 1]: subtract the image's cheapest primitive and divide by
            # the room left under the cap d_max^2 (the dearest a point can cost without
            # colliding), so small differences stay small.
            cap = p.d_max**2
            lo = float(raw[~collides].min()) if (~collides).any() else 0.0
            obstacle = (raw - lo) / max(cap - lo, 1e-12)
            # Colliding primitives cost COLLISION_COST; rlnav's tie-break adds the share of the
            # path left when it first collides, so that the one that collides sooner ranks worse.
            hit = d < p.collision_distance
            first = np.where(hit.any(axis=1), hit.argmax(axis=1), d.shape[1] - 1)
            remaining = 1.0 - first / (d.shape[1] - 1)
            obstacle = np.where(collides, COLLISION_COST * (1.0 + remaining), obstacle)
        return obstacle, obstacle + self.smooth

    def goal_term(self, bearing: np.ndarray) -> np.ndarray:
        """(N, P) goal cost for goal bearings (N,) in radians, left positive (the env's ``goal``
        observation's second value): ``goal_weight * (angle to the primitive's end / pi)^2``."""
        return goal_term(bearing, self.params.goal_weight, self.primitives, self.n_points)

    def label_cloud(self, cloud: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(obstacle (P,), costs (P,), min distance (P,)) for one camera-frame point cloud."""
        d = self.distances(cloud)
        obstacle, costs = self.costs_from_distances(d)
        return obstacle, costs, d.min(axis=1)

    def __call__(self, depth: np.ndarray, goal_bearing: np.ndarray | None = None) -> Labels:
        """Label a batch of depth images, (N, H, W) or (H, W) metres; with ``goal_weight`` > 0
        and ``goal_bearing`` (N,) radians the goal term is added to the costs."""
        depth = np.asarray(depth)
        if depth.ndim == 4 and depth.shape[-1] == 1:
            depth = depth[..., 0]
        batch = depth[None] if depth.ndim == 2 else depth
        if batch.ndim != 3:
            raise ValueError(f"depth must be (N, H, W) or (H, W), got shape {depth.shape}")
        n, n_prims = len(batch), len(self.primitives)
        obstacle = np.empty((n, n_prims))
        costs = np.empty((n, n_prims))
        min_d = np.empty((n, n_prims))
        for i in range(n):
            obstacle[i], costs[i], min_d[i] = self.label_cloud(self.point_cloud(batch[i]))
        if self.params.goal_weight > 0:
            if goal_bearing is None:
                raise ValueError("goal_weight > 0 needs goal_bearing (one bearing per image)")
            costs = costs + self.goal_term(np.atleast_1d(goal_bearing))
        return Labels(
            costs=costs,
            label=costs.argmin(axis=1),
            obstacle=obstacle,
            smooth=self.smooth.copy(),
            min_distance=min_d,
        )


def goal_term(
    bearing: np.ndarray,
    weight: float,
    primitives: PrimitiveSet = DEFAULT_PRIMITIVES,
    n_points: int = 28,
) -> np.ndarray:
    """(N, P) goal cost of each primitive for goal bearings (N,) in radians (left positive):
    ``weight * (angle between the primitive's end point and the bearing / pi)^2``. Mirror
    symmetric: the bearing negated gives the mirrored primitives' costs."""
    ends = primitives.sample(n_points)[:, -1]  # (P, 2) robot frame
    heading = libm.arctan2(ends[:, 1], ends[:, 0])
    diff = np.asarray(bearing, np.float64)[:, None] - heading[None]
    diff = (diff + np.pi) % (2 * np.pi) - np.pi
    return weight * (diff / np.pi) ** 2


def goal_labels(costs: np.ndarray, bearing: np.ndarray, weight: float) -> np.ndarray:
    """Labels (N,) int64 of the route task: argmin of the stored costs (N, P) (the paper's
    label) plus :func:`goal_term` of the goal bearings (N,); weight 0 gives the paper's label."""
    costs = np.asarray(costs, np.float64)
    if weight > 0:
        costs = costs + goal_term(bearing, weight)
    return costs.argmin(axis=1).astype(np.int64)
