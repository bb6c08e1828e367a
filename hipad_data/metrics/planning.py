"""Open-loop planning metrics: L2 and collision rate at 1 / 2 / 3 s under each published protocol.

Every array is in a forward-left frame of the current keyframe (x forward, y left; callers convert LIDAR_TOP
plans). Steps are at 2 Hz; horizon h seconds = the first 2h steps. Shapes: plans (S, 6, 2); masks (S, 6);
obstacle boxes per step as :class:`StepBoxes`.

Protocols (reference/planning-metrics.md):
- ``sparsedrive``: oriented ego box (L 4.084 x W 1.85, centre 0.5 m ahead of the waypoint, heading from the
  trajectory, :func:`trajectory_yaw`) against the future GT boxes of each step (all classes, lidar points
  > 0 or unknown), touching counts; reported collision = pred & ~gt; samples with 6 valid GT steps; value@h =
  mean of steps 1..2h.
- ``stp3`` (VAD): 0.5 m raster, unrotated ego box; occupancy of the current agents within 15 m laterally and
  30 m longitudinally (strictly) moved along their GT futures; samples with 6 valid steps; mean of steps 1..2h.
- ``uniad``: 0.5 m raster, unrotated ego box, future GT boxes of vehicles; steps past the scene's end fully
  occupied; all samples; the value at step 2h.
- ``bevplanner``: 0.1 m raster, ego box 0.5 + 0.985793 m ahead rotated by the step displacement's heading
  (0 under 1 m); future GT boxes of vehicles; collision@h = any collision in steps 1..2h; L2 as stp3.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from hipad_data._optional import opencv

# The modes live in metrics.modes (no numpy there, for the CLI); re-exported here.
from hipad_data.metrics.modes import Heading as Heading
from hipad_data.metrics.modes import PredFrame as PredFrame
from hipad_data.metrics.modes import Protocol as Protocol

F64 = NDArray[np.float64]
B = NDArray[np.bool_]

EGO_LENGTH_M = 4.084
EGO_WIDTH_M = 1.85
EGO_FORWARD_SHIFT_M = 0.5
BEVPLANNER_EXTRA_SHIFT_M = 0.985793
VEHICLE_CLASSES = ("car", "truck", "construction_vehicle", "bus", "trailer", "motorcycle", "bicycle")
HORIZONS_S = (1, 2, 3)


#: SparseDrive's heading where a difference is exactly zero: ``atan2(0, 0) = 0`` in its lidar frame (x right,
#: y forward) is the lidar +x axis, the ego's right: -pi/2 in the forward-left frame.
SPARSEDRIVE_ZERO_DIFFERENCE_YAW_RAD = -np.pi / 2
#: SparseDrive's ``get_yaw``: a plan whose last point lies under this from its first is all "forward".
SPARSEDRIVE_STILL_M = 0.5


@dataclass(frozen=True)
class StepBoxes:
    """Obstacles per (sample, step): flat arrays with ``sample`` and ``step`` indices; BEV boxes in the current
    forward-left frame: centre (N, 2), length, width (N,), yaw (N,)."""

    sample: NDArray[np.int64]
    step: NDArray[np.int64]
    center: F64
    length: F64
    width: F64
    yaw: F64

    def take(self, keep: B) -> StepBoxes:
        return StepBoxes(self.sample[keep], self.step[keep], self.center[keep], self.length[keep], self.width[keep],
                         self.yaw[keep])


def aggregate(per_step: F64, valid: B, protocol: Protocol, kind: str) -> dict[str, float]:
    """Per-sample per-step values (S, 6) -> {"1s", "2s", "3s", "avg"}. ``valid`` marks the counted
    (sample, step) entries. uniad: value at step 2h; bevplanner collisions: any in 1..2h; otherwise the mean of
    steps 1..2h (stp3, used by VAD and SparseDrive)."""
    out: dict[str, float] = {}
    with np.errstate(invalid="ignore"):
        cnt = valid.sum(axis=0)
        step_mean = np.where(cnt > 0, np.where(valid, per_step, 0).sum(axis=0) / np.maximum(cnt, 1), np.nan)
        for h in HORIZONS_S:
            n = 2 * h
            if protocol is Protocol.UNIAD:
                v = float(step_mean[n - 1])
            elif protocol is Protocol.BEVPLANNER and kind == "collision":
                rows = valid[:, :n].all(axis=1)
                v = float(per_step[rows, :n].max(axis=1).mean()) if rows.any() else float("nan")
            else:
                v = float(np.mean(step_mean[:n]))
            out[f"{h}s"] = v
    out["avg"] = float(np.mean([out[f"{h}s"] for h in HORIZONS_S]))
    return out


def l2_per_step(pred: F64, gt: F64) -> F64:
    d = pred - gt
    return np.asarray(np.sqrt(d[..., 0] ** 2 + d[..., 1] ** 2))


def trajectory_yaw(traj: F64, heading: Heading = Heading.OFFICIAL) -> F64:
    """The ego heading along (S, T, 2) forward-left waypoints, as SparseDrive's ``get_yaw`` computes it.

    SparseDrive (``planning_eval.py: get_yaw``, on plans in its lidar frame, x right, y forward): when the last
    point lies under 0.5 m from the first, every step is "forward" (pi/2 there, 0 here); otherwise step k takes
    the heading of p[k+1] - p[k-1] with p[-1] = the origin, and the last step that of p[T-1] - p[T-2].

    **Quirk** (``heading="official"``, the default): where that difference is exactly zero (the ego stands still
    for two steps of a plan that moves >= 0.5 m overall, or over its last step), ``atan2(0, 0) = 0`` in the
    lidar frame points the box along the lidar x axis, the ego's **right** (-pi/2 here), whatever frame the plan
    came in. ``heading="corrected"`` keeps the heading of the step before instead (forward at the first step).
    Signed zeros are not distinguished: torch gives +-pi for atan2(+-0, -0), which only exact -0.0 coordinates
    could produce.
    """
    prev = np.concatenate([np.zeros_like(traj[:, :1]), traj[:, :-1]], axis=1)
    nxt = np.concatenate([traj[:, 1:], traj[:, -1:]], axis=1)  # the last step: p[T-1] - p[T-2]
    d = nxt - prev
    yaw = np.arctan2(d[..., 1], d[..., 0])
    zero = (d[..., 0] == 0) & (d[..., 1] == 0)
    if heading is Heading.OFFICIAL:
        yaw = np.where(zero, SPARSEDRIVE_ZERO_DIFFERENCE_YAW_RAD, yaw)
    else:
        # the heading of the latest step before with a non-zero difference; forward (0) when there is none
        steps = np.arange(traj.shape[1])
        last_moving = np.maximum.accumulate(np.where(zero, -1, steps), axis=1)
        held = np.take_along_axis(yaw, np.maximum(last_moving, 0), axis=1)
        yaw = np.where(last_moving >= 0, held, 0.0)
    still = np.linalg.norm(traj[:, -1] - traj[:, 0], axis=-1) < SPARSEDRIVE_STILL_M
    return np.asarray(np.where(still[:, None], 0.0, yaw))


def _corners(center: F64, length: F64, width: F64, yaw: F64) -> F64:
    """(..., 4, 2) rectangle corners."""
    c, s = np.cos(yaw), np.sin(yaw)
    dx = np.stack([c, s], -1) * (length / 2)[..., None]
    dy = np.stack([-s, c], -1) * (width / 2)[..., None]
    cen = center
    return np.stack([cen + dx + dy, cen + dx - dy, cen - dx - dy, cen - dx + dy], axis=-2)


def boxes_intersect(a: F64, b: F64) -> B:
    """Separating-axis test for (N, 4, 2) vs (N, 4, 2) rectangles; touching counts as intersecting."""
    hit = np.ones(a.shape[0], bool)
    for poly in (a, b):
        for e in range(2):
            axis = poly[:, e + 1] - poly[:, e]
            axis = np.stack([-axis[:, 1], axis[:, 0]], -1)
            pa = np.einsum("nkd,nd->nk", a, axis)
            pb = np.einsum("nkd,nd->nk", b, axis)
            hit &= ~((pa.max(1) < pb.min(1)) | (pb.max(1) < pa.min(1)))
    return hit


def sparsedrive_collisions(traj: F64, boxes: StepBoxes, heading: Heading = Heading.OFFICIAL) -> B:
    """(S, T) ego-box collisions against each step's obstacles."""
    s_count, t_count = traj.shape[:2]
    yaw = trajectory_yaw(traj, heading)
    centre = traj + EGO_FORWARD_SHIFT_M * np.stack([np.cos(yaw), np.sin(yaw)], -1)
    out = np.zeros((s_count, t_count), bool)
    if len(boxes.sample) == 0:
        return out
    # Bounding circles first: only pairs closer than the sum of their half diagonals can touch.
    ego_c = centre[boxes.sample, boxes.step]
    reach = 0.5 * (np.hypot(EGO_LENGTH_M, EGO_WIDTH_M) + np.hypot(boxes.length, boxes.width))
    d = boxes.center - ego_c
    near = np.nonzero(d[:, 0] ** 2 + d[:, 1] ** 2 <= reach ** 2 + 1e-9)[0]
    m = len(near)
    ego = _corners(ego_c[near], np.full(m, EGO_LENGTH_M), np.full(m, EGO_WIDTH_M),
                   yaw[boxes.sample[near], boxes.step[near]])
    other = _corners(boxes.center[near], boxes.length[near], boxes.width[near], boxes.yaw[near])
    hit = near[boxes_intersect(ego, other)]
    np.logical_or.at(out, (boxes.sample[hit], boxes.step[hit]), True)
    return out


@dataclass(frozen=True)
class Raster:
    """A BEV occupancy grid over [-half, half] m at ``res`` m; rows = forward, columns = right."""

    res: float
    half: float = 50.0

    @property
    def size(self) -> int:
        return round(2 * self.half / self.res)

    def cells(self, xy: F64) -> NDArray[np.int32]:
        """Corner coordinates -> (col, row) integer grid points, ``round((c + half) / res)`` (cv2 order)."""
        fwd, right = xy[..., 0], -xy[..., 1]
        return np.stack([np.round((right + self.half) / self.res), np.round((fwd + self.half) / self.res)],
                        -1).astype(np.int32)


def _uniad_footprint(res: float, half: float) -> NDArray[np.int64]:
    """The 32 grid cells of the unrotated ego box at the origin, as the raster protocols build it: the box
    corners at (c - (-half + res / 2)) / res, and every cell centre inside (rows forward, columns right)."""
    lo = -half + res / 2
    r0, r1 = (-EGO_LENGTH_M / 2 + EGO_FORWARD_SHIFT_M - lo) / res, (EGO_LENGTH_M / 2 + EGO_FORWARD_SHIFT_M - lo) / res
    c0, c1 = (-EGO_WIDTH_M / 2 - lo) / res, (EGO_WIDTH_M / 2 - lo) / res
    rows = np.arange(int(np.ceil(r0)), int(np.floor(r1)) + 1)
    cols = np.arange(int(np.ceil(c0)), int(np.floor(c1)) + 1)
    rr, cc = np.meshgrid(rows, cols, indexing="ij")
    return np.stack([rr.reshape(-1), cc.reshape(-1)], -1)


def raster_collisions(traj: F64, boxes: StepBoxes, raster: Raster, *, rotated: bool,
                      full: B | None = None, lines: list[list[F64]] | None = None) -> B:
    """(S, T) collisions of the ego footprint with rasterised obstacles (and optionally 1-px polylines).

    Unrotated (uniad / stp3): the 32-cell box shifted by the waypoint / res, truncated to integers, clipped to the
    grid. Rotated (bevplanner): the box polygon rasterised at each step with its heading. ``full[s, t]`` marks
    steps whose grid is fully occupied (past the scene's end, uniad). Only the obstacles whose bounding box meets
    the footprint's are drawn, into a window that holds all of them whole: ``fillPoly`` and ``line`` clip at the
    canvas border, so a window that cut a shape would change its pixels (the test against a whole-grid
    reference checks this).
    """
    cv2 = opencv("BEV rasterisation (stp3, uniad, bevplanner, boundary)")
    s_count, t_count = traj.shape[:2]
    n = raster.size
    out = np.zeros((s_count, t_count), bool)
    foot = _uniad_footprint(raster.res, raster.half)
    order = np.lexsort((boxes.step, boxes.sample))
    keys = boxes.sample[order] * t_count + boxes.step[order]
    corners = raster.cells(_corners(boxes.center, boxes.length, boxes.width, boxes.yaw))[order]
    c_lo, c_hi = corners.min(axis=1), corners.max(axis=1)  # (N, 2) as (col, row)
    shift = EGO_FORWARD_SHIFT_M + (BEVPLANNER_EXTRA_SHIFT_M if rotated else 0.0)
    prev = np.concatenate([np.zeros_like(traj[:, :1]), traj[:, :-1]], axis=1)
    disp = traj - prev
    segs: list[NDArray[np.int32]] = []
    if lines:
        for sample_lines in lines:
            cells = [raster.cells(pl) for pl in sample_lines if len(pl) > 1]
            segs.append(np.concatenate([np.stack([c[:-1], c[1:]], 1) for c in cells]) if cells
                        else np.zeros((0, 2, 2), np.int32))
    for s in range(s_count):
        for t in range(t_count):
            if full is not None and full[s, t]:
                out[s, t] = True
                continue
            lo, hi = np.searchsorted(keys, [s * t_count + t, s * t_count + t + 1])
            sample_segs = segs[s] if segs else np.zeros((0, 2, 2), np.int32)
            if lo == hi and not len(sample_segs):
                continue
            if rotated:
                d = disp[s, t]
                yaw = 0.0 if np.hypot(d[0], d[1]) < 1.0 else float(np.arctan2(d[1], d[0]))
                centre = traj[s, t] + shift * np.array([np.cos(yaw), np.sin(yaw)])
                ego_poly = raster.cells(_corners(centre, np.array(EGO_LENGTH_M), np.array(EGO_WIDTH_M),
                                                 np.array(yaw)))
                f_lo, f_hi = ego_poly.min(axis=0), ego_poly.max(axis=0)
            else:
                fwd, right = traj[s, t, 0], -traj[s, t, 1]
                r = np.clip((foot[:, 0] + fwd / raster.res).astype(np.int32), 0, n - 1)
                c = np.clip((foot[:, 1] + right / raster.res).astype(np.int32), 0, n - 1)
                f_lo, f_hi = np.array([c.min(), r.min()]), np.array([c.max(), r.max()])
            sel = lo + np.nonzero(np.all(c_lo[lo:hi] <= f_hi, axis=1) & np.all(c_hi[lo:hi] >= f_lo, axis=1))[0]
            if len(sample_segs):
                s_lo, s_hi = sample_segs.min(axis=1), sample_segs.max(axis=1)
                seg_sel = sample_segs[np.all(s_lo <= f_hi, axis=1) & np.all(s_hi >= f_lo, axis=1)]
            else:
                seg_sel = sample_segs
            if not len(sel) and not len(seg_sel):
                continue
            w_lo = np.minimum.reduce([f_lo, *([c_lo[sel].min(axis=0)] if len(sel) else []),
                                      *([seg_sel.min(axis=(0, 1))] if len(seg_sel) else [])])
            w_hi = np.maximum.reduce([f_hi, *([c_hi[sel].max(axis=0)] if len(sel) else []),
                                      *([seg_sel.max(axis=(0, 1))] if len(seg_sel) else [])])
            w_lo, w_hi = np.maximum(w_lo, 0), np.minimum(w_hi, n - 1)
            if np.any(w_hi < w_lo):
                continue
            origin = w_lo.astype(np.int32)
            grid = np.zeros((int(w_hi[1] - w_lo[1]) + 1, int(w_hi[0] - w_lo[0]) + 1), np.uint8)
            if len(sel):
                cv2.fillPoly(grid, list(corners[sel] - origin), 1)
            for a, b in seg_sel - origin:
                cv2.line(grid, (int(a[0]), int(a[1])), (int(b[0]), int(b[1])), 1, 1)
            if rotated:
                ego = np.zeros_like(grid)
                cv2.fillPoly(ego, [ego_poly - origin], 1)
                out[s, t] = bool((grid & ego).any())
            else:
                out[s, t] = bool(grid[r - origin[1], c - origin[0]].any())
    return out


@dataclass(frozen=True)
class PlanningInputs:
    pred: F64  # (S, 6, 2)
    gt: F64  # (S, 6, 2)
    gt_valid: B  # (S, 6)
    future_boxes: StepBoxes  # future GT boxes at each step's time t_k + 0.5 (step + 1) s (filters applied)
    future_vehicle: B  # (N,) which future boxes are vehicles
    agent_boxes: StepBoxes  # current agents moved along their GT futures (VAD occupancy)
    beyond_end: B  # (S, 6) steps past the scene's end
    boundaries: list[list[F64]] | None = None  # per sample: road-boundary polylines (forward-left)


def planning_metrics(x: PlanningInputs, protocol: Protocol,
                     heading: Heading = Heading.OFFICIAL) -> tuple[dict[str, object], dict[str, F64]]:
    """The report of one protocol, and per-sample per-step values (L2, collision, GT collision, counted).
    ``heading`` is the sparsedrive ego heading (:func:`trajectory_yaw`); the other protocols do not use it."""
    l2 = l2_per_step(x.pred, x.gt)
    all_valid: B = np.asarray(x.gt_valid.all(axis=1))
    counted = np.broadcast_to(all_valid[:, None], x.gt_valid.shape)
    if protocol is Protocol.SPARSEDRIVE:
        col_pred = sparsedrive_collisions(x.pred, x.future_boxes, heading)
        col_gt = sparsedrive_collisions(x.gt, x.future_boxes, heading)
        reported = col_pred & ~col_gt
        mask = counted
    elif protocol is Protocol.STP3:
        r = Raster(0.5)
        col_pred = raster_collisions(x.pred, x.agent_boxes, r, rotated=False)
        col_gt = raster_collisions(x.gt, x.agent_boxes, r, rotated=False)
        reported = col_pred & ~col_gt
        mask = counted
    elif protocol is Protocol.UNIAD:
        r = Raster(0.5)
        veh = x.future_boxes.take(x.future_vehicle)
        col_pred = raster_collisions(x.pred, veh, r, rotated=False, full=x.beyond_end)
        col_gt = raster_collisions(x.gt, veh, r, rotated=False, full=x.beyond_end)
        reported = col_pred & ~col_gt
        mask = np.ones_like(x.gt_valid)
    else:
        r = Raster(0.1)
        veh = x.future_boxes.take(x.future_vehicle)
        col_pred = raster_collisions(x.pred, veh, r, rotated=True)
        col_gt = raster_collisions(x.gt, veh, r, rotated=True)
        reported = col_pred
        mask = counted
    l2_mask: B = x.gt_valid & mask if protocol is not Protocol.UNIAD else x.gt_valid
    report: dict[str, object] = {
        "protocol": protocol.value, "n_samples": int(mask[:, 0].sum()),
        "L2": aggregate(l2, l2_mask, protocol, "l2"),
        "collision": aggregate(reported.astype(float), mask, protocol, "collision"),
        "gt_collision": aggregate(col_gt.astype(float), mask, protocol, "collision"),
    }
    if x.boundaries is not None:
        r = Raster(0.1)
        empty = x.future_boxes.take(np.zeros(len(x.future_boxes.sample), bool))
        hit = raster_collisions(x.pred, empty, r, rotated=True, lines=x.boundaries)
        report["boundary"] = aggregate(hit.astype(float), counted, Protocol.BEVPLANNER, "collision")
    per_sample = {f"{name}_{j + 1}": arr[:, j].astype(float) for name, arr in
                  (("l2", l2), ("collision", reported), ("gt_collision", col_gt)) for j in range(l2.shape[1])}
    per_sample["counted"] = mask[:, 0].astype(float)
    return report, per_sample
