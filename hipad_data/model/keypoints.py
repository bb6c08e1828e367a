"""Key-point generators of the deformable aggregation: box (fixed + learnable scale multiples of the box size) and
polyline (learnable metre offsets around each anchor point at several heights). Ego frame, metres."""

from __future__ import annotations

import torch
from torch import nn


class BoxKeyPoints(nn.Module):
    """Box key points: ``fix_scale * size`` (frozen ``fix_scale`` (n_fix, 3)) and ``(sigmoid(learnable_fc(x)) - 0.5)
    * size``, rotated by the anchor's raw (unnormalised) sin/cos and moved to its centre.

    HiP-AD feeds the **anchor embedding** to ``learnable_fc`` (trap 4), so the ego's learnable points are constant."""

    def __init__(self, embed_dims: int, fix_points: tuple[tuple[float, float, float], ...], num_learnable: int) -> None:
        super().__init__()
        self.fix_scale = nn.Parameter(torch.tensor(fix_points, dtype=torch.float32).reshape(-1, 3),
                                      requires_grad=False)
        self.num_learnable = num_learnable
        self.learnable_fc = nn.Linear(embed_dims, num_learnable * 3) if num_learnable else None

    @property
    def num_points(self) -> int:
        """Fixed + learnable points."""
        return self.fix_scale.shape[0] + self.num_learnable

    def forward(self, anchor: torch.Tensor, embed: torch.Tensor) -> torch.Tensor:
        """``anchor`` (B, N, 11) box state, ``embed`` (B, N, E) -> key points (B, N, P, 3), ego frame."""
        size = anchor[..., None, 3:6].exp()
        points = self.fix_scale * size
        if self.learnable_fc is not None:
            learn = self.learnable_fc(embed).unflatten(-1, (self.num_learnable, 3)).sigmoid() - 0.5
            points = torch.cat((points, learn * size), dim=-2)
        sin, cos = anchor[..., 6, None], anchor[..., 7, None]
        x = cos * points[..., 0] - sin * points[..., 1]
        y = sin * points[..., 0] + cos * points[..., 1]
        return torch.stack((x, y, points[..., 2]), dim=-1) + anchor[..., None, 0:3]


class PolylineKeyPoints(nn.Module):
    """Polyline key points: ``offset = learnable_fc(feature)`` in raw metres laid out (point, height, learnable, xy);
    xy = anchor point + offset, z = ``ground_z`` + height. Flattened point -> height -> learnable."""

    def __init__(self, embed_dims: int, num_points: int, heights_m: tuple[float, ...], num_learnable: int,
                 ground_z_m: float) -> None:
        super().__init__()
        self.shape = (num_points, len(heights_m), num_learnable)
        self.learnable_fc = nn.Linear(embed_dims, num_points * len(heights_m) * num_learnable * 2)
        self.register_buffer("z_m", torch.tensor(heights_m, dtype=torch.float32) + ground_z_m, persistent=False)

    @property
    def num_points(self) -> int:
        """Key points per instance."""
        s, h, n = self.shape
        return s * h * n

    def forward(self, anchor: torch.Tensor, feature: torch.Tensor) -> torch.Tensor:
        """``anchor`` (B, N, S * 2) flattened points, ``feature`` (B, N, E) -> key points (B, N, P, 3)."""
        s, h, n = self.shape
        offset = self.learnable_fc(feature).unflatten(-1, (s, h, n, 2))
        xy = anchor.unflatten(-1, (s, 1, 1, 2)) + offset
        z_m: torch.Tensor = self.z_m  # type: ignore[assignment]
        z = z_m.to(xy.dtype)[:, None].expand(xy.shape[:-1])[..., None]
        return torch.cat((xy, z), dim=-1).flatten(2, 4)
