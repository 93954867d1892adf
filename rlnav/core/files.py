"""Atomic writes, and the sweep of what a killed writer leaves behind.

Every rlnav writer puts a file or folder under its final name by writing a hidden temporary
beside it and renaming it (``os.replace``), so that a kill leaves either the old artefact or the
new one under the final name, never half of one. What a kill does leave is the temporary:
``.NAME.rlnav-tmp``, ``.NAME.XXXX.rlnav-tmp`` or ``.NAME.XXXX.rlnav-tmp.EXT`` (a hidden name
ending in rlnav's own ``.rlnav-tmp`` part, which no user file is expected to have).
:func:`sweep_temporaries` removes those, and only those; every command that writes to ``--out``
calls it first, so that a rerun or a ``--resume`` ends with no leftovers, and a user's own
``.notes.tmp`` stays.
"""

from __future__ import annotations

import contextlib
import errno
import json
import os
import re
import shutil
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

TEMPORARY = re.compile(r"^\..+\.rlnav-(tmp|old)(\.[A-Za-z0-9]+)?$")
TMP = ".rlnav-tmp"  # the end of every temporary's name (a user's ".x.tmp" is not swept)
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
    if path.exists() and not (path.is_dir() if folder else path.is_file()):
        # a FIFO, a device or a socket: renaming over it would destroy it
        raise OSError(
            errno.EEXIST, "not a regular file; rlnav writes only to files or new paths", str(path)
        )
    if folder:
        tmp = Path(tempfile.mkdtemp(dir=path.parent, prefix=f".{path.name}.", suffix=TMP))
        tmp.chmod(0o777 & ~_UMASK)
    else:
        fd, name = tempfile.mkstemp(
            dir=path.parent, prefix=f".{path.name}.", suffix=f"{TMP}{suffix}"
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


def temporary_beside(path: Path, kind: str = "tmp") -> Path:
    """The fixed temporary name beside ``path`` (``.NAME.rlnav-tmp``; ``kind="old"`` for the
    previous version of a folder being replaced) for writers that cannot use :func:`replacing`."""
    return Path(path).with_name(f".{Path(path).name}.rlnav-{kind}")


def is_temporary(path: Path) -> bool:
    """Whether ``path``'s name is one of the temporaries rlnav's writers use."""
    return bool(TEMPORARY.match(path.name))


def sweep_temporaries(out: Path) -> list[Path]:
    """Remove the temporaries of ``out`` left by killed writers: those of its own name beside it
    (``.OUT.*.rlnav-tmp`` in its parent, as a folder written whole leaves) and, when ``out`` is a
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


MAX_JSON_BYTES = 64 << 20
MAX_JSON_DEPTH = 32


def read_json(
    path: Path,
    error: type[Exception] = ValueError,
    max_bytes: int = MAX_JSON_BYTES,
    max_depth: int = MAX_JSON_DEPTH,
) -> Any:
    """The JSON value in ``path``: a regular file of at most ``max_bytes``, UTF-8, nested at
    most ``max_depth`` levels; anything else raises ``error`` with one line naming the file."""
    path = Path(path)
    try:
        if not path.is_file():
            raise error(f"{path}: no such file")
        size = path.stat().st_size
        if size > max_bytes:
            raise error(f"{path}: {size:,} bytes; expected a JSON file under {max_bytes:,}")
        text = path.read_bytes().decode("utf-8")
        value = json.loads(text)
    except UnicodeDecodeError:
        raise error(f"{path}: not UTF-8 text (expected a JSON file)") from None
    except json.JSONDecodeError as exc:
        raise error(f"{path}: not valid JSON ({exc})") from None
    except RecursionError:
        raise error(f"{path}: nested too deeply (at most {max_depth} levels)") from None
    except OSError as exc:
        raise error(f"{path}: cannot be read ({exc.strerror})") from None
    if nesting_depth(value, max_depth) > max_depth:
        raise error(f"{path}: nested more than {max_depth} levels deep")
    return value


def nesting_depth(value: Any, limit: int, level: int = 0) -> int:
    """How deep mappings and lists nest in ``value`` (parsed JSON or YAML), counting no
    further than just past ``limit``."""
    if level > limit:
        return level
    if isinstance(value, dict):
        return max((nesting_depth(v, limit, level + 1) for v in value.values()), default=level + 1)
    if isinstance(value, list):
        return max((nesting_depth(v, limit, level + 1) for v in value), default=level + 1)
    return level


class OutputBusy(OSError):
    """Another process holds the output path's lock (:func:`hold_output`)."""


@contextmanager
def hold_output(out: Path) -> Iterator[None]:
    """Hold ``out`` for this process while the block runs: a lock file ``.NAME.rlnav-lock``
    beside it (``flock``, released when the process ends, however it ends), so that two
    commands never write one output at once; a second one raises :class:`OutputBusy`."""
    import fcntl

    out = Path(out)
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
    except (FileExistsError, NotADirectoryError):  # a file on the way: say so of --out itself
        raise NotADirectoryError(errno.ENOTDIR, os.strerror(errno.ENOTDIR), str(out)) from None
    lock = temporary_beside(out, "lock")  # not a temporary the sweep removes: held, then gone
    while True:
        try:
            fd = os.open(lock, os.O_RDWR | os.O_CREAT, 0o666 & ~_UMASK)
        except OSError as exc:  # an unwritable folder: say so of --out, which the user named
            raise OSError(exc.errno, exc.strerror, str(out)) from None
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            os.close(fd)
            raise OutputBusy(
                errno.EBUSY,
                "another rlnav command is writing there; wait for it or choose another --out",
                str(out),
            ) from None
        try:  # the holder before may have removed the file after we opened it: open it anew
            same = os.stat(lock).st_ino == os.fstat(fd).st_ino
        except FileNotFoundError:
            same = False
        if same:
            break
        os.close(fd)
    try:
        yield
    finally:
        with contextlib.suppress(OSError):
            os.unlink(lock)
        os.close(fd)


def glob_escape(name: str) -> str:
    """``name`` with glob's special characters escaped."""
    return re.sub(r"([*?\[])", r"[\1]", name)
