"""The paper's stage-1 losses (section "Intermediate Perception", after Eigen and Fergus)."""

from __future__ import annotations

import torch
from torch import Tensor


def scale_invariant_depth_loss(
    log_pred: Tensor, depth: Tensor, mask: Tensor | None = None
) -> Tensor:
    """Scale-invariant log-depth loss with the gradient term.

    With d_i = log(pred_i) - log(true_i) over the n valid pixels of each image::

        L = 1/n sum d_i^2 - 1/(2 n^2) (sum d_i)^2 + 1/n sum (grad_x d_i^2 + grad_y d_i^2)

    averaged over the batch. Args: ``log_pred`` (B, H, W) predicted log depth; ``depth``
    (B, H, W) true depth in metres (<= 0 unknown); ``mask`` (B, H, W) extra validity.
    """
    valid = depth > 0
    if mask is not None:
        valid = valid & mask
    d = torch.where(valid, log_pred - torch.log(depth.clamp_min(1e-6)), torch.zeros_like(depth))
    w = valid.to(d.dtype)
    n = w.sum(dim=(1, 2)).clamp_min(1.0)
    mse = (d**2).sum(dim=(1, 2)) / n
    scale = d.sum(dim=(1, 2)) ** 2 / (2 * n**2)
    gx_valid = w[:, :, 1:] * w[:, :, :-1]
    gy_valid = w[:, 1:, :] * w[:, :-1, :]
    gx = ((d[:, :, 1:] - d[:, :, :-1]) ** 2 * gx_valid).sum(dim=(1, 2))
    gy = ((d[:, 1:, :] - d[:, :-1, :]) ** 2 * gy_valid).sum(dim=(1, 2))
    return (mse - scale + (gx + gy) / n).mean()


def normal_loss(pred: Tensor, normal: Tensor, mask: Tensor | None = None) -> Tensor:
    """Negative mean dot product ``-1/n sum v_i . v*_i`` of unit normals, (B, H, W, 3).

    ``pred`` is normalised first; pixels whose true normal is zero (unknown) are left out.
    """
    pred = torch.nn.functional.normalize(pred, dim=-1)
    valid = normal.norm(dim=-1) > 0.5
    if mask is not None:
        valid = valid & mask
    dots = (pred * normal).sum(-1)
    return -(dots * valid).sum() / valid.sum().clamp_min(1)
