"""The decoder's attentions: a packed multi-head attention (``nn.MultiheadAttention``'s parameter layout, SDPA
core), the plain residual attention and HiP-AD's decoupled attention (query/key ``cat(feature, pos)`` at 2E)."""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn


class MultiheadAttention(nn.Module):
    """Packed in-projection ``in_proj_weight`` (3E, E) / ``in_proj_bias`` (3E), rows q, k, v, and ``out_proj``;
    scale ``1 / sqrt(E / heads)``; attention dropout in training. No mask (the official flash wrapper forbids one).

    ``forward(q (B, Lq, E), k (B, Lk, E), v (B, Lk, E)) -> (B, Lq, E)``."""

    def __init__(self, embed_dims: int, num_heads: int, dropout: float) -> None:
        super().__init__()
        self.embed_dims, self.num_heads, self.dropout = embed_dims, num_heads, dropout
        self.in_proj_weight = nn.Parameter(torch.empty(3 * embed_dims, embed_dims))
        self.in_proj_bias = nn.Parameter(torch.zeros(3 * embed_dims))
        self.out_proj = nn.Linear(embed_dims, embed_dims)
        nn.init.xavier_uniform_(self.in_proj_weight)
        nn.init.zeros_(self.out_proj.bias)

    def forward(self, q: torch.Tensor, k: torch.Tensor, v: torch.Tensor) -> torch.Tensor:
        """(B, Lq, E), (B, Lk, E), (B, Lk, E) -> (B, Lq, E)."""
        e, h = self.embed_dims, self.num_heads
        wq, wk, wv = self.in_proj_weight.split(e)
        bq, bk, bv = self.in_proj_bias.split(e)

        def heads(x: torch.Tensor) -> torch.Tensor:
            return x.unflatten(-1, (h, e // h)).transpose(1, 2)

        out = F.scaled_dot_product_attention(heads(F.linear(q, wq, bq)), heads(F.linear(k, wk, bk)),
                                             heads(F.linear(v, wv, bv)),
                                             dropout_p=self.dropout if self.training else 0.0)
        return self.out_proj(out.transpose(1, 2).flatten(-2))


class PlainAttention(nn.Module):
    """``out = f_q + Dropout(MHA(f_q + p_q, f_k + p_k, f_k))`` (self-attention: key = query)."""

    def __init__(self, embed_dims: int, num_heads: int = 8, dropout: float = 0.1) -> None:
        super().__init__()
        self.attn = MultiheadAttention(embed_dims, num_heads, dropout)
        self.proj_drop = nn.Dropout(dropout)

    def forward(self, f_q: torch.Tensor, p_q: torch.Tensor, f_k: torch.Tensor, p_k: torch.Tensor) -> torch.Tensor:
        """Features and positions (B, Lq, E) and (B, Lk, E) -> (B, Lq, E)."""
        return f_q + self.proj_drop(self.attn(f_q + p_q, f_k + p_k, f_k))


class DecoupledAttention(nn.Module):
    """HiP-AD's decoupled attention at 2E: ``y = cat(f_q, p_q) + Dropout(MHA(cat(f_q, p_q), cat(f_k, p_k),
    fc_before(v)))``, ``out = fc_after(y)``; ``fc_before``/``fc_after`` (bias-free) are shared by every decoupled
    call of every layer and passed in. ``v = None`` is the official first-frame path of temp_gnn: value = key
    (2E) and ``fc_before`` skipped (trap 13)."""

    def __init__(self, embed_dims: int, num_heads: int = 8, dropout: float = 0.1) -> None:
        super().__init__()
        self.attn = MultiheadAttention(2 * embed_dims, num_heads, dropout)
        self.proj_drop = nn.Dropout(dropout)

    def forward(self, f_q: torch.Tensor, p_q: torch.Tensor, f_k: torch.Tensor, p_k: torch.Tensor,
                v: torch.Tensor | None, fc_before: nn.Module, fc_after: nn.Module) -> torch.Tensor:
        """(B, Lq, E) query feature/position, (B, Lk, E) key feature/position, (B, Lk, E) value or None
        -> (B, Lq, E)."""
        q = torch.cat((f_q, p_q), dim=-1)
        k = torch.cat((f_k, p_k), dim=-1)
        value = k if v is None else fc_before(v)
        return fc_after(q + self.proj_drop(self.attn(q, k, value)))
