"""The on-disk dataset format: a folder of shards of memory-mappable ``.npy`` arrays.

::

    DATASET/
      meta.json          format, version, camera intrinsics, labeller, fields (dtype, shape),
                         how it was made (command, family, split, seed, window), shard count
      shard-00000/       one .npy per field, first axis = frames in the shard
        rgb.npy          (n, H, W, 3) uint8
        depth.npy        (n, H, W) float32, metres (0 = unknown)
        normal.npy       (n, H, W, 3) float32, unit, camera frame (OpenCV axes)
        costs.npy        (n, P) float32, the cost label's cost per primitive
        label.npy        (n,) int64, argmin of costs
        safe.npy         (n, P) bool;  safe2m.npy (n, P) bool
        pose.npy         (n, 3) float32 (x, y, heading) in the world (NaN for real frames)
        world_seed.npy   (n,) int64 (-1 for real frames)
        family.npy       (n,) int16, index into meta["families"]
        window.npy       (n,) int64 window id;  step.npy (n,) int64 position in the window
        goal.npy         (n, 2) float32, optional: the env's ``goal`` observation at the frame
                         (distance m, bearing rad of the route 2 m ahead); datasets made before
                         it, and real frames, have none
        action.npy       (n,) int64, optional: the primitive flown from this frame to the next
                         of its window (-1 at a window's last frame): windows are real flights
        sha256           the shard's content digest, written with it (:func:`shard_digest`);
                         datasets written before it have none
      shard-00001/ ...

A shard is written into a temporary folder and renamed into place, so an interrupted writer
loses at most the shard in progress; readers see only complete shards. Reading memory-maps the
arrays (``np.load(mmap_mode="r")``): no pickles, nothing executed.
"""

from __future__ import annotations

import hashlib
import json
import re
import shutil
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from rlnav.core.files import TMP, atomic_write, read_json, replacing
from rlnav.data.schema import check_meta, check_shard

FORMAT = "rlnav-frames"
VERSION = 1
META = "meta.json"
SHARD_RE = re.compile(r"^shard-(\d{5})$")
DIGEST = "sha256"  # in each shard folder: its content digest, hex, written once with the shard
DIGEST_RE = re.compile(r"^[0-9a-f]{64}\n?$")
FIELDS = (
    "rgb",
    "depth",
    "normal",
    "costs",
    "label",
    "safe",
    "safe2m",
    "pose",
    "world_seed",
    "family",
    "window",
    "step",
)

OPTIONAL_FIELDS = ("goal", "action", "map")  # written when given; read when every shard has them


class DatasetError(ValueError):
    """A dataset folder is missing, incomplete or not of this format; the message says which."""


def shard_name(index: int) -> str:
    """Folder name of shard ``index``."""
    return f"shard-{index:05d}"


def write_meta(root: Path, meta: dict[str, Any]) -> None:
    """Write ``meta.json`` atomically."""
    root.mkdir(parents=True, exist_ok=True)
    atomic_write(root / META, json.dumps(meta, indent=2, sort_keys=True).encode())


def read_meta(root: Path) -> dict[str, Any]:
    """Read and check ``meta.json``; a clear DatasetError if it is missing or foreign."""
    path = Path(root) / META
    if not path.is_file():
        raise DatasetError(f"{root}: not an rlnav dataset (no {META})")
    meta = read_json(path, DatasetError, max_bytes=16 << 20)
    if not isinstance(meta, dict):
        raise DatasetError(f"{path}: expected a JSON object, not {type(meta).__name__}")
    if meta.get("format") != FORMAT or meta.get("version") != VERSION:
        raise DatasetError(
            f"{path}: key 'format'/'version' = {meta.get('format')!r}/"
            f"{meta.get('version')!r}; expected {FORMAT!r}/{VERSION}"
        )
    check_meta(path, meta)
    return meta


def shard_digest(arrays: dict[str, np.ndarray]) -> str:
    """SHA-256 (hex) of a shard's content: every field in name order (name, dtype, shape, bytes).
    A single pixel changes it; file sizes do not see that."""
    h = hashlib.sha256()
    for name in sorted(arrays):
        a = np.ascontiguousarray(arrays[name])
        h.update(f"{name}|{a.dtype.str}|{a.shape}|".encode())
        h.update(memoryview(a).cast("B"))
    return h.hexdigest()


def write_shard(root: Path, index: int, arrays: dict[str, np.ndarray]) -> Path:
    """Write one shard atomically (temporary folder, then rename), its content digest
    (:data:`DIGEST`) beside its arrays; returns its folder."""
    missing = [f for f in FIELDS if f not in arrays]
    if missing:
        raise ValueError(f"write_shard: fields missing: {', '.join(missing)}")
    n = {len(a) for a in arrays.values()}
    if len(n) != 1:
        raise ValueError(f"write_shard: fields have different lengths {sorted(n)}")
    final = root / shard_name(index)
    names = FIELDS + tuple(f for f in OPTIONAL_FIELDS if f in arrays)
    with replacing(final, folder=True) as tmp:
        for name in names:
            np.save(tmp / f"{name}.npy", np.ascontiguousarray(arrays[name]), allow_pickle=False)
        (tmp / DIGEST).write_text(shard_digest({n: arrays[n] for n in names}) + "\n")
    return final


def complete_shards(root: Path) -> list[int]:
    """Indices of the shards that were written completely, sorted."""
    out = []
    for p in Path(root).iterdir():
        m = SHARD_RE.match(p.name)
        if m and p.is_dir() and all((p / f"{f}.npy").is_file() for f in FIELDS):
            if p.is_symlink() or any((p / f"{f}.npy").is_symlink() for f in FIELDS):
                raise DatasetError(f"{p}: a symbolic link; a dataset's shards are its own files")
            out.append(int(m.group(1)))
    return sorted(out)


def remove_partial(root: Path) -> None:
    """Delete temporary folders an interrupted writer left behind."""
    for p in Path(root).glob(f".shard-*{TMP}"):
        shutil.rmtree(p, ignore_errors=True)


FINITE_FIELDS = ("depth", "normal", "costs", "goal", "map")  # NaN or inf here trains a NaN model


def _check_complete(
    root: Path, meta: dict[str, Any], indices: list[int], shards: list[dict[str, np.ndarray]]
) -> None:
    """A DatasetError unless the shards on disk are the ones ``meta.json`` promises (all of
    them: an interrupted writer leaves fewer), every field of a shard has its length, values
    that must be finite are, and labels name a primitive."""
    want = meta.get("shards")
    if isinstance(want, int) and (len(indices) != want or indices != list(range(want))):
        raise DatasetError(
            f"{root}/meta.json: key 'shards' = {want}, but the complete shards on disk are "
            f"{len(indices)} ({_span(indices)}): an interrupted writer? rerun it with --resume"
        )
    n_primitives = len(meta.get("primitives") or ()) or None
    total = 0
    for index, shard in zip(indices, shards, strict=True):
        folder = root / shard_name(index)
        n = len(shard["label"])
        total += n
        for name, a in shard.items():
            if len(a) != n:
                raise DatasetError(f"{folder}/{name}.npy: {len(a)} frames, label.npy has {n}")
            if name in FINITE_FIELDS and a.dtype.kind == "f" and not np.isfinite(a).all():
                bad = int(np.count_nonzero(~np.isfinite(a).reshape(n, -1).all(axis=1)))
                raise DatasetError(f"{folder}/{name}.npy: NaN or inf in {bad} of {n} frames")
        label = np.asarray(shard["label"])
        if n and n_primitives and (label.min() < 0 or label.max() >= n_primitives):
            raise DatasetError(
                f"{folder}/label.npy: labels in [{label.min()}, {label.max()}]; expected "
                f"[0, {n_primitives - 1}] (meta.json's primitives)"
            )
    frames = meta.get("frames")
    if isinstance(frames, int) and total < frames:
        raise DatasetError(f"{root}/meta.json: key 'frames' = {frames}, the shards hold {total}")


def _span(indices: list[int]) -> str:
    return "none" if not indices else f"shard-{indices[0]:05d} .. shard-{indices[-1]:05d}"


@dataclass
class FrameDataset:
    """A dataset opened for reading; arrays are memory-mapped, shard by shard.

    ``ds[i]`` is a dict of one frame's fields; ``ds.field(name)`` the whole field as one array
    (a copy for several shards).
    """

    root: Path
    meta: dict[str, Any]
    shards: list[dict[str, np.ndarray]]
    offsets: np.ndarray
    indices: list[int]

    @staticmethod
    def open(root: str | Path) -> FrameDataset:
        """Open a dataset folder (complete shards only)."""
        root = Path(root)
        meta = read_meta(root)
        shards = []
        indices = complete_shards(root)
        optional = tuple(
            f
            for f in OPTIONAL_FIELDS
            if indices and all((root / shard_name(i) / f"{f}.npy").is_file() for i in indices)
        )
        for index in indices:
            folder = root / shard_name(index)
            arrays = {}
            for f in FIELDS + optional:
                try:
                    arrays[f] = np.load(folder / f"{f}.npy", mmap_mode="r", allow_pickle=False)
                except ValueError as exc:  # a pickled object array among them, a torn header
                    raise DatasetError(f"{folder}/{f}.npy: unreadable array ({exc})") from None
            check_shard(folder, arrays, meta)
            shards.append(arrays)
        if not shards:
            raise DatasetError(f"{root}: no complete shards")
        _check_complete(root, meta, indices, shards)
        sizes = [len(s["label"]) for s in shards]
        return FrameDataset(root, meta, shards, np.concatenate([[0], np.cumsum(sizes)]), indices)

    def __len__(self) -> int:
        return int(self.offsets[-1])

    def locate(self, i: int) -> tuple[int, int]:
        """(shard, row) of frame ``i``."""
        if not 0 <= i < len(self):
            raise IndexError(f"frame {i} out of range [0, {len(self)})")
        s = int(np.searchsorted(self.offsets, i, side="right") - 1)
        return s, i - int(self.offsets[s])

    def __getitem__(self, i: int) -> dict[str, np.ndarray]:
        s, r = self.locate(int(i))
        return {f: np.asarray(a[r]) for f, a in self.shards[s].items()}

    def field(self, name: str) -> np.ndarray:
        """One field over all frames, (N, ...)."""
        if name not in self.shards[0]:
            raise KeyError(f"unknown field {name!r}; fields: {', '.join(self.shards[0])}")
        parts = [s[name] for s in self.shards]
        return np.asarray(parts[0]) if len(parts) == 1 else np.concatenate(parts)

    def take(self, indices: np.ndarray, fields: tuple[str, ...]) -> dict[str, np.ndarray]:
        """Frames ``indices`` (any order) of the given fields, gathered shard by shard."""
        indices = np.asarray(indices, dtype=np.int64)
        shard = np.searchsorted(self.offsets, indices, side="right") - 1
        out = {
            f: np.empty((len(indices), *self.shards[0][f].shape[1:]), dtype=self.shards[0][f].dtype)
            for f in fields
        }
        for s in np.unique(shard):
            sel = np.nonzero(shard == s)[0]
            rows = indices[sel] - self.offsets[s]
            order = np.argsort(rows)  # ascending reads from the memory map
            for f in fields:
                out[f][sel[order]] = self.shards[s][f][rows[order]]
        return out

    @property
    def split(self) -> str | None:
        """The split the frames come from (``train``, ``val``, ``test``), None if unrecorded."""
        split = self.meta.get("split", self.meta.get("collect", {}).get("split"))
        return None if split is None else str(split)

    def require_split(self, split: str, role: str) -> None:
        """A DatasetError unless the frames are of ``split`` (``role`` names the setting)."""
        if self.split != split:
            raise DatasetError(
                f"{self.root}/meta.json: key 'split' is {self.split!r}, but {role} needs "
                f"{split!r} frames"
            )

    def has(self, name: str) -> bool:
        """Whether the dataset holds field ``name`` (optional fields: :data:`OPTIONAL_FIELDS`)."""
        return name in self.shards[0]

    def require(self, name: str, role: str, remedy: str) -> None:
        """A DatasetError unless the frames carry the optional field ``name`` (``role`` names
        what needs it, ``remedy`` how to collect a dataset that has it)."""
        if not self.has(name):
            raise DatasetError(f"{self.root}: no {name!r} field, but {role} needs it; {remedy}")

    def require_goal(self, role: str) -> None:
        """:meth:`require` of the ``goal`` field."""
        self.require(
            "goal", role, "collect the dataset again with this version of `rlnav data collect` "
            "(real frames have no route)",
        )

    def require_map(self, role: str) -> None:
        """:meth:`require` of the privileged ``map`` field."""
        self.require("map", role, "collect the dataset with `rlnav data collect --map`")

    def families(self) -> list[str]:
        """Family name per index of the ``family`` field."""
        return list(self.meta.get("families", []))

    def recorded_digests(self) -> list[str | None]:
        """Each shard's digest as written with it (None for a shard written before digests)."""
        out: list[str | None] = []
        for index in self.indices:
            path = self.root / shard_name(index) / DIGEST
            if path.is_symlink():
                raise DatasetError(f"{path}: a symbolic link; a shard's digest is its own file")
            if not path.is_file():
                out.append(None)  # written before digests
                continue
            text = path.read_bytes()[:80].decode("ascii", "replace")
            if not DIGEST_RE.match(text):
                raise DatasetError(f"{path}: not a SHA-256 digest (64 hex digits)")
            out.append(text.strip())
        return out

    def verify(self) -> int:
        """Recompute every shard's digest and compare it with the one written at collection:
        a DatasetError names the first shard whose arrays changed since. Returns how many shards
        had a digest to compare (datasets written before digests have none)."""
        checked = 0
        for index, arrays, recorded in zip(
            self.indices, self.shards, self.recorded_digests(), strict=True
        ):
            if recorded is None:
                continue
            folder = self.root / shard_name(index)
            extra = {  # an optional field that only some shards hold is not read, but digested
                f: np.load(folder / f"{f}.npy", mmap_mode="r", allow_pickle=False)
                for f in OPTIONAL_FIELDS
                if f not in arrays and (folder / f"{f}.npy").is_file()
            }
            if shard_digest({**arrays, **extra}) != recorded:
                raise DatasetError(
                    f"{self.root / shard_name(index)}: its arrays differ from the digest written "
                    f"with them ({DIGEST}): changed since collection"
                )
            checked += 1
        return checked

    def digest(self) -> str:
        """Short identity (16 hex) of the dataset from ``meta.json`` and the shards' recorded
        digests, without reading an array (a shard without one is digested now). Call
        :meth:`verify` first where the content must be what the digests say."""
        h = hashlib.sha256(json.dumps(self.meta, sort_keys=True, separators=(",", ":")).encode())
        for arrays, recorded in zip(self.shards, self.recorded_digests(), strict=True):
            h.update((recorded or shard_digest(arrays)).encode())
        return h.hexdigest()[:16]

    def content_hash(self) -> str:
        """SHA-256 (hex) of what the dataset holds: ``meta.json`` as canonical JSON, then every
        complete shard's every field in order (name, dtype, shape, bytes). Two datasets with the
        same hash hold the same frames, labels and metadata, byte for byte; unlike the file
        sizes, a single pixel changes it."""
        h = hashlib.sha256(json.dumps(self.meta, sort_keys=True, separators=(",", ":")).encode())
        for arrays in self.shards:
            for name in sorted(arrays):
                a = np.ascontiguousarray(arrays[name])
                h.update(f"{name}|{a.dtype.str}|{a.shape}|".encode())
                h.update(memoryview(a).cast("B"))
        return h.hexdigest()
