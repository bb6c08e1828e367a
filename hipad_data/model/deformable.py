"""Deformable feature aggregation (DFA) in plain torch: project key points into every camera, sample every level
bilinearly with ``F.grid_sample`` and sum with learned per-(query, camera, level, point, group) weights.

Semantics of the official CUDA kernel (``deformable_aggregation``): the sample of normalised location ``loc``
(in (0, 1) x (0, 1)) reads pixel ``loc * size - 0.5`` bilinearly with out-of-map neighbours as zero, and a sample
whose normalised x or y is <= 0 or >= 1 contributes nothing. ``grid_sample(align_corners=False, zeros)`` equals the
bilinear read; the border rule is an explicit mask (without it, samples within half a pixel outside get weight).
Batched over cameras, points and groups; the only Python loop is over the (4) levels.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn
from torch.utils.checkpoint import checkpoint

from hipad_data.model.layers import linear_relu_ln
from hipad_data.model.sampling import PackedMaps, aggregate_packed

#: The kernel's depth clamp (a point behind the camera lands far outside and is dropped).
DEPTH_EPS = 1e-5


def project_points(points: torch.Tensor, image_from_ego: torch.Tensor, image_wh: torch.Tensor) -> torch.Tensor:
    """Normalised image locations of ego-frame points.

    ``points`` (B, N, P, 3) metres; ``image_from_ego`` (B, Nc, 4, 4) mapping ``[x, y, z, 1]`` to ``[u d, v d, d,
    1]`` (pixels of the network input); ``image_wh`` (B, Nc, 2) pixels. Returns (B, Nc, N, P, 2) ``(u / W, v / H)``
    with the depth clamped to ``DEPTH_EPS``."""
    homo = torch.cat((points, torch.ones_like(points[..., :1])), dim=-1)
    uvd = torch.einsum("bcij,bnpj->bcnpi", image_from_ego[..., :3, :], homo)
    uv = uvd[..., :2] / uvd[..., 2:3].clamp(min=DEPTH_EPS)
    return uv / image_wh[:, :, None, None, :]


def aggregate(feature_maps: list[torch.Tensor], locations: torch.Tensor, weights: torch.Tensor) -> torch.Tensor:
    """The kernel's weighted multi-camera, multi-level bilinear sum.

    ``feature_maps``: [(B, Nc, E, H_l, W_l)] per level; ``locations`` (B, Nc, N, P, 2) normalised (x, y);
    ``weights`` (B, N, Nc, L, P, G), group g owning channels [g E/G, (g + 1) E/G). Returns (B, N, E)."""
    b, nc, n, p, _ = locations.shape
    g = weights.shape[-1]
    inside = ((locations > 0) & (locations < 1)).all(dim=-1)  # (B, Nc, N, P)
    grid = (2 * locations - 1).flatten(0, 1)  # (B Nc, N, P, 2)
    w = weights * inside.permute(0, 2, 1, 3)[:, :, :, None, :, None].to(weights.dtype)
    out = weights.new_zeros(b, n, g, feature_maps[0].shape[2] // g)
    for level, fmap in enumerate(feature_maps):
        e = fmap.shape[2]
        sampled = F.grid_sample(fmap.flatten(0, 1), grid.to(fmap.dtype), mode="bilinear", padding_mode="zeros",
                                align_corners=False)  # (B Nc, E, N, P)
        sampled = sampled.reshape(b, nc, g, e // g, n, p)
        term = torch.einsum("bcgenp,bncpg->bnge", sampled, w[:, :, :, level].to(sampled.dtype))
        out = out + term
    return out.flatten(2)


class DeformableAggregation(nn.Module):
    """One task's DFA in one layer: key points, camera embedding (12 raw projection numbers), ``weights_fc`` on
    ``feature + anchor_embed + camera_embed`` (one weight vector per (query, camera), layout (level, point,
    group)), softmax jointly over cameras x levels x points per group, weight dropout over (query, camera, point),
    the kernel sum, ``output_proj`` and ``cat([new, feature])`` (2E).

    ``kps_from_embed``: the box generators take the anchor embedding (HiP-AD, trap 4); polylines the feature."""

    def __init__(self, kps_generator: nn.Module, embed_dims: int, num_groups: int, num_levels: int,
                 num_cams: int, kps_from_embed: bool, weight_dropout: float, use_checkpoint: bool) -> None:
        super().__init__()
        self.kps_generator = kps_generator
        self.num_points: int = kps_generator.num_points  # type: ignore[assignment]
        self.num_groups, self.num_levels, self.num_cams = num_groups, num_levels, num_cams
        self.kps_from_embed = kps_from_embed
        self.weight_dropout = weight_dropout
        self.use_checkpoint = use_checkpoint
        self.camera_encoder = nn.Sequential(*linear_relu_ln(embed_dims, 1, 2, 12))
        self.weights_fc = nn.Linear(embed_dims, num_groups * num_levels * self.num_points)
        self.output_proj = nn.Linear(embed_dims, embed_dims)
        nn.init.zeros_(self.weights_fc.weight)
        nn.init.zeros_(self.weights_fc.bias)
        nn.init.xavier_uniform_(self.output_proj.weight)
        nn.init.zeros_(self.output_proj.bias)

    def sampling_weights(self, feature: torch.Tensor, anchor_embed: torch.Tensor,
                         image_from_ego: torch.Tensor) -> torch.Tensor:
        """(B, N, E), (B, N, E), (B, Nc, 4, 4) -> softmax weights (B, N, Nc, L, P, G)."""
        b, n = feature.shape[:2]
        nc = image_from_ego.shape[1]
        cam = self.camera_encoder(image_from_ego[:, :, :3].flatten(2))  # (B, Nc, E)
        logits = self.weights_fc((feature + anchor_embed)[:, :, None] + cam[:, None])
        w = logits.reshape(b, n, -1, self.num_groups).softmax(dim=-2)
        w = w.reshape(b, n, nc, self.num_levels, self.num_points, self.num_groups)
        if self.training and self.weight_dropout > 0:
            keep = torch.rand(b, n, nc, 1, self.num_points, 1, device=w.device) > self.weight_dropout
            w = w * keep / (1 - self.weight_dropout)
        return w

    def forward(self, feature: torch.Tensor, anchor: torch.Tensor, anchor_embed: torch.Tensor,
                feature_maps: list[torch.Tensor] | PackedMaps, image_from_ego: torch.Tensor,
                image_wh: torch.Tensor) -> torch.Tensor:
        """``feature``/``anchor_embed`` (B, N, E), ``anchor`` (B, N, D) the task's state, ``feature_maps``
        [(B, Nc, E, H_l, W_l)] (summed with ``F.grid_sample``) or the same maps packed (:func:`pack_maps`,
        summed with one ``embedding_bag``), ``image_from_ego`` (B, Nc, 4, 4), ``image_wh`` (B, Nc, 2)
        -> (B, N, 2E)."""
        points = self.kps_generator(anchor, anchor_embed if self.kps_from_embed else feature)
        weights = self.sampling_weights(feature, anchor_embed, image_from_ego)
        locations = project_points(points, image_from_ego, image_wh)
        fn = aggregate_packed if isinstance(feature_maps, PackedMaps) else aggregate
        if self.use_checkpoint and torch.is_grad_enabled():
            # The kernel keeps no per-sample tensor for backward; recomputing the samples keeps memory alike.
            sampled = checkpoint(fn, feature_maps, locations, weights, use_reentrant=False)
        else:
            sampled = fn(feature_maps, locations, weights)  # type: ignore[arg-type]
        return torch.cat((self.output_proj(sampled), feature), dim=-1)
