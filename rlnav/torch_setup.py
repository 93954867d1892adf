"""Process-wide torch settings for training and benchmarks on a CPU."""

from __future__ import annotations

import numpy as np
import torch


def configure_torch(threads: int, deterministic: bool = False) -> None:
    """Use ``threads`` intra-op threads and flush denormal floats to zero.

    Without the flush, training slows 3-5x after a dozen epochs: Adam's moment estimates of units
    whose gradients stay zero decay geometrically into the denormal range (below 1.2e-38 for
    float32), and x86 CPUs compute on denormals an order of magnitude slower. Flushing them
    changes values smaller than float32 can represent at full precision, nothing a model uses.
    """
    # numpy computes (and caches) its float limits on first use; doing that with denormals
    # flushed makes it warn that the smallest subnormal is zero.
    for dtype in (np.float16, np.float32, np.float64, np.longdouble):
        np.finfo(dtype)
    torch.set_flush_denormal(True)
    torch.set_num_threads(threads)
    if deterministic:
        torch.use_deterministic_algorithms(True)
