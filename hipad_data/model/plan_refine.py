"""HiP-AD's planning refinement with align fusion (``SparsePlanAlignRefinementModule``).

Groups in config order (Bench2Drive: temp-5 Hz, spat-2 m, temp-2 Hz, spat-5 m, three speed-5 Hz bins, three
speed-2 Hz bins), each of ``M`` modes. The temporal/spatial ("align") groups are summed into one query per mode;
speed bin j adds its two frequencies' queries to it. Regression branches are named by group name, so the speed
bins of one frequency share a branch (the official ``setattr`` overwrite, trap 3); the align groups share one
score (``plan_cls_branch``), the two frequencies of a speed bin another (``plan_cls_branch_speed``).
"""

from __future__ import annotations

import torch
from torch import nn

from hipad_data.model.refine import cls_branch, reg_branch


class PlanRefine(nn.Module):
    """``forward`` -> new cumulative anchors (B, G M, 2 T), scores (B, G M), the persisted plan features."""

    def __init__(self, embed_dims: int, groups: tuple[tuple[str, str], ...], num_modes: int, steps: int) -> None:
        super().__init__()
        self.groups, self.num_modes = groups, num_modes
        for name in dict.fromkeys(g for g, _ in groups):
            self.add_module(f"plan_reg_branch_{name}", reg_branch(embed_dims, steps * 2))
        self.plan_cls_branch = cls_branch(embed_dims, 1)
        speed = [i for i, (_, kind) in enumerate(groups) if kind == "speed"]
        self.plan_cls_branch_speed = cls_branch(embed_dims, 1) if speed else None
        names = [g for g, kind in groups if kind == "speed"]
        self.speed_names = list(dict.fromkeys(names))
        self.num_bins = len(names) // max(1, len(self.speed_names))

    def forward(self, plan_feature: torch.Tensor, plan_embed: torch.Tensor, plan_anchor: torch.Tensor,
                ego_feature: torch.Tensor, ego_embed: torch.Tensor, extra_embed: torch.Tensor
                ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """``plan_feature``/``plan_embed`` (B, G M, E); ``plan_anchor`` (B, G M, 2 T) cumulative; ``ego_*``
        (B, 1, E); ``extra_embed`` (B, E) command + target-point embedding (transient)."""
        b, _, e = plan_feature.shape
        m = self.num_modes
        pe = plan_embed + extra_embed[:, None]
        plan_feature = plan_feature + ego_feature
        pe = pe + ego_embed
        x = (plan_feature + pe).reshape(b, len(self.groups), m, e)
        align_idx = [i for i, (_, kind) in enumerate(self.groups) if kind == "align"]
        align = x[:, align_idx].sum(dim=1)
        regs: list[torch.Tensor] = []
        scores: list[torch.Tensor] = []
        align_score = self.plan_cls_branch(align)[..., 0]
        speed_inputs: dict[int, torch.Tensor] = {}
        speed_scores: dict[int, torch.Tensor] = {}
        for i, (name, kind) in enumerate(self.groups):
            branch = getattr(self, f"plan_reg_branch_{name}")
            if kind == "align":
                regs.append(branch(align))
                scores.append(align_score)
                continue
            j = [k for k, (n, kd) in enumerate(self.groups) if n == name and kd == "speed"].index(i)
            if j not in speed_inputs:
                bins = [[k for k, (n, kd) in enumerate(self.groups) if n == s and kd == "speed"][j]
                        for s in self.speed_names]
                speed_inputs[j] = align + x[:, bins].sum(dim=1)
                speed_scores[j] = self.plan_cls_branch_speed(speed_inputs[j])[..., 0]  # type: ignore[misc]
            regs.append(branch(speed_inputs[j]))
            scores.append(speed_scores[j])
        reg = torch.stack(regs, dim=1).flatten(1, 2)
        return reg + plan_anchor, torch.stack(scores, dim=1).flatten(1, 2), plan_feature
