"""A demo dataset's content hash, written once when it is recorded and checked when it is used.

:func:`record_content` writes ``meta/rlnav_content.json`` as the last step of a recording: the
size and SHA-256 of every file under the dataset's root, and the hash of them all
(:func:`demos_content_hash`). :func:`verify_content` reads every file again and compares, so a
BC run that records the hash of its demos records the recording's, or stops with one line
naming the file that changed since. A dataset without the file (recorded before it existed, or
a copy made by ``lerobot-edit-dataset``, which writes LeRobot's metadata afresh and drops files
it does not know) is hashed as it is, with nothing to compare.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import Any

from rlnav.core.files import atomic_write, read_json
from rlnav.data.format import DatasetError

CONTENT_FILE = "rlnav_content.json"  # in meta/, written last by a recording


def _is_hex64(value: Any) -> bool:
    return (
        isinstance(value, str) and len(value) == 64 and all(c in "0123456789abcdef" for c in value)
    )


def _digests(root: Path) -> tuple[str, dict[str, dict[str, Any]]]:
    """The dataset's hash and each file's size and SHA-256, from one read of every file
    (relative POSIX paths in path order; the content file itself is left out)."""
    total = hashlib.sha256()
    files: dict[str, dict[str, Any]] = {}
    own = root / "meta" / CONTENT_FILE
    for path in sorted(p for p in root.rglob("*") if p.is_file() and p != own):
        data = path.read_bytes()
        name = path.relative_to(root).as_posix()
        total.update(f"{name}|{len(data)}|".encode())
        total.update(data)
        files[name] = {"bytes": len(data), "sha256": hashlib.sha256(data).hexdigest()}
    return total.hexdigest(), files


def demos_content_hash(root: Path) -> str:
    """SHA-256 (hex) of what a demo dataset holds: every file under ``root`` (its spec,
    LeRobot's metadata and every parquet file; not ``meta/rlnav_content.json``), in path order,
    each as its relative path, size and bytes. Two datasets with the same hash hold the same
    episodes byte for byte; one changed pixel changes it. Call it on a dataset
    :func:`rlnav.demos.schema.check_demos` accepted (no links)."""
    return _digests(Path(root))[0]


def record_content(root: Path) -> str:
    """Write ``meta/rlnav_content.json`` for the dataset at ``root`` (atomically); its hash."""
    root = Path(root)
    total, files = _digests(root)
    body = {"sha256": total, "files": files}
    atomic_write(root / "meta" / CONTENT_FILE, json.dumps(body, indent=1).encode())
    return total


def verify_content(root: Path) -> tuple[str, bool]:
    """The dataset's hash (:func:`demos_content_hash`) and whether it was checked against the
    one written at recording. A file that differs from the recording, is missing or was added
    since is a one-line :class:`DatasetError` naming it."""
    root = Path(root)
    path = root / "meta" / CONTENT_FILE
    total, files = _digests(root)
    if not path.exists() and not path.is_symlink():
        return total, False
    written = read_json(path, DatasetError, max_bytes=64 << 20)
    listed = written.get("files") if isinstance(written, dict) else None
    if (
        not isinstance(listed, dict)
        or not _is_hex64(written.get("sha256"))
        or set(written) != {"sha256", "files"}
        or not all(
            isinstance(v, dict) and set(v) == {"bytes", "sha256"} and _is_hex64(v["sha256"])
            for v in listed.values()
        )
    ):
        raise DatasetError(
            f'{path}: expected {{"sha256": HEX, "files": {{PATH: {{"bytes": N, '
            '"sha256": HEX}}}}, as a recording writes it'
        )
    fix = f"record it again, or remove {path} if the change was meant"
    for name, entry in files.items():
        if name not in listed:
            raise DatasetError(
                f"{root / name}: added after the recording ({path} lists no such file); {fix}"
            )
        if listed[name] != entry:
            raise DatasetError(f"{root / name}: differs from the recording ({path}); {fix}")
    for name in listed:
        if name not in files:
            raise DatasetError(f"{root / name}: missing; the recording wrote it ({path}); {fix}")
    if written["sha256"] != total:  # every file agrees, so only the total itself was changed
        raise DatasetError(f"{path}: key 'sha256' is not the hash of the files it lists; {fix}")
    return total, True
