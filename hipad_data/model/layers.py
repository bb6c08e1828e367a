"""Building blocks shared by the head: ``linear_relu_ln`` stacks, the learnable ``Scale``, the sine embedding."""

from __future__ import annotations

import math

import torch
from torch import nn


def linear_relu_ln(embed_dims: int, in_loops: int, out_loops: int, input_dims: int | None = None) -> list[nn.Module]:
    """SparseDrive's ``linear_relu_ln``: ``out_loops`` x ([Linear, ReLU] x ``in_loops``, LayerNorm), the first
    Linear from ``input_dims`` (default ``embed_dims``). Its Sequential keys are the official ones (e.g. LRL(2, 2):
    Linear 0, 2, 5, 7; LN 4, 9)."""
    layers: list[nn.Module] = []
    dims = embed_dims if input_dims is None else input_dims
    for _ in range(out_loops):
        for _ in range(in_loops):
            layers += [nn.Linear(dims, embed_dims), nn.ReLU(inplace=True)]
            dims = embed_dims
        layers.append(nn.LayerNorm(embed_dims))
    return layers


class Scale(nn.Module):
    """Per-channel learnable factors (``scale``, initialised to 1): (..., C) -> (..., C)."""

    def __init__(self, channels: int) -> None:
        super().__init__()
        self.scale = nn.Parameter(torch.ones(channels))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """(..., C) * scale."""
        return x * self.scale


def sine_embedding(pos_xy: torch.Tensor, num_feats: int = 128, temperature: float = 10000.0) -> torch.Tensor:
    """DAB-DETR sine embedding of raw metres: (..., 2) x, y -> (..., 2 * num_feats) ``[y-part, x-part]``.

    Per axis: ``a * 2 pi / t_i`` with ``t_i = temperature ** (2 * (i // 2) / num_feats)``; sin at even ``i``,
    cos at odd ``i``, interleaved. No normalisation of the input (HiP-AD feeds metres)."""
    i = torch.arange(num_feats, dtype=pos_xy.dtype, device=pos_xy.device)
    dim_t = temperature ** (2 * torch.div(i, 2, rounding_mode="floor") / num_feats)
    scaled = pos_xy[..., None] * (2 * math.pi) / dim_t  # (..., 2, F)
    emb = torch.stack((scaled[..., 0::2].sin(), scaled[..., 1::2].cos()), dim=-1).flatten(-2)  # (..., 2, F)
    return torch.cat((emb[..., 1, :], emb[..., 0, :]), dim=-1)
