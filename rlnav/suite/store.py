"""The episode store: every evaluated episode of a suite, one Parquet file per batch flown.

``STORE/<policy id>/<spec id>/<first episode>-<count>.parquet``, each row one
:class:`~rlnav.eval.closed_loop.EpisodeRecord` (its metrics, decision latencies and
trajectory) plus the policy's and the episodes' identities:

- the **policy id** hashes what decides its actions: algo, backbone and mode, fusion and
  frames, training seed, its recipe (less the paths of its data) and the bytes of its weights
  (every ``*.safetensors`` file of the run and its ``pretrained_model/``), or a reference
  policy's name; both with rlnav's version;
- the **spec id** hashes the episodes' source: the family (its YAML file's bytes), task, split,
  first start seed and rlnav's version. Episode ``i`` of a spec is always the same world and
  start, so adding test episodes or a policy flies only what the store lacks.

Files are written whole (a temporary file, then a rename), so a killed evaluation leaves
complete files only and the missing batches are flown again. An episode found twice is a
one-line :class:`StoreError`: the store never counts an episode twice. Parquet through
pyarrow, which LeRobot's datasets already need: columnar, typed, compressed, and read by
pandas, DuckDB and Polars as they are.
"""

from __future__ import annotations

import hashlib
from collections.abc import Iterable, Sequence
from dataclasses import fields
from pathlib import Path

from rlnav.eval.closed_loop import EpisodeRecord, EvalSpec, PolicyKey
from rlnav.suite.plan import code_version, digest

RECORD_FIELDS = tuple(f.name for f in fields(EpisodeRecord))
ID_FIELDS = ("policy_id", "spec_id")


class StoreError(ValueError):
    """The store holds something it must not (an episode twice, an unreadable file)."""


def weights_digest(run: Path) -> str:
    """SHA-256 over the bytes of a run folder's weights (``*.safetensors`` in the folder and
    in ``pretrained_model/``), in name order."""
    h = hashlib.sha256()
    files = sorted([*run.glob("*.safetensors"), *run.glob("pretrained_model/*.safetensors")])
    for path in files:
        h.update(path.relative_to(run).as_posix().encode())
        with path.open("rb") as f:
            for block in iter(lambda: f.read(1 << 20), b""):
                h.update(block)
    return h.hexdigest()


def policy_id(key: PolicyKey, run: Path | None, weights: Path | None = None) -> str:
    """The store's id of a policy (see module doc); ``run`` None for a reference policy. The
    recipe enters without the paths of the data it read (the same run trained in another work
    folder is the same policy: its weights say so). ``weights``: the folder inside ``run``
    the policy loads from where it is not the run's own (a BC run's last checkpoint); its
    place in the run enters too."""
    from rlnav.runs import read_record
    from rlnav.suite.plan import PATH_KEYS

    core = (key.algo, key.backbone, key.fusion, key.seed)
    if run is None:
        return digest({"key": core, "version": code_version()})
    recipe = {k: v for k, v in read_record(run)["recipe"].items() if k not in PATH_KEYS}
    ident = {"key": core, "recipe": recipe, "version": code_version()}
    if weights is None or Path(weights) == Path(run):
        ident["weights"] = weights_digest(run)
    else:
        ident["weights"] = weights_digest(Path(weights))
        ident["weights_from"] = Path(weights).relative_to(run).as_posix()
    return digest(ident)


def spec_id(spec: EvalSpec) -> str:
    """The store's id of a spec's episodes (see module doc); the count is not part of it."""
    from rlnav.world.config import resolve_family_path

    family = hashlib.sha256(resolve_family_path(spec.family).read_bytes()).hexdigest()
    return digest(
        {
            "family": [spec.family, family],
            "task": spec.task,
            "split": spec.split,
            "seed": spec.seed,
            "version": code_version(),
        }
    )


class EpisodeStore:
    """The Parquet episode store rooted at ``root`` (see module doc)."""

    def __init__(self, root: Path) -> None:
        self.root = Path(root)

    def _files(self, pid: str | None = None, sid: str | None = None) -> list[Path]:
        return sorted(self.root.glob(f"{pid or '*'}/{sid or '*'}/*.parquet"))

    def flown(self, pid: str, sid: str) -> set[int]:
        """The episode indices of spec ``sid`` the store holds for policy ``pid`` (read from
        the file names: no file is opened)."""
        out: set[int] = set()
        for path in self._files(pid, sid):
            first, count = _span(path)
            span = set(range(first, first + count))
            if span & out:
                raise StoreError(f"{path}: episodes {min(span & out)}.. are in another file too")
            out |= span
        return out

    def add(self, pid: str, sid: str, records: Sequence[EpisodeRecord]) -> Path:
        """Write ``records`` (consecutive episodes of one policy and spec) as one file."""
        import pyarrow as pa
        import pyarrow.parquet as pq

        from rlnav.core.files import replacing

        episodes = [r.episode for r in records]
        first = min(episodes)
        if sorted(episodes) != list(range(first, first + len(episodes))):
            raise StoreError(f"episodes {episodes} are not consecutive; write them in runs")
        taken = self.flown(pid, sid) & set(episodes)
        if taken:
            raise StoreError(f"{self.root / pid / sid}: episode {min(taken)} is stored already")
        rows = [{**r.to_json(), "policy_id": pid, "spec_id": sid} for r in records]
        table = pa.Table.from_pylist(rows)
        path = self.root / pid / sid / f"{first:07d}-{len(records)}.parquet"
        path.parent.mkdir(parents=True, exist_ok=True)
        with replacing(path) as tmp:
            pq.write_table(table, tmp, compression="zstd")
        return path

    def take_from(self, other: EpisodeStore, pid: str, sid: str, episodes: int) -> int:
        """Copy ``other``'s files of policy ``pid`` and spec ``sid`` that lie within the first
        ``episodes`` and overlap nothing this store holds; returns the episodes copied. Equal
        ids are equal episodes (the ids hash the weights, the recipe, the family's file and
        rlnav's version), so an included suite's flights need not be flown again."""
        import shutil

        from rlnav.core.files import replacing

        if Path(other.root).resolve() == self.root.resolve():
            return 0
        have = self.flown(pid, sid)
        copied = 0
        for path in other._files(pid, sid):
            first, count = _span(path)
            span = set(range(first, first + count))
            if first + count > episodes or span & have:
                continue
            dest = self.root / pid / sid / path.name
            dest.parent.mkdir(parents=True, exist_ok=True)
            with replacing(dest) as tmp:
                shutil.copyfile(path, tmp)
            have |= span
            copied += count
        return copied

    def records(self, wanted: Iterable[tuple[str, str, int]] | None = None) -> list[EpisodeRecord]:
        """Every stored episode (or those of ``wanted``: (policy id, spec id, episodes) —
        the first N episodes of each), as records, in policy, spec and episode order."""
        import pyarrow.parquet as pq

        paths: list[tuple[Path, int | None]] = []
        if wanted is None:
            paths = [(p, None) for p in self._files()]
        else:
            for pid, sid, n in wanted:
                paths += [(p, n) for p in self._files(pid, sid) if _span(p)[0] < n]
        out: list[EpisodeRecord] = []
        seen: set[tuple[str, str, int]] = set()
        for path, limit in paths:
            try:
                table = pq.read_table(path)
            except Exception as exc:  # pyarrow raises several kinds for a damaged file
                raise StoreError(f"{path}: not a readable Parquet file ({exc})") from None
            missing = [
                f
                for f in (*RECORD_FIELDS, *ID_FIELDS)
                if f not in table.column_names and f != "recipe"
            ]
            if missing:
                raise StoreError(f"{path}: column {missing[0]!r} missing")
            for row in table.to_pylist():
                ident = (row["policy_id"], row["spec_id"], int(row["episode"]))
                if limit is not None and ident[2] >= limit:
                    continue
                if ident in seen:
                    raise StoreError(f"{path}: episode {ident[2]} of policy {ident[0]} twice")
                seen.add(ident)
                out.append(EpisodeRecord(**{k: row[k] for k in RECORD_FIELDS if k in row}))
        return out

    def count(self) -> int:
        """How many episodes the store holds (from the file names)."""
        return sum(_span(p)[1] for p in self._files())


def _span(path: Path) -> tuple[int, int]:
    """(first episode, count) of a store file's name ``FIRST-COUNT.parquet``."""
    try:
        first, count = path.stem.split("-")
        return int(first), int(count)
    except ValueError:
        raise StoreError(f"{path}: not a store file name (FIRST-COUNT.parquet)") from None


def missing_runs(flown: set[int], episodes: int) -> list[list[int]]:
    """The episodes in ``range(episodes)`` not in ``flown``, as runs of consecutive indices."""
    out: list[list[int]] = []
    for i in range(episodes):
        if i in flown:
            continue
        if out and out[-1][-1] == i - 1:
            out[-1].append(i)
        else:
            out.append([i])
    return out
