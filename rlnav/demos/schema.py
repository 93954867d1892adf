"""What a demo dataset (``rlnav data demos``, a DAgger round) must hold, checked before LeRobot
reads it.

A demo dataset is a LeRobot v3 folder plus ``meta/rlnav_demos.json`` (the :class:`DemoSpec` it
was recorded with). The spec is also carried inside LeRobot's own metadata, in ``meta/info.json``
as the ``action`` feature's ``info.rlnav_demos`` (less the episode count and offset, which an
edit changes), because LeRobot's tools keep a feature's ``info`` and drop files they do not
know: a copy made by ``lerobot-edit-dataset`` (episodes deleted, a split, a merge of recordings
with the same spec) is read from it (:func:`load_demo_spec`).

LeRobot trusts its files: a count in ``meta/info.json`` that the parquet files do not hold, an
action outside the five primitives (a torch ``IndexError`` deep in the loss), an image that is
not a PNG or is 10,000 pixels square (decoded whole, once per frame: the machine runs out of
memory) all reach it. Here every key rlnav reads has its type and range, the spec, ``info.json``
and the parquet files agree, and each image's PNG header (not its pixels) is read for its size,
so a decompression bomb is refused before anything is decoded. Each failure is one
:class:`~rlnav.data.format.DatasetError` naming the file, the key or column and what was
expected.
"""

from __future__ import annotations

import dataclasses
import io
import warnings
from pathlib import Path
from typing import Any

import numpy as np

from rlnav.core.files import read_json
from rlnav.core.json_values import is_whole
from rlnav.data.format import DatasetError
from rlnav.sim.primitives import DEFAULT_PRIMITIVES
from rlnav.sim.settings import MAX_IMAGE_PX
from rlnav.world.config import ConfigError, resolve_family_path

MAX_EPISODES = 10_000_000
FINITE_COLUMNS = (
    "observation.goal",
    "pose",
    "next.reward",
    "observation.depth",
    "observation.normal",
)




def check_spec(path: Path, raw: Any, meta: Path | None = None) -> dict[str, Any]:
    """``raw`` (the parsed ``rlnav_demos.json`` at ``path``) as :class:`DemoSpec` keyword
    arguments (tuples for lists), or a DatasetError naming ``path`` and the key. ``meta`` is
    the dataset's ``meta/`` folder (default ``path``'s folder), where a family file's copy is."""
    from rlnav.demos.record import DEMO_IMAGES, TASK_PROMPTS, DemoSpec

    if not isinstance(raw, dict):
        raise DatasetError(
            f"{path}: expected a JSON object (the spec the demos were recorded with)"
        )
    fields = {f.name: f for f in dataclasses.fields(DemoSpec)}
    unknown = sorted(set(raw) - set(fields))
    if unknown:
        raise DatasetError(
            f"{path}: key {unknown[0]!r} is not a demo setting; expected {', '.join(fields)}"
        )
    required = ("family", "episodes", "seed", "task", "split", "images", "size")
    missing = [k for k in required if k not in raw]
    if missing:
        raise DatasetError(f"{path}: key {missing[0]!r} missing; not an rlnav demo dataset")
    out = dict(raw)
    for key in ("family", "task", "split", "expert"):
        if key in raw and not isinstance(raw[key], str):
            raise DatasetError(f"{path}: key {key!r} = {raw[key]!r}; expected a string")
    for key, low, high in (
        ("episodes", 1, MAX_EPISODES),
        ("seed", 0, 2**31 - 1),
        ("offset", 0, 2**40),
    ):
        if key in raw and not is_whole(raw[key], low, high):
            raise DatasetError(
                f"{path}: key {key!r} = {raw[key]!r}; expected a whole number in [{low}, {high}]"
            )
    size = raw["size"]
    if not (
        isinstance(size, list)
        and len(size) == 2
        and all(is_whole(v, 8, MAX_IMAGE_PX) for v in size)
    ):
        raise DatasetError(
            f"{path}: key 'size' = {size!r}; expected [height, width] in 8..{MAX_IMAGE_PX}"
        )
    images = raw["images"]
    if not (
        isinstance(images, list)
        and "rgb" in images
        and all(k in DEMO_IMAGES for k in images)
        and len(set(images)) == len(images)
    ):
        raise DatasetError(
            f"{path}: key 'images' = {images!r}; expected rgb and optionally depth, normal"
        )
    if "extra" in raw and not isinstance(raw["extra"], dict):
        raise DatasetError(f"{path}: key 'extra' = {raw['extra']!r}; expected a JSON object")
    if raw["task"] not in TASK_PROMPTS or raw.get("expert", "privileged") != "privileged":
        raise DatasetError(
            f"{path}: key 'task' = {raw['task']!r}, 'expert' = {raw.get('expert')!r}; expected "
            f"{' or '.join(TASK_PROMPTS)} and 'privileged'"
        )
    if is_family_file(raw["family"]):
        # a family file was recorded as the dataset's own copy: that is what is read, never a
        # file elsewhere that the spec names
        own = Path(meta or Path(path).parent) / FAMILY_FILE
        if own.is_symlink() or not own.is_file():
            raise DatasetError(
                f"{path}: key 'family' = {raw['family']!r} names a family file, and the dataset "
                f"holds no copy of it ({own}); rlnav reads no file a dataset names"
            )
        out["family"] = str(own)
    try:
        resolve_family_path(out["family"])
    except ConfigError as exc:
        raise DatasetError(f"{path}: key 'family': {exc}") from None
    out["images"], out["size"] = tuple(images), tuple(size)
    return out


FAMILY_FILE = "family.yaml"  # in meta/: the family file demos were recorded in, copied
CARRIER_FEATURE, CARRIER_KEY = "action", "rlnav_demos"  # info.json: features.action.info.<key>
CARRIED = ("family", "seed", "task", "split", "images", "size", "expert", "extra")
FAMILY_TEXT = "family_yaml"  # the carrier's copy of a family file's text


def carried_spec(spec: Any) -> dict[str, Any]:
    """What ``meta/info.json`` carries of a :class:`DemoSpec` (the ``action`` feature's
    ``info.rlnav_demos``): every setting but the episode count and offset, which
    ``lerobot-edit-dataset`` changes and LeRobot's merge must not see differ, and a family
    file's text, since the tools drop ``meta/family.yaml`` too."""
    out = {k: v for k, v in spec.to_json().items() if k in CARRIED}
    if is_family_file(spec.family):
        out[FAMILY_TEXT] = Path(spec.family).read_text(encoding="utf-8")
    return out


def _carrier(info_path: Path, info: Any) -> dict[str, Any] | None:
    """The spec ``info`` (the parsed ``info_path``) carries (checked for its keys, not their
    values), or None."""
    features = info.get("features") if isinstance(info, dict) else None
    feature = features.get(CARRIER_FEATURE) if isinstance(features, dict) else None
    extra = feature.get("info") if isinstance(feature, dict) else None
    key = f"features.{CARRIER_FEATURE}.info"
    if extra is None:
        return None
    if not isinstance(extra, dict):
        raise DatasetError(f"{info_path}: key {key!r} = {extra!r}; expected a JSON object")
    carried = extra.get(CARRIER_KEY)
    if carried is None:
        return None
    key += f".{CARRIER_KEY}"
    if not isinstance(carried, dict):
        raise DatasetError(
            f"{info_path}: key {key!r} = {str(carried)[:60]}; expected a JSON object (the spec)"
        )
    allowed = set(CARRIED) | {FAMILY_TEXT}
    unknown = sorted(set(carried) - allowed)
    if unknown:
        raise DatasetError(
            f"{info_path}: key {key}.{unknown[0]!r} is not a carried demo setting; expected "
            f"{', '.join(sorted(allowed))}"
        )
    text = carried.get(FAMILY_TEXT)
    if text is not None and not (isinstance(text, str) and len(text) <= 1 << 20):
        raise DatasetError(
            f"{info_path}: key {key}.{FAMILY_TEXT!r}; expected a family file's text (at most 1 MiB)"
        )
    return carried


def missing_spec(root: Path) -> str:
    """The one-line error for a folder that holds no demo spec."""
    return (
        f"{Path(root) / 'meta' / 'rlnav_demos.json'}: no such file, and {Path(root) / 'meta'}"
        f"/info.json carries no spec; record demos with `rlnav data demos`"
    )


def load_demo_spec(root: Path) -> Any:
    """The :class:`DemoSpec` a demo dataset at ``root`` was recorded with, checked, or None
    where the folder has no spec. ``meta/rlnav_demos.json`` is read where it exists (its
    carried copy in ``meta/info.json`` must agree with it); otherwise the copy LeRobot's tools
    kept, with the episode count from ``info.json`` and, for a family file, ``meta/family.yaml``
    written back from the carried text."""
    from rlnav.core.files import atomic_write
    from rlnav.demos.record import SPEC_FILE, DemoSpec

    meta = Path(root) / "meta"
    spec_path, info_path = meta / SPEC_FILE, meta / "info.json"
    info = read_json(info_path, DatasetError, max_bytes=16 << 20) if info_path.is_file() else None
    carried = _carrier(info_path, info) if info is not None else None
    own = meta / FAMILY_FILE
    if spec_path.exists():
        raw = read_json(spec_path, DatasetError)
        spec = DemoSpec(**check_spec(spec_path, raw))
        if carried is not None:
            for key in CARRIED:
                if carried.get(key) != raw.get(key, carried.get(key)):
                    raise DatasetError(
                        f"{info_path}: its carried spec says {key} = {carried.get(key)!r}, "
                        f"{spec_path} says {raw.get(key)!r}; one of them was changed"
                    )
            text = carried.get(FAMILY_TEXT)
            if text is not None and own.is_file() and own.read_text(encoding="utf-8") != text:
                raise DatasetError(
                    f"{own}: not the family file {info_path} carries; one of them was changed"
                )
        return spec
    if carried is None or not isinstance(info, dict):
        return None
    episodes = info.get("total_episodes")
    if not is_whole(episodes, 1, MAX_EPISODES):
        raise DatasetError(
            f"{info_path}: key 'total_episodes' = {episodes!r}; expected a whole number in "
            f"[1, {MAX_EPISODES}]"
        )
    raw = {k: v for k, v in carried.items() if k != FAMILY_TEXT}
    raw |= {"episodes": episodes, "offset": 0}
    text = carried.get(FAMILY_TEXT)
    if isinstance(raw.get("family"), str) and is_family_file(raw["family"]):
        if text is None:
            raise DatasetError(
                f"{info_path}: its carried spec names a family file and holds no copy of it"
            )
        if own.is_symlink() or (own.is_file() and own.read_text(encoding="utf-8") != text):
            raise DatasetError(f"{own}: not the family file {info_path} carries")
        if not own.exists():
            try:
                atomic_write(own, text.encode("utf-8"))  # a LeRobot tool dropped the copy
            except OSError as exc:
                raise DatasetError(
                    f"{own}: cannot write back the family file {info_path} carries ({exc})"
                ) from None
    return DemoSpec(**check_spec(Path(f"{info_path} ({CARRIER_FEATURE}.info)"), raw, meta))


def is_family_file(family: str) -> bool:
    """Whether a demo spec's ``family`` names a YAML file rather than a built-in family."""
    return Path(family).suffix in (".yaml", ".yml")


def store_family(family: str, meta: Path) -> None:
    """Copy the family file ``family`` names (if it names one) into a dataset's ``meta/``."""
    if is_family_file(family):
        import shutil

        meta.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(family, meta / FAMILY_FILE)


def _check_features(info_path: Path, info: dict[str, Any], spec: Any) -> None:
    """``info.json``'s features must be exactly those a recording of ``spec`` writes (rlnav's
    and LeRobot's own), each of its dtype and shape."""
    from lerobot.utils.constants import DEFAULT_FEATURES

    from rlnav.demos.record import features as recorded

    features = info.get("features")
    if not isinstance(features, dict):
        raise DatasetError(f"{info_path}: key 'features' missing or not an object")
    expected = {**recorded(spec), **DEFAULT_FEATURES}
    names = f"the demo spec says size {spec.size[0]}x{spec.size[1]}, images {list(spec.images)}"
    for key in sorted(set(expected) | set(features)):
        if key not in features:
            raise DatasetError(f"{info_path}: feature {key!r} missing ({names})")
        if key not in expected:
            raise DatasetError(f"{info_path}: feature {key!r} is not one rlnav records ({names})")
        feature, want = features[key], expected[key]
        shape = list(want["shape"])
        if (
            not isinstance(feature, dict)
            or feature.get("dtype") != want["dtype"]
            or feature.get("shape") != shape
        ):
            got = feature
            if isinstance(feature, dict):
                got = [feature.get("dtype"), feature.get("shape")]
            raise DatasetError(
                f"{info_path}: feature {key!r} is {got!r}; expected {want['dtype']} of shape "
                f"{shape} ({names})"
            )


def _check_info(info_path: Path, info: Any, spec: Any) -> dict[str, Any]:
    # the layout and version of the LeRobot rlnav records with; rlnav writes no other
    from lerobot.datasets.dataset_metadata import CODEBASE_VERSION
    from lerobot.datasets.utils import DEFAULT_DATA_PATH as DATA_PATH

    if not isinstance(info, dict):
        raise DatasetError(f"{info_path}: expected a JSON object (LeRobot's dataset info)")
    for key, low, high in (
        ("total_episodes", 1, MAX_EPISODES),
        ("total_frames", 1, 10**12),
        ("fps", 1, 1000),
        ("chunks_size", 1, 10**9),  # these three size what LeRobot writes (a DAgger merge)
        ("data_files_size_in_mb", 1, 10**9),
        ("video_files_size_in_mb", 1, 10**9),
    ):
        if not is_whole(info.get(key), low, high):
            raise DatasetError(
                f"{info_path}: key {key!r} = {info.get(key)!r}; expected a whole number in "
                f"[{low}, {high}]"
            )
    if info["total_frames"] < info["total_episodes"]:
        raise DatasetError(
            f"{info_path}: {info['total_frames']} frames in {info['total_episodes']} episodes; "
            "every episode has a frame"
        )
    if info.get("codebase_version") != CODEBASE_VERSION:
        raise DatasetError(
            f"{info_path}: key 'codebase_version' = {info.get('codebase_version')!r}; expected "
            f"{CODEBASE_VERSION!r} (LeRobot's dataset format this rlnav reads)"
        )
    if info.get("data_path") != DATA_PATH or info.get("video_path") is not None:
        raise DatasetError(
            f"{info_path}: key 'data_path' = {info.get('data_path')!r}, 'video_path' = "
            f"{info.get('video_path')!r}; expected {DATA_PATH!r} and null (rlnav's layout)"
        )
    _check_features(info_path, info, spec)
    return info


def _check_images(path: Path, column: Any, size: tuple[int, int]) -> None:
    """Each row's PNG header: an image of ``size`` (H, W), RGB, its bytes in the file (a
    ``path`` would be read from wherever it points)."""
    from PIL import Image, UnidentifiedImageError

    h, w = size
    for row, cell in enumerate(column.to_pylist()):
        data = cell.get("bytes") if isinstance(cell, dict) else None
        if not isinstance(data, bytes):
            raise DatasetError(
                f"{path}: column 'observation.images.rgb' row {row} holds no image bytes"
            )
        try:
            with warnings.catch_warnings():  # a bomb's size is refused below, not warned of
                warnings.simplefilter("ignore", Image.DecompressionBombWarning)
                with Image.open(io.BytesIO(data), formats=["PNG"]) as img:  # the header only
                    got, mode = img.size, img.mode
        except (UnidentifiedImageError, Image.DecompressionBombError, OSError, ValueError):
            raise DatasetError(
                f"{path}: column 'observation.images.rgb' row {row} is not a PNG image"
            ) from None
        if got != (w, h) or mode != "RGB":
            raise DatasetError(
                f"{path}: column 'observation.images.rgb' row {row} is a {got[1]}x{got[0]} "
                f"{mode} image; expected {h}x{w} RGB"
            )


def _arrow_matches(kind: Any, dtype: str, shape: list[int]) -> bool:
    """Whether a parquet column's arrow type stores a LeRobot feature of ``dtype`` and
    ``shape`` as LeRobot writes it (shape ``[1]`` as a scalar, images as bytes and a path)."""
    import pyarrow as pa

    if isinstance(kind, pa.ExtensionType):  # the datasets library's ArrayND for 2-D and up
        kind = kind.storage_type
    if dtype == "image":
        return pa.types.is_struct(kind) and {f.name for f in kind} == {"bytes", "path"}
    base = {"float32": pa.float32(), "int64": pa.int64(), "bool": pa.bool_()}.get(dtype)
    if base is None:
        return False
    if list(shape) == [1]:
        return kind == base
    for n in shape:  # outermost axis first
        if not (pa.types.is_list(kind) or pa.types.is_fixed_size_list(kind)):
            return False
        if pa.types.is_fixed_size_list(kind) and kind.list_size != n:
            return False
        kind = kind.value_type
    return kind == base


def _check_parquet(
    path: Path, spec: Any, info: dict[str, Any], first_row: int
) -> tuple[int, set[int]]:
    """(rows, episode indices) of one data file whose rows start at ``first_row`` of the
    dataset: every feature's column present and of its type, then the values checked."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    features = info["features"]
    try:
        schema = pq.read_schema(path)
    except (pa.ArrowException, OSError) as exc:
        first = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise DatasetError(f"{path}: not a readable parquet file ({first[:120]})") from None
    for name, feature in features.items():
        if name not in schema.names:
            raise DatasetError(f"{path}: column {name!r} missing (meta/info.json has it)")
        kind = schema.field(name).type
        if not _arrow_matches(kind, feature.get("dtype"), feature.get("shape") or []):
            raise DatasetError(
                f"{path}: column {name!r} is {kind}; meta/info.json says "
                f"{feature.get('dtype')} of shape {feature.get('shape')}"
            )
    try:
        table = pq.read_table(path, columns=list(features))
    except (pa.ArrowException, OSError) as exc:
        first = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise DatasetError(f"{path}: not a readable parquet file ({first[:120]})") from None
    for name in features:
        if table.column(name).null_count:
            raise DatasetError(f"{path}: column {name!r} holds nulls")

    def values(name: str) -> np.ndarray:
        col = table.column(name).combine_chunks()
        if isinstance(col, pa.ExtensionArray):
            col = col.storage
        while pa.types.is_list(col.type) or pa.types.is_fixed_size_list(col.type):
            col = col.flatten()
        return np.asarray(col.to_numpy(zero_copy_only=False))

    n_primitives = len(DEFAULT_PRIMITIVES)
    for name in ("action", "flown_action"):
        if name in features:
            a = values(name)
            if a.size and (a.min() < 0 or a.max() >= n_primitives):
                raise DatasetError(
                    f"{path}: column {name!r} holds values outside 0..{n_primitives - 1}"
                    f" (one of the {n_primitives} primitives expected)"
                )
    for name in FINITE_COLUMNS:
        if name in features and not bool(np.isfinite(values(name)).all()):
            raise DatasetError(f"{path}: column {name!r} holds NaN or inf")
    _check_order(path, info, first_row, {n: values(n) for n in ORDER_COLUMNS if n in features})
    _check_images(path, table.column("observation.images.rgb"), spec.size)
    return table.num_rows, {int(e) for e in np.unique(values("episode_index"))}


ORDER_COLUMNS = (
    "index",
    "episode_index",
    "frame_index",
    "timestamp",
    "task_index",
    "next.done",
    "next.success",
    "world_seed",
    "start_seed",
)


def _check_order(path: Path, info: dict[str, Any], first: int, v: dict[str, np.ndarray]) -> None:
    """The bookkeeping LeRobot and rlnav read: rows numbered from ``first``, episodes in order
    with frames 0, 1, ... at 1/fps seconds apart, tasks known, an episode's seeds constant and
    ``next.done`` on its last frame only."""

    def bad(name: str, expected: str) -> DatasetError:
        return DatasetError(f"{path}: column {name!r} is not {expected}")

    n = len(v["index"])
    if not np.array_equal(v["index"], np.arange(first, first + n)):
        raise bad("index", f"the rows' numbers {first}..{first + n - 1}")
    episodes = v["episode_index"]
    if n and (np.any(np.diff(episodes) < 0) or episodes.min() < 0):
        raise bad("episode_index", "episode numbers >= 0 in order")
    starts = np.r_[True, episodes[1:] != episodes[:-1]] if n else np.zeros(0, bool)
    ends = np.r_[starts[1:], True] if n else np.zeros(0, bool)
    begin = np.maximum.accumulate(np.where(starts, np.arange(n), 0))
    if not np.array_equal(v["frame_index"], np.arange(n) - begin):
        raise bad("frame_index", "0, 1, ... within each episode")
    if "timestamp" in v and not np.allclose(
        v["timestamp"], v["frame_index"] / info["fps"], rtol=0, atol=1e-4
    ):
        raise bad("timestamp", f"frame_index / fps ({info['fps']})")
    tasks = info.get("total_tasks")
    if "task_index" in v and (
        not is_whole(tasks, 1, 10**6)
        or np.any(v["task_index"] < 0)
        or np.any(v["task_index"] >= tasks)
    ):
        raise bad("task_index", f"one of the {tasks} tasks")
    if "next.done" in v and not np.array_equal(v["next.done"], ends):
        raise bad("next.done", "true on each episode's last frame only")
    if "next.success" in v and np.any(v["next.success"] & ~ends):
        raise bad("next.success", "true only on an episode's last frame")
    for name in ("world_seed", "start_seed"):
        if name in v and (np.any(v[name] < 0) or np.any(v[name] != v[name][begin])):
            raise bad(name, "a seed >= 0, the same through each episode")


def check_demos(root: Path) -> Any:
    """The :class:`DemoSpec` a demo dataset at ``root`` was recorded with, after checking its
    spec, ``meta/info.json`` and every data file against each other (see module doc)."""
    root = Path(root)
    spec = load_demo_spec(root)
    if spec is None:
        raise DatasetError(missing_spec(root))
    info_path = root / "meta" / "info.json"
    info = _check_info(info_path, read_json(info_path, DatasetError, max_bytes=16 << 20), spec)
    for needed in ("tasks.parquet", "episodes"):
        if not (root / "meta" / needed).exists():
            raise DatasetError(f"{root / 'meta' / needed}: no such file; the dataset is incomplete")
    data = root / "data"
    paths = sorted(data.glob("*/*.parquet")) if data.is_dir() else []
    if not paths:
        raise DatasetError(f"{data}: no parquet files; not a LeRobot dataset")
    inside = root.resolve()
    rows, episodes = 0, set[int]()
    for path in paths:
        if path.is_symlink() or path.parent.is_symlink() or not path.is_file():
            raise DatasetError(f"{path}: a link or not a regular file; a dataset holds its files")
        if not path.resolve().is_relative_to(inside):
            raise DatasetError(f"{path}: outside {root}")
        n, eps = _check_parquet(path, spec, info, rows)
        rows, episodes = rows + n, episodes | eps
    if rows != info["total_frames"] or episodes != set(range(info["total_episodes"])):
        raise DatasetError(
            f"{info_path}: says {info['total_frames']} frames in {info['total_episodes']} episodes;"
            f" {data} holds {rows} frames in {len(episodes)} episodes"
        )
    return spec
