"""DenseDepthNet: HiP-AD's auxiliary dense depth head (training only): one 1x1 conv per level on the first three."""

from __future__ import annotations

import torch
from torch import nn


class DenseDepthNet(nn.Module):
    """``depth = exp(conv(feat)) * fx / 100`` on levels 0..``num_levels - 1`` (771 parameters at E = 256)."""

    def __init__(self, embed_dims: int = 256, num_levels: int = 3, equal_focal: float = 100.0) -> None:
        super().__init__()
        self.depth_layers = nn.ModuleList(nn.Conv2d(embed_dims, 1, 1) for _ in range(num_levels))
        self.equal_focal = equal_focal

    def forward(self, feature_maps: list[torch.Tensor], focal_px: torch.Tensor) -> list[torch.Tensor]:
        """``feature_maps``: [(B, Nc, E, H_l, W_l)]; ``focal_px``: (B, Nc) fx after resize (pixels).
        Returns [(B, Nc, H_l, W_l)] metric depth (metres) on the first ``num_levels`` levels."""
        out = []
        for conv, feat in zip(self.depth_layers, feature_maps, strict=False):
            b, n = feat.shape[:2]
            d = conv(feat.flatten(0, 1)).exp().reshape(b, n, *feat.shape[-2:])
            out.append(d * focal_px[..., None, None] / self.equal_focal)
        return out
