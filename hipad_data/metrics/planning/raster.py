"""BEV raster collision tests (the stp3 / VAD, uniad and bevplanner protocols, and the road-boundary rate).

Waypoints and boxes are in the forward-left frame of the sample's keyframe (x forward, y left, metres). The
grid's rows run forward and its columns to the right, cell index ``round((c + half_m) / res_m)``, as the
references draw with ``cv2.fillPoly``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from hipad_data._checks import require_number
from hipad_data._optional import opencv
from hipad_data.metrics.planning.boxes import StepBoxes, box_corners
from hipad_data.metrics.planning.constants import (
    BEVPLANNER_EXTRA_SHIFT_M,
    BEVPLANNER_STILL_M,
    EGO_FORWARD_SHIFT_M,
    EGO_LENGTH_M,
    EGO_WIDTH_M,
    RASTER_HALF_M,
)

F64 = NDArray[np.float64]
B = NDArray[np.bool_]


@dataclass(frozen=True, slots=True)
class Raster:
    """A BEV occupancy grid over [-half_m, half_m] m in x and y at ``res_m`` m per cell; rows = forward,
    columns = right. Validated on construction."""

    res_m: float
    half_m: float = RASTER_HALF_M

    def __post_init__(self) -> None:
        self.validate()

    def validate(self) -> None:
        """Both sizes finite and > 0; a HipadInputError naming the field otherwise."""
        require_number("Raster.res_m", self.res_m, positive=True)
        require_number("Raster.half_m", self.half_m, positive=True)

    @property
    def size(self) -> int:
        """Cells along each side."""
        return round(2 * self.half_m / self.res_m)

    def cells(self, xy: F64) -> NDArray[np.int32]:
        """(..., 2) forward-left points in metres -> (..., 2) integer grid points (col, row),
        ``round((c + half_m) / res_m)`` (cv2's point order)."""
        fwd, right = xy[..., 0], -xy[..., 1]
        return np.stack([np.round((right + self.half_m) / self.res_m), np.round((fwd + self.half_m) / self.res_m)],
                        -1).astype(np.int32)


def unrotated_footprint(res_m: float, half_m: float = RASTER_HALF_M,
                        forward_shift_m: float = EGO_FORWARD_SHIFT_M) -> NDArray[np.int64]:
    """(C, 2) grid cells (row, col) of the unrotated ego box at the origin, as UniAD / VAD build it: the box
    corners at (c - (-half_m + res_m / 2)) / res_m, and every cell centre inside (32 cells at 0.5 m)."""
    lo = -half_m + res_m / 2
    r0 = (-EGO_LENGTH_M / 2 + forward_shift_m - lo) / res_m
    r1 = (EGO_LENGTH_M / 2 + forward_shift_m - lo) / res_m
    c0, c1 = (-EGO_WIDTH_M / 2 - lo) / res_m, (EGO_WIDTH_M / 2 - lo) / res_m
    rows = np.arange(int(np.ceil(r0)), int(np.floor(r1)) + 1)
    cols = np.arange(int(np.ceil(c0)), int(np.floor(c1)) + 1)
    rr, cc = np.meshgrid(rows, cols, indexing="ij")
    return np.stack([rr.reshape(-1), cc.reshape(-1)], -1)


def raster_collisions(traj: F64, boxes: StepBoxes, raster: Raster, *, rotated: bool,
                      full: B | None = None, lines: list[list[F64]] | None = None,
                      forward_shift_m: float | None = None) -> B:
    """(S, T) collisions of the ego footprint with rasterised obstacles (and optionally 1-px polylines).

    ``traj`` (S, T, 2) waypoints in metres; ``boxes`` the obstacles of each (sample, step); ``lines[s]`` sample
    s's polylines, each (P, 2) metres; all in each sample's forward-left frame. ``forward_shift_m``: the box
    centre ahead of the waypoint (default 0.5 m unrotated, 0.5 + 0.985793 m rotated).

    Unrotated (uniad / stp3): the footprint cells (:func:`unrotated_footprint`) shifted by the waypoint / res,
    truncated to integers, clipped to the grid. Rotated (bevplanner): the box polygon rasterised at each step with
    the step displacement's heading (0 under 1 m). ``full[s, t]`` marks steps whose grid is fully occupied (past
    the scene's end, uniad). Only the obstacles whose bounding box meets the footprint's are drawn, into a window
    that holds all of them whole: ``fillPoly`` and ``line`` clip at the canvas border, so a window that cut a shape
    would change its pixels (the test against a whole-grid reference checks this).
    """
    cv2 = opencv("BEV rasterisation (stp3, uniad, bevplanner, boundary)")
    s_count, t_count = traj.shape[:2]
    n = raster.size
    out = np.zeros((s_count, t_count), bool)
    if forward_shift_m is None:
        forward_shift_m = EGO_FORWARD_SHIFT_M + (BEVPLANNER_EXTRA_SHIFT_M if rotated else 0.0)
    foot = unrotated_footprint(raster.res_m, raster.half_m, forward_shift_m)
    order = np.lexsort((boxes.step, boxes.sample))
    keys = boxes.sample[order] * t_count + boxes.step[order]
    corners = raster.cells(box_corners(boxes.center_m, boxes.length_m, boxes.width_m, boxes.yaw_rad))[order]
    c_lo, c_hi = corners.min(axis=1), corners.max(axis=1)  # (N, 2) as (col, row)
    shift = forward_shift_m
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
                yaw = 0.0 if np.hypot(d[0], d[1]) < BEVPLANNER_STILL_M else float(np.arctan2(d[1], d[0]))
                centre = traj[s, t] + shift * np.array([np.cos(yaw), np.sin(yaw)])
                ego_poly = raster.cells(box_corners(centre, np.array(EGO_LENGTH_M), np.array(EGO_WIDTH_M),
                                                    np.array(yaw)))
                f_lo, f_hi = ego_poly.min(axis=0), ego_poly.max(axis=0)
            else:
                fwd, right = traj[s, t, 0], -traj[s, t, 1]
                r = np.clip((foot[:, 0] + fwd / raster.res_m).astype(np.int32), 0, n - 1)
                c = np.clip((foot[:, 1] + right / raster.res_m).astype(np.int32), 0, n - 1)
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
