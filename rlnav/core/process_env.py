"""The process settings of rlnav's reproducible mode, without importing torch.

The libraries under torch read these environment variables once, when torch first uses them,
so the ``rlnav`` command sets them before anything imports torch (``rlnav.core.torch_setup``
explains each setting and re-exports these names); how glibc's allocator hands memory back
(:func:`keep_freed_memory`); and the life of worker processes: they die with their parent
(:func:`die_with_parent`), a pool left by an exception ends them at once
(:func:`stopped_on_exit`), and a process of rlnav's own ends without the interpreter's last
garbage collections (:func:`skip_collections_at_exit`).
"""

from __future__ import annotations

import atexit
import contextlib
import functools
import gc
import os
from collections.abc import Iterator
from concurrent.futures import ProcessPoolExecutor

# MKL's reproducibility conditions also ask that it never change its thread count at run time.
REPRODUCIBLE_ENV = {
    "ATEN_CPU_CAPABILITY": "avx2",
    "MKL_CBWR": "COMPATIBLE",
    "MKL_DYNAMIC": "FALSE",
    "OMP_DYNAMIC": "FALSE",
}
SETTINGS_ENV = (
    *REPRODUCIBLE_ENV,
    "ONEDNN_MAX_CPU_ISA",
    "OMP_NUM_THREADS",
    "MKL_NUM_THREADS",
    "RLNAV_PORTABLE_MATH",
)


def portable_math_requested() -> bool:
    """Whether the reproducible mode replaces MKL's vector math (``rlnav.core.portable_math``): yes,
    unless ``RLNAV_PORTABLE_MATH=0`` (the math of results trained before it was the default)."""
    return os.environ.get("RLNAV_PORTABLE_MATH", "1") != "0"


def apply_reproducible_env(environ: dict[str, str] | None = None) -> None:
    """Put ``REPRODUCIBLE_ENV`` into ``environ`` (default ``os.environ``), overriding.

    Takes effect only if torch has not computed anything yet in this process: call it before
    ``import torch`` (the ``rlnav`` command does), or in the environment of a child process.
    """
    target = os.environ if environ is None else environ
    target.update(REPRODUCIBLE_ENV)


# mallopt(3) parameters (glibc's malloc.h)
M_TRIM_THRESHOLD = -1
M_MMAP_MAX = -4
KEEP_TRIM_BYTES = 1 << 30  # free memory glibc may keep at the top of the heap


def keep_freed_memory() -> bool:
    """Have glibc's malloc serve large blocks from the heap and keep freed memory for the next
    one (``mallopt(M_MMAP_MAX, 0)``, ``M_TRIM_THRESHOLD`` 1 GiB), instead of mapping each block
    over 32 MiB afresh and unmapping it when freed. Training allocates such blocks every step
    (a two-stage run's batches of 64: blocks of 70 to 95 MB, a few a step), and each fresh
    mapping is paid in page faults: measured on a two-stage run of one epoch per stage, 3.9
    million of them and 15% of its CPU time in the kernel, against a tenth of the faults and
    3% with this (``rlnav bench perception`` prices it). The arithmetic is the same (torch
    aligns its buffers to 64 bytes either way); a process's resident memory stays nearer its
    peak. ``RLNAV_KEEP_FREED_MEMORY=0`` leaves glibc's defaults. Returns whether it took
    effect (False off glibc)."""
    import ctypes

    if os.environ.get("RLNAV_KEEP_FREED_MEMORY", "1") == "0":
        return False
    try:
        mallopt = ctypes.CDLL(None).mallopt
    except (OSError, AttributeError):  # not glibc (macOS, musl without it)
        return False
    mallopt.argtypes = [ctypes.c_int, ctypes.c_int]
    return bool(mallopt(M_MMAP_MAX, 0)) and bool(mallopt(M_TRIM_THRESHOLD, KEEP_TRIM_BYTES))


def die_with_parent() -> None:
    """Have the kernel kill this process when the process that started it dies (Linux's
    ``PR_SET_PDEATHSIG``): a worker's first call, so that a ``kill -9`` of its parent (``rlnav
    eval --workers N``) leaves no worker behind. Exits at once if the parent is already gone."""
    import ctypes
    import signal

    try:
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(1, signal.SIGKILL, 0, 0, 0)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):  # not Linux: the pool's own shutdown still applies
        return
    if os.getppid() == 1:  # the parent died before the call
        os._exit(1)


@functools.cache
def skip_collections_at_exit() -> None:
    """At this process's exit, after every other exit handler (the first one registered runs
    last), freeze the garbage collector's objects: the interpreter's last collections, which
    walked the 240,000 objects torch and the others make, are skipped (a tiny training's
    process took 7.6 s instead of 6.5). Objects are still freed as their references go; only
    a reference cycle's finalizer no longer runs at exit, which Python never promised.

    For a process's own entry point only (``rlnav``, a suite's unit, a pool's worker): a
    process that goes on after the call, such as a test's, would run on as before, but
    whatever it left in a cycle when it exits is never collected. Once per process (a Ray
    worker's evaluation tasks call the pool workers' set-up again and again)."""
    atexit.register(gc.freeze)


@contextlib.contextmanager
def stopped_on_exit(pool: ProcessPoolExecutor) -> Iterator[ProcessPoolExecutor]:
    """``pool`` for a ``with`` block that, left by an exception (Ctrl-C, ``SIGTERM``, a task's
    error, a closed generator), cancels the queued tasks and ends the workers at once; a
    ``with pool:`` would first run every queued task (minutes of episodes whose results
    nobody reads). Left normally, the pool shuts down as usual."""
    try:
        yield pool
    except BaseException:
        # Python 3.14 has pool.terminate_workers(); 3.12's pool holds its processes here, and
        # forgets them in shutdown(), so they are taken first
        processes = list((getattr(pool, "_processes", None) or {}).values())
        pool.shutdown(wait=False, cancel_futures=True)
        for process in processes:
            process.terminate()
        raise
    pool.shutdown(wait=True)
