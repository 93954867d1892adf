"""Ground truth from a world's geometry rather than from a depth image.

``primitive_safety``: does each primitive's swept robot disc stay clear of every static obstacle
(``safe``), and its first 2 m (``safe@2m``, the paper's 95.55% figure)?

``visible_cloud`` / ``world_cloud``: point clouds of the true geometry, in the camera frame, for
checking the renderer and the back-projection against the labeller (inside the camera's view) and
for measuring what the camera cannot see (the whole geometry).
"""

from __future__ import annotations

import math

import numpy as np

from rlnav.core.libm import apply_2x2, norm2
from rlnav.sim.camera import CameraSpec
from rlnav.sim.physics import Simulator
from rlnav.sim.primitives import PrimitiveSet
from rlnav.world.geometry import point_in_polygon, point_segment_distance
from rlnav.world.world import ROBOT_RADIUS_M, World

SAFE_HORIZON_M = 2.0  # safe@2m looks at the first 2 m of a primitive
SWEEP_STEP_M = 0.02  # spacing of the disc centres checked along a primitive


def primitive_safety(
    world: World, pose: np.ndarray, primitives: PrimitiveSet, radius: float = ROBOT_RADIUS_M
) -> tuple[np.ndarray, np.ndarray]:
    """(safe (P,) bool, safe@2m (P,) bool) for the primitives flown from ``pose``.

    A primitive is safe when the robot disc centred at every point along it (every 2 cm) clears
    every static obstacle edge by more than ``radius`` and never lies inside an obstacle.
    """
    edges = world.edges
    # Only edges within reach of any primitive (their length plus the radius) can matter.
    reach = max(primitives.length(k) for k in range(len(primitives))) + radius + 0.1
    near = point_segment_distance(pose[:2], edges[:, :2], edges[:, 2:]) < reach
    edges = edges[near] if near.any() else edges[:1]
    c, s = math.cos(pose[2]), math.sin(pose[2])
    safe = np.zeros(len(primitives), dtype=bool)
    safe2 = np.zeros(len(primitives), dtype=bool)
    for k in range(len(primitives)):
        length = primitives.length(k)
        arc = np.arange(0.0, length + 1e-9, SWEEP_STEP_M)
        local = primitives.pose_at(k, arc)[:, :2]
        pts = pose[:2] + apply_2x2(local, np.array([[c, s], [-s, c]]))
        d = point_segment_distance(pts[:, None], edges[None, :, :2], edges[None, :, 2:]).min(1)
        clear = d > radius
        if clear[0] and any(point_in_polygon(pts[0], poly) for poly in world.obstacles):
            clear[:] = False
        blocked = np.nonzero(~clear)[0]
        first = arc[blocked[0]] if len(blocked) else np.inf
        safe[k] = first > length
        safe2[k] = first > SAFE_HORIZON_M
    return safe, safe2


def _to_camera(
    points: np.ndarray, heights: np.ndarray, pose: np.ndarray, mount_height: float
) -> np.ndarray:
    """World (x, y) with heights above the floor -> camera frame (x right, y down, z fwd)."""
    c, s = math.cos(pose[2]), math.sin(pose[2])
    rel = points - pose[:2]
    forward = rel[:, 0] * c + rel[:, 1] * s
    right = rel[:, 0] * s - rel[:, 1] * c
    return np.stack([right, mount_height - heights, forward], axis=1)


def visible_cloud(
    world: World, pose: np.ndarray, spec: CameraSpec, oversample: int = 2, max_range: float = 10.0
) -> np.ndarray:
    """Camera-frame points of what the camera sees, found without the renderer.

    Each of ``oversample x`` as many rays per column as the image has is cast with pymunk's
    segment query; each of as many rows meets the wall (full height) or the floor / ceiling plane.
    """
    sim = Simulator(world)
    fx = spec.fx * oversample
    w, h = spec.width * oversample, spec.height * oversample
    xs = (np.arange(w) + 0.5 - w / 2) / fx
    ys = (np.arange(h) + 0.5 - h / 2) / fx
    c, s = math.cos(pose[2]), math.sin(pose[2])
    points = []
    cam_h, ceil_h = spec.mount_height_m, world.ceiling_height
    for x in xs:
        d = np.array([c + x * s, s - x * c])
        norm = norm2(d)
        hit = sim.ray_distance(pose[:2], d / norm, max_distance=50.0)
        wall_z = np.inf if hit is None else hit / norm
        with np.errstate(divide="ignore"):
            plane_z = np.where(ys > 0, cam_h / ys, (ceil_h - cam_h) / -ys)
        z = np.minimum(wall_z, plane_z)
        keep = z <= max_range
        points.append(np.stack([x * z[keep], ys[keep] * z[keep], z[keep]], axis=1))
    return np.concatenate(points)


def world_cloud(
    world: World, pose: np.ndarray, spec: CameraSpec, spacing: float = 0.04, radius: float = 7.0
) -> np.ndarray:
    """Camera-frame points on every surface within ``radius`` m: walls, floor, ceiling.

    Includes what the camera cannot see (behind it, outside the view, occluded).
    """
    pts, heights = [], []
    wall_h = np.arange(spacing / 2, world.ceiling_height, spacing)
    for ax, ay, bx, by in world.edges:
        n = max(2, int(np.hypot(bx - ax, by - ay) / spacing) + 1)
        t = np.linspace(0.0, 1.0, n)
        line = np.stack([ax + t * (bx - ax), ay + t * (by - ay)], axis=1)
        line = line[np.linalg.norm(line - pose[:2], axis=1) < radius]
        if len(line):
            pts.append(np.repeat(line, len(wall_h), axis=0))
            heights.append(np.tile(wall_h, len(line)))
    g = np.arange(-radius, radius, spacing)
    gx, gy = np.meshgrid(g, g)
    disc = np.stack([gx.ravel(), gy.ravel()], axis=1)
    disc = disc[np.linalg.norm(disc, axis=1) < radius] + pose[:2]
    for height in (0.0, world.ceiling_height):
        pts.append(disc)
        heights.append(np.full(len(disc), height))
    return _to_camera(np.concatenate(pts), np.concatenate(heights), pose, spec.mount_height_m)
