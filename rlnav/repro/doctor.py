"""``rlnav doctor``: does this machine reproduce rlnav's committed numbers?

It prints what decides the last bits here (the CPU and its vector extensions, numpy's SIMD
dispatch, OpenBLAS's kernel, the C library, torch's kernels and the reproducible settings in
force), then recomputes every layer of :mod:`rlnav.repro.goldens` (worlds, frames, labels,
flights, a
dataset, a few training steps, logits) and compares each with the committed digest, naming the
layers that differ. The first layer that differs is where this machine parts from the others.
"""

from __future__ import annotations

import ctypes
import os
import platform
import time
from pathlib import Path
from typing import Any

import numpy as np
from rich.console import Console
from rich.table import Table

from rlnav.core.cpuinfo import cpu_info
from rlnav.repro import goldens


def _cpu_info() -> dict[str, Any]:
    info = cpu_info()
    flags = set(info["flags"].split())
    return {
        "vendor": info["vendor_id"],
        "model": info["model name"] or platform.machine(),
        "extensions": [f for f in ("sse4_2", "avx", "fma", "avx2", "avx512f") if f in flags],
        "cores": os.cpu_count(),
    }


def _numpy_dispatch() -> dict[str, Any]:
    from numpy._core._multiarray_umath import (
        __cpu_baseline__,
        __cpu_dispatch__,
        __cpu_features__,
    )

    return {
        "version": np.__version__,
        "baseline": list(__cpu_baseline__),
        "dispatched_here": [f for f in __cpu_dispatch__ if __cpu_features__.get(f)],
        "disabled_by_env": os.environ.get("NPY_DISABLE_CPU_FEATURES", ""),
    }


def _openblas_core() -> str:
    """The kernel OpenBLAS (numpy's copy) chose for this CPU, e.g. Haswell, SkylakeX, Zen."""
    libs = Path(np.__file__).parent.parent / "numpy.libs"
    for lib in sorted(libs.glob("libscipy_openblas*.so*")):
        handle = ctypes.CDLL(str(lib))
        for name in ("scipy_openblas_get_corename64_", "scipy_openblas_get_corename"):
            fn = getattr(handle, name, None)
            if fn is not None:
                fn.restype = ctypes.c_char_p
                return str(fn().decode())
    return "unknown"


def machine_record() -> dict[str, Any]:
    """What decides the numbers on this machine (everything but torch's, which
    ``rlnav.core.torch_setup.machine_provenance`` gives)."""
    import numba

    return {
        "cpu": _cpu_info(),
        "os": f"{platform.system()} {platform.release()}",
        "libc": " ".join(platform.libc_ver()),
        "python": platform.python_version(),
        "numpy": _numpy_dispatch(),
        "openblas_kernel": _openblas_core(),
        "numba": {
            "version": numba.__version__,
            "svml": bool(getattr(numba.config, "USING_SVML", False)),
        },
    }


def _print_record(record: dict[str, Any], console: Console) -> None:
    table = Table(title="this machine", show_header=False)
    table.add_column("what", style="bold")
    table.add_column("value")
    cpu = record["cpu"]
    table.add_row("CPU", f"{cpu['vendor']} {cpu['model']} ({cpu['cores']} cores)")
    table.add_row("vector extensions", " ".join(cpu["extensions"]) or "none of sse4.2..avx512")
    table.add_row("OS, C library, Python", f"{record['os']}, {record['libc']}, {record['python']}")
    npy = record["numpy"]
    disabled = f"; disabled: {npy['disabled_by_env']}" if npy["disabled_by_env"] else ""
    table.add_row(
        f"numpy {npy['version']} dispatch", " ".join(npy["dispatched_here"]) + disabled
    )
    table.add_row("OpenBLAS kernel (numpy's)", record["openblas_kernel"])
    nb = record["numba"]
    table.add_row(f"numba {nb['version']}", "Intel SVML in use" if nb["svml"] else "no SVML")
    torch = record.get("torch")
    if torch:
        table.add_row(
            f"torch {torch['version']}",
            f"ATen {torch['cpu_capability']}, {torch['torch_threads']} threads, "
            f"oneDNN {'on' if torch['mkldnn_enabled'] else 'off'}, "
            f"deterministic {torch['deterministic_algorithms']}",
        )
        env = " ".join(f"{k}={v}" for k, v in torch["env"].items()) or "none"
        table.add_row("reproducible settings", env)
        table.add_row("reproducible mode", "yes" if torch["reproducible_mode"] else "NO")
        kept = torch["mkl_vector_math_kept"]
        table.add_row(
            "MKL vector math (rlnav.core.portable_math)",
            f"{len(torch['mkl_vector_math_replaced'])} functions replaced"
            + (f"; kept: {' '.join(kept)}" if kept else ""),
        )
    console.print(table)


def run_doctor(
    console: Console,
    layers: tuple[str, ...] = goldens.LAYERS,
    record_out: Path | None = None,
    reference: tuple[dict[str, str], str] | None = None,
) -> int:
    """Print the machine record and check ``layers`` against the committed goldens (or
    ``reference``: the digests and origin another machine's ``--json`` record gives,
    ``goldens.read_goldens(path)``).

    Returns 0 when every layer reproduces, 1 when one differs.
    """
    import json

    golden, made = reference if reference is not None else goldens.read_goldens()
    record = machine_record()
    if any(layer in goldens.TORCH_LAYERS for layer in layers):
        import torch

        from rlnav.core.portable_math import replaced_slots
        from rlnav.core.torch_setup import torch_settings

        with torch_settings(2, reproducible=True) as prov:
            slots = replaced_slots()
            record["torch"] = {
                "version": torch.__version__,
                **prov,
                "mkl_vector_math_replaced": sorted(k for k, v in slots.items() if v),
                "mkl_vector_math_kept": sorted(k for k, v in slots.items() if not v),
            }
    _print_record(record, console)
    started = time.perf_counter()
    timings: dict[str, float] = {}

    def progress(names: str) -> None:
        timings[names] = time.perf_counter()
        console.print(f"  computing {names} ...")

    found = goldens.compute(layers, progress=progress)
    bad = goldens.differing(found, golden)
    table = Table(title=f"golden digests (the reference: {made})")
    for column in ("layer", "this machine", "reference", ""):
        table.add_column(column)
    for layer, digest in found.items():
        ok = layer not in bad
        table.add_row(
            layer,
            digest[:16],
            golden.get(layer, "-")[:16],
            "[green]ok[/green]" if ok else "[red]DIFFERS[/red]",
        )
    console.print(table)
    took = time.perf_counter() - started
    if record_out is not None:
        from rlnav.core.files import atomic_write

        record["digests"] = found
        record["differ"] = bad
        atomic_write(record_out, json.dumps(record, indent=1, default=str).encode())
    if bad:
        console.print(
            f"[red]{len(bad)} of {len(found)} layers differ[/red] ({', '.join(bad)}; the first "
            f"is where this machine parts from the reference) in {took:.0f} s. Numbers made here "
            "are not comparable bit for bit with the reference's; docs/reproducibility.md says "
            "what decides each layer."
        )
        return 1
    console.print(
        f"[green]all {len(found)} layers reproduce the reference's digests[/green] "
        f"({took:.0f} s)"
    )
    return 0
