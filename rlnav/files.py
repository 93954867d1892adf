"""Atomic writes, and the sweep of what a killed writer leaves behind.

Every rlnav writer puts a file or folder under its final name by writing a hidden temporary
beside it and renaming it (``os.replace``), so that a kill leaves either the old artefact or the
new one under the final name, never half of one. What a kill does leave is the temporary:
``.NAME.tmp``, ``.NAME.XXXX.tmp`` or ``.NAME.tmp.EXT`` (a hidden name with a ``.tmp`` part).
:func:`sweep_temporaries` removes them; every command that writes to ``--out`` calls it first,
so that a rerun or a ``--resume`` ends with no leftovers.
"""

from __future__ import annotations

import errno
import os
import re
import shutil
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

TEMPORARY = re.compile(r"^\..+\.tmp(\.[A-Za-z0-9]+)?$")
# Free bytes under which a failed write is taken for a full disk. A write that fails for want of
# space has used up what was left, so what remains is less than a block or two.
FULL_BELOW = 1 << 20
_UMASK = os.umask(0)  # read once: the temporaries get the modes a plain open() would give
os.umask(_UMASK)


@contextmanager
def replacing(path: Path, suffix: str = "", folder: bool = False) -> Iterator[Path]:
    """A temporary beside ``path`` to write (a file, or an empty folder if ``folder``), renamed
    to ``path`` when the block ends and removed if it raises, so that ``path`` is the old file
    or the new one, never half of one. ``suffix`` ends the temporary's name (``.png`` for
    writers that pick a format by it). A write that failed on a full disk becomes an
    ``OSError(ENOSPC)`` naming ``path``: NumPy, torch and safetensors report it otherwise."""
    path = Path(path)
    if not folder and path.is_dir():
        raise IsADirectoryError(errno.EISDIR, "a folder is there; expected a file name", str(path))
    if folder:
        tmp = Path(tempfile.mkdtemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp"))
        tmp.chmod(0o777 & ~_UMASK)
    else:
        fd, name = tempfile.mkstemp(
            dir=path.parent, prefix=f".{path.name}.", suffix=f".tmp{suffix}"
        )
        os.close(fd)
        tmp = Path(name)
        tmp.chmod(0o666 & ~_UMASK)  # mkstemp's 0600 would make every result private
    try:
        yield tmp
        if folder and path.is_dir():
            shutil.rmtree(path)
        os.replace(tmp, path)
    except BaseException as exc:
        full = disk_full(path, exc)  # before the temporary goes: it holds the space
        if tmp.is_dir():
            shutil.rmtree(tmp, ignore_errors=True)
        else:
            tmp.unlink(missing_ok=True)
        if full is not None:
            raise full from exc
        raise


def disk_full(path: Path, exc: BaseException) -> OSError | None:
    """``OSError(ENOSPC)`` naming ``path`` if ``exc`` was a write failing on a full disk (the
    file system of ``path`` has less than :data:`FULL_BELOW` bytes free), else None."""
    if not isinstance(exc, Exception):  # a kill or Ctrl-C is not a full disk
        return None
    if not (isinstance(exc, OSError) and exc.errno == errno.ENOSPC):
        where = Path(path)
        while not where.exists() and where != where.parent:
            where = where.parent
        try:
            if shutil.disk_usage(where).free >= FULL_BELOW:
                return None
        except OSError:
            return None
    return OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(path))


def atomic_write(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` so that a crash leaves either the old file or the new one."""
    with replacing(path) as tmp:
        tmp.write_bytes(data)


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
