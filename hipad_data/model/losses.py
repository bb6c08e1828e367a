"""HiP-AD's training losses (``shared/reference/hipad-model.md`` §9, §3.3, §12; official
``sparse_onedecoder.py`` ``loss_*`` of nullmax-vision/HiP-AD), summed over the decoder layers, with mmdet's
reduction semantics. All geometry in the toolkit's ego frame (x forward, y left, z up; metres, m/s).

Reductions (mmdet ``weight_reduce_loss``): ``sum / (avg_factor + float32 eps)`` where an average factor is given,
else the plain mean over every element, masked ones included.

- det / map: ``avg_factor = max(1, matched GT count of the batch)``; classification over every query
  (background = all-zero target); regression only on matched queries whose max class sigmoid exceeds
  ``reg_score_threshold``.
- motion: the LAST layer's det matching for every layer; winner-take-all mode by the masked mean cumulative L2;
  ``avg_factor = max(1, matched count)``.
- plan, ego status: plain means.

Deviations from the official loss (all documented in the README):

- the ego status GT is the loader's 4 entries (speed, longitudinal accel, yaw rate, steering); the model's
  entries 4 and 5 are unsupervised (weight 0) but still count in the mean over B x 6, as masked entries do;
- num_pos is this process's count (no all-reduce over GPUs);
- the plan temporal and spatial terms are reported together (``plan_cls``, ``plan_reg``; officially
  ``plan_loss_temp_*`` and ``plan_loss_spat_*``); their sum is the same.
"""

from __future__ import annotations

import re
from collections.abc import Mapping
from dataclasses import dataclass, fields, replace
from typing import Any

import torch
import torch.nn.functional as F

from hipad_data.errors import HipadInputError
from hipad_data.model.config import GROUP_GRANULARITY, ModelConfig
from hipad_data.model.matching import (
    CONE_INSTANCE_WEIGHTS,
    FOCAL_ALPHA,
    FOCAL_GAMMA,
    MAP_COST_BETA,
    MAP_RANGE_M,
    det_match_cost,
    encode_gt_boxes,
    hungarian,
    instance_reg_weights,
    map_match_cost,
    masked_mode_distance,
    normalize_map_points,
    smooth_l1,
)

#: mmdet adds float32 eps to every average factor.
AVG_EPS = float(torch.finfo(torch.float32).eps)
#: Gaussian focal loss (mmdet ``GaussianFocalLoss``) exponents and log epsilon.
GAUSSIAN_ALPHA = 2.0
GAUSSIAN_GAMMA = 4.0
GAUSSIAN_EPS = 1e-12
#: Driving-style speed areas (m/s, [start, end)) of the speed bins, in bin order; speeds outside every area get
#: bin 1 (the official default).
STYLE_SPEED_AREAS_MPS = ((0.0, 0.4), (0.4, 3.0), (3.0, 999.0))
STYLE_DEFAULT_BIN = 1
#: The temporal granularity the style speed is measured on (official ``plan_speed_refer``) and the epsilon of
#: ``sum |step| / (n_valid dt + 1e-4)``.
STYLE_SPEED_SOURCE = "temporal_5hz"
STYLE_SPEED_EPS_S = 1e-4
#: The group whose prediction picks the reference mode (official ``plan_anchor_refer``).
PLAN_REFERENCE_GROUP = "spat_2m"
#: Dense depth: predictions clipped to [0, DEPTH_MAX_M]; strides of the supervised levels.
DEPTH_MAX_M = 60.0
DEPTH_STRIDES = (4, 8, 16)
#: The loader's ego status has 4 entries; the model predicts 6.
EGO_STATUS_GT_DIMS = 4


@dataclass(frozen=True)
class LossWeights:
    """Loss weights (the official ``loss_weight`` of each term) and the det box per-dimension weights over
    (x, y, z, log l, log w, log h, sin, cos, vx, vy). Defaults: stage 2 (§9). ``motion``: whether the motion
    terms exist (stage 1 has no motion task). ``plan_style_*`` use the official plan cls / reg losses."""

    det_cls: float = 2.0
    det_box: float = 0.25
    det_centerness: float = 1.0
    det_yawness: float = 1.0
    det_reg_weights: tuple[float, ...] = (2.0, 2.0, 2.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0)
    map_cls: float = 1.0
    map_line: float = 10.0
    motion_cls: float = 0.2
    motion_reg: float = 0.2
    plan_cls: float = 0.5
    plan_reg: float = 1.0
    plan_style_cls: float = 0.5
    plan_style_reg: float = 1.0
    ego_status: float = 1.0
    depth: float = 0.2
    motion: bool = True

    @classmethod
    def for_stage(cls, stage: int) -> LossWeights:
        """Stage 2: the defaults. Stage 1 (§12): plan and ego-status weights 0, no motion terms."""
        if stage == 2:
            return cls()
        if stage == 1:
            return replace(cls(), plan_cls=0.0, plan_reg=0.0, plan_style_cls=0.0, plan_style_reg=0.0,
                           ego_status=0.0, motion_cls=0.0, motion_reg=0.0, motion=False)
        raise ValueError(f"stage must be 1 or 2, got {stage!r}")

    def with_overrides(self, overrides: Mapping[str, float]) -> LossWeights:
        """These weights with ``overrides`` (field name -> weight) replaced; a name that is not a scalar loss
        weight is a :class:`HipadInputError` naming it."""
        scalar = {f.name for f in fields(self) if f.type in (float, "float")}
        for name in overrides:
            if name not in scalar:
                raise HipadInputError(f"unknown loss weight {name!r} (expected one of {', '.join(sorted(scalar))})",
                                      field="loss_weights")
        changes: dict[str, Any] = {k: float(v) for k, v in overrides.items()}
        return replace(self, **changes)


def sigmoid_focal_loss(logits: torch.Tensor, labels: torch.Tensor, alpha: float = FOCAL_ALPHA,
                       gamma: float = FOCAL_GAMMA) -> torch.Tensor:
    """Elementwise mmdet sigmoid focal loss: logits (N, C), labels (N,) int64 in [0, C] (C = background, an
    all-zero target) -> (N, C) ``BCE(logit, t) x (alpha t + (1 - alpha)(1 - t)) x pt^gamma`` with
    ``pt = (1 - p) t + p (1 - t)``."""
    c = logits.shape[-1]
    target = F.one_hot(labels.clamp(0, c), c + 1)[..., :c].to(logits.dtype)
    p = logits.sigmoid()
    pt = (1 - p) * target + p * (1 - target)
    weight = (alpha * target + (1 - alpha) * (1 - target)) * pt.pow(gamma)
    return F.binary_cross_entropy_with_logits(logits, target, reduction="none") * weight


def gaussian_focal_loss(prob: torch.Tensor, target: torch.Tensor, alpha: float = GAUSSIAN_ALPHA,
                        gamma: float = GAUSSIAN_GAMMA) -> torch.Tensor:
    """Elementwise mmdet Gaussian focal loss of probabilities (...) against soft targets (...):
    ``-log(p + eps) (1 - p)^alpha [t == 1] - log(1 - p + eps) p^alpha (1 - t)^gamma``."""
    pos = -(prob + GAUSSIAN_EPS).log() * (1 - prob).pow(alpha) * target.eq(1).to(prob.dtype)
    neg = -(1 - prob + GAUSSIAN_EPS).log() * prob.pow(alpha) * (1 - target).pow(gamma)
    return pos + neg


def reduce_avg(loss: torch.Tensor, avg_factor: float | torch.Tensor) -> torch.Tensor:
    """mmdet's reduction with an average factor: ``loss.sum() / (avg_factor + float32 eps)``."""
    return loss.sum() / (avg_factor + AVG_EPS)


def _fp32(x: Any) -> Any:
    """Half / bfloat16 tensors -> float32 (the official loss runs under mmcv's ``force_fp32``)."""
    if isinstance(x, torch.Tensor) and x.dtype in (torch.float16, torch.bfloat16):
        return x.float()
    return x


def _speed_hz(granularity: str) -> float:
    m = re.search(r"(\d+(?:\.\d+)?)hz$", granularity)
    if m is None:
        raise ValueError(f"cannot read a frequency from the granularity name {granularity!r}")
    return float(m.group(1))


def style_bins(points: torch.Tensor, valid: torch.Tensor, dt_s: float,
               areas: tuple[tuple[float, float], ...] = STYLE_SPEED_AREAS_MPS) -> torch.Tensor:
    """The official driving-style bin (B,) int64 of temporal GT: points (B, T, 2) cumulative metres (0 where
    invalid), valid (B, T), dt_s the step (s). Speed = sum of the per-step offset lengths (offsets 0 where
    invalid) / (n_valid dt + 1e-4) m/s; the bin is the last area [start, end) containing it, else 1."""
    prev = torch.cat([torch.zeros_like(points[:, :1]), points[:, :-1]], dim=1)
    step = torch.where(valid[..., None], points - prev, torch.zeros_like(points))
    speed = torch.linalg.norm(step, dim=-1).sum(-1) / (valid.sum(-1).to(points.dtype) * dt_s + STYLE_SPEED_EPS_S)
    out = torch.full_like(speed, STYLE_DEFAULT_BIN, dtype=torch.long)
    for i, (start, end) in enumerate(areas):
        out = torch.where((speed >= start) & (speed < end), torch.full_like(out, i), out)
    return out


class HipadLoss:
    """The HiP-AD training loss of one frame's outputs (:class:`~hipad_data.model.hipad.HipAD` ``forward``) and
    its collated batch (``hipad_data.loader.collate``). See :meth:`__call__` for the keys.

    cfg: the model config (classes, plan groups, steps). stage: 1 or 2 (selects the default weights).
    weights: overrides the stage's :class:`LossWeights`. reg_score_threshold: det / map regression only on
    matched queries whose max class sigmoid is above it (official ``cls_threshold_to_reg``). map_range_m: the
    map ROI (x_min, y_min, x_max, y_max) of the coordinate normalisation (ego frame, metres).
    detach_centerness_target: False (the official quirk): the centerness target ``exp(-|pred xyz - GT xyz|)``
    carries gradient into the predicted box centre; True detaches it (the corrected mode).

    Planning: the reference mode is taken on the ``spat_2m`` group's prediction against ``plan_spatial_2m``
    when the config has that group, else on the first align group (stage 1: ``temp_2hz``, as the official stage-1
    config's ``plan_anchor_refer``); it is the target of every align group's classifier (weight: any valid
    reference step) and selects each align group's trajectory, regressed against its own GT. Speed groups, per
    frequency: the bins' scores and trajectories at the reference mode; the bin label is
    :func:`style_bins` of ``plan_temporal_5hz`` (computed here on the batch's GT as the official code does, so
    the batch's ``style_label`` is not read); the label's trajectory is regressed against that frequency's
    temporal GT.
    """

    def __init__(self, cfg: ModelConfig, stage: int = 2, weights: LossWeights | None = None,
                 reg_score_threshold: float = 0.05,
                 map_range_m: tuple[float, float, float, float] = MAP_RANGE_M,
                 detach_centerness_target: bool = False) -> None:
        self.cfg = cfg
        self.detach_centerness_target = detach_centerness_target
        self.stage = stage
        self.weights = weights if weights is not None else LossWeights.for_stage(stage)
        self.reg_score_threshold = reg_score_threshold
        self.map_range_m = map_range_m
        self.class_weights = ({cfg.det_classes.index("traffic_cone"): CONE_INSTANCE_WEIGHTS}
                              if "traffic_cone" in cfg.det_classes else {})
        align = [i for i, (_, kind) in enumerate(cfg.plan_groups) if kind == "align"]
        names = [cfg.plan_groups[i][0] for i in align]
        self.align_groups = align
        self.reference_group = align[names.index(PLAN_REFERENCE_GROUP)] if PLAN_REFERENCE_GROUP in names else (
            align[0] if align else -1)
        speed: dict[str, list[int]] = {}
        for i, (name, kind) in enumerate(cfg.plan_groups):
            if kind == "speed":
                speed.setdefault(name, []).append(i)
        self.speed_groups = speed

    # ---------------------------------------------------------------- det
    def _det_targets(self, cls: torch.Tensor, box: torch.Tensor, gt_boxes: list[torch.Tensor],
                     gt_labels: list[torch.Tensor]
                     ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, list[tuple[torch.Tensor, torch.Tensor]]]:
        b, n, c = cls.shape
        cls_t = torch.full((b, n), c, dtype=torch.long, device=cls.device)
        reg_t = box.new_zeros((b, n, 10))
        reg_w = box.new_zeros((b, n, 10))
        matches = []
        for i in range(b):
            labels = gt_labels[i].to(cls.device)
            if len(labels) == 0:
                e = torch.zeros(0, dtype=torch.long, device=cls.device)
                matches.append((e, e.clone()))
                continue
            boxes = gt_boxes[i].to(device=box.device, dtype=box.dtype)
            target = encode_gt_boxes(boxes)
            pred_idx, gt_idx = hungarian(det_match_cost(cls[i], box[i], boxes, labels, self.class_weights))
            matches.append((pred_idx, gt_idx))
            cls_t[i, pred_idx] = labels[gt_idx]
            reg_t[i, pred_idx] = target[gt_idx]
            reg_w[i, pred_idx] = instance_reg_weights(target, labels, self.class_weights)[gt_idx]
        return cls_t, reg_t, reg_w, matches

    def det_layer(self, cls: torch.Tensor, anchor: torch.Tensor, quality: torch.Tensor,
                  gt_boxes: list[torch.Tensor], gt_labels: list[torch.Tensor]
                  ) -> tuple[dict[str, torch.Tensor], list[tuple[torch.Tensor, torch.Tensor]], torch.Tensor]:
        """One layer's det terms (weighted): cls (B, N, C) logits, anchor (B, N, 11), quality (B, N, 2) logits;
        GT lists of (M_b, 9) boxes and (M_b,) labels. Returns (terms, per-sample matches, num_pos)."""
        w = self.weights
        box = anchor[..., :10]
        cls_t, reg_t, reg_w, matches = self._det_targets(cls, box, gt_boxes, gt_labels)
        mask = ~(reg_t == 0).all(dim=-1)
        num_pos = mask.sum().to(box.dtype).clamp(min=1.0)
        cls_loss = reduce_avg(sigmoid_focal_loss(cls.flatten(0, 1), cls_t.flatten()), num_pos) * w.det_cls
        mask = mask & (cls.max(dim=-1).values.sigmoid() > self.reg_score_threshold)
        pred, target = box[mask], reg_t[mask]
        target = torch.where(target.isnan(), target.new_zeros(()), target)
        weight = reg_w[mask] * box.new_tensor(w.det_reg_weights)
        box_loss = reduce_avg((pred - target).abs() * weight, num_pos) * w.det_box
        q = quality[mask]
        # quirk: the official centerness target exp(-|dxyz|) is not detached, so the centerness BCE also pulls
        # the box centre (through the target); detach_centerness_target=True is the corrected mode
        centre = pred[:, :3].detach() if self.detach_centerness_target else pred[:, :3]
        cns_target = torch.exp(-torch.linalg.norm(target[:, :3] - centre, dim=-1))
        cns = F.binary_cross_entropy_with_logits(q[:, 0], cns_target, reduction="none")
        yns_target = (F.cosine_similarity(target[:, 6:8], pred[:, 6:8], dim=-1) > 0).to(pred.dtype)
        yns = gaussian_focal_loss(q[:, 1].sigmoid(), yns_target)
        terms = {"det_cls": cls_loss, "det_box": box_loss,
                 "det_centerness": reduce_avg(cns, num_pos) * w.det_centerness,
                 "det_yawness": reduce_avg(yns, num_pos) * w.det_yawness}
        return terms, matches, num_pos

    # ---------------------------------------------------------------- map
    def map_layer(self, cls: torch.Tensor, points: torch.Tensor, gt_points: list[torch.Tensor],
                  gt_labels: list[torch.Tensor]) -> tuple[dict[str, torch.Tensor], torch.Tensor]:
        """One layer's map terms (weighted): cls (B, N, C) logits, points (B, N, 2 P) metres; GT lists of
        (K_b, P, 2) polylines and (K_b,) labels. Returns (terms, num_pos)."""
        w = self.weights
        b, n, c = cls.shape
        p = points.shape[-1] // 2
        cls_t = torch.full((b, n), c, dtype=torch.long, device=cls.device)
        reg_t = points.new_zeros(points.shape)
        for i in range(b):
            labels = gt_labels[i].to(cls.device)
            if len(labels) == 0:
                continue
            gt = gt_points[i].to(device=points.device, dtype=points.dtype)
            if gt.shape[1] != p:
                raise ValueError(f"gt_map_points has {gt.shape[1]} points per polyline, the model {p}")
            cost, perm_idx, perms = map_match_cost(cls[i], points[i], gt, labels, self.map_range_m)
            pred_idx, gt_idx = hungarian(cost)
            cls_t[i, pred_idx] = labels[gt_idx]
            reg_t[i, pred_idx] = perms[gt_idx, perm_idx[pred_idx, gt_idx]].flatten(1)
        mask = ~(reg_t == 0).all(dim=-1)
        num_pos = mask.sum().to(points.dtype).clamp(min=1.0)
        cls_loss = reduce_avg(sigmoid_focal_loss(cls.flatten(0, 1), cls_t.flatten()), num_pos) * w.map_cls
        mask = mask & (cls.max(dim=-1).values.sigmoid() > self.reg_score_threshold)
        pred = normalize_map_points(points[mask].unflatten(-1, (p, 2)), self.map_range_m).flatten(1)
        target = reg_t[mask]
        target = normalize_map_points(torch.where(target.isnan(), target.new_zeros(()), target)
                                      .unflatten(-1, (p, 2)), self.map_range_m).flatten(1)
        line = reduce_avg(smooth_l1(pred, target, MAP_COST_BETA), num_pos) / p * w.map_line
        return {"map_cls": cls_loss, "map_line": line}, num_pos

    # ---------------------------------------------------------------- motion
    def motion_layer(self, cls: torch.Tensor, reg: torch.Tensor, matches: list[tuple[torch.Tensor, torch.Tensor]],
                     futures: list[torch.Tensor], valid: list[torch.Tensor]) -> dict[str, torch.Tensor]:
        """One layer's motion terms (weighted): cls (B, N, M) mode logits, reg (B, N, M, T, 2) per-step ego-frame
        offsets; ``matches`` the last layer's det matching; GT lists of (M_b, S, 2) cumulative offsets from the
        box centre and (M_b, S) validity. The prediction is cumsummed and compared with the cumulative GT (the
        official code cumsums both its per-step prediction and per-step GT), on the first min(T, S) steps."""
        w = self.weights
        rows_cls, rows_reg, rows_gt, rows_valid = [], [], [], []
        for i, (pred_idx, gt_idx) in enumerate(matches):
            if len(pred_idx) == 0:
                continue
            rows_cls.append(cls[i, pred_idx])
            rows_reg.append(reg[i, pred_idx])
            rows_gt.append(futures[i].to(device=reg.device, dtype=reg.dtype)[gt_idx])
            rows_valid.append(valid[i].to(reg.device)[gt_idx])
        if not rows_cls:
            zero = reg.sum() * 0.0
            return {"motion_cls": zero, "motion_reg": zero.clone()}
        steps = min(reg.shape[-2], rows_gt[0].shape[1])
        m_cls = torch.cat(rows_cls)
        pos = torch.cat(rows_reg)[:, :, :steps].cumsum(dim=-2)  # (K, M, T', 2)
        gt = torch.cat(rows_gt)[:, :steps]
        ok = torch.cat(rows_valid)[:, :steps].to(reg.dtype)
        num_pos = max(float(len(m_cls)), 1.0)
        with torch.no_grad():
            winner = masked_mode_distance(pos, gt, ok).argmin(dim=-1)
        cls_w = ok.any(dim=-1).to(reg.dtype)[:, None]
        cls_loss = reduce_avg(sigmoid_focal_loss(m_cls, winner) * cls_w, num_pos) * w.motion_cls
        best = pos[torch.arange(len(pos), device=pos.device), winner]
        reg_loss = reduce_avg((best - gt).abs() * ok[..., None], num_pos) * w.motion_reg
        return {"motion_cls": cls_loss, "motion_reg": reg_loss}

    # ---------------------------------------------------------------- plan
    def _plan_gt(self, batch: dict[str, Any], granularity: str, like: torch.Tensor
                 ) -> tuple[torch.Tensor, torch.Tensor]:
        key = f"plan_{granularity}"
        if key not in batch or f"{key}_valid" not in batch:
            raise KeyError(f"batch has no {key!r} / {key + '_valid'!r} (the config's plan groups need it)")
        pts = torch.as_tensor(batch[key]).to(device=like.device, dtype=like.dtype)
        ok = torch.as_tensor(batch[f"{key}_valid"]).to(like.device).bool()
        t = self.cfg.plan_steps
        if pts.shape[1] < t:
            raise ValueError(f"{key} has {pts.shape[1]} points, the model plans {t}")
        return pts[:, :t], ok[:, :t]

    def plan_layer(self, anchor: torch.Tensor, score: torch.Tensor, batch: dict[str, Any]
                   ) -> dict[str, torch.Tensor]:
        """One layer's plan terms (weighted): anchor (B, G M, 2 T) cumulative ego-frame positions, score
        (B, G M) logits (groups in cfg.plan_groups order). See the class docstring for the matching."""
        cfg, w = self.cfg, self.weights
        b = anchor.shape[0]
        g, m, t = len(cfg.plan_groups), cfg.num_plan_modes, cfg.plan_steps
        traj = anchor.reshape(b, g, m, t, 2)
        scores = score.reshape(b, g, m)
        rows = torch.arange(b, device=anchor.device)
        terms: dict[str, torch.Tensor] = {}
        if self.reference_group < 0:
            return terms
        ref_name = cfg.plan_groups[self.reference_group][0]
        ref_gt, ref_ok = self._plan_gt(batch, GROUP_GRANULARITY[ref_name], anchor)
        with torch.no_grad():
            ref_mode = masked_mode_distance(traj[:, self.reference_group], ref_gt, ref_ok).argmin(dim=-1)
        ref_w = ref_ok.any(dim=-1).to(anchor.dtype)[:, None]
        cls_loss = anchor.new_zeros(())
        reg_loss = anchor.new_zeros(())
        for gi in self.align_groups:
            gt, ok = self._plan_gt(batch, GROUP_GRANULARITY[cfg.plan_groups[gi][0]], anchor)
            cls_loss = cls_loss + (sigmoid_focal_loss(scores[:, gi], ref_mode) * ref_w).mean()
            best = traj[rows, gi, ref_mode]
            reg_loss = reg_loss + ((best - gt).abs() * ok[..., None].to(anchor.dtype)).mean()
        terms["plan_cls"] = cls_loss * w.plan_cls
        terms["plan_reg"] = reg_loss * w.plan_reg
        if self.speed_groups:
            src, src_ok = self._plan_gt(batch, STYLE_SPEED_SOURCE, anchor)
            areas = STYLE_SPEED_AREAS_MPS
            label = style_bins(src, src_ok, 1.0 / _speed_hz(STYLE_SPEED_SOURCE), areas)
            style_w = src_ok.any(dim=-1).to(anchor.dtype)[:, None]
            s_cls = anchor.new_zeros(())
            s_reg = anchor.new_zeros(())
            for name, idx in self.speed_groups.items():
                if len(idx) != len(areas):
                    raise ValueError(f"plan group {name!r} has {len(idx)} speed bins, the style areas {len(areas)}")
                gt, ok = self._plan_gt(batch, f"temporal_{name.split('_', 1)[1]}", anchor)
                bins = torch.tensor(idx, device=anchor.device)
                bin_scores = scores[rows[:, None], bins[None], ref_mode[:, None]]  # (B, n_bins)
                s_cls = s_cls + (sigmoid_focal_loss(bin_scores, label) * style_w).mean()
                best = traj[rows, bins[label], ref_mode]
                s_reg = s_reg + ((best - gt).abs() * ok[..., None].to(anchor.dtype)).mean()
            terms["plan_style_cls"] = s_cls * w.plan_style_cls
            terms["plan_style_reg"] = s_reg * w.plan_style_reg
        return terms

    # ---------------------------------------------------------------- ego, depth
    def ego_layer(self, status: torch.Tensor, batch: dict[str, Any]) -> torch.Tensor:
        """One layer's weighted ego-status L1: status (B, 1, 6) against the batch's ``ego_status`` (B, 4) with
        ``ego_status_valid`` (B, 4); entries 4, 5 weigh 0; the mean is over B x 6 (NaN -> 0, as the official)."""
        pred = status[:, 0]
        gt = torch.zeros_like(pred)
        ok = torch.zeros_like(pred)
        d = EGO_STATUS_GT_DIMS
        gt[:, :d] = torch.as_tensor(batch["ego_status"]).to(device=pred.device, dtype=pred.dtype)[:, :d]
        ok[:, :d] = torch.as_tensor(batch["ego_status_valid"]).to(device=pred.device, dtype=pred.dtype)[:, :d]
        return torch.nan_to_num(((pred - gt).abs() * ok).mean()) * self.weights.ego_status

    def depth_loss(self, depth: list[torch.Tensor], batch: dict[str, Any]) -> torch.Tensor:
        """§3.3: per level, ``sum |clip(pred, 0, 60) - gt|`` over pixels with gt > 0 (and a finite prediction)
        / max(1, n_valid x n_levels); levels summed; x the depth weight. depth: [(B, Nc, H/s, W/s)] metres for
        s = 4, 8, 16; GT ``gt_depth_s{s}`` of the same shapes (0 = no target)."""
        total = depth[0].new_zeros(())
        for pred, s in zip(depth, DEPTH_STRIDES, strict=False):
            gt = torch.as_tensor(batch[f"gt_depth_s{s}"]).to(device=pred.device, dtype=pred.dtype)
            fg = (gt > 0) & ~pred.isnan()
            err = (pred[fg].clamp(0.0, DEPTH_MAX_M) - gt[fg]).abs().sum()
            total = total + err / max(1.0, float(fg.sum()) * len(depth))
        return total * self.weights.depth

    # ---------------------------------------------------------------- all
    def __call__(self, outputs: dict[str, Any], batch: dict[str, Any]) -> dict[str, torch.Tensor]:
        """The losses of one frame: ``outputs`` of ``HipAD.forward`` (per-layer lists), ``batch`` the collated
        loader batch (``gt_boxes``, ``gt_labels``, ``gt_agent_future(_valid)``, ``gt_map_points``,
        ``gt_map_labels`` lists; ``plan_<granularity>(_valid)``, ``ego_status(_valid)``; optional
        ``gt_depth_s4/s8/s16``).

        Returns 0-d tensors, each summed over the decoder layers and already weighted: ``det_cls``, ``det_box``,
        ``det_centerness``, ``det_yawness``, ``map_cls``, ``map_line``, ``motion_cls``, ``motion_reg`` (stage 2),
        ``plan_cls``, ``plan_reg`` (align groups), ``plan_style_cls``, ``plan_style_reg`` (configs with speed
        groups), ``ego_status``, ``depth`` (when ``outputs`` has ``depth`` and the batch its targets); ``loss``
        their sum (the thing to backward); and, detached, ``num_pos_det`` / ``num_pos_map`` (the last layer's
        matched GT count of the batch, at least 1). Half-precision outputs are cast to float32 first."""
        outputs = {k: ([_fp32(x) for x in v] if isinstance(v, list) else v) for k, v in outputs.items()}
        out: dict[str, torch.Tensor] = {}

        def add(terms: dict[str, torch.Tensor]) -> None:
            for k, v in terms.items():
                out[k] = out[k] + v if k in out else v

        gt_boxes, gt_labels = list(batch["gt_boxes"]), list(batch["gt_labels"])
        num_layers = len(outputs["det_cls"])
        matches: list[tuple[torch.Tensor, torch.Tensor]] = []
        num_det = num_map = torch.ones(())
        for i in range(num_layers):
            terms, matches, num_det = self.det_layer(outputs["det_cls"][i], outputs["det_anchor"][i],
                                                     outputs["det_quality"][i], gt_boxes, gt_labels)
            add(terms)
            terms, num_map = self.map_layer(outputs["map_cls"][i], outputs["map_anchor"][i],
                                            list(batch["gt_map_points"]), list(batch["gt_map_labels"]))
            add(terms)
        if self.weights.motion:
            for i in range(num_layers):
                add(self.motion_layer(outputs["motion_cls"][i], outputs["motion_reg"][i], matches,
                                      list(batch["gt_agent_future"]), list(batch["gt_agent_future_valid"])))
        for i in range(num_layers):
            add(self.plan_layer(outputs["plan_anchor"][i], outputs["plan_score"][i], batch))
            add({"ego_status": self.ego_layer(outputs["ego_status"][i], batch)})
        if "depth" in outputs and all(f"gt_depth_s{s}" in batch for s in DEPTH_STRIDES[:len(outputs["depth"])]):
            out["depth"] = self.depth_loss(outputs["depth"], batch)
        out["loss"] = torch.stack(list(out.values())).sum()
        out["num_pos_det"] = num_det.detach().float()
        out["num_pos_map"] = num_map.detach().float()
        return out
