"""Atomic writes, and the sweep of what a killed writer leaves behind.

Every rlnav writer puts a file or folder under its final name by writing a hidden temporary
beside it and renaming it (``os.replace``), so that a kill leaves either the old artefact or the
new one under the final name, never half of one. What a kill does leave is the temporary:
``.NAME.tmp``, ``.NAME.XXXX.tmp`` or ``.NAME.tmp.EXT`` (a hidden name with a ``.tmp`` part).
:func:`sweep_temporaries` removes them; every command that writes to ``--out`` calls it first,
so that a rerun or a ``--resume`` ends with no leftovers.
"""

from __future__ import annotations

import os
import re
import shutil
import tempfile
from pathlib import Path

TEMPORARY = re.compile(r"^\..+\.tmp(\.[A-Za-z0-9]+)?$")


def atomic_write(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` so that a crash leaves either the old file or the new one."""
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def is_temporary(path: Path) -> bool:
    """Whether ``path``'s name is one of the temporaries rlnav's writers use."""
    return bool(TEMPORARY.match(path.name))


def sweep_temporaries(out: Path) -> list[Path]:
    """Remove the temporaries of ``out`` left by killed writers: those of its own name beside it
    (``.OUT.*.tmp`` in its parent, as a folder written whole leaves) and, when ``out`` is a
    folder, every temporary under it (hidden folders other than temporaries are not entered).
    Returns what was removed, in no particular order (nothing when ``out`` is absent).
    """
    out = Path(out)
    found: list[Path] = []
    if out.parent.is_dir():
        found += [p for p in out.parent.glob(f".{glob_escape(out.name)}.*") if is_temporary(p)]
    if out.is_dir():
        for folder, dirs, files in os.walk(out):
            here = Path(folder)
            found += [here / n for n in dirs + files if TEMPORARY.match(n)]
            dirs[:] = [d for d in dirs if not d.startswith(".")]
    for p in found:
        if p.is_dir() and not p.is_symlink():
            shutil.rmtree(p, ignore_errors=True)
        else:
            p.unlink(missing_ok=True)
    return found


def glob_escape(name: str) -> str:
    """``name`` with glob's special characters escaped."""
    return re.sub(r"([*?\[])", r"[\1]", name)
