"""The networks, sized for a CPU at 64x80.

Stage 1, ``DepthNormalNet`` (Eigen and Fergus, "Predicting depth, surface normals and semantic
labels with a common multi-scale convolutional architecture", ICCV 2015, in miniature)::

    rgb (B,3,H,W) ─┬─ coarse: 4 strided convs -> fc -> fc -> (B,8,H/8,W/8) ─ upsample ─┐
                   └─ fine:   conv s2 (B,F,H/2,W/2) ────────── concat ──────────────────┴─
                      3 convs -> (B,4,H/2,W/2) -> bilinear x2 -> (B,4,H,W)
                      = log depth (1) + normal (3)

Stage 2, ``PathNet`` (the paper's Fig. 4: AlexNet-style, two inputs fused at the 4th conv)::

    depth x3 (B,3,H,W) -> conv1 -> pool -> conv2 -> pool -> conv3 ─┐
    normal   (B,3,H,W) -> conv1 -> pool -> conv2 -> pool -> conv3 ─┴ concat -> conv4 -> conv5
                                                  -> pool -> fc -> features (B, F)

``PathNet`` with one branch is the direct-RGB baseline (the same layers on raw RGB) and the
depth-only variant.
"""

from __future__ import annotations

import torch
from torch import Tensor, nn

from rlnav.perception.dropout import Dropout


def _conv(c_in: int, c_out: int, k: int = 3, stride: int = 1) -> nn.Sequential:
    return nn.Sequential(nn.Conv2d(c_in, c_out, k, stride, k // 2), nn.ReLU(inplace=True))


def decode_geometry(out: Tensor, size: tuple[int, int]) -> tuple[Tensor, Tensor]:
    """A coarse geometry map (B, 4, h, w) upsampled (bilinear) to ``size`` = (H, W): log
    depth (B, H, W), centred near e (~2.7 m), and unit normals (B, H, W, 3)."""
    out = nn.functional.interpolate(out, size=size, mode="bilinear", align_corners=False)
    log_depth = out[:, 0] + 1.0
    normal = nn.functional.normalize(out[:, 1:], dim=1).permute(0, 2, 3, 1)
    return log_depth, normal


class DepthNormalNet(nn.Module):
    """Stage 1: RGB (B, 3, H, W) in [0, 1] -> log depth (B, H, W) and normals (B, H, W, 3)."""

    def __init__(self, height: int = 64, width: int = 80, coarse: int = 32, fine: int = 24) -> None:
        super().__init__()
        self.coarse_conv = nn.Sequential(
            _conv(3, coarse // 2, 5, 2),
            _conv(coarse // 2, coarse, 3, 2),
            _conv(coarse, coarse * 2, 3, 2),
            _conv(coarse * 2, coarse * 2, 3, 2),
        )
        with torch.no_grad():  # size the fc layer by one dry pass, not by hand
            n_flat = self.coarse_conv(torch.zeros(1, 3, height, width)).numel()
        self.coarse_shape = (8, -(-height // 8), -(-width // 8))
        n_out = self.coarse_shape[0] * self.coarse_shape[1] * self.coarse_shape[2]
        self.coarse_fc = nn.Sequential(
            nn.Flatten(),
            nn.Linear(n_flat, 256),
            nn.ReLU(True),
            Dropout(0.2),
            nn.Linear(256, n_out),
        )
        self.fine1 = _conv(3, fine, 5, 2)
        self.fine2 = nn.Sequential(
            _conv(fine + 8, fine), _conv(fine, fine), nn.Conv2d(fine, 4, 3, 1, 1)
        )

    def forward(self, rgb: Tensor) -> tuple[Tensor, Tensor]:
        h, w = rgb.shape[-2:]
        c = self.coarse_fc(self.coarse_conv(rgb)).view(-1, *self.coarse_shape)
        f = self.fine1(rgb)  # (B, fine, H/2, W/2)
        c = nn.functional.interpolate(c, size=f.shape[-2:], mode="bilinear", align_corners=False)
        out = self.fine2(torch.cat([f, c], 1))  # (B, 4, H/2, W/2), as Eigen-Fergus, at half res
        return decode_geometry(out, (h, w))


class _Branch(nn.Sequential):
    def __init__(self, widths: tuple[int, int, int]) -> None:
        a, b, c = widths
        super().__init__(
            _conv(3, a, 5, 2), nn.MaxPool2d(2), _conv(a, b), nn.MaxPool2d(2), _conv(b, c)
        )


class PathNet(nn.Module):
    """Stage 2 (or a one-branch baseline): (B, 3, H, W) inputs -> features (B, features_dim)."""

    def __init__(
        self,
        branches: int = 2,
        height: int = 64,
        width: int = 80,
        widths: tuple[int, int, int] = (24, 48, 64),
        features_dim: int = 256,
    ) -> None:
        super().__init__()
        self.branches = nn.ModuleList([_Branch(widths) for _ in range(branches)])
        self.trunk = nn.Sequential(
            _conv(widths[2] * branches, 96), _conv(96, 64), nn.MaxPool2d(2), nn.Flatten()
        )
        with torch.no_grad():
            z = [torch.zeros(1, 3, height, width)] * branches
            n_flat = self.trunk(
                torch.cat([b(x) for b, x in zip(self.branches, z, strict=True)], 1)
            ).shape[1]
        self.fc = nn.Sequential(nn.Linear(n_flat, features_dim), nn.ReLU(True), Dropout(0.3))
        self.features_dim = features_dim
        self.branch_channels = widths[2]  # each branch's output (B, C, H/8, W/8)

    def forward(self, *inputs: Tensor) -> Tensor:
        x = torch.cat([b(x) for b, x in zip(self.branches, inputs, strict=True)], 1)
        return self.fc(self.trunk(x))
