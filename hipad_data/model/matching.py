"""HiP-AD's target assignment: det and map Hungarian matching costs, ``hungarian``, and the min-distance mode
choice of planning and motion (``shared/reference/hipad-model.md`` §9; official ``det/target.py``,
``map/target.py``, ``map/match_cost.py``, ``plan/target.py``, ``motion/target.py`` of nullmax-vision/HiP-AD).

Everything is in the toolkit's ego frame (x forward, y left, z up; metres, radians, m/s). Box states are the model's
``[x, y, z, log l, log w, log h, sin yaw, cos yaw, vx, vy(, vz)]`` (l: extent along the heading); GT boxes are the
loader's ``[x, y, z, length, width, height, yaw, vx, vy]``.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np
import torch
from scipy.optimize import linear_sum_assignment

#: Focal cost / loss constants (mmdet ``FocalLossCost``, ``SparseBox3DTarget``): alpha, gamma, log epsilon.
FOCAL_ALPHA = 0.25
FOCAL_GAMMA = 2.0
FOCAL_COST_EPS = 1e-12
#: Det matching: class-cost and box-cost factors and the per-dimension L1 weights over the 10-d target
#: (x, y, z, log l, log w, log h, sin, cos, vx, vy): yaw and velocity are ignored in matching.
DET_COST_CLS_WEIGHT = 2.0
DET_COST_BOX_WEIGHT = 0.25
DET_COST_REG_WEIGHTS = (2.0, 2.0, 2.0, 0.5, 0.5, 0.5, 0.0, 0.0, 0.0, 0.0)
#: Per-instance regression weights of traffic cones (official ``cls_wise_reg_weights``): no yaw. They replace the
#: instance's row of weights both in the matching cost and in the box loss.
CONE_INSTANCE_WEIGHTS = (2.0, 2.0, 2.0, 1.0, 1.0, 1.0, 0.0, 0.0, 1.0, 1.0)
#: The official det matching replaces NaN and -inf costs by this.
INVALID_COST = 1e8
#: Map matching: FocalLossCost weight, LinesL1Cost weight and its smooth-L1 beta (normalised units).
MAP_COST_CLS_WEIGHT = 1.0
MAP_COST_REG_WEIGHT = 10.0
MAP_COST_BETA = 0.01
#: The map region (x_min, y_min, x_max, y_max) in the ego frame (metres): the official lidar-frame ROI (30, 60)
#: with x right / y forward, i.e. 60 m along x forward and 30 m along y left here.
MAP_RANGE_M = (-30.0, -15.0, 30.0, 15.0)
#: ``normalize_line`` adds this to the ROI size so that the range maps into the open interval (0, 1).
MAP_NORM_EPS = 1e-5
#: Padding value of the unused permutation slots of open polylines (HiP-AD ``VectorizePloyLine.permute_line``).
MAP_PERMUTE_PADDING = 1e5
#: ``np.allclose(first, last, atol=1e-3)`` decides that a resampled polyline is closed (metres).
CLOSED_ATOL_M = 1e-3
CLOSED_RTOL = 1e-5


def encode_gt_boxes(gt_box: torch.Tensor) -> torch.Tensor:
    """GT boxes (M, 9) ``[x, y, z, length, width, height, yaw, vx, vy]`` (metres, radians, m/s) -> the target
    state (M, 10) ``[x, y, z, log l, log w, log h, sin yaw, cos yaw, vx, vy]`` (official ``encode_reg_target``)."""
    return torch.cat([gt_box[..., 0:3], gt_box[..., 3:6].log(), gt_box[..., 6:7].sin(), gt_box[..., 6:7].cos(),
                      gt_box[..., 7:9]], dim=-1)


def instance_reg_weights(target: torch.Tensor, labels: torch.Tensor,
                         class_weights: Mapping[int, Sequence[float]] | None = None) -> torch.Tensor:
    """Per-instance regression weights (M, D): 1 where the encoded target (M, D) is not NaN, else 0; the rows of
    labels (M,) named in ``class_weights`` (class index -> D weights) are replaced by those weights."""
    weights = (~target.isnan()).to(target.dtype)
    for cls, row in (class_weights or {}).items():
        weights = torch.where((labels == cls)[:, None], weights.new_tensor(row), weights)
    return weights


def focal_cost(cls_logits: torch.Tensor, gt_labels: torch.Tensor, alpha: float = FOCAL_ALPHA,
               gamma: float = FOCAL_GAMMA, eps: float = FOCAL_COST_EPS) -> torch.Tensor:
    """mmdet ``FocalLossCost`` without its weight: logits (N, C), labels (M,) -> (N, M) ``pos - neg`` at each GT
    label, with ``p = sigmoid(logit)``, ``pos = -log(p + eps) alpha (1 - p)^gamma`` and
    ``neg = -log(1 - p + eps) (1 - alpha) p^gamma``."""
    p = cls_logits.sigmoid()
    neg = -(1 - p + eps).log() * (1 - alpha) * p.pow(gamma)
    pos = -(p + eps).log() * alpha * (1 - p).pow(gamma)
    return pos[:, gt_labels] - neg[:, gt_labels]


def det_match_cost(cls_logits: torch.Tensor, pred_box: torch.Tensor, gt_box: torch.Tensor, gt_labels: torch.Tensor,
                   class_weights: Mapping[int, Sequence[float]] | None = None) -> torch.Tensor:
    """The det matching cost of one sample (N, M) (official ``SparseBox3DTarget.sample``).

    cls_logits (N, C); pred_box (N, >= 10) model states (only the first 10 entries are read); gt_box (M, 9) loader
    boxes; gt_labels (M,) into the model's classes; class_weights: per-class instance-weight rows (HiP-AD:
    traffic_cone -> :data:`CONE_INSTANCE_WEIGHTS`). Cost = focal cost x 2 + sum over the 10 dims of
    ``|pred - target| x instance weight x`` :data:`DET_COST_REG_WEIGHTS` x 0.25 (NaN targets weigh 0). NaN and -inf
    entries become :data:`INVALID_COST`. No gradient is kept (the cost only selects pairs)."""
    with torch.no_grad():
        target = encode_gt_boxes(gt_box.to(pred_box.dtype))
        weights = instance_reg_weights(target, gt_labels, class_weights)
        cls_cost = focal_cost(cls_logits, gt_labels) * DET_COST_CLS_WEIGHT
        diff = (pred_box[:, None, :10] - target[None]).abs() * weights[None] * pred_box.new_tensor(
            DET_COST_REG_WEIGHTS)
        cost = cls_cost + diff.sum(dim=-1) * DET_COST_BOX_WEIGHT
        bad = cost.isnan() | cost.isneginf()
        return torch.where(bad, cost.new_tensor(INVALID_COST), cost)


def normalize_map_points(points: torch.Tensor, map_range_m: tuple[float, float, float, float] = MAP_RANGE_M
                         ) -> torch.Tensor:
    """Ego-frame points (..., 2) metres -> ROI-normalised ``((x - x_min) / (x_size + 1e-5), (y - y_min) /
    (y_size + 1e-5))`` (official ``normalize_line``, converted from its lidar frame)."""
    x0, y0, x1, y1 = map_range_m
    origin = points.new_tensor([x0, y0])
    size = points.new_tensor([x1 - x0, y1 - y0]) + MAP_NORM_EPS
    return (points - origin) / size


def closed_polylines(points: torch.Tensor) -> torch.Tensor:
    """(M, P, 2) -> (M,) bool: the first point equals the last (``np.allclose`` with atol 1e-3 m, rtol 1e-5)."""
    d = (points[:, 0] - points[:, -1]).abs()
    return (d <= CLOSED_ATOL_M + CLOSED_RTOL * points[:, -1].abs()).all(dim=-1)


def map_permutations(points: torch.Tensor, closed: torch.Tensor | None = None) -> torch.Tensor:
    """Every equivalent point order of each GT polyline (HiP-AD ``VectorizePloyLine.permute_line``, the MapTR
    scheme): (M, P, 2) -> (M, 2 (P - 1), P, 2) metres.

    Open polylines: the polyline and its reverse, then ``2 (P - 1) - 2`` rows of :data:`MAP_PERMUTE_PADDING` (never
    the minimum). Closed ones (first point == last, see :func:`closed_polylines`, or ``closed`` (M,) True): the
    ``P - 1`` distinct points rolled by 0 .. P - 2 (``np.roll``), then the reversed points rolled likewise, each
    closed again by repeating its first point (38 orders for P = 20)."""
    return _permutations(points, closed)[0]


def _permutations(points: torch.Tensor, closed: torch.Tensor | None) -> tuple[torch.Tensor, torch.Tensor]:
    m, p, _ = points.shape
    k = 2 * (p - 1)
    is_closed = closed_polylines(points) if m else torch.zeros(0, dtype=torch.bool, device=points.device)
    if closed is not None:
        is_closed = is_closed | closed.to(device=points.device, dtype=torch.bool)
    out = points.new_full((m, k, p, 2), MAP_PERMUTE_PADDING)
    out[:, 0] = points
    out[:, 1] = points.flip(1)
    if bool(is_closed.any()):
        ring = points[is_closed, :-1]  # (Mc, P - 1, 2)
        n = p - 1
        shift = torch.arange(n, device=points.device)
        idx = (torch.arange(n, device=points.device)[None, :] - shift[:, None]) % n  # roll by s: out[i] = a[i - s]
        rolled = torch.cat([ring[:, idx], ring.flip(1)[:, idx]], dim=1)  # (Mc, 2 n, n, 2)
        out[is_closed] = torch.cat([rolled, rolled[:, :, :1]], dim=2)
    return out, is_closed


def smooth_l1(pred: torch.Tensor, target: torch.Tensor, beta: float) -> torch.Tensor:
    """Elementwise mmdet / torch smooth L1: ``0.5 d^2 / beta`` where ``d = |pred - target| < beta``, else
    ``d - 0.5 beta``."""
    d = (pred - target).abs()
    return torch.where(d < beta, 0.5 * d * d / beta, d - 0.5 * beta)


def map_match_cost(cls_logits: torch.Tensor, pred_points: torch.Tensor, gt_points: torch.Tensor,
                   gt_labels: torch.Tensor, map_range_m: tuple[float, float, float, float] = MAP_RANGE_M,
                   closed: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """The map matching cost of one sample (official ``MapQueriesCost`` with ``LinesL1Cost(permute=True)``).

    cls_logits (N, C); pred_points (N, 2 P) flattened (x, y) ego-frame metres; gt_points (M, P, 2) metres;
    gt_labels (M,); closed: optional (M,) flags added to the geometric closed test. Cost = focal cost x 1 +
    10 x min over the GT permutations of (sum over the 2 P normalised coordinates of smooth-L1 (beta 0.01)) / P;
    NaN -> 0 (``torch.nan_to_num``). Returns (cost (N, M), permutation index (N, M) of the minimum, the
    permutations (M, K, P, 2) metres of :func:`map_permutations`). No gradient is kept."""
    with torch.no_grad():
        n, m = pred_points.shape[0], gt_points.shape[0]
        p = gt_points.shape[1]
        perms, is_closed = _permutations(gt_points.to(pred_points.dtype), closed)
        pred = normalize_map_points(pred_points.reshape(n, p, 2), map_range_m).flatten(1)
        gt = normalize_map_points(perms, map_range_m).flatten(2)  # (M, K, 2 P)
        reg = pred.new_zeros((n, m))
        perm_idx = torch.zeros((n, m), dtype=torch.long, device=pred.device)
        # open polylines: only their first two orders are real (the padding rows cost ~1e5 / ROI and never win),
        # so the 2 (P - 1) - 2 padding rows are skipped: the same minimum, 19x less work on lane lines
        for sel, rows in ((~is_closed, 2), (is_closed, gt.shape[1])):
            if bool(sel.any()):
                dist = smooth_l1(pred[:, None, None], gt[sel][None, :, :rows], MAP_COST_BETA).sum(dim=-1) / p
                reg[:, sel], perm_idx[:, sel] = dist.min(dim=-1)
        cost = focal_cost(cls_logits, gt_labels) * MAP_COST_CLS_WEIGHT + reg * MAP_COST_REG_WEIGHT
        return torch.nan_to_num(cost), perm_idx, perms if m else perms.new_zeros((0, 2 * (p - 1), p, 2))


def hungarian(cost: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Minimum-cost one-to-one assignment of a (N, M) cost (``scipy.optimize.linear_sum_assignment`` on CPU):
    (pred_idx (K,), gt_idx (K,)) int64 on the cost's device, K = min(N, M), pred_idx ascending."""
    c = cost.detach().cpu().numpy()
    if c.size == 0:
        empty = torch.zeros(0, dtype=torch.long, device=cost.device)
        return empty, empty.clone()
    rows, cols = linear_sum_assignment(c)
    return (torch.as_tensor(np.asarray(rows), dtype=torch.long, device=cost.device),
            torch.as_tensor(np.asarray(cols), dtype=torch.long, device=cost.device))


def masked_mode_distance(pred: torch.Tensor, gt: torch.Tensor, valid: torch.Tensor) -> torch.Tensor:
    """Mean over T of the masked L2 between cumulative positions: pred (..., M, T, 2), gt (..., T, 2), valid
    (..., T) -> (..., M). Masked steps count 0 and the mean still divides by T (official ``get_cls_target``)."""
    dist = torch.linalg.norm(gt[..., None, :, :] - pred, dim=-1) * valid[..., None, :].to(pred.dtype)
    return dist.mean(dim=-1)


def plan_reference_mode(pred: torch.Tensor, gt: torch.Tensor, valid: torch.Tensor) -> torch.Tensor:
    """The winning mode (B,) int64: argmin over M of :func:`masked_mode_distance` of pred (B, M, T, 2) cumulative
    ego-frame positions (metres) against gt (B, T, 2) with valid (B, T) (first index on ties)."""
    with torch.no_grad():
        return masked_mode_distance(pred, gt, valid).argmin(dim=-1)
