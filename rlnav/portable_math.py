"""Torch's elementwise math on one code path on every CPU (an experiment, off by default).

ATen sends ``sqrt``, ``exp``, ``log``, ``tanh``, ``sin``, ``cos`` ... of contiguous CPU float
tensors to MKL's vector math (``vmsSqrt(n, x, y, VML_HA | ...)``, ``ATen/cpu/vml.h``), whose
results are not IEEE's (20% of float32 square roots here are off by one in the last bit) and
follow the CPU: ``MKL_CBWR`` does not pin them, and an emulated Intel CPU gives other square
roots than this AMD one. That is the one part of rlnav's reproducible mode that still depends
on the CPU vendor (docs/reproducibility.md).

Inside :class:`PortableMath` those ops are computed otherwise: ``sqrt`` by numpy (IEEE's
correctly rounded root in every SIMD loop), the others by the C library in float64
(``rlnav.libm``), rounded to the tensor's dtype. Autograd is unchanged (the mode sits below it:
the derivative formulas use the results). It costs a Python call per torch op (2-5% of the
two-stage network's training throughput in a one-off check).

It changes the weights on every CPU, this one included, so it is not on in the reproducible mode
yet: every committed trained result would have to be retrained with it.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
import torch
from torch.utils._python_dispatch import TorchDispatchMode

from rlnav import libm

aten = torch.ops.aten


def _np_sqrt(a: np.ndarray) -> np.ndarray:
    return np.sqrt(a)  # IEEE sqrt: correctly rounded in every numpy loop


def _via_float64(fn: Callable[[np.ndarray], np.ndarray]) -> Callable[[np.ndarray], np.ndarray]:
    def run(a: np.ndarray) -> np.ndarray:
        return np.asarray(fn(a.astype(np.float64)), dtype=np.float64).astype(a.dtype)

    return run


_FUNCTIONS: dict[str, Callable[[np.ndarray], np.ndarray]] = {
    "sqrt": _np_sqrt,
    "exp": _via_float64(libm.exp),
    "log": _via_float64(libm.log),
    "tanh": _via_float64(libm.tanh),
    "sin": _via_float64(libm.sin),
    "cos": _via_float64(libm.cos),
}
# ATen's other MKL vector-math ops: refused inside the mode rather than computed by MKL
_REFUSED = ("acos", "asin", "atan", "erf", "erfc", "erfinv", "log10", "log2", "tan")


class PortableMath(TorchDispatchMode):
    """Compute torch's CPU float ``sqrt``, ``exp``, ``log``, ``tanh``, ``sin``, ``cos`` (and
    their in-place forms) without MKL's vector math, inside a ``with`` block (see module doc).

    Any other op ATen would send to MKL's vector math raises, so none slips through.
    """

    def __init__(self) -> None:
        super().__init__()
        table: dict[Any, tuple[Callable[[np.ndarray], np.ndarray], bool]] = {}
        for name, fn in _FUNCTIONS.items():
            table[getattr(aten, name).default] = (fn, False)
            table[getattr(aten, name + "_").default] = (fn, True)
        self._table = table
        self._refused = {
            getattr(aten, n + s).default for n in _REFUSED for s in ("", "_")
        }

    def __torch_dispatch__(
        self, func: Any, types: Any, args: tuple = (), kwargs: dict | None = None
    ) -> Any:
        kwargs = kwargs or {}
        entry = self._table.get(func)
        x = args[0] if args else None
        if not (
            isinstance(x, torch.Tensor)
            and x.device.type == "cpu"
            and x.dtype in (torch.float32, torch.float64)
        ):
            return func(*args, **kwargs)
        if entry is not None and not kwargs:
            fn, in_place = entry
            values = torch.from_numpy(fn(x.detach().contiguous().numpy()))
            if in_place:
                return x.copy_(values)
            return values
        if func in self._refused:
            raise NotImplementedError(
                f"{func} would run MKL's vector math, whose results follow the CPU; "
                "rlnav.portable_math has no CPU-independent form of it"
            )
        return func(*args, **kwargs)
