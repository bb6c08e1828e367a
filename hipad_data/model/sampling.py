"""The fused deformable-aggregation sum as one ``F.embedding_bag``: every (camera, level, point, bilinear tap) of
a (query, group) is one bag entry with weight ``attention weight * bilinear weight`` (0 for a tap outside the map
or a sample outside (0, 1)), read from the channels-last packed maps (the official kernel's layout).

Numerically the same sum as :func:`hipad_data.model.deformable.aggregate` (``F.grid_sample`` per level), without
its (B Nc, E, N, P) intermediate: on CPU it is several times faster and it keeps no per-sample tensor for backward.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn.functional as F


@dataclass(frozen=True)
class PackedMaps:
    """Feature maps packed channels-last: ``table`` (B Nc sum(H_l W_l) G, E / G) rows of one channel group,
    ``hw`` (L, 2) long sizes (H_l, W_l), ``starts`` (L,) long first pixel row of each level, ``batch``,
    ``cams``, ``groups``."""

    table: torch.Tensor
    hw: torch.Tensor
    starts: torch.Tensor
    batch: int
    cams: int
    groups: int


def pack_maps(feature_maps: list[torch.Tensor], groups: int) -> PackedMaps:
    """[(B, Nc, E, H_l, W_l)] -> :class:`PackedMaps` (one copy per frame, shared by every DFA)."""
    b, nc, e = feature_maps[0].shape[:3]
    flat = [f.permute(0, 1, 3, 4, 2).reshape(-1, e) for f in feature_maps]
    sizes = [f.shape[-2] * f.shape[-1] * b * nc for f in feature_maps]
    starts = torch.tensor([0, *sizes[:-1]]).cumsum(0)
    hw = torch.tensor([[f.shape[-2], f.shape[-1]] for f in feature_maps])
    table = torch.cat(flat, dim=0).reshape(-1, e // groups)
    return PackedMaps(table, hw.to(table.device), starts.to(table.device), b, nc, groups)


def aggregate_packed(packed: PackedMaps, locations: torch.Tensor, weights: torch.Tensor) -> torch.Tensor:
    """The kernel's weighted bilinear sum. ``locations`` (B, Nc, N, P, 2) normalised (x, y); ``weights``
    (B, N, Nc, L, P, G). Returns (B, N, E)."""
    b, nc, n = locations.shape[:3]
    g = packed.groups
    dev = locations.device
    loc = locations.permute(0, 2, 1, 3, 4)[:, :, :, None]  # (B, N, Nc, 1, P, 2)
    inside = ((loc > 0) & (loc < 1)).all(dim=-1)[..., None]  # (B, N, Nc, 1, P, 1)
    hl = packed.hw[:, 0][:, None, None]  # (L, 1, 1)
    wl = packed.hw[:, 1][:, None, None]
    x = loc[..., 0, None] * wl.to(loc.dtype) - 0.5  # (B, N, Nc, L, P, 1)
    y = loc[..., 1, None] * hl.to(loc.dtype) - 0.5
    x0, y0 = x.floor(), y.floor()
    fx, fy = x - x0, y - y0
    dx = torch.tensor([0, 1, 0, 1], device=dev)
    dy = torch.tensor([0, 0, 1, 1], device=dev)
    taps = torch.where(dx == 1, fx, 1 - fx) * torch.where(dy == 1, fy, 1 - fy)  # (B, N, Nc, L, P, 4)
    xi, yi = x0.long() + dx, y0.long() + dy
    ok = inside & (xi >= 0) & (xi < wl) & (yi >= 0) & (yi < hl)
    cam = (torch.arange(b, device=dev)[:, None] * nc + torch.arange(nc, device=dev))[:, None, :, None, None, None]
    rows = packed.starts[:, None, None] + (cam * hl + yi.clamp(0) .minimum(hl - 1)) * wl + xi.clamp(0).minimum(wl - 1)
    groups = torch.arange(g, device=dev)[:, None, None, None, None]
    bags = rows[:, :, None] * g + groups  # (B, N, G, Nc, L, P, 4): one bag per (query, group)
    att = weights.permute(0, 1, 5, 2, 3, 4)[..., None]  # (B, N, G, Nc, L, P, 1)
    per_sample = (taps * ok.to(taps.dtype))[:, :, None] * att
    out = F.embedding_bag(bags.reshape(b * n * g, -1), packed.table, mode="sum",
                          per_sample_weights=per_sample.reshape(b * n * g, -1).to(packed.table.dtype))
    return out.reshape(b, n, -1)
