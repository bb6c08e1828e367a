"""One layer of the unified decoder: the attention ops (temp_gnn, gnn, inter_gnn), the two norms and the FFN.

The op order (``concat, [temp_gnn,] gnn, inter_gnn, norm, split, deformable, concat, ffn, norm, split, refine``)
is run by :class:`hipad_data.model.head.HipadHead`; this module owns the parameters of one layer's op slots.
"""

from __future__ import annotations

import torch
from torch import nn

from hipad_data.model.attention import DecoupledAttention, PlainAttention
from hipad_data.model.ffn import AsymmetricFFN


class GroupAttention(nn.Module):
    """A list of per-group attentions (``attns.{i}``), in the official order."""

    def __init__(self, *attns: nn.Module) -> None:
        super().__init__()
        self.attns = nn.ModuleList(attns)


class DecoderLayer(nn.Module):
    """``gnn`` (det decoupled, map plain), ``inter_gnn`` (plan + ego -> det + map), ``temp_gnn`` (det -> cached det
    decoupled, map self, plan + ego -> cached det) when ``temporal``, ``norm1``, ``ffn`` (2E -> E), ``norm2``."""

    def __init__(self, embed_dims: int, num_heads: int, dropout: float, ffn_dims: int, temporal: bool) -> None:
        super().__init__()
        e = embed_dims
        self.temp_gnn = (GroupAttention(DecoupledAttention(e, num_heads, dropout),
                                        PlainAttention(e, num_heads, dropout), PlainAttention(e, num_heads, dropout))
                         if temporal else None)
        self.gnn = GroupAttention(DecoupledAttention(e, num_heads, dropout), PlainAttention(e, num_heads, dropout))
        self.inter_gnn = GroupAttention(PlainAttention(e, num_heads, dropout))
        self.norm1 = nn.LayerNorm(e)
        self.ffn = AsymmetricFFN(2 * e, ffn_dims, e, dropout)
        self.norm2 = nn.LayerNorm(e)

    def attend(self, q: dict[str, torch.Tensor], pos: dict[str, torch.Tensor], cached: torch.Tensor | None,
               cached_pos: torch.Tensor | None, fc_before: nn.Module, fc_after: nn.Module) -> dict[str, torch.Tensor]:
        """The layer's attention ops on the features ``q`` and positions ``pos`` (keys det (B, Nd, E), map, plan,
        ego) with the cached det features/positions (B, K, E) or None (first frame). Returns new features."""
        q = dict(q)
        if self.temp_gnn is not None:
            t_det, t_map, t_pe = self.temp_gnn.attns
            pe_f, pe_p = torch.cat((q["plan"], q["ego"]), 1), torch.cat((pos["plan"], pos["ego"]), 1)
            if cached is not None and cached_pos is not None:
                det = t_det(q["det"], pos["det"], cached, cached_pos, cached, fc_before, fc_after)
                pe = t_pe(pe_f, pe_p, cached, cached_pos)
            else:  # first frame: attend to the current queries; the decoupled value is the key (no fc_before)
                det = t_det(q["det"], pos["det"], q["det"], pos["det"], None, fc_before, fc_after)
                pe = t_pe(pe_f, pe_p, torch.cat((q["det"], q["map"]), 1), torch.cat((pos["det"], pos["map"]), 1))
            q["map"] = t_map(q["map"], pos["map"], q["map"], pos["map"])
            q["det"] = det
            q["plan"], q["ego"] = pe[:, :-1], pe[:, -1:]
        g_det, g_map = self.gnn.attns
        det = g_det(q["det"], pos["det"], q["det"], pos["det"], q["det"], fc_before, fc_after)
        q["map"] = g_map(q["map"], pos["map"], q["map"], pos["map"])
        q["det"] = det
        pe = self.inter_gnn.attns[0](torch.cat((q["plan"], q["ego"]), 1), torch.cat((pos["plan"], pos["ego"]), 1),
                                     torch.cat((q["det"], q["map"]), 1), torch.cat((pos["det"], pos["map"]), 1))
        q["plan"], q["ego"] = pe[:, :-1], pe[:, -1:]
        return {k: self.norm1(v) for k, v in q.items()}

    def feed_forward(self, sampled: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        """The shared FFN and ``norm2`` on every task's (B, N, 2E) DFA output -> (B, N, E)."""
        return {k: self.norm2(self.ffn(v)) for k, v in sampled.items()}
