"""Images people look at: frame panels (RGB | depth | normals), world sheets and galleries."""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from rlnav.core.files import atomic_write, replacing
from rlnav.sim.camera import Camera, CameraSpec, Frame, Scene
from rlnav.sim.primitives import DEFAULT_PRIMITIVES
from rlnav.sim.topdown import draw_topdown
from rlnav.world.world import World


def depth_image(depth: np.ndarray, max_depth: float = 10.0) -> np.ndarray:
    """(H, W) metres -> (H, W, 3) uint8 RGB, near bright (magma colour map)."""
    scaled = (255 * (1 - np.clip(depth / max_depth, 0, 1))).astype(np.uint8)
    return cv2.applyColorMap(scaled, cv2.COLORMAP_MAGMA)[..., ::-1]


def normal_image(normal: np.ndarray) -> np.ndarray:
    """(H, W, 3) unit normals -> (H, W, 3) uint8, the usual (n + 1) / 2 colouring."""
    return np.clip((normal + 1.0) * 127.5, 0, 255).astype(np.uint8)


def frame_panel(frame: Frame, scale: int = 3) -> np.ndarray:
    """RGB, depth and normals side by side, upscaled by ``scale`` (nearest)."""
    row = np.concatenate([frame.rgb, depth_image(frame.depth), normal_image(frame.normal)], 1)
    return cv2.resize(row, None, fx=scale, fy=scale, interpolation=cv2.INTER_NEAREST)


def _label(img: np.ndarray, text: str) -> np.ndarray:
    bar = np.full((22, img.shape[1], 3), 255, np.uint8)
    cv2.putText(bar, text, (6, 16), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (20, 20, 20), 1, cv2.LINE_AA)
    return np.concatenate([bar, img], 0)


def _fit_height(img: np.ndarray, height: int) -> np.ndarray:
    if img.shape[0] == height:
        return img
    pad = np.full((height - img.shape[0], img.shape[1], 3), 255, np.uint8)
    return np.concatenate([img, pad], 0) if img.shape[0] < height else img[:height]


def world_sheet(
    world: World, pose: np.ndarray | None = None, spec: CameraSpec | None = None, title: str = ""
) -> np.ndarray:
    """The top-down view beside the camera's RGB, depth and normal images (uint8 RGB)."""
    pose = world.start_pose() if pose is None else pose
    frame = Camera(spec).render(Scene(world), pose)
    panel = _label(frame_panel(frame), "RGB | depth | normals")
    top = draw_topdown(world, pose, DEFAULT_PRIMITIVES, None, None, size=560)
    top = _label(top, title or f"{world.family} seed {world.seed}")
    height = max(top.shape[0], panel.shape[0])
    return np.concatenate(
        [
            _fit_height(top, height),
            np.full((height, 8, 3), 255, np.uint8),
            _fit_height(panel, height),
        ],
        1,
    )


def family_gallery(families: Sequence[str], split: str = "test") -> np.ndarray:
    """One :func:`world_sheet` per family (its split's first world), stacked (uint8 RGB)."""
    from rlnav.world.config import load_family
    from rlnav.world.families import generate_world

    sheets = []
    for family in families:
        config = load_family(family)
        world = generate_world(config, config.splits[split].start)
        sheets.append(world_sheet(world, title=f"{config.name}: {split} world {world.seed}"))
    return stack_rows(sheets)


def stack_rows(images: list[np.ndarray], gap: int = 8) -> np.ndarray:
    """Stack images vertically on white, left-aligned."""
    width = max(i.shape[1] for i in images)
    rows = []
    for img in images:
        pad = np.full((img.shape[0], width - img.shape[1], 3), 255, np.uint8)
        rows += [np.concatenate([img, pad], 1), np.full((gap, width, 3), 255, np.uint8)]
    return np.concatenate(rows[:-1], 0)


def save_png(path: str | Path, rgb: np.ndarray) -> Path:
    """Write an RGB uint8 image atomically (temporary file, then rename)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    ok, data = cv2.imencode(".png", np.ascontiguousarray(rgb[..., ::-1]))
    if not ok:
        raise OSError(f"{path}: could not encode the image as PNG")
    atomic_write(path, data.tobytes())
    return path


def finite_json(value: Any, indent: int | None = None) -> bytes:
    """``value`` as strict JSON bytes: NaN and infinities (not JSON) become ``null``."""

    def clean(v: Any) -> Any:
        if isinstance(v, float) and not math.isfinite(v):
            return None
        if isinstance(v, dict):
            return {k: clean(x) for k, x in v.items()}
        if isinstance(v, list | tuple):
            return [clean(x) for x in v]
        return v

    return json.dumps(clean(value), indent=indent, allow_nan=False).encode()


def save_figure(fig: object, path: Path) -> Path:
    """Save a matplotlib figure as PNG at ``path`` through a temporary file, then close it."""
    import matplotlib.pyplot as plt

    try:
        with replacing(path, ".png") as tmp:
            fig.savefig(tmp)  # type: ignore[attr-defined]
    finally:
        plt.close(fig)  # type: ignore[arg-type]
    return path
