"""Arrays -> torch tensors, the one conversion every algo and every policy adapter uses.

Datasets, env observations and LeRobot frames all reach a network through these functions, so a
policy sees in closed loop exactly what it was trained on.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np
import torch
from torch import Tensor

from rlnav.sim.primitives import DEFAULT_PRIMITIVES, PrimitiveSet

GOAL_SCALE = (2.0, math.pi)  # goal distance (m) and bearing (rad) are divided by these

BATCH_FIELDS = ("rgb", "depth", "normal", "label")
IMAGE_FIELDS = ("rgb", "depth", "normal", "map")  # per frame: a window stacks these


def batch_fields(obs_keys: tuple[str, ...] | list[str]) -> tuple[str, ...]:
    """The dataset fields a classifier reading ``obs_keys`` trains on: :data:`BATCH_FIELDS`,
    and the privileged ``map`` when it reads it (a field only ``--map`` collections hold)."""
    return BATCH_FIELDS + (("map",) if "map" in obs_keys else ())


def obs_to_tensors(obs: Mapping[str, np.ndarray]) -> dict[str, Tensor]:
    """Batched observation arrays (B, H, W, C) -> float tensors: rgb / 255, depth in metres
    (B, H, W) or (B, H, W, 1), normals as they are; other keys (``goal``) as float32."""
    out: dict[str, Tensor] = {}
    for key, value in obs.items():
        arr = np.asarray(value)
        if key == "rgb":
            out[key] = torch.from_numpy(arr.astype(np.float32) / 255.0)
        else:
            out[key] = torch.from_numpy(np.ascontiguousarray(arr, dtype=np.float32))
    return out


def scaled_goal(goal: Tensor) -> Tensor:
    """(B, 2) goal distance m, bearing rad -> about [-1, 1] (what every policy network reads)."""
    return goal / goal.new_tensor(GOAL_SCALE)


def to_batch(
    arrays: dict[str, np.ndarray],
    flip: np.ndarray | None = None,
    primitives: PrimitiveSet = DEFAULT_PRIMITIVES,
) -> tuple[dict[str, Tensor], Tensor]:
    """Arrays from a dataset -> (float observation tensors, labels), flipping ``flip`` rows.

    Rows are single frames (rgb (n, H, W, 3), depth (n, H, W), normal (n, H, W, 3), the
    privileged map (n, H, W, 1) when the arrays hold it, goal (n, 2)) or windows of K frames
    (one more axis after the first: (n, K, H, W, 3), ...; see ``rlnav.data.window``), with
    one label per row. A flip mirrors rgb, depth and normals (and the map) left-right, in
    every frame of a window, negates the normals' x and the goal's bearing (when the arrays
    hold ``goal``), and maps the row's label k once to its mirror image,
    ``primitives.flip_index(k)`` (4 - k of the five).
    """
    rgb = arrays["rgb"].astype(np.float32) / 255.0
    depth = arrays["depth"].astype(np.float32)
    normal = arrays["normal"].astype(np.float32)
    label = arrays["label"].astype(np.int64)
    if flip is not None and flip.any():
        # the width axis: rgb and normals (..., H, W, 3), depth (..., H, W)
        rgb[flip] = np.flip(rgb[flip], axis=-2)
        depth[flip] = np.flip(depth[flip], axis=-1)
        mirrored = np.flip(normal[flip], axis=-2).copy()
        mirrored[..., 0] *= -1.0
        normal[flip] = mirrored
        label[flip] = primitives.flip_index(label[flip])
    obs = {
        "rgb": torch.from_numpy(rgb),
        "depth": torch.from_numpy(depth),
        "normal": torch.from_numpy(normal),
    }
    if "map" in arrays:  # (..., H, W, 1): mirrored along the width axis like the images
        clearance = np.array(arrays["map"], dtype=np.float32)
        if flip is not None and flip.any():
            clearance[flip] = np.flip(clearance[flip], axis=-2)
        obs["map"] = torch.from_numpy(clearance)
    if "goal" in arrays:
        goal = np.array(arrays["goal"], dtype=np.float32)
        if flip is not None:
            goal[flip, ..., 1] *= -1.0
        obs["goal"] = torch.from_numpy(goal)
    return obs, torch.from_numpy(label)
