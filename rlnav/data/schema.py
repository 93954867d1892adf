"""What a dataset's ``meta.json`` and shards must hold, checked before anything uses them.

``rlnav data collect`` and ``rlnav data import-rgbd`` write one layout (``rlnav.data.format``);
a dataset from elsewhere, or one edited by hand, is held to it here: every key that code reads
has its type and range, every shard's arrays have the dtype, shape and memory order the writers
give them, and the shards agree with ``meta.json`` and with each other. Each failure is one
:class:`~rlnav.data.format.DatasetError` naming the file, the key or field and what was
expected. The checks read only ``.npy`` headers (the arrays are memory-mapped); the value checks
(finite numbers, label ranges) are in ``rlnav.data.format``.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from rlnav.core.json_values import is_finite, is_whole

MAX_SHARDS = 100_000
MAX_FRAMES = 1_000_000_000
MAX_PRIMITIVES = 64
MAX_SIDE = 4096

# field -> (dtype kind or exact dtype, trailing shape with H, W, P for height, width, primitives)
SHARD_FIELDS: dict[str, tuple[str, tuple[int | str, ...]]] = {
    "rgb": ("uint8", ("H", "W", 3)),
    "depth": ("float32", ("H", "W")),
    "normal": ("float32", ("H", "W", 3)),
    "costs": ("float32", ("P",)),
    "label": ("integer", ()),
    "safe": ("bool", ("P",)),
    "safe2m": ("bool", ("P",)),
    "pose": ("float32", (3,)),
    "world_seed": ("integer", ()),
    "family": ("integer", ()),
    "window": ("integer", ()),
    "step": ("integer", ()),
    "goal": ("float32", (2,)),
    "action": ("integer", ()),
    "map": ("float32", ("H", "W", 1)),
}


def _error(message: str) -> Exception:
    from rlnav.data.format import DatasetError

    return DatasetError(message)






def check_meta(path: Path, meta: Any) -> None:
    """Raise a DatasetError naming ``path`` and the key unless ``meta`` (the parsed
    ``meta.json``) has the keys rlnav reads, of the right types and ranges."""
    if not isinstance(meta, dict):
        raise _error(f"{path}: expected a JSON object, not {type(meta).__name__}")
    for key, high in (("shards", MAX_SHARDS), ("frames", MAX_FRAMES)):
        if key in meta and not is_whole(meta[key], 0, high):
            raise _error(f"{path}: key {key!r} must be a whole number in [0, {high:,}]")
    primitives = meta.get("primitives")
    if not (
        isinstance(primitives, list)
        and 0 < len(primitives) <= MAX_PRIMITIVES
        and all(isinstance(p, str) for p in primitives)
    ):
        raise _error(f"{path}: key 'primitives' must be a list of 1 to {MAX_PRIMITIVES} names")
    k = meta.get("intrinsics")
    if not isinstance(k, dict) or not all(is_finite(k.get(c)) for c in ("fx", "fy", "cx", "cy")):
        raise _error(f"{path}: key 'intrinsics' must be an object of numbers fx, fy, cx, cy")
    if k["fx"] <= 0 or k["fy"] <= 0:
        raise _error(f"{path}: key 'intrinsics': fx and fy must be > 0 (pixels)")
    camera = meta.get("camera")
    if not isinstance(camera, dict) or not all(
        is_whole(camera.get(s), 1, MAX_SIDE) for s in ("height", "width")
    ):
        raise _error(
            f"{path}: key 'camera' must be an object with 'height' and 'width' in "
            f"[1, {MAX_SIDE}] pixels"
        )
    families = meta.get("families", [])
    if not isinstance(families, list) or not all(isinstance(f, str) for f in families):
        raise _error(f"{path}: key 'families' must be a list of names")
    collect = meta.get("collect", {})
    if not isinstance(collect, dict):
        raise _error(f"{path}: key 'collect' must be an object")
    split = meta.get("split")
    if split is not None and not isinstance(split, str):
        raise _error(f"{path}: key 'split' must be a string")
    if split is not None and "split" in collect and collect["split"] != split:
        raise _error(
            f"{path}: key 'split' = {split!r}, but 'collect' records {collect['split']!r}: "
            "which split these frames are from is not clear"
        )


def check_shard(folder: Path, arrays: dict[str, np.ndarray], meta: dict[str, Any]) -> None:
    """Raise a DatasetError naming the ``.npy`` file unless each array of a shard has the
    dtype, shape and memory order rlnav writes (``SHARD_FIELDS``) for ``meta``'s camera and
    primitives, and the ``family`` indices name ``meta``'s families."""
    size = {
        "H": meta["camera"]["height"],
        "W": meta["camera"]["width"],
        "P": len(meta["primitives"]),
    }
    for name, a in arrays.items():
        if name not in SHARD_FIELDS:
            continue
        kind, trailing = SHARD_FIELDS[name]
        want = tuple(size[d] if isinstance(d, str) else d for d in trailing)
        path = folder / f"{name}.npy"
        ok = (
            a.dtype.kind in "iu" and a.dtype.itemsize >= 2
            if kind == "integer"
            else a.dtype == np.dtype(kind)
        )
        if not ok:
            what = "an integer type of 16 bits or more" if kind == "integer" else kind
            raise _error(f"{path}: dtype {a.dtype}; expected {what}")
        if a.ndim != 1 + len(want) or tuple(a.shape[1:]) != want:
            shape = "(frames, " + ", ".join(str(w) for w in want) + ")" if want else "(frames,)"
            raise _error(
                f"{path}: shape {tuple(a.shape)}; expected {shape} (meta.json: a "
                f"{size['H']}x{size['W']} camera, {size['P']} primitives)"
            )
        if a.ndim > 1 and not a.flags.c_contiguous:
            raise _error(f"{path}: stored in Fortran order; expected C order (as rlnav writes)")
    families = meta.get("families") or []
    family = arrays.get("family")
    if family is not None and len(family) and families:
        low, high = int(np.min(family)), int(np.max(family))
        if low < 0 or high >= len(families):
            raise _error(
                f"{folder}/family.npy: indices in [{low}, {high}]; meta.json lists "
                f"{len(families)} families"
            )
