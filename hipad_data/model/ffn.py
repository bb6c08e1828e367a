"""The decoder FFN, one per layer and shared by all queries (HiP-AD's ``AsymmetricFFN``)."""

from __future__ import annotations

import torch
from torch import nn


class AsymmetricFFN(nn.Module):
    """``x' = LN(x)`` (2E); ``y = identity_fc(x') + Dropout(Linear(Dropout(ReLU(Linear(x')))))`` -> E."""

    def __init__(self, in_dims: int = 512, ffn_dims: int = 1024, out_dims: int = 256, dropout: float = 0.1) -> None:
        super().__init__()
        self.pre_norm = nn.LayerNorm(in_dims)
        self.layers = nn.Sequential(nn.Sequential(nn.Linear(in_dims, ffn_dims), nn.ReLU(inplace=True),
                                                  nn.Dropout(dropout)),
                                    nn.Linear(ffn_dims, out_dims), nn.Dropout(dropout))
        self.identity_fc = nn.Linear(in_dims, out_dims)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """(B, N, 2E) -> (B, N, E)."""
        x = self.pre_norm(x)
        return self.identity_fc(x) + self.layers(x)
