"""The process settings of rlnav's reproducible mode, without importing torch.

The libraries under torch read these environment variables once, when torch first uses them,
so the ``rlnav`` command sets them before anything imports torch (``rlnav.core.torch_setup``
explains each setting and re-exports these names), and the life of worker processes: they die
with their parent (:func:`die_with_parent`) and a pool left by an exception ends them at once
(:func:`stopped_on_exit`).
"""

from __future__ import annotations

import contextlib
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


@contextlib.contextmanager
def stopped_on_exit(pool: ProcessPoolExecutor) -> Iterator[ProcessPoolExecutor]:
    """``pool`` for a ``with`` block that, left by an exception (Ctrl-C, ``SIGTERM``, a task's
    error, a closed generator), cancels the queued tasks and ends the workers at once; a
    ``with pool:`` would first run every queued task (minutes of episodes whose results
    nobody reads). Left normally, the pool shuts down as usual."""
    try:
        yield pool
    except BaseException:
        pool.shutdown(wait=False, cancel_futures=True)
        # Python 3.14 has pool.terminate_workers(); 3.12's pool holds its processes here
        for process in list((getattr(pool, "_processes", None) or {}).values()):
            process.terminate()
        raise
    pool.shutdown(wait=True)
