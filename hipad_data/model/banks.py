"""The instance banks: det (learned anchors, frozen zero features, temporal cache), map, ego and plan.

The temporal cache lives in an explicit :class:`DetMemory` (returned by the head, passed back next frame) instead of
hidden module state, so one model can serve several sequences (a batch, or the 10 round-robin banks of closed loop).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
from torch import nn

from hipad_data.model.encoders import front_camera_encoder


@dataclass(frozen=True)
class DetMemory:
    """The det bank's cache after a frame: ``anchor`` (B, K, 11) box states in that frame's ego frame, ``feature``
    (B, K, E) detached, ``confidence`` (B, K), ``instance_id`` (B, K) int64 tracking ids, ``timestamp_s`` (B,),
    ``next_id`` () int64 tensor, the first unused id (a tensor: no host sync)."""

    anchor: torch.Tensor
    feature: torch.Tensor
    confidence: torch.Tensor
    instance_id: torch.Tensor
    timestamp_s: torch.Tensor
    next_id: torch.Tensor


def project_anchor(anchor: torch.Tensor, cur_from_prev: torch.Tensor, dt_s: torch.Tensor) -> torch.Tensor:
    """Move cached box states to the current frame: the centre first by ``+ v dt`` (constant velocity), then
    ``cur_from_prev`` rotates and translates the centre and rotates (cos, sin) and the velocity.

    ``anchor`` (B, K, 11); ``cur_from_prev`` (B, 4, 4) previous ego frame -> current ego frame; ``dt_s`` (B,)
    current - cached timestamp. Returns (B, K, 11); log sizes unchanged."""
    rot = cur_from_prev[:, None, :3, :3].to(anchor.dtype)
    vel = anchor[..., 8:11]
    centre = anchor[..., 0:3] + vel * dt_s[:, None, None].to(anchor.dtype)
    centre = (rot @ centre[..., None])[..., 0] + cur_from_prev[:, None, :3, 3].to(anchor.dtype)
    cos_sin = (rot[..., :2, :2] @ anchor[..., [7, 6], None])[..., 0]
    vel = (rot @ vel[..., None])[..., 0]
    return torch.cat((centre, anchor[..., 3:6], cos_sin[..., [1, 0]], vel), dim=-1)


def topk_rows(score: torch.Tensor, k: int, *tensors: torch.Tensor) -> tuple[torch.Tensor, list[torch.Tensor]]:
    """The top-``k`` ``score`` (B, N) and the matching rows of each (B, N, ...) tensor, best first."""
    top, idx = score.topk(k, dim=1)
    out = [t.gather(1, idx.reshape(*idx.shape, *([1] * (t.dim() - 2))).expand(-1, -1, *t.shape[2:]))
           for t in tensors]
    return top, out


class DetInstanceBank(nn.Module):
    """900 learnable anchors, frozen zero features, the 600-deep temporal cache (decay 0.6, max gap 2 s).

    ``anchor`` (N, 11) trainable; ``instance_feature`` (N, E) frozen zeros (trap 10); ``anchor_handler.fix_scale``
    (1, 3), the official bank's unused default key-point generator (kept for the state dict and the count)."""

    def __init__(self, num_anchor: int, embed_dims: int, num_temp: int, confidence_decay: float,
                 max_time_interval_s: float, default_time_interval_s: float) -> None:
        super().__init__()
        self.anchor = nn.Parameter(torch.zeros(num_anchor, 11))
        self.instance_feature = nn.Parameter(torch.zeros(num_anchor, embed_dims), requires_grad=False)
        self.anchor_handler = nn.Module()
        self.anchor_handler.fix_scale = nn.Parameter(torch.zeros(1, 3), requires_grad=False)
        self.num_temp, self.decay = num_temp, confidence_decay
        self.max_gap_s, self.default_dt_s = max_time_interval_s, default_time_interval_s
        self.reset_anchors()

    def reset_anchors(self, seed: int = 0, range_m: float = 50.0) -> None:
        """Spread the anchors over the ROI (the official k-means file is not shipped): centres uniform in
        +-``range_m``, log sizes 1 (a 2.72 m cube, as the official file), heading forward (sin 0, cos 1), v 0."""
        g = torch.Generator().manual_seed(seed)
        with torch.no_grad():
            a = torch.zeros_like(self.anchor)
            a[:, 0:2] = (torch.rand(a.shape[0], 2, generator=g) * 2 - 1) * range_m
            a[:, 2] = 0.8
            a[:, 3:6] = 1.0
            a[:, 7] = 1.0
            self.anchor.copy_(a)

    def initial(self, batch: int) -> tuple[torch.Tensor, torch.Tensor]:
        """The learnable queries tiled over the batch: features (B, N, E), anchors (B, N, 11)."""
        return (self.instance_feature[None].expand(batch, -1, -1),
                self.anchor[None].expand(batch, -1, -1))

    def temporal(self, memory: DetMemory | None, timestamp_s: torch.Tensor, cur_from_prev: torch.Tensor
                 ) -> tuple[torch.Tensor | None, torch.Tensor | None, torch.Tensor, torch.Tensor]:
        """The cache moved into the current frame. Returns (cached features (B, K, E) or None, projected anchors
        (B, K, 11) or None, the fresh-time mask (B,) |dt| <= max gap, the refinement interval (B,) seconds:
        dt where fresh and non-zero, else the default 0.5 s)."""
        b = timestamp_s.shape[0]
        default = torch.full((b,), self.default_dt_s, dtype=timestamp_s.dtype, device=timestamp_s.device)
        if memory is None or memory.anchor.shape[0] != b:
            return None, None, torch.zeros(b, dtype=torch.bool, device=timestamp_s.device), default
        dt = timestamp_s - memory.timestamp_s
        mask = dt.abs() <= self.max_gap_s
        anchor = project_anchor(memory.anchor, cur_from_prev, dt)
        interval = torch.where((dt != 0) & mask, dt, default)
        return memory.feature, anchor, mask, interval

    def update(self, feature: torch.Tensor, anchor: torch.Tensor, cls: torch.Tensor, memory: DetMemory,
               cached_anchor: torch.Tensor, mask: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """After layer 1's refine: 600 cached + the top 300 fresh queries by max class logit, where ``mask``;
        the fresh queries elsewhere. Returns features (B, N, E), anchors (B, N, 11) and the instance ids
        (B, N): the cached ids for the cached rows, -1 for fresh ones."""
        n_new = feature.shape[1] - self.num_temp
        _, (f_new, a_new, order) = topk_rows(cls.max(dim=-1).values, n_new, feature, anchor,
                                            torch.arange(feature.shape[1], device=feature.device)[None, :, None]
                                            .expand(feature.shape[0], -1, 1))
        sel_f = torch.cat((memory.feature.to(feature.dtype), f_new), dim=1)
        sel_a = torch.cat((cached_anchor.to(anchor.dtype), a_new), dim=1)
        ids = torch.cat((memory.instance_id, torch.full_like(order[..., 0], -1)), dim=1)
        m = mask[:, None, None]
        return (torch.where(m, sel_f, feature), torch.where(m, sel_a, anchor),
                torch.where(mask[:, None], ids, torch.full_like(ids, -1)))

    def cache(self, feature: torch.Tensor, anchor: torch.Tensor, cls: torch.Tensor, instance_id: torch.Tensor,
              memory: DetMemory | None, timestamp_s: torch.Tensor, static_classes: list[int],
              next_id: torch.Tensor) -> tuple[DetMemory, torch.Tensor]:
        """After the last layer: assign new ids to rows with id -1 (no threshold), ``conf = sigmoid(max logit)``
        (the first 600 rows: ``max(0.6 prev, conf)`` when a cache exists), keep the top 600 (features detached),
        zero the velocity of cached static classes. Returns the memory and the ids of all N rows (B, N)."""
        new = instance_id < 0
        order = new.flatten().long().cumsum(0).reshape(new.shape) - 1  # row-major numbering of the new rows
        ids = torch.where(new, next_id + order, instance_id)
        n_new = new.sum()
        conf = cls.max(dim=-1).values.sigmoid().detach()
        if memory is not None and memory.confidence.shape[0] == conf.shape[0]:
            k = self.num_temp
            conf = torch.cat((torch.maximum(memory.confidence * self.decay, conf[:, :k]), conf[:, k:]), dim=1)
        label = cls.argmax(dim=-1, keepdim=True).float()
        top, (f, a, i, lab) = topk_rows(conf, self.num_temp, feature.detach(), anchor.detach(), ids[..., None],
                                        label)
        if static_classes:
            static = torch.isin(lab[..., 0].long(), torch.tensor(static_classes, device=lab.device))
            a = torch.cat((a[..., :8], torch.where(static[..., None], 0.0, a[..., 8:])), dim=-1)
        return DetMemory(a, f, top, i[..., 0], timestamp_s, next_id + n_new), ids


class MapInstanceBank(nn.Module):
    """100 learnable polyline anchors (N, 2 S) and learnable features (N, E), xavier; no temporal map."""

    def __init__(self, num_anchor: int, num_points: int, embed_dims: int) -> None:
        super().__init__()
        self.anchor = nn.Parameter(torch.zeros(num_anchor, num_points * 2))
        self.instance_feature = nn.Parameter(torch.empty(num_anchor, embed_dims))
        nn.init.xavier_uniform_(self.instance_feature)
        with torch.no_grad():  # straight lines spread over the ROI (the k-means file is not shipped)
            g = torch.Generator().manual_seed(1)
            start = (torch.rand(num_anchor, 1, 2, generator=g) * 2 - 1) * torch.tensor([30.0, 15.0])
            t = torch.linspace(0, 1, num_points)[None, :, None]
            self.anchor.copy_((start + t * torch.tensor([10.0, 0.0])).flatten(1))

    def initial(self, batch: int) -> tuple[torch.Tensor, torch.Tensor]:
        """Features (B, N, E), anchors (B, N, 2 S)."""
        return self.instance_feature[None].expand(batch, -1, -1), self.anchor[None].expand(batch, -1, -1)


class EgoInstanceBank(nn.Module):
    """One frozen ego box (centre 0.5 m ahead of the ego origin, on the ground + h/2, heading forward) whose
    feature comes from a conv encoder on the front camera's stride-32 map."""

    def __init__(self, embed_dims: int, pool_kernel: tuple[int, int], ego_lwh_m: tuple[float, float, float],
                 ground_z_m: float) -> None:
        super().__init__()
        height = ego_lwh_m[2]
        anchor = torch.tensor([[0.5, 0.0, ground_z_m + height / 2, *(math.log(v) for v in ego_lwh_m),
                                0.0, 1.0, 0.0, 0.0, 0.0]])
        self.anchor = nn.Parameter(anchor, requires_grad=False)
        self.ego_feature_encoder = front_camera_encoder(embed_dims, pool_kernel)

    def forward(self, front_map: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """``front_map`` (B, E, H/32, W/32) of camera 0 -> ego feature (B, 1, E), anchor (B, 1, 11)."""
        f = self.ego_feature_encoder(front_map).flatten(2).mean(-1)
        return f[:, None], self.anchor[None].expand(front_map.shape[0], -1, -1)


class PlanInstanceBank(nn.Module):
    """Learnable cumulative trajectory anchors (G M, 2 T); one front-camera feature shared by all plan queries."""

    def __init__(self, num_anchor: int, steps: int, embed_dims: int, pool_kernel: tuple[int, int]) -> None:
        super().__init__()
        self.anchor = nn.Parameter(torch.zeros(num_anchor, steps * 2))
        self.plan_feature_encoder = front_camera_encoder(embed_dims, pool_kernel)
        with torch.no_grad():  # fans of straight trajectories (the k-means files are not shipped)
            g = torch.Generator().manual_seed(2)
            speed = torch.rand(num_anchor, 1, generator=g) * 10
            heading = (torch.rand(num_anchor, 1, generator=g) - 0.5) * 0.6
            t = torch.arange(1, steps + 1)[None] * 0.5
            self.anchor.copy_(torch.stack((speed * t * heading.cos(), speed * t * heading.sin()), -1).flatten(1))

    def forward(self, front_map: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """``front_map`` (B, E, H/32, W/32) -> features (B, G M, E) (one vector tiled), anchors (B, G M, 2 T)."""
        b = front_map.shape[0]
        f = self.plan_feature_encoder(front_map).flatten(2).mean(-1)
        return f[:, None].expand(-1, self.anchor.shape[0], -1), self.anchor[None].expand(b, -1, -1)
