"""Torch settings for training and benchmarks on a CPU: scoped, and reproducible across machines.

Two layers, because torch reads some settings once per process and others at any time:

- **Process settings** (``REPRODUCIBLE_ENV``), read by the libraries under torch when they first
  run, so they must be in the environment before torch computes anything:
  ``ATEN_CPU_CAPABILITY=avx2`` (ATen's vectorised kernels: the AVX2 build on every AVX2 machine,
  not the AVX-512 one where the CPU has it) and ``MKL_CBWR=COMPATIBLE`` (MKL's conditional
  numerical reproducibility on its SSE2 branch: the one branch MKL supports on Intel and AMD
  processors alike, with fixed cache sizes, deterministic reductions and static scheduling), and
  ``MKL_DYNAMIC=FALSE OMP_DYNAMIC=FALSE`` (no thread counts chosen at run time).
  ``rlnav`` commands that train set them before importing torch (``apply_reproducible_env``).
- **Scoped settings** (``torch_settings``): intra-op threads, deterministic algorithms, denormals
  flushed to zero, and in reproducible mode oneDNN and NNPACK off (both pick kernels and
  blocking from the CPU they run on; oneDNN promises bit-identical results only on one
  platform), so convolutions run as im2col + MKL GEMM, and MKL's vector math (``sqrt``,
  ``exp``, ``log``, ``tanh`` ..., which ``MKL_CBWR`` does not pin) replaced by
  ``rlnav.core.portable_math``; restored on exit so that a caller's process is unchanged.

Measured on this project's machine (AMD EPYC, AVX2), with 15 Adam steps of the two-stage and
direct-RGB classifiers: each of the ATen capability, MKL's branch, oneDNN's ISA and the thread
count changes the weights when varied alone; in reproducible mode no outside setting that can be
varied here does (``tests/test_reproducible.py``). It costs 1.4-3.5x in training speed. Under an
emulated Intel CPU the same training gives the same weights only with the vector math replaced;
``docs/reproducibility.md`` says what is and is not promised.
"""

from __future__ import annotations

import contextlib
import os
import platform
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

import numpy as np
import torch

from rlnav.core.cpuinfo import cpu_info
from rlnav.core.process_env import (
    REPRODUCIBLE_ENV,
    SETTINGS_ENV,
    apply_reproducible_env,
    portable_math_requested,
)

__all__ = [
    "REPRODUCIBLE_ENV",
    "SETTINGS_ENV",
    "apply_reproducible_env",
    "portable_math_requested",
]

def process_is_reproducible() -> bool:
    """Whether this process started with ``REPRODUCIBLE_ENV`` and runs ATen's AVX2 kernels."""
    return torch.backends.cpu.get_cpu_capability() == "AVX2" and all(
        os.environ.get(k, "").split(",")[0].upper() == v.upper()
        for k, v in REPRODUCIBLE_ENV.items()
    )


def _flush_denormal_on() -> None:
    # numpy computes (and caches) its float limits on first use; doing that with denormals
    # flushed makes it warn that the smallest subnormal is zero.
    for dtype in (np.float16, np.float32, np.float64, np.longdouble):
        np.finfo(dtype)
    torch.set_flush_denormal(True)


@contextmanager
def torch_settings(
    threads: int,
    deterministic: bool = True,
    reproducible: bool = False,
    portable_math: bool | None = None,
) -> Iterator[dict[str, Any]]:
    """Run a block with ``threads`` intra-op threads, denormals flushed, deterministic algorithms
    (if asked) and, in ``reproducible`` mode, oneDNN and NNPACK off; restored on exit.

    With ``portable_math`` (default: yes, unless ``RLNAV_PORTABLE_MATH=0``), reproducible mode
    also computes what libtorch sends to MKL's vector math (``sqrt``, ``exp``, ``log``, ``tanh``
    ...) by one code path on every CPU (``rlnav.core.portable_math``; process-wide while the block
    runs).

    Yields the provenance of the settings in force (``machine_provenance``). Without the flush,
    training slows 3-5x after a dozen epochs: Adam's moment estimates of units whose gradients
    stay zero decay into the float32 denormal range, on which x86 CPUs compute an order of
    magnitude slower; flushing changes nothing a model can use.
    """
    saved = (
        torch.get_num_threads(),
        torch.are_deterministic_algorithms_enabled(),
        torch.backends.mkldnn.enabled,
        torch._C._get_nnpack_enabled(),
    )
    _flush_denormal_on()
    torch.set_num_threads(threads)
    torch.use_deterministic_algorithms(deterministic)
    torch.backends.mkldnn.enabled = bool(saved[2]) and not reproducible  # type: ignore[assignment]
    torch.backends.nnpack.set_flags(saved[3] and not reproducible)
    if portable_math is None:
        portable_math = portable_math_requested()
    portable: contextlib.AbstractContextManager = contextlib.nullcontext()
    if reproducible and portable_math:
        from rlnav.core.portable_math import portable_math as replace_vector_math

        portable = replace_vector_math()
    try:
        with portable:
            record = machine_provenance(reproducible)
            record["portable_math"] = bool(reproducible and portable_math)
            yield record
    finally:
        torch.set_num_threads(saved[0])
        torch.use_deterministic_algorithms(saved[1])
        torch.backends.mkldnn.enabled = saved[2]
        torch.backends.nnpack.set_flags(saved[3])
        # Nothing can ask torch whether denormals were flushed before; a flush is harmless to
        # keep (see above), so it stays on.


def configure_torch(threads: int) -> None:
    """Process-wide: ``threads`` intra-op threads, denormals flushed (benchmarks only)."""
    _flush_denormal_on()
    torch.set_num_threads(threads)


def _cpu_model() -> tuple[str, str]:
    """(vendor id, model name) from /proc/cpuinfo; empty strings where it is absent."""
    info = cpu_info()
    return info["vendor_id"], info["model name"]


def machine_provenance(reproducible: bool | None = None) -> dict[str, Any]:
    """What decides the numbers on this machine: CPU, torch's kernels, the settings in force."""
    vendor, model = _cpu_model()
    record: dict[str, Any] = {
        "cpu_vendor": vendor,
        "cpu_model": model,
        "machine": platform.machine(),
        "cpu_capability": torch.backends.cpu.get_cpu_capability(),
        "torch_threads": torch.get_num_threads(),
        "deterministic_algorithms": torch.are_deterministic_algorithms_enabled(),
        "mkldnn_enabled": bool(torch.backends.mkldnn.enabled),
        "nnpack_enabled": bool(torch._C._get_nnpack_enabled()),
        "env": {k: os.environ[k] for k in SETTINGS_ENV if k in os.environ},
        "process_reproducible": process_is_reproducible(),
    }
    if reproducible is not None:
        record["reproducible_mode"] = reproducible and record["process_reproducible"]
    return record
