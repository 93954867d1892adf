"""Dropout whose masks depend on the seed alone.

``torch.nn.Dropout`` draws its mask with ``bernoulli_(1 - p)``. ATen's CPU kernel for it has had
two paths over torch's versions: its own loop (a float64 uniform per element from torch's
generator, kept when below ``1 - p``) and, in MKL builds, MKL's VSL generator seeded from torch's
and split over threads (taken on Intel CPUs only in some versions, always in others). The two
give other masks for the same seed, and VSL's depend on the thread count. :class:`Dropout` draws
the mask as the loop does, with ``uniform_``, which has one path; where torch takes the loop
(torch 2.11 on this project's machines, AMD and an emulated Intel CPU alike) it equals
``nn.Dropout`` bit for bit: outputs, gradients and the generator state after it.
"""

from __future__ import annotations

import torch
from torch import Tensor, nn


class Dropout(nn.Dropout):
    """``nn.Dropout`` with a CPU-independent mask (see module doc); a subclass, so code that
    looks for ``nn.Dropout`` (to switch it off, say) finds it, and the state dict is unchanged."""

    def forward(self, x: Tensor) -> Tensor:
        if not self.training or self.p == 0 or x.numel() == 0:
            return x
        if self.p == 1:
            return x * torch.zeros((), dtype=x.dtype, device=x.device)
        keep = 1.0 - self.p
        # What ATen's dropout does, with bernoulli_(keep) replaced by its loop's draw: a fresh
        # tensor laid out like x, a float64 uniform per element, kept below keep.
        noise = (torch.empty_like(x, dtype=torch.float64).uniform_() < keep).to(x.dtype)
        noise.div_(keep)
        if self.inplace:
            return x.mul_(noise)
        return x * noise
