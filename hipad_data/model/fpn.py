"""The mmdet FPN as HiP-AD configures it: biased 1x1 laterals without norm, 3x3 bias-free output convs + BN.

mmdet names (``lateral_convs.{i}.conv``, ``fpn_convs.{i}.conv`` / ``.bn``) so the official weights load; torchvision's
``FeaturePyramidNetwork`` has other names and another norm/bias layout. Top-down: nearest upsampling to the finer
lateral's size, add; output convs after the sum; no activation; 4 outputs from 4 inputs (no extra levels).
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn


class ConvModule(nn.Module):
    """mmcv's ConvModule without activation: ``conv`` and, when ``norm``, a bias-free conv followed by ``bn``."""

    def __init__(self, in_ch: int, out_ch: int, kernel: int, norm: bool) -> None:
        super().__init__()
        self.conv = nn.Conv2d(in_ch, out_ch, kernel, padding=kernel // 2, bias=not norm)
        self.bn: nn.Module | None = nn.BatchNorm2d(out_ch) if norm else None

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """(N, in_ch, H, W) -> (N, out_ch, H, W)."""
        x = self.conv(x)
        return x if self.bn is None else self.bn(x)


class FPN(nn.Module):
    """``in_channels`` (C2..C5) -> ``len(in_channels)`` maps of ``out_channels`` at the same strides."""

    def __init__(self, in_channels: tuple[int, ...], out_channels: int = 256) -> None:
        super().__init__()
        self.lateral_convs = nn.ModuleList(ConvModule(c, out_channels, 1, norm=False) for c in in_channels)
        self.fpn_convs = nn.ModuleList(ConvModule(out_channels, out_channels, 3, norm=True) for _ in in_channels)

    def forward(self, feats: list[torch.Tensor]) -> list[torch.Tensor]:
        """[(N, C_i, H_i, W_i)] -> [(N, out_channels, H_i, W_i)], finest first."""
        lat = [conv(f) for conv, f in zip(self.lateral_convs, feats, strict=True)]
        for i in range(len(lat) - 1, 0, -1):
            lat[i - 1] = lat[i - 1] + F.interpolate(lat[i], size=lat[i - 1].shape[-2:], mode="nearest")
        return [conv(x) for conv, x in zip(self.fpn_convs, lat, strict=True)]
