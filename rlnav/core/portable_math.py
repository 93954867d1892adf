"""Torch's elementwise math on one code path on every CPU: MKL's vector math, replaced.

ATen sends ``sqrt``, ``exp``, ``log``, ``tanh``, ``sin``, ``cos`` ... of contiguous CPU float
tensors to MKL's vector math (``vmsSqrt(n, x, y, VML_HA | ...)``, ``ATen/cpu/vml.h``), whose
results are not IEEE's (20% of float32 square roots here are off by one in the last bit) and
follow the CPU: ``MKL_CBWR`` does not pin them, and an emulated Intel CPU gives other square
roots than this AMD one. ATen's own kernels call them too, out of sight of any Python hook
(``logsumexp``, which every ``torch.distributions.Categorical`` runs, exponentiates through
``vmsExp``).

``libtorch_cpu.so`` reaches these functions through its procedure linkage table: 32 jump slots
(``vmsSqrt``, ``vmdExp`` ...), one per function. :func:`portable_math` points each slot at a
function compiled here by numba that computes the same thing on every CPU:

- ``sqrt``: IEEE's correctly rounded root (one instruction);
- ``exp``, ``log``, ``tanh``, ``sin``, ``cos``, ``tan``, ``acos``, ``asin``, ``atan``,
  ``erf``, ``erfc``, ``log2``, ``log10``: the C library's double-precision function (float32
  arguments widened, the result rounded once to float32), as ``rlnav.core.libm`` does for worlds;
- ``trunc``: exact everywhere, computed here too so that every slot is covered.
- ``erfinv`` has no C-library form; its slots stay MKL's (``UNREPLACED``; rlnav's networks and
  LeRobot's policy here never call it).

On exit the slots get their old targets back. The slots are process-wide, so the replacement
covers every thread (ATen's intra-op pool, autograd) and a forked data-loader worker. The cost:
a scalar C-library call per element instead of MKL's vector code, about 16% of the two-stage
network's training throughput (``rlnav bench perception``).
"""

from __future__ import annotations

import ctypes
import math
import mmap
import os
import struct
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from functools import cache
from pathlib import Path
from typing import Any

import numpy as np
from numba import cfunc, types

__all__ = ["UNREPLACED", "jump_slots", "libtorch_cpu_path", "portable_math", "replaced_slots"]

_OPS = (
    "Exp",
    "Ln",
    "Tanh",
    "Sin",
    "Cos",
    "Tan",
    "Acos",
    "Asin",
    "Atan",
    "Erf",
    "Erfc",
    "Log2",
    "Log10",
)
UNREPLACED = frozenset({"vmsErfInv", "vmdErfInv"})
"""MKL vector-math slots of libtorch_cpu that :func:`portable_math` leaves to MKL."""

_F1 = types.float64(types.float64)
# MKL's LP64 interface: void vm?Op(MKL_INT n, const T* a, T* r, MKL_INT64 mode)
_single = cfunc(
    types.void(
        types.int32, types.CPointer(types.float32), types.CPointer(types.float32), types.int64
    ),
    cache=True,
)
_double = cfunc(
    types.void(
        types.int32, types.CPointer(types.float64), types.CPointer(types.float64), types.int64
    ),
    cache=True,
)
# The C library's functions, called from compiled code. Each replacement is written out (not
# made by a factory) because numba caches only module-level functions, and compiling all 30
# takes seconds.
_c_exp: Any = types.ExternalFunction("exp", _F1)
_c_log: Any = types.ExternalFunction("log", _F1)
_c_tanh: Any = types.ExternalFunction("tanh", _F1)
_c_sin: Any = types.ExternalFunction("sin", _F1)
_c_cos: Any = types.ExternalFunction("cos", _F1)
_c_tan: Any = types.ExternalFunction("tan", _F1)
_c_acos: Any = types.ExternalFunction("acos", _F1)
_c_asin: Any = types.ExternalFunction("asin", _F1)
_c_atan: Any = types.ExternalFunction("atan", _F1)
_c_erf: Any = types.ExternalFunction("erf", _F1)
_c_erfc: Any = types.ExternalFunction("erfc", _F1)
_c_log2: Any = types.ExternalFunction("log2", _F1)
_c_log10: Any = types.ExternalFunction("log10", _F1)


@_single
def vmsSqrt(n, a, r, mode):  # pragma: no cover - compiled
    for i in range(n):
        r[i] = np.sqrt(a[i])  # IEEE: correctly rounded


@_double
def vmdSqrt(n, a, r, mode):  # pragma: no cover - compiled
    for i in range(n):
        r[i] = math.sqrt(a[i])


@_single
def vmsTrunc(n, a, r, mode):  # pragma: no cover - compiled
    for i in range(n):
        r[i] = np.trunc(a[i])


@_double
def vmdTrunc(n, a, r, mode):  # pragma: no cover - compiled
    for i in range(n):
        r[i] = np.trunc(a[i])


@_single
def vmsExp(n, a, r, mode):  # pragma: no cover - compiled
    for i in range(n):
        r[i] = np.float32(_c_exp(np.float64(a[i])))


@_double
def vmdExp(n, a, r, mode):  # pragma: no cover - compiled
    for i in range(n):
        r[i] = _c_exp(a[i])


@_single
def vmsLn(n, a, r, mode):  # pragma: no cover - compiled
    for i in range(n):
        r[i] = np.float32(_c_log(np.float64(a[i])))


@_double
def vmdLn(n, a, r, mode):  # pragma: no cover - compiled
    for i in range(n):
        r[i] = _c_log(a[i])


@_single
def vmsTanh(n, a, r, mode):  # pragma: no cover - compiled
    for i in range(n):
        r[i] = np.float32(_c_tanh(np.float64(a[i])))


@_double
def vmdTanh(n, a, r, mode):  # pragma: no cover - compiled
    for i in range(n):
        r[i] = _c_tanh(a[i])


@_single
def vmsSin(n, a, r, mode):  # pragma: no cover - compiled
    for i in range(n):
        r[i] = np.float32(_c_sin(np.float64(a[i])))


@_double
def vmdSin(n, a, r, mode):  # pragma: no cover - compiled
    for i in range(n):
        r[i] = _c_sin(a[i])


@_single
def vmsCos(n, a, r, mode):  # pragma: no cover - compiled
    for i in range(n):
        r[i] = np.float32(_c_cos(np.float64(a[i])))


@_double
def vmdCos(n, a, r, mode):  # pragma: no cover - compiled
    for i in range(n):
        r[i] = _c_cos(a[i])


@_single
def vmsTan(n, a, r, mode):  # pragma: no cover - compiled
    for i in range(n):
        r[i] = np.float32(_c_tan(np.float64(a[i])))


@_double
def vmdTan(n, a, r, mode):  # pragma: no cover - compiled
    for i in range(n):
        r[i] = _c_tan(a[i])


@_single
def vmsAcos(n, a, r, mode):  # pragma: no cover - compiled
    for i in range(n):
        r[i] = np.float32(_c_acos(np.float64(a[i])))


@_double
def vmdAcos(n, a, r, mode):  # pragma: no cover - compiled
    for i in range(n):
        r[i] = _c_acos(a[i])


@_single
def vmsAsin(n, a, r, mode):  # pragma: no cover - compiled
    for i in range(n):
        r[i] = np.float32(_c_asin(np.float64(a[i])))


@_double
def vmdAsin(n, a, r, mode):  # pragma: no cover - compiled
    for i in range(n):
        r[i] = _c_asin(a[i])


@_single
def vmsAtan(n, a, r, mode):  # pragma: no cover - compiled
    for i in range(n):
        r[i] = np.float32(_c_atan(np.float64(a[i])))


@_double
def vmdAtan(n, a, r, mode):  # pragma: no cover - compiled
    for i in range(n):
        r[i] = _c_atan(a[i])


@_single
def vmsErf(n, a, r, mode):  # pragma: no cover - compiled
    for i in range(n):
        r[i] = np.float32(_c_erf(np.float64(a[i])))


@_double
def vmdErf(n, a, r, mode):  # pragma: no cover - compiled
    for i in range(n):
        r[i] = _c_erf(a[i])


@_single
def vmsErfc(n, a, r, mode):  # pragma: no cover - compiled
    for i in range(n):
        r[i] = np.float32(_c_erfc(np.float64(a[i])))


@_double
def vmdErfc(n, a, r, mode):  # pragma: no cover - compiled
    for i in range(n):
        r[i] = _c_erfc(a[i])


@_single
def vmsLog2(n, a, r, mode):  # pragma: no cover - compiled
    for i in range(n):
        r[i] = np.float32(_c_log2(np.float64(a[i])))


@_double
def vmdLog2(n, a, r, mode):  # pragma: no cover - compiled
    for i in range(n):
        r[i] = _c_log2(a[i])


@_single
def vmsLog10(n, a, r, mode):  # pragma: no cover - compiled
    for i in range(n):
        r[i] = np.float32(_c_log10(np.float64(a[i])))


@_double
def vmdLog10(n, a, r, mode):  # pragma: no cover - compiled
    for i in range(n):
        r[i] = _c_log10(a[i])


def _replacements() -> dict[str, Any]:
    """MKL symbol -> this module's compiled function of the same name."""
    module = globals()
    return {p + op: module[p + op] for op in ("Sqrt", "Trunc", *_OPS) for p in ("vms", "vmd")}


def libtorch_cpu_path() -> Path:
    """The ``libtorch_cpu.so`` this process's torch loaded."""
    import torch

    return Path(torch.__file__).parent / "lib" / "libtorch_cpu.so"


@cache
def jump_slots(path: Path) -> dict[str, int]:
    """``{symbol: address of its GOT slot, relative to the load base}`` for every
    ``R_X86_64_JUMP_SLOT`` relocation of an MKL vector-math function (``vm[sdcz]*``) in the
    ELF file ``path`` (read from disk: the dynamic section, its ``DT_JMPREL`` relocations and
    their symbols)."""
    with open(path, "rb") as f, mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ) as m:
        if m[:4] != b"\x7fELF" or m[4] != 2 or m[5] != 1:
            raise ValueError(f"{path}: not a 64-bit little-endian ELF file")
        (phoff,) = struct.unpack_from("<Q", m, 0x20)
        phentsize, phnum = struct.unpack_from("<HH", m, 0x36)
        loads: list[tuple[int, int, int]] = []
        dynamic = None
        for i in range(phnum):
            p_type, _, p_offset, p_vaddr, _, p_filesz, _, _ = struct.unpack_from(
                "<IIQQQQQQ", m, phoff + i * phentsize
            )
            if p_type == 1:  # PT_LOAD
                loads.append((p_vaddr, p_offset, p_filesz))
            elif p_type == 2:  # PT_DYNAMIC
                dynamic = (p_offset, p_filesz)
        if dynamic is None:
            raise ValueError(f"{path}: no dynamic section")

        def offset_of(vaddr: int) -> int:
            for start, off, size in loads:
                if start <= vaddr < start + size:
                    return vaddr - start + off
            raise ValueError(f"{path}: address {vaddr:#x} is in no loaded segment")

        tags: dict[int, int] = {}
        for i in range(dynamic[1] // 16):
            tag, val = struct.unpack_from("<qQ", m, dynamic[0] + 16 * i)
            if tag == 0:
                break
            tags.setdefault(tag, val)
        if tags.get(20) != 7:  # DT_PLTREL must be DT_RELA
            raise ValueError(f"{path}: PLT relocations are not RELA")
        rela, rela_size = offset_of(tags[23]), tags[2]  # DT_JMPREL, DT_PLTRELSZ
        symtab, strtab = offset_of(tags[6]), offset_of(tags[5])  # DT_SYMTAB, DT_STRTAB
        slots: dict[str, int] = {}
        for i in range(rela_size // 24):
            r_offset, r_info, _ = struct.unpack_from("<QQq", m, rela + 24 * i)
            if r_info & 0xFFFFFFFF != 7:  # R_X86_64_JUMP_SLOT
                continue
            (st_name,) = struct.unpack_from("<I", m, symtab + 24 * (r_info >> 32))
            end = m.find(b"\0", strtab + st_name)
            name = m[strtab + st_name : end].decode()
            if name[:3] in ("vms", "vmd", "vmc", "vmz") and name[3:4].isupper():
                slots[name] = r_offset
        return slots


class _LinkMap(ctypes.Structure):
    _fields_ = [("l_addr", ctypes.c_size_t), ("l_name", ctypes.c_char_p)]


def _load_base(path: Path) -> int:
    """Where the dynamic linker put ``path`` in this process (its ``link_map.l_addr``)."""
    lib = ctypes.CDLL(str(path), mode=os.RTLD_NOLOAD | os.RTLD_NOW)
    libc = ctypes.CDLL(None)
    link = ctypes.POINTER(_LinkMap)()
    if libc.dlinfo(ctypes.c_void_p(lib._handle), 2, ctypes.byref(link)) != 0:  # LINKMAP
        raise OSError(f"dlinfo failed for {path}")
    return int(link.contents.l_addr)


def _make_writable(address: int) -> None:
    libc = ctypes.CDLL(None, use_errno=True)
    libc.mprotect.argtypes = (ctypes.c_void_p, ctypes.c_size_t, ctypes.c_int)
    page = address & ~(mmap.PAGESIZE - 1)
    if libc.mprotect(ctypes.c_void_p(page), mmap.PAGESIZE, 3) != 0:  # PROT_READ | WRITE
        raise OSError(ctypes.get_errno(), f"mprotect of a GOT page at {page:#x}")


_lock = threading.Lock()
_depth = 0
_saved: dict[int, int] = {}


def _swap_in() -> None:
    path = libtorch_cpu_path()
    base = _load_base(path)
    table = _replacements()
    slots = jump_slots(path)
    missing = set(slots) - set(table) - UNREPLACED
    if missing:
        raise RuntimeError(
            f"{path} calls MKL vector-math functions rlnav.core.portable_math does not replace: "
            f"{sorted(missing)}"
        )
    for name, offset in slots.items():
        if name in table:
            address = base + offset
            _make_writable(address)
            slot = ctypes.c_uint64.from_address(address)
            _saved[address] = slot.value
            slot.value = table[name].address


def _swap_out() -> None:
    for address, value in _saved.items():
        ctypes.c_uint64.from_address(address).value = value
    _saved.clear()


@contextmanager
def portable_math() -> Iterator[None]:
    """Inside the block, every MKL vector-math call of libtorch_cpu but ``UNREPLACED`` runs
    rlnav's CPU-independent function instead (module doc); nestable, process-wide."""
    global _depth
    with _lock:
        if _depth == 0:
            _swap_in()
        _depth += 1
    try:
        yield
    finally:
        with _lock:
            _depth -= 1
            if _depth == 0:
                _swap_out()


def replaced_slots() -> dict[str, bool]:
    """``{MKL function: whether its slot now points at rlnav's replacement}`` (for the doctor
    and the tests)."""
    path = libtorch_cpu_path()
    base = _load_base(path)
    table = _replacements()
    return {
        name: name in table
        and ctypes.c_uint64.from_address(base + offset).value == table[name].address
        for name, offset in jump_slots(path).items()
    }
