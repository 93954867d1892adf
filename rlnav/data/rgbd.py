"""``rlnav data import-rgbd``: real RGB-D frames into the rlnav dataset format.

Sources: NYUv2's labelled ``nyu_depth_v2_labeled.mat`` (HDF5 / MATLAB v7.3: ``images`` and
``depths``, stored with MATLAB's axes reversed, so h5py reads (N, 3, W, H) and (N, W, H)), and a
folder of colour / depth image pairs (TUM RGB-D style: 16-bit depth PNGs, metres = value /
depth scale). Each frame is centre-cropped to the dataset's aspect ratio and resized, labelled by
the same :class:`rlnav.data.labels.Labeller` as rendered frames, given normals by local
least-squares
plane fits to its point cloud (as the paper did, after Silberman et al.), and ``safe`` flags judged
from its own point cloud (``meta["safe_source"] == "point_cloud"``). The dataset is written to a
temporary folder and renamed into place only when every frame converted: a failed import leaves
an existing dataset untouched.
"""

from __future__ import annotations

import hashlib
import math
import re
import shutil
import tempfile
from collections import deque
from collections.abc import Iterator
from concurrent.futures import Future, ThreadPoolExecutor
from pathlib import Path

import cv2
import numba
import numpy as np
from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn

from rlnav.core.files import TMP, disk_full, temporary_beside
from rlnav.data.format import (
    FIELDS,
    FORMAT,
    VERSION,
    DatasetError,
    read_meta,
    write_meta,
    write_shard,
)
from rlnav.data.labels import CostParams, Intrinsics, Labeller
from rlnav.sim.primitives import DEFAULT_PRIMITIVES
from rlnav.world.world import ROBOT_RADIUS_M

# NYUv2's Kinect RGB camera (the labelled frames are registered to it), 640 x 480.
NYU_INTRINSICS = Intrinsics(fx=518.86, fy=519.47, cx=325.58, cy=253.74)
TUM_DEPTH_SCALE = 5000.0  # TUM RGB-D: 16-bit depth value / 5000 = metres
SEVEN_SCENES_INTRINSICS = Intrinsics(fx=585.0, fy=585.0, cx=320.0, cy=240.0)
PLANE_WINDOW = 5  # pixels on a side of the neighbourhood a normal's plane is fitted to
FRAMES_PER_SHARD = 256
MIN_VALID_SHARE = 0.05  # of pixels with depth, for a frame to be imported
PLAUSIBLE_MEDIAN_M = (0.6, 10.0)  # an indoor frame's median depth, metres (Kinect: 0.5-10 m)
COMMON_DEPTH_SCALES = (1.0, 1000.0, 5000.0)  # raw units per metre: metres, millimetres, TUM
TUM_MAX_DIFFERENCE_S = 0.02  # TUM's associate.py: colour and depth at most this far apart
COLOUR_SUFFIXES = (".png", ".jpg", ".jpeg", ".ppm")
DEPTH_SUFFIXES = (".png", ".pgm")
DEPTH_ENCODINGS = ("plain", "sunrgbd")

# rgb (H, W, 3) uint8, depth (H, W) metres, a display name, the source files (name -> sha256)
Frame = tuple[np.ndarray, np.ndarray, str, dict[str, str]]


class RGBDImportError(DatasetError):
    """A source file is missing, unreadable or of the wrong layout."""


def normals_from_depth(depth: np.ndarray, k: Intrinsics, window: int = PLANE_WINDOW) -> np.ndarray:
    """Unit normals (H, W, 3) float32 by least-squares planes over ``window`` x ``window``.

    Each pixel's normal is the eigenvector of the smallest eigenvalue of the covariance of the
    valid back-projected points around it, turned to face the camera. Pixels without depth, or
    with fewer than 3 valid neighbours, get (0, 0, 0). The window sums are box filters (cv2);
    the per-pixel 3x3 eigenproblem is solved in closed form, compiled (``np.linalg.eigh`` on
    many small matrices took most of an import's time).
    """
    h, w = depth.shape
    valid = np.isfinite(depth) & (depth > 0)
    z = np.where(valid, depth, 0.0).astype(np.float64)
    u, v = np.meshgrid(np.arange(w) + 0.5, np.arange(h) + 0.5)
    p = ((u - k.cx) * z / k.fx, (v - k.cy) * z / k.fy, z)  # zero where there is no depth

    sums = np.empty((10, h, w))

    def box(a: np.ndarray, row: int) -> None:
        cv2.boxFilter(
            a,
            -1,
            (window, window),
            dst=sums[row],
            normalize=False,
            borderType=cv2.BORDER_CONSTANT,
        )

    box(valid.astype(np.float64), 0)
    for i in range(3):
        box(p[i], 1 + i)
    for n, (i, j) in enumerate(((0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2))):
        box(p[i] * p[j], 4 + n)
    normal = np.empty((h * w, 3))
    kernel = _plane_normals_parallel if h * w >= PARALLEL_MIN_PIXELS else _plane_normals_serial
    px, py, pz = (c.ravel() for c in p)
    kernel(sums.reshape(10, h * w), px, py, pz, valid.ravel(), normal)
    return normal.reshape(h, w, 3).astype(np.float32)


@numba.njit(cache=True, inline="always")
def _eig_min(
    a00: float, a01: float, a02: float, a11: float, a12: float, a22: float
) -> tuple[float, float, float]:  # pragma: no cover
    """Unit eigenvector of the smallest eigenvalue of a symmetric 3x3 matrix; 0 if degenerate."""
    q = (a00 + a11 + a22) / 3.0
    b00, b11, b22 = a00 - q, a11 - q, a22 - q
    p = np.sqrt((b00 * b00 + b11 * b11 + b22 * b22 + 2 * (a01 * a01 + a02 * a02 + a12 * a12)) / 6.0)
    if p == 0.0:
        return 0.0, 0.0, 0.0
    det = (
        b00 * (b11 * b22 - a12 * a12)
        - a01 * (a01 * b22 - a12 * a02)
        + a02 * (a01 * a12 - b11 * a02)
    )
    r = min(max(det / (2.0 * p * p * p), -1.0), 1.0)
    lam = q + 2.0 * p * math.cos(math.acos(r) / 3.0 + 2.0 * math.pi / 3.0)
    m00, m11, m22 = a00 - lam, a11 - lam, a22 - lam
    # each row of A - lam I is orthogonal to the eigenvector: take the largest cross product
    x0, y0, z0 = a01 * a12 - a02 * m11, a02 * a01 - m00 * a12, m00 * m11 - a01 * a01
    x1, y1, z1 = a01 * m22 - a02 * a12, a02 * a02 - m00 * m22, m00 * a12 - a01 * a02
    x2, y2, z2 = m11 * m22 - a12 * a12, a12 * a02 - a01 * m22, a01 * a12 - m11 * a02
    n0, n1, n2 = (
        x0 * x0 + y0 * y0 + z0 * z0,
        x1 * x1 + y1 * y1 + z1 * z1,
        x2 * x2 + y2 * y2 + z2 * z2,
    )
    if n0 >= n1 and n0 >= n2:
        best, x, y, z = n0, x0, y0, z0
    elif n1 >= n2:
        best, x, y, z = n1, x1, y1, z1
    else:
        best, x, y, z = n2, x2, y2, z2
    if best <= 1e-24 * ((p * p) * (p * p)):  # = p**4 as numba computes it
        return 0.0, 0.0, 0.0
    length = np.sqrt(best)
    return x / length, y / length, z / length


def _plane_normals_py(
    sums: np.ndarray,
    px: np.ndarray,
    py: np.ndarray,
    pz: np.ndarray,
    valid: np.ndarray,
    out: np.ndarray,
) -> None:  # pragma: no cover
    for q in numba.prange(sums.shape[1]):
        n = sums[0, q]
        if not valid[q] or n < 3:
            out[q, 0] = out[q, 1] = out[q, 2] = 0.0
            continue
        mx, my, mz = sums[1, q] / n, sums[2, q] / n, sums[3, q] / n
        x, y, z = _eig_min(
            sums[4, q] / n - mx * mx,
            sums[5, q] / n - mx * my,
            sums[6, q] / n - mx * mz,
            sums[7, q] / n - my * my,
            sums[8, q] / n - my * mz,
            sums[9, q] / n - mz * mz,
        )
        sign = -1.0 if x * px[q] + y * py[q] + z * pz[q] > 0 else 1.0
        out[q, 0], out[q, 1], out[q, 2] = sign * x, sign * y, sign * z


# Threads pay off only on large images: at 64x80 waking numba's pool costs more than it saves.
# numba's OpenMP layer leaves its threads spinning after each call, taking the cores that the
# image-reading threads need; the workqueue layer does not spin.
if getattr(numba.config, "THREADING_LAYER", "default") == "default":
    numba.config.THREADING_LAYER = "workqueue"  # type: ignore[attr-defined]
_plane_normals_parallel = numba.njit(cache=True, parallel=True)(_plane_normals_py)
_plane_normals_serial = numba.njit(cache=True)(_plane_normals_py)
PARALLEL_MIN_PIXELS = 100_000


def crop_box(shape: tuple[int, ...], size: tuple[int, int]) -> tuple[int, int, int, int]:
    """(x0, y0, height, width) of the centred crop of an image of ``shape`` (H, W) to the
    aspect of ``size`` (H, W)."""
    h, w = shape[:2]
    th, tw = size
    if w * th > h * tw:  # too wide: crop columns
        cw = round(h * tw / th)
        return (w - cw) // 2, 0, h, cw
    ch = round(w * th / tw)
    return 0, (h - ch) // 2, ch, w


def crop_resize(
    rgb: np.ndarray, depth: np.ndarray, k: Intrinsics, size: tuple[int, int]
) -> tuple[np.ndarray, np.ndarray, Intrinsics]:
    """Centre-crop to the aspect of ``size`` (H, W), resize, and adjust the intrinsics.

    RGB is area-averaged; depth takes, for each output pixel, the source pixel nearest to its
    centre (it never averages across edges or with unknown pixels). Both keep the pixel-centre
    convention of the intrinsics: output pixel ``i`` covers source ``[i s, (i + 1) s)``.
    """
    th, tw = size
    x0, y0, ch, cw = crop_box(depth.shape, size)
    if ch < th or cw < tw:
        raise ValueError(f"crop {ch}x{cw} is smaller than the size {th}x{tw}")
    rgb = rgb[y0 : y0 + ch, x0 : x0 + cw]
    depth = depth[y0 : y0 + ch, x0 : x0 + cw]
    k = k.cropped(x0, y0).scaled(tw / cw, th / ch)
    rgb = cv2.resize(rgb, (tw, th), interpolation=cv2.INTER_AREA)
    # cv2's INTER_NEAREST takes floor(i * s), the corner of each block, (s - 1) / 2 px off centre.
    rows = np.minimum(((np.arange(th) + 0.5) * ch / th).astype(np.int64), ch - 1)
    cols = np.minimum(((np.arange(tw) + 0.5) * cw / tw).astype(np.int64), cw - 1)
    depth = np.ascontiguousarray(depth[rows[:, None], cols[None, :]])
    return rgb, depth, k


def check_depth(depth: np.ndarray, name: str, scale: float | None = None) -> None:
    """An RGBDImportError unless ``depth`` (metres) looks like an indoor RGB-D frame.

    At least ``MIN_VALID_SHARE`` of the pixels must have depth and their median must lie in
    ``PLAUSIBLE_MEDIAN_M``. With the ``scale`` (raw units per metre) it was decoded with, the
    error names the scale that would make the median plausible.
    """
    valid = np.isfinite(depth) & (depth > 0)
    share = float(valid.mean()) if depth.size else 0.0
    if share < MIN_VALID_SHARE:
        raise RGBDImportError(
            f"{name}: only {share:.1%} of the pixels have depth; expected at least "
            f"{MIN_VALID_SHARE:.0%} in an RGB-D frame (all zero or NaN?)"
        )
    median = float(np.median(depth[valid]))
    low, high = PLAUSIBLE_MEDIAN_M
    if low <= median <= high:
        return
    hint = ""
    if scale is not None:
        raw = median * scale
        fits = [c for c in COMMON_DEPTH_SCALES if low <= raw / c <= high]
        best = min(fits, key=lambda c: abs(math.log(raw / c / 2.0))) if fits else None
        hint = (
            f" with --depth-scale {scale:g}; --depth-scale {best:g} would give {raw / best:.2f} m"
            if best is not None
            else f" with --depth-scale {scale:g}"
        )
    raise RGBDImportError(
        f"{name}: median depth {median:,.3g} m{hint}; an indoor frame's median lies in "
        f"[{low}, {high}] m"
    )


def sha256_file(path: Path) -> str:
    """Hex SHA-256 of a file, read in chunks."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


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
                if rgb.dtype != np.uint8:  # a cast would turn NaN or 300.0 into some byte
                    raise RGBDImportError(
                        f"{path}: 'images' are {rgb.dtype}; expected uint8 colour (0..255)"
                    )
                yield np.ascontiguousarray(rgb), depth, f"{path.name}[{i}]", {}
        finally:
            f.close()

    return n, frames()


def _images(folder: Path, suffixes: tuple[str, ...]) -> list[Path]:
    return sorted(p for p in folder.iterdir() if p.is_file() and p.suffix.lower() in suffixes)


def _timestamp(stem: str) -> float | None:
    try:
        return float(stem)
    except ValueError:
        return None


def pair_by_name(rgbs: list[Path], depths: list[Path], where: Path) -> list[tuple[Path, Path]]:
    """Colour and depth files paired by name; TUM-style timestamp names by nearest time.

    Files with the same stem pair. If the stems are timestamps (seconds, as TUM RGB-D names its
    frames) and do not all match, each colour frame is paired with the nearest depth frame no
    more than ``TUM_MAX_DIFFERENCE_S`` away, closest pairs first, each frame used once (TUM's
    ``associate.py``). Any frame left unpaired is an error that names it.
    """
    by_stem = {p.stem: p for p in depths}
    pairs = [(r, by_stem[r.stem]) for r in rgbs if r.stem in by_stem]
    stamps_r = [_timestamp(p.stem) for p in rgbs]
    stamps_d = [_timestamp(p.stem) for p in depths]
    timestamps = None not in stamps_r + stamps_d
    if len(pairs) < max(len(rgbs), len(depths)) and timestamps:
        times_r = np.array(stamps_r, dtype=np.float64)
        times_d = np.array(stamps_d, dtype=np.float64)
        order = np.argsort(times_d)
        candidates = []
        for i, t in enumerate(times_r):  # only depth frames within the window can pair
            lo, hi = np.searchsorted(
                times_d[order], [t - TUM_MAX_DIFFERENCE_S, t + TUM_MAX_DIFFERENCE_S]
            )
            candidates += [
                (abs(t - times_d[j]), i, int(j))
                for j in order[lo : hi + 1]
                if abs(t - times_d[j]) <= TUM_MAX_DIFFERENCE_S
            ]
        candidates.sort()
        used_r: set[int] = set()
        used_d: set[int] = set()
        matched = []
        for _, i, j in candidates:
            if i not in used_r and j not in used_d:
                used_r.add(i)
                used_d.add(j)
                matched.append((rgbs[i], depths[j]))
        pairs = sorted(matched)
    paired_r, paired_d = {r for r, _ in pairs}, {d for _, d in pairs}
    lone = [p.name for p in rgbs if p not in paired_r]
    lone += [p.name for p in depths if p not in paired_d]
    if lone or not pairs:
        rule = (
            f"same name, or timestamps at most {TUM_MAX_DIFFERENCE_S} s apart"
            if timestamps
            else "same name"
        )
        raise RGBDImportError(
            f"{where}: {len(lone)} of {len(rgbs)} colour and {len(depths)} depth images have no "
            f"partner ({rule})" + (f", e.g. {', '.join(lone[:3])}" if lone else "")
        )
    return pairs


def decode_depth(raw: np.ndarray, scale: float, encoding: str = "plain") -> np.ndarray:
    """16-bit depth image -> metres (float32): ``value / scale``; 0 and 65535 are unknown.

    ``encoding="sunrgbd"``: SUN RGB-D stores each value rotated left by 3 bits (its toolbox
    reads ``bitor(bitshift(d, -3), bitshift(d, 16 - 3))``), undone before scaling.
    """
    if encoding == "sunrgbd":
        raw = ((raw >> 3) | (raw << 13)).astype(np.uint16)
    depth = raw.astype(np.float32) / scale
    depth[(raw == 0) | (raw == np.iinfo(np.uint16).max)] = 0.0
    return depth


MAX_IMAGE_PIXELS = 50_000_000  # 8K x 6K: a larger image is refused before it is decoded


def _check_image_size(path: Path) -> None:
    """An RGBDImportError if ``path``'s header declares more than :data:`MAX_IMAGE_PIXELS`
    (a decompression bomb: a few kB of PNG that decode to gigabytes). Only the header is read."""
    from PIL import Image

    try:
        with Image.open(path) as im:
            w, h = im.size
    except Image.DecompressionBombError:
        w = h = MAX_IMAGE_PIXELS  # PIL's own, larger bound: over ours too
    except (OSError, ValueError, SyntaxError):
        return  # not an image PIL knows: OpenCV's reader says so below
    if w * h > MAX_IMAGE_PIXELS:
        raise RGBDImportError(
            f"{path}: {w}x{h} pixels declared; at most {MAX_IMAGE_PIXELS:,} are decoded"
        )


def _read_pair(rp: Path, dp: Path, depth_scale: float, encoding: str) -> Frame:
    _check_image_size(rp)
    _check_image_size(dp)
    bgr = cv2.imread(str(rp), cv2.IMREAD_COLOR)
    raw = cv2.imread(str(dp), cv2.IMREAD_UNCHANGED)
    if bgr is None:
        raise RGBDImportError(f"{rp}: not a readable image")
    if raw is None or raw.ndim != 2 or raw.dtype != np.uint16:
        got = "unreadable" if raw is None else f"{raw.dtype} {raw.shape}"
        raise RGBDImportError(f"{dp}: expected a single-channel 16-bit depth PNG or PGM, got {got}")
    if raw.shape != bgr.shape[:2]:
        raise RGBDImportError(
            f"{rp} {bgr.shape[:2]} and {dp} {raw.shape}: colour and depth sizes differ"
        )
    sources = {f"{p.parent.name}/{p.name}": sha256_file(p) for p in (rp, dp)}
    rgb = cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
    return rgb, decode_depth(raw, depth_scale, encoding), rp.name, sources


def read_rgbd_pairs(
    pairs: list[tuple[Path, Path]], depth_scale: float, encoding: str = "plain", ahead: int = 4
) -> Iterator[Frame]:
    """Frames of (colour file, 16-bit depth file) pairs, depth decoded to metres, in order.

    Up to ``ahead`` pairs are read and decoded in two background threads (image decoding
    releases the GIL) while the caller converts the previous ones.
    """
    with ThreadPoolExecutor(max_workers=2, thread_name_prefix="rlnav-read") as pool:
        pending: deque[Future[Frame]] = deque()
        for rp, dp in pairs:
            pending.append(pool.submit(_read_pair, rp, dp, depth_scale, encoding))
            if len(pending) > ahead:
                yield pending.popleft().result()
        while pending:
            yield pending.popleft().result()


def _check_scale(depth_scale: float, encoding: str) -> None:
    if not (np.isfinite(depth_scale) and depth_scale > 0):
        raise RGBDImportError(f"--depth-scale must be a positive number, got {depth_scale}")
    if encoding not in DEPTH_ENCODINGS:
        raise RGBDImportError(
            f"--depth-encoding {encoding!r} not known; choose from {', '.join(DEPTH_ENCODINGS)}"
        )


def read_rgbd_folder(
    folder: Path, depth_scale: float, encoding: str = "plain"
) -> tuple[int, Iterator[Frame]]:
    """(count, frames) of ``folder/rgb`` (or ``folder/image``) colour images paired by name with
    ``folder/depth`` 16-bit PNG or PGM depth images (see :func:`pair_by_name`)."""
    folder = Path(folder)
    _check_scale(depth_scale, encoding)
    rgb_dir = next((folder / n for n in ("rgb", "image") if (folder / n).is_dir()), None)
    depth_dir = folder / "depth"
    if rgb_dir is None or not depth_dir.is_dir():
        raise RGBDImportError(
            f"{folder}: expected folders {folder}/rgb (or image) and {folder}/depth"
        )
    pairs = pair_by_name(
        _images(rgb_dir, COLOUR_SUFFIXES), _images(depth_dir, DEPTH_SUFFIXES), folder
    )
    return len(pairs), read_rgbd_pairs(pairs, depth_scale, encoding)


SEVEN_SCENES_RE = re.compile(r"^(frame-\d+)\.(color|depth)\.png$")


def read_7scenes(folder: Path, depth_scale: float = 1000.0) -> tuple[int, Iterator[Frame]]:
    """(count, frames) of a 7-Scenes sequence: ``frame-NNNNNN.color.png`` beside
    ``frame-NNNNNN.depth.png`` (millimetres, 65535 unknown), in ``folder`` or its ``seq-*``."""
    folder = Path(folder)
    _check_scale(depth_scale, "plain")
    if not folder.is_dir():
        raise RGBDImportError(f"{folder}: no such folder")
    seqs = sorted(p for p in folder.glob("seq-*") if p.is_dir()) or [folder]
    pairs: list[tuple[Path, Path]] = []
    for seq in seqs:
        found: dict[str, dict[str, Path]] = {}
        for p in sorted(seq.iterdir()):
            m = SEVEN_SCENES_RE.match(p.name)
            if m:
                found.setdefault(m.group(1), {})[m.group(2)] = p
        lone = [f"{seq.name}/{stem}" for stem, d in found.items() if len(d) != 2]
        if lone:
            raise RGBDImportError(
                f"{seq}: {len(lone)} frames lack their colour or depth image, e.g. "
                + ", ".join(lone[:3])
            )
        pairs += [(d["color"], d["depth"]) for _, d in sorted(found.items())]
    if not pairs:
        raise RGBDImportError(
            f"{folder}: no 7-Scenes frames (frame-NNNNNN.color.png and .depth.png)"
        )
    return len(pairs), read_rgbd_pairs(pairs, depth_scale)


MIN_FOV_DEG, MAX_FOV_DEG = 1.0, 170.0


def check_intrinsics_fit(k: Intrinsics, shape: tuple[int, ...], name: str) -> None:
    """An RGBDImportError unless pinhole intrinsics ``k`` (pixels) are plausible for frames of
    ``shape`` (H, W): the principal point inside the frame and each field of view within
    [1, 170] degrees (fx 1e308 or cx -1e6 would label every frame from a point cloud that is not
    the scene's)."""
    h, w = shape[:2]
    fov_x = math.degrees(2 * math.atan2(w, 2 * k.fx))
    fov_y = math.degrees(2 * math.atan2(h, 2 * k.fy))
    if not (0 <= k.cx <= w and 0 <= k.cy <= h):
        raise RGBDImportError(
            f"intrinsics cx={k.cx}, cy={k.cy}: the principal point must lie in the first frame "
            f"({name}, {h}x{w} pixels)"
        )
    if not (MIN_FOV_DEG <= fov_x <= MAX_FOV_DEG and MIN_FOV_DEG <= fov_y <= MAX_FOV_DEG):
        raise RGBDImportError(
            f"intrinsics fx={k.fx}, fy={k.fy}: fields of view {fov_x:.3g} x {fov_y:.3g} degrees "
            f"for {name}'s {h}x{w} pixels; expected {MIN_FOV_DEG:g}..{MAX_FOV_DEG:g}"
        )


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
    depth_scale: float | None = None,
    depth_encoding: str = "plain",
    source_files: dict[str, str] | None = None,
    split: str = "test",
) -> Path:
    """Convert, label and write real frames as an rlnav dataset at ``out`` (atomically).

    Every frame's depth must look like an indoor frame (:func:`check_depth`). ``meta.json``
    records the source, the depth scale (raw units per metre) and encoding, the split, and every
    source file's SHA-256 (``source_files`` plus those the frames name). ``overwrite`` replaces
    only an rlnav dataset, never another folder.
    """
    console = console or Console()
    out = Path(out)
    old = temporary_beside(out, "old")
    if not out.exists() and (old / "meta.json").is_file():
        old.rename(out)  # a kill between the two renames of an --overwrite: the old one is back
    if out.exists() and not overwrite:
        raise RGBDImportError(f"{out}: already exists; pass --overwrite to replace it")
    if out.exists():
        try:
            read_meta(out)
        except DatasetError:
            raise RGBDImportError(
                f"{out}: --overwrite replaces only an rlnav dataset, and this folder is not one "
                "(no valid meta.json); choose another --out"
            ) from None
    if (
        not (intrinsics.fx > 0 and intrinsics.fy > 0)
        or not np.isfinite([intrinsics.fx, intrinsics.fy, intrinsics.cx, intrinsics.cy]).all()
    ):
        raise RGBDImportError(
            f"intrinsics fx={intrinsics.fx}, fy={intrinsics.fy}, cx={intrinsics.cx}, "
            f"cy={intrinsics.cy}: fx and fy must be positive, all finite"
        )
    files: dict[str, str] = dict(source_files or {})
    params = CostParams.named(cost)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(dir=out.parent, prefix=f".{out.name}.", suffix=TMP))
    try:
        labeller, k_out = None, None
        buffer: dict[str, list] = {f: [] for f in FIELDS}
        shard = 0
        with Progress(
            TextColumn("[bold]import"),
            BarColumn(),
            MofNCompleteColumn(),
            TextColumn("{task.fields[rate]}"),
            console=console,
            refresh_per_second=4,
        ) as progress:
            task = progress.add_task("import", total=count, rate="")
            for i, (rgb, depth, name, sources) in enumerate(frames):
                if rgb.shape[:2] != depth.shape:
                    raise RGBDImportError(
                        f"{name}: colour {rgb.shape[:2]} and depth {depth.shape} sizes differ"
                    )
                check_depth(depth, name, depth_scale)
                if i == 0:
                    check_intrinsics_fit(intrinsics, depth.shape, name)
                _, _, ch, cw = crop_box(depth.shape, size)
                if ch < size[0] or cw < size[1]:
                    raise RGBDImportError(
                        f"{name}: {depth.shape[0]}x{depth.shape[1]} frame, {ch}x{cw} after "
                        f"cropping to the aspect of --size {size[0]}x{size[1]}; frames are "
                        "never enlarged: choose a smaller --size"
                    )
                files.update(sources)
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
                speed = progress.tasks[0].speed
                progress.update(task, rate=f"{speed:,.1f} frames/s" if speed else "")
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
                "split": split,
                "depth_scale": depth_scale,
                "depth_encoding": depth_encoding,
                "source_files": files,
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
        if out.exists():  # swap in the new one, then drop the old (a kill between: see above)
            shutil.rmtree(old, ignore_errors=True)
            out.rename(old)
            tmp.rename(out)
            shutil.rmtree(old, ignore_errors=True)
        else:
            tmp.rename(out)
    except BaseException as exc:
        full = disk_full(out, exc)  # before the temporary goes: it holds the space
        shutil.rmtree(tmp, ignore_errors=True)
        if full is not None:
            raise full from exc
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
