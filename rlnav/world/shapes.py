"""Compiled obstacle shapes: boxes and regular polygons with the same floats on every CPU.

A box used to be ``local @ rotation + centre`` in numpy. The matrix product goes to OpenBLAS,
whose kernel is chosen per CPU at run time: on the Haswell kernel each vertex coordinate is
``fma(y, r1, x * r0)`` (one fused multiply-add), the SkylakeX kernel and a CPU without FMA round
otherwise, so a world could move by the last bit from one machine to another. These kernels write
that fused form out with LLVM's ``fma`` (``rlnav.core.libm.fma``: exact on every CPU; in software
where
the CPU lacks it) and use libm's ``cos`` and ``sin``, so every box is the one the numpy form gave
on the machines the results were made on, and the same everywhere. ``tests/test_world_digest.py``
holds worlds to those floats.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from rlnav.core.libm import fma


@numba.njit(cache=True, nogil=True)
def box_into(out: np.ndarray, cx: float, cy: float, hx: float, hy: float, angle: float) -> None:
    """Write the counter-clockwise rectangle of half extents (hx, hy), turned ``angle`` rad
    about its centre (cx, cy), into ``out`` (4, 2), metres."""
    c, s = math.cos(angle), math.sin(angle)
    for i, (x, y) in enumerate(((-hx, -hy), (hx, -hy), (hx, hy), (-hx, hy))):
        out[i, 0] = fma(y, -s, x * c) + cx
        out[i, 1] = fma(y, c, x * s) + cy


@numba.njit(cache=True, nogil=True)
def regular_polygon_into(
    out: np.ndarray, cx: float, cy: float, radius: float, angle: float
) -> None:
    """Write the counter-clockwise regular polygon of ``out.shape[0]`` vertices on a circle of
    ``radius`` about (cx, cy), the first at ``angle`` rad, into ``out`` (k, 2), metres."""
    k = out.shape[0]
    for i in range(k):
        t = angle + i * 2 * math.pi / k
        out[i, 0] = math.cos(t) * radius + cx
        out[i, 1] = math.sin(t) * radius + cy


@numba.njit(cache=True, nogil=True)
def wall_into(
    out: np.ndarray, ax: float, ay: float, bx: float, by: float, thickness: float, side: float
) -> None:
    """Write the wall from (ax, ay) to (bx, by) into ``out`` (4, 2) (see ``world.wall``)."""
    dx, dy = bx - ax, by - ay
    length = max(math.sqrt(dx * dx + dy * dy), 1e-12)  # = norm on the Haswell BLAS kernel
    nx, ny = -(dy / length), dx / length  # left normal
    if side == 0:
        lo, hi = -0.5 * thickness, 0.5 * thickness
    elif side > 0:
        lo, hi = 0.0, thickness
    else:
        lo, hi = -thickness, 0.0
    out[0, 0], out[0, 1] = ax + lo * nx, ay + lo * ny
    out[1, 0], out[1, 1] = bx + lo * nx, by + lo * ny
    out[2, 0], out[2, 1] = bx + hi * nx, by + hi * ny
    out[3, 0], out[3, 1] = ax + hi * nx, ay + hi * ny


@numba.njit(cache=True, nogil=True)
def is_counter_clockwise(poly: np.ndarray) -> bool:
    """Whether the polygon ``poly`` (k, 2) winds counter-clockwise (signed area >= 0)."""
    k = poly.shape[0]
    area2 = 0.0
    for i in range(k):
        j = (i + 1) % k
        area2 += poly[i, 0] * poly[j, 1] - poly[j, 0] * poly[i, 1]
    return area2 >= 0
