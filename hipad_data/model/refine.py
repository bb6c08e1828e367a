"""Refinement heads of det, map, motion and ego status (the ``refine`` op; the planning head has its own module).

Shorthand LRL(a, b) = :func:`linear_relu_ln`. Classification biases start at -log(99) (prior 0.01).
"""

from __future__ import annotations

import math
from typing import cast

import torch
from torch import nn

from hipad_data.model.layers import Scale, linear_relu_ln

#: -log((1 - 0.01) / 0.01): the classification bias of every branch.
CLS_BIAS = -math.log(99.0)


def cls_branch(embed_dims: int, outputs: int) -> nn.Sequential:
    """LRL(1, 2) -> Linear(E, outputs) with the prior bias (keys 0, 2, 3, 5, 6)."""
    head = nn.Linear(embed_dims, outputs)
    nn.init.constant_(head.bias, CLS_BIAS)
    return nn.Sequential(*linear_relu_ln(embed_dims, 1, 2), head)


def reg_branch(embed_dims: int, outputs: int) -> nn.Sequential:
    """LRL(2, 2) -> Linear(E, outputs) -> Scale(outputs) (keys 0, 2, 4, 5, 7, 9, 10, 11)."""
    return nn.Sequential(*linear_relu_ln(embed_dims, 2, 2), nn.Linear(embed_dims, outputs), Scale(outputs))


def mlp3(embed_dims: int, outputs: int) -> nn.Sequential:
    """Linear, ReLU, Linear, ReLU, Linear(E, outputs) (keys 0, 2, 4)."""
    e = embed_dims
    return nn.Sequential(nn.Linear(e, e), nn.ReLU(inplace=True), nn.Linear(e, e), nn.ReLU(inplace=True),
                         nn.Linear(e, outputs))


class DetRefine(nn.Module):
    """Box refinement: ``layers`` on ``f + embed`` adds to state 0..7; velocity ``out / dt + v_anchor``;
    ``cls_layers`` on the feature only; ``quality_layers`` (centerness, yawness) on ``f + embed``."""

    def __init__(self, embed_dims: int, num_classes: int) -> None:
        super().__init__()
        self.layers = reg_branch(embed_dims, 11)
        self.cls_layers = cls_branch(embed_dims, num_classes)
        self.quality_layers = cls_branch(embed_dims, 2)
        nn.init.zeros_(cast(nn.Linear, self.quality_layers[-1]).bias)

    def forward(self, feature: torch.Tensor, anchor: torch.Tensor, embed: torch.Tensor, dt_s: torch.Tensor
                ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """(B, N, E), (B, N, 11), (B, N, E), (B,) seconds -> new anchor (B, N, 11), class logits (B, N, C),
        quality logits (B, N, 2)."""
        x = feature + embed
        out = self.layers(x)
        vel = out[..., 8:] / dt_s[:, None, None] + anchor[..., 8:]
        new = torch.cat((out[..., :8] + anchor[..., :8], vel), dim=-1)
        return new, self.cls_layers(feature), self.quality_layers(x)


class MapRefine(nn.Module):
    """Polyline refinement: ``layers`` on ``f + embed`` added to the anchor; ``cls_layers`` on the feature."""

    def __init__(self, embed_dims: int, num_points: int, num_classes: int) -> None:
        super().__init__()
        self.layers = reg_branch(embed_dims, num_points * 2)
        self.cls_layers = cls_branch(embed_dims, num_classes)

    def forward(self, feature: torch.Tensor, anchor: torch.Tensor, embed: torch.Tensor
                ) -> tuple[torch.Tensor, torch.Tensor]:
        """(B, N, E), (B, N, 2 S), (B, N, E) -> new polylines (B, N, 2 S), class logits (B, N, C)."""
        return self.layers(feature + embed) + anchor, self.cls_layers(feature)


class MotionRefine(nn.Module):
    """Motion: per mode query ``mode_query + (f + embed)``; ``motion_cls_branch`` (1 logit) and
    ``motion_reg_branch`` (per-step offsets, ego frame, not added to the anchor)."""

    def __init__(self, embed_dims: int, steps: int) -> None:
        super().__init__()
        self.steps = steps
        self.motion_cls_branch = cls_branch(embed_dims, 1)
        self.motion_reg_branch = mlp3(embed_dims, steps * 2)

    def forward(self, det_feature: torch.Tensor, det_embed: torch.Tensor, mode_query: torch.Tensor
                ) -> tuple[torch.Tensor, torch.Tensor]:
        """(B, N, E), (B, N, E), (B, N, M, E) -> mode logits (B, N, M), offsets (B, N, M, T, 2) metres."""
        q = mode_query + (det_feature + det_embed)[:, :, None]
        return self.motion_cls_branch(q)[..., 0], self.motion_reg_branch(q).unflatten(-1, (self.steps, 2))


class EgoRefine(nn.Module):
    """Ego status (speed, accel x, y, two angular rates, steer; supervision only) from ``f_ego + embed_ego``."""

    def __init__(self, embed_dims: int) -> None:
        super().__init__()
        self.plan_status_branch = mlp3(embed_dims, 6)

    def forward(self, feature: torch.Tensor, embed: torch.Tensor) -> torch.Tensor:
        """(B, 1, E), (B, 1, E) -> (B, 1, 6)."""
        return self.plan_status_branch(feature + embed)
