"""``rlnav data import-rgbd``: real RGB-D frames into the rlnav dataset format.

Sources: NYUv2's labelled ``nyu_depth_v2_labeled.mat`` (HDF5 / MATLAB v7.3: ``images`` and
``depths``, stored with MATLAB's axes reversed, so h5py reads (N, 3, W, H) and (N, W, H)), and a
folder of colour / depth image pairs (TUM RGB-D style: 16-bit depth PNGs, metres = value /
depth scale). Each frame is centre-cropped to the dataset's aspect ratio and resized, labelled by
the same :class:`rlnav.labels.Labeller` as rendered frames, given normals by local least-squares
plane fits to its point cloud (as the paper did, after Silberman et al.), and ``safe`` flags judged
from its own point cloud (``meta["safe_source"] == "point_cloud"``). The dataset is written to a
temporary folder and renamed into place only when every frame converted: a failed import leaves
an existing dataset untouched.
"""

from __future__ import annotations

import shutil
import tempfile
from collections.abc import Iterator
from pathlib import Path

import cv2
import numpy as np
from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn

from rlnav.data.format import FIELDS, FORMAT, VERSION, DatasetError, write_meta, write_shard
from rlnav.labels import CostParams, Intrinsics, Labeller
from rlnav.primitives import DEFAULT_PRIMITIVES
from rlnav.world.world import ROBOT_RADIUS_M

# NYUv2's Kinect RGB camera (the labelled frames are registered to it), 640 x 480.
NYU_INTRINSICS = Intrinsics(fx=518.86, fy=519.47, cx=325.58, cy=253.74)
TUM_DEPTH_SCALE = 5000.0  # TUM RGB-D: 16-bit depth value / 5000 = metres
PLANE_WINDOW = 5  # pixels on a side of the neighbourhood a normal's plane is fitted to
FRAMES_PER_SHARD = 256

Frame = tuple[np.ndarray, np.ndarray, str]  # rgb (H, W, 3) uint8, depth (H, W) m, name


class RGBDImportError(DatasetError):
    """A source file is missing, unreadable or of the wrong layout."""


def normals_from_depth(depth: np.ndarray, k: Intrinsics, window: int = PLANE_WINDOW) -> np.ndarray:
    """Unit normals (H, W, 3) float32 by least-squares planes over ``window`` x ``window``.

    Each pixel's normal is the eigenvector of the smallest eigenvalue of the covariance of the
    valid back-projected points around it, turned to face the camera. Pixels without depth, or
    with fewer than 3 valid neighbours, get (0, 0, 0).
    """
    h, w = depth.shape
    valid = np.isfinite(depth) & (depth > 0)
    z = np.where(valid, depth, 0.0).astype(np.float64)
    u, v = np.meshgrid(np.arange(w) + 0.5, np.arange(h) + 0.5)
    p = np.stack([(u - k.cx) * z / k.fx, (v - k.cy) * z / k.fy, z], axis=-1)
    wgt = valid.astype(np.float64)

    def box(a: np.ndarray) -> np.ndarray:
        return cv2.boxFilter(
            a, -1, (window, window), normalize=False, borderType=cv2.BORDER_CONSTANT
        )

    n = box(wgt)
    mean = np.stack([box(p[..., i] * wgt) for i in range(3)], -1) / np.maximum(n, 1)[..., None]
    cov = np.empty((h, w, 3, 3))
    for i in range(3):
        for j in range(i, 3):
            cov[..., i, j] = cov[..., j, i] = (
                box(p[..., i] * p[..., j] * wgt) / np.maximum(n, 1) - mean[..., i] * mean[..., j]
            )
    _, vecs = np.linalg.eigh(cov)
    normal = vecs[..., :, 0]  # eigenvector of the smallest eigenvalue
    flip = (normal * p).sum(-1) > 0  # face the camera
    normal[flip] *= -1
    normal[~valid | (n < 3)] = 0.0
    return normal.astype(np.float32)


def crop_resize(
    rgb: np.ndarray, depth: np.ndarray, k: Intrinsics, size: tuple[int, int]
) -> tuple[np.ndarray, np.ndarray, Intrinsics]:
    """Centre-crop to the aspect of ``size`` (H, W), resize, and adjust the intrinsics.

    RGB is area-averaged; depth takes the nearest pixel (never averages across edges or with
    unknown pixels).
    """
    h, w = depth.shape
    th, tw = size
    if w * th > h * tw:  # too wide: crop columns
        cw = round(h * tw / th)
        x0, y0, ch = (w - cw) // 2, 0, h
    else:
        ch = round(w * th / tw)
        x0, y0, cw = 0, (h - ch) // 2, w
    rgb = rgb[y0 : y0 + ch, x0 : x0 + cw]
    depth = depth[y0 : y0 + ch, x0 : x0 + cw]
    k = k.cropped(x0, y0).scaled(tw / cw, th / ch)
    rgb = cv2.resize(rgb, (tw, th), interpolation=cv2.INTER_AREA)
    depth = cv2.resize(depth, (tw, th), interpolation=cv2.INTER_NEAREST)
    return rgb, depth, k


def read_nyu_mat(path: Path) -> tuple[int, Iterator[Frame]]:
    """(frame count, frames) of NYUv2's labelled .mat file, read lazily with h5py."""
    import h5py

    path = Path(path)
    if not path.is_file():
        raise RGBDImportError(f"{path}: no such file")
    try:
        f = h5py.File(path, "r")
    except OSError as exc:
        raise RGBDImportError(
            f"{path}: cannot read as an HDF5 (MATLAB v7.3) file: {str(exc).splitlines()[0]}"
        ) from None
    for key in ("images", "depths"):
        if key not in f:
            f.close()
            raise RGBDImportError(
                f"{path}: key '{key}' missing; expected 'images' "
                "(N, 3, 640, 480) uint8 and 'depths' (N, 640, 480) float"
            )
    images, depths = f["images"], f["depths"]
    if (
        images.ndim != 4
        or images.shape[1] != 3
        or depths.ndim != 3
        or images.shape[0] != depths.shape[0]
        or images.shape[2:] != depths.shape[1:]
    ):
        shapes = f"'images' {images.shape}, 'depths' {depths.shape}"
        f.close()
        raise RGBDImportError(
            f"{path}: wrong shapes {shapes}; expected 'images' (N, 3, W, H) "
            "and 'depths' (N, W, H) (MATLAB's axes reversed)"
        )
    n = images.shape[0]

    def frames() -> Iterator[Frame]:
        try:
            for i in range(n):
                try:
                    rgb = np.asarray(images[i]).transpose(2, 1, 0)  # (3, W, H) -> (H, W, 3)
                    depth = np.asarray(depths[i], dtype=np.float32).T  # (W, H) -> (H, W)
                except OSError as exc:
                    raise RGBDImportError(
                        f"{path}: frame {i} unreadable (truncated file?): "
                        f"{str(exc).splitlines()[0]}"
                    ) from None
                yield np.ascontiguousarray(rgb.astype(np.uint8)), depth, f"{path.name}[{i}]"
        finally:
            f.close()

    return n, frames()


def read_rgbd_folder(folder: Path, depth_scale: float) -> tuple[int, Iterator[Frame]]:
    """(count, frames) of ``folder/rgb/*.png`` paired with ``folder/depth/*.png`` by order."""
    folder = Path(folder)
    rgb_dir, depth_dir = folder / "rgb", folder / "depth"
    for d in (rgb_dir, depth_dir):
        if not d.is_dir():
            raise RGBDImportError(
                f"{d}: no such folder; expected {folder}/rgb/*.png and {folder}/depth/*.png"
            )
    rgbs = sorted(p for p in rgb_dir.iterdir() if p.suffix.lower() in (".png", ".jpg"))
    deps = sorted(p for p in depth_dir.iterdir() if p.suffix.lower() == ".png")
    if len(rgbs) != len(deps) or not rgbs:
        raise RGBDImportError(
            f"{folder}: {len(rgbs)} colour and {len(deps)} depth images; "
            "expected the same number (at least one), paired by name order"
        )
    if depth_scale <= 0:
        raise RGBDImportError(f"--depth-scale must be positive, got {depth_scale}")

    def frames() -> Iterator[Frame]:
        for rp, dp in zip(rgbs, deps, strict=True):
            bgr = cv2.imread(str(rp), cv2.IMREAD_COLOR)
            raw = cv2.imread(str(dp), cv2.IMREAD_UNCHANGED)
            if bgr is None:
                raise RGBDImportError(f"{rp}: not a readable image")
            if raw is None or raw.ndim != 2 or raw.dtype != np.uint16:
                got = "unreadable" if raw is None else f"{raw.dtype} {raw.shape}"
                raise RGBDImportError(
                    f"{dp}: expected a single-channel 16-bit depth PNG, got {got}"
                )
            if raw.shape != bgr.shape[:2]:
                raise RGBDImportError(
                    f"{rp} {bgr.shape[:2]} and {dp} {raw.shape}: colour and depth sizes differ"
                )
            yield bgr[..., ::-1].copy(), raw.astype(np.float32) / depth_scale, rp.name

    return len(rgbs), frames()


def import_rgbd(
    count: int,
    frames: Iterator[Frame],
    intrinsics: Intrinsics,
    out: Path,
    source: str,
    size: tuple[int, int] = (64, 80),
    cost: str = "authors",
    overwrite: bool = False,
    console: Console | None = None,
) -> Path:
    """Convert, label and write real frames as an rlnav dataset at ``out`` (atomically)."""
    console = console or Console()
    out = Path(out)
    if out.exists() and not overwrite:
        raise RGBDImportError(f"{out}: already exists; pass --overwrite to replace it")
    params = CostParams.named(cost)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(dir=out.parent, prefix=f".{out.name}.", suffix=".tmp"))
    try:
        labeller, k_out = None, None
        buffer: dict[str, list] = {f: [] for f in FIELDS}
        shard = 0
        with Progress(
            TextColumn("[bold]import"), BarColumn(), MofNCompleteColumn(), console=console
        ) as progress:
            task = progress.add_task("import", total=count)
            for i, (rgb, depth, name) in enumerate(frames):
                if rgb.shape[:2] != depth.shape:
                    raise RGBDImportError(
                        f"{name}: colour {rgb.shape[:2]} and depth {depth.shape} sizes differ"
                    )
                rgb_s, depth_s, k = crop_resize(rgb, depth, intrinsics, size)
                depth_s = np.where(np.isfinite(depth_s) & (depth_s > 0), depth_s, 0.0)
                if labeller is None:
                    labeller, k_out = Labeller(k, params), k
                cloud = labeller.point_cloud(depth_s)
                _, costs, _ = labeller.label_cloud(cloud)
                safe, safe2 = labeller.cloud_safety(cloud, ROBOT_RADIUS_M)
                row = {
                    "rgb": rgb_s,
                    "depth": depth_s.astype(np.float32),
                    "normal": normals_from_depth(depth_s, k),
                    "costs": costs.astype(np.float32),
                    "label": int(np.argmin(costs)),
                    "safe": safe,
                    "safe2m": safe2,
                    "pose": np.full(3, np.nan, np.float32),
                    "world_seed": -1,
                    "family": 0,
                    "window": i,
                    "step": 0,
                }
                for f, v in row.items():
                    buffer[f].append(v)
                if len(buffer["label"]) == FRAMES_PER_SHARD:
                    write_shard(tmp, shard, _stack(buffer))
                    shard, buffer = shard + 1, {f: [] for f in FIELDS}
                progress.advance(task)
        if buffer["label"]:
            write_shard(tmp, shard, _stack(buffer))
            shard += 1
        if labeller is None or k_out is None:
            raise RGBDImportError(f"{source}: no frames to import")
        write_meta(
            tmp,
            {
                "format": FORMAT,
                "version": VERSION,
                "source": source,
                "frames": count,
                "shards": shard,
                "families": [source],
                "intrinsics": {"fx": k_out.fx, "fy": k_out.fy, "cx": k_out.cx, "cy": k_out.cy},
                "labeller": vars(params),
                "primitives": list(DEFAULT_PRIMITIVES.names),
                "safe_source": "point_cloud",
                "robot_radius_m": ROBOT_RADIUS_M,
                "camera": {"height": size[0], "width": size[1]},
            },
        )
        if out.exists():  # swap in the new one, then drop the old: never neither
            old = out.with_name(f".{out.name}.old")
            shutil.rmtree(old, ignore_errors=True)
            out.rename(old)
            tmp.rename(out)
            shutil.rmtree(old, ignore_errors=True)
        else:
            tmp.rename(out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    console.print(f"imported {count} frames from {source} into {out}")
    return out


def _stack(buffer: dict[str, list]) -> dict[str, np.ndarray]:
    dtypes = {
        "label": np.int64,
        "world_seed": np.int64,
        "family": np.int16,
        "window": np.int64,
        "step": np.int64,
    }
    return {
        f: np.asarray(v, dtype=dtypes.get(f)) if f in dtypes else np.stack(v)
        for f, v in buffer.items()
    }
