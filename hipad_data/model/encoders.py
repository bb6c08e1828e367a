"""Anchor encoders (box, polyline / trajectory, motion mode, command, target point) and the front-camera encoder.

Box state (11): ``[x, y, z, log l, log w, log h, sin yaw, cos yaw, vx, vy, vz]`` in the ego frame (x forward,
y left; index 3 is the extent along the heading, as the official ``W`` slot is). Polylines and trajectories are
flattened ``(points, xy)`` in metres.
"""

from __future__ import annotations

import torch
from torch import nn

from hipad_data.model.layers import linear_relu_ln, sine_embedding


class BoxEncoder(nn.Module):
    """SparseBox3DEncoder: four branches ([Linear, ReLU, LN] x 4) on centre (E/2), size (E/8), yaw sin/cos (E/8)
    and velocity (E/4), concatenated to E (no output fc). (..., 11) -> (..., E)."""

    def __init__(self, embed_dims: int = 256) -> None:
        super().__init__()
        e = embed_dims
        self.pos_fc = nn.Sequential(*linear_relu_ln(e // 2, 1, 4, 3))
        self.size_fc = nn.Sequential(*linear_relu_ln(e // 8, 1, 4, 3))
        self.yaw_fc = nn.Sequential(*linear_relu_ln(e // 8, 1, 4, 2))
        self.vel_fc = nn.Sequential(*linear_relu_ln(e // 4, 1, 4, 3))

    def forward(self, box: torch.Tensor) -> torch.Tensor:
        """(..., 11) box state -> (..., E)."""
        return torch.cat((self.pos_fc(box[..., 0:3]), self.size_fc(box[..., 3:6]), self.yaw_fc(box[..., 6:8]),
                          self.vel_fc(box[..., 8:11])), dim=-1)


class PointsEncoder(nn.Module):
    """Polyline / trajectory encoder: ``pos_fc`` = LRL(1, 2) from the flattened points. (..., D) -> (..., E)."""

    def __init__(self, input_dims: int, embed_dims: int = 256) -> None:
        super().__init__()
        self.pos_fc = nn.Sequential(*linear_relu_ln(embed_dims, 1, 2, input_dims))

    def forward(self, points: torch.Tensor) -> torch.Tensor:
        """(..., D) flattened points (metres) -> (..., E)."""
        return self.pos_fc(points)


def motion_mode_encoder(embed_dims: int = 256) -> nn.Sequential:
    """Linear, ReLU, LN, Linear on the sine embedding of a mode's end point (keys 0, 2, 3)."""
    return nn.Sequential(nn.Linear(embed_dims, embed_dims), nn.ReLU(inplace=True), nn.LayerNorm(embed_dims),
                         nn.Linear(embed_dims, embed_dims))


def command_encoder(num_commands: int, embed_dims: int = 256) -> nn.Sequential:
    """One-hot command -> Linear, ReLU, Linear, ReLU, LN, Linear (keys 0, 2, 4, 5): (B, n_cmd) -> (B, E)."""
    e = embed_dims
    return nn.Sequential(nn.Linear(num_commands, e), nn.ReLU(inplace=True), nn.Linear(e, e), nn.ReLU(inplace=True),
                         nn.LayerNorm(e), nn.Linear(e, e))


class TargetPointEncoder(nn.Module):
    """Sine embedding of the target point in metres (y part first) -> Linear, ReLU, Linear, ReLU, LN, Linear."""

    def __init__(self, embed_dims: int = 256) -> None:
        super().__init__()
        e = embed_dims
        self.num_feats = e // 2
        self.layers = nn.Sequential(nn.Linear(e, e), nn.ReLU(inplace=True), nn.Linear(e, e), nn.ReLU(inplace=True),
                                    nn.LayerNorm(e), nn.Linear(e, e))

    def forward(self, target_xy: torch.Tensor) -> torch.Tensor:
        """(B, 2) target point, ego frame, metres -> (B, E)."""
        return self.layers(sine_embedding(target_xy, self.num_feats))


def front_camera_encoder(embed_dims: int, pool_kernel: tuple[int, int]) -> nn.Sequential:
    """conv3x3 (no bias), BN, conv3x3/2 (no bias), BN, ReLU, AvgPool(``pool_kernel``) on the front camera's
    stride-32 map: (B, E, H/32, W/32) -> (B, E, 1, 1) (keys 0..3)."""
    e = embed_dims
    return nn.Sequential(nn.Conv2d(e, e, 3, padding=1, bias=False), nn.BatchNorm2d(e),
                         nn.Conv2d(e, e, 3, stride=2, padding=1, bias=False), nn.BatchNorm2d(e),
                         nn.ReLU(inplace=True), nn.AvgPool2d(pool_kernel))
