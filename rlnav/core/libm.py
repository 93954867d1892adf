"""Elementary functions and small products with the same bits on every x86-64 CPU.

numpy chooses the loops of its transcendental ufuncs when it is imported, by CPU: on an AVX-512
machine ``np.exp``, ``np.log``, ``np.arctan2``, ``np.power``, ``np.arccos`` ... (float64) run
numpy's own AVX-512 code, elsewhere the C library's; on AVX2 machines ``np.tanh`` (float64) and
float32 ``sin``, ``cos``, ``exp``, ``log`` run numpy's AVX2 code. The results differ in the last
bit. ``np.linalg.norm`` of a vector, ``np.dot`` and ``@`` go to OpenBLAS, whose kernel is also
chosen by CPU. Worlds, frames, labels and flights must not depend on either, so the code that
makes them calls these instead:

- ``sin``, ``cos``, ``exp``, ``log``, ``tanh``, ``arctan2``, ``arccos``: ufuncs (any shape;
  float64 out, but ``arccos`` keeps float32 as ``acosf``) that call the C library's scalar
  function on every element from compiled code. On an AVX2 machine they equal numpy's float64
  results bit for bit (numpy calls the same functions there; ``tanh`` aside, which numpy
  computes with its own AVX2 code and rlnav's worlds never used), so switching to them changed
  no committed number. Scalars can use ``math``, which calls the same functions.
- ``norm2``, ``dot2``, ``apply_2x2``: 2-vector norm, dot product and ``points @ matrix`` for
  (N, 2) points, written out in the operation order OpenBLAS's Haswell kernels use (the kernels
  these machines ran when the committed results were made): ``sqrt(x*x + y*y)``,
  ``a0*b0 + a1*b1`` and ``fma(y, m1j, x*m0j)``, the fused multiply-add rounded once by LLVM's
  ``fma`` (correctly rounded on every CPU, in software where the CPU has no FMA unit).

What still differs between machines: the C library itself (glibc picks its FMA variants of
``exp``, ``sin`` ... on CPUs with FMA, which every AVX2 CPU has) and its version;
docs/reproducibility.md says what is promised.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any, cast

import numba
import numpy as np
from llvmlite import ir
from numba import types
from numba.extending import intrinsic

__all__ = [
    "apply_2x2",
    "arccos",
    "arctan2",
    "cos",
    "dot2",
    "exp",
    "fma",
    "log",
    "norm2",
    "sin",
    "tanh",
]

_F1 = types.float64(types.float64)
_F2 = types.float64(types.float64, types.float64)
# the C library's own symbols, called from compiled code (resolved in this process: glibc's libm)
_sin: Any = types.ExternalFunction("sin", _F1)
_cos: Any = types.ExternalFunction("cos", _F1)
_exp: Any = types.ExternalFunction("exp", _F1)
_log: Any = types.ExternalFunction("log", _F1)
_tanh: Any = types.ExternalFunction("tanh", _F1)
_acos: Any = types.ExternalFunction("acos", _F1)
_acosf: Any = types.ExternalFunction("acosf", types.float32(types.float32))
_atan2: Any = types.ExternalFunction("atan2", _F2)


# The ufuncs are made (numba.vectorize, from its cache after the first time) when first used,
# through the module's __getattr__: made at import, the eight cost 0.6 s of the start of every
# rlnav process, most of which never call them.
_UFUNCS: dict[str, tuple[str, Callable[..., float]]] = {}
sin: Callable[..., Any]  # declared for the type checker; made by __getattr__
cos: Callable[..., Any]
exp: Callable[..., Any]
log: Callable[..., Any]
tanh: Callable[..., Any]
arctan2: Callable[..., Any]


def _ufunc_of(name: str, signature: str) -> Callable[[Callable[..., float]], Callable[..., float]]:
    def register(kernel: Callable[..., float]) -> Callable[..., float]:
        _UFUNCS[name] = (signature, kernel)
        return kernel

    return register


@_ufunc_of("sin", "float64(float64)")
def _sin_kernel(x: float) -> float:  # pragma: no cover - compiled
    """Sine (radians), the C library's, elementwise."""
    return _sin(x)


@_ufunc_of("cos", "float64(float64)")
def _cos_kernel(x: float) -> float:  # pragma: no cover - compiled
    """Cosine (radians), the C library's, elementwise."""
    return _cos(x)


@_ufunc_of("exp", "float64(float64)")
def _exp_kernel(x: float) -> float:  # pragma: no cover - compiled
    """e**x, the C library's, elementwise."""
    return _exp(x)


@_ufunc_of("log", "float64(float64)")
def _log_kernel(x: float) -> float:  # pragma: no cover - compiled
    """Natural logarithm, the C library's, elementwise."""
    return _log(x)


@_ufunc_of("tanh", "float64(float64)")
def _tanh_kernel(x: float) -> float:  # pragma: no cover - compiled
    """Hyperbolic tangent, the C library's, elementwise."""
    return _tanh(x)


@_ufunc_of("_arccos64", "float64(float64)")
def _arccos64_kernel(x: float) -> float:  # pragma: no cover - compiled
    return _acos(x)


@_ufunc_of("_arccos32", "float32(float32)")
def _arccos32_kernel(x: float) -> float:  # pragma: no cover - compiled
    return _acosf(x)


@_ufunc_of("arctan2", "float64(float64, float64)")
def _arctan2_kernel(y: float, x: float) -> float:  # pragma: no cover - compiled
    """Angle of (x, y) in radians, (-pi, pi], the C library's, elementwise."""
    return _atan2(y, x)


def __getattr__(name: str) -> Any:
    """``sin``, ``cos``, ``exp``, ``log``, ``tanh`` and ``arctan2``: numba ufuncs (float64 in
    and out, any shape), each made at its first use and kept in the module."""
    if name not in _UFUNCS:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    signature, kernel = _UFUNCS[name]
    made = numba.vectorize([signature], cache=True)(kernel)
    made.__doc__ = kernel.__doc__
    globals()[name] = made
    return made


def _ufunc(name: str) -> Any:
    """The ufunc ``name`` from inside the module (a global name lookup skips __getattr__)."""
    return globals().get(name) or __getattr__(name)


def arccos(x: np.ndarray | float) -> np.ndarray:
    """Inverse cosine (radians, [0, pi]), the C library's, elementwise; float32 in, float32 out
    (``acosf``), anything else in float64."""
    a = np.asarray(x)
    return _ufunc("_arccos32")(a) if a.dtype == np.float32 else _ufunc("_arccos64")(a)


@intrinsic
def _fma(typingctx: object, a: object, b: object, c: object) -> tuple[object, object]:
    sig = types.float64(types.float64, types.float64, types.float64)

    def codegen(context: object, builder: ir.IRBuilder, signature: object, args: list) -> object:
        f64 = ir.DoubleType()
        fnty = ir.FunctionType(f64, [f64, f64, f64])
        fn = builder.module.declare_intrinsic("llvm.fma", [f64], fnty)
        return builder.call(fn, args)

    return sig, codegen


fma = cast(Callable[[float, float, float], float], _fma)
"""``a * b + c`` rounded once (float64), callable inside numba-compiled code."""


def norm2(v: np.ndarray | tuple[float, float]) -> float:
    """Euclidean length of a 2-vector: ``sqrt(x*x + y*y)`` (= ``np.linalg.norm`` on the Haswell
    BLAS kernel, bit for bit)."""
    x, y = float(v[0]), float(v[1])
    return math.sqrt(x * x + y * y)


def dot2(a: np.ndarray | tuple[float, float], b: np.ndarray | tuple[float, float]) -> float:
    """Dot product of two 2-vectors: ``a0*b0 + a1*b1`` (= ``np.dot`` on the Haswell kernel)."""
    return float(a[0]) * float(b[0]) + float(a[1]) * float(b[1])


@numba.njit(cache=True, nogil=True)
def _apply_2x2(
    points: np.ndarray, m: np.ndarray, column_major: bool, out: np.ndarray
) -> None:  # pragma: no cover - compiled
    n = points.shape[0]
    for i in range(n):
        x = points[i, 0]
        y = points[i, 1]
        for j in range(2):
            # "+ 0.0": BLAS adds the product to its zeroed output, so -0.0 comes out +0.0
            if n >= 2:  # gemm
                out[i, j] = fma(y, m[1, j], x * m[0, j]) + 0.0
            elif column_major:  # one point: gemv, its "N" kernel
                out[i, j] = fma(x, m[0, j], y * m[1, j]) + 0.0
            else:  # gemv, its "T" kernel
                out[i, j] = x * m[0, j] + y * m[1, j] + 0.0


def apply_2x2(points: np.ndarray, matrix: np.ndarray) -> np.ndarray:
    """``points @ matrix`` for points (2,) or (N, 2) and a (2, 2) matrix, float64, rounded as
    numpy rounds it with OpenBLAS's Haswell kernels, on every CPU.

    Each entry is ``fma(y, m[1, j], x * m[0, j])`` for N >= 2 points (gemm); for one point numpy
    calls gemv, which computes ``x * m[0, j] + y * m[1, j]``, or ``fma(x, m[0, j], y * m[1, j])``
    when ``matrix`` is stored column-major (a transposed view such as ``m.T``).
    """
    p = np.ascontiguousarray(points, dtype=np.float64)
    m = np.asarray(matrix, dtype=np.float64)
    if p.shape[-1:] != (2,) or p.ndim > 2 or m.shape != (2, 2):
        raise ValueError(f"apply_2x2 takes (2,) or (N, 2) points and a (2, 2) matrix, got "
                         f"{p.shape} and {m.shape}")
    column_major = bool(m.flags.f_contiguous and not m.flags.c_contiguous)
    flat = p.reshape(-1, 2)
    out = np.empty_like(flat)
    _apply_2x2(flat, np.ascontiguousarray(m), column_major, out)
    return out.reshape(p.shape)
