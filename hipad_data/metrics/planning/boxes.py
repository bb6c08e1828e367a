"""Obstacle boxes per plan step and the exact oriented-box collision test (the sparsedrive protocol).

Every array is in the forward-left frame of the sample's current keyframe (x forward, y left, metres; yaw in
radians from +x towards +y). Steps are at 2 Hz (:data:`~.constants.STEP_S`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from hipad_data._checks import require, require_range
from hipad_data.metrics.modes import Heading
from hipad_data.metrics.planning.constants import (
    EGO_FORWARD_SHIFT_M,
    EGO_LENGTH_M,
    EGO_WIDTH_M,
    SPARSEDRIVE_STILL_M,
    SPARSEDRIVE_ZERO_DIFFERENCE_YAW_RAD,
)

F64 = NDArray[np.float64]
I64 = NDArray[np.int64]
B = NDArray[np.bool_]


@dataclass(frozen=True, slots=True)
class StepBoxes:
    """Obstacles per (sample, step), struct of arrays over N boxes, validated on construction.

    ``sample`` (N,) int64: the sample each box belongs to; ``step`` (N,) int64: its plan step (0 = 0.5 s ahead);
    ``center_m`` (N, 2) float64: BEV centre in the sample's forward-left frame; ``length_m``, ``width_m`` (N,)
    float64: full sizes along and across ``yaw_rad`` (N,) float64. Optional ``category`` (N,) str (unified
    classes) and ``num_lidar_pts`` (N,) int64 (-1 = unknown) let a protocol filter the boxes.
    """

    sample: I64
    step: I64
    center_m: F64
    length_m: F64
    width_m: F64
    yaw_rad: F64
    category: NDArray[np.str_] | None = None
    num_lidar_pts: I64 | None = None

    def __post_init__(self) -> None:
        self.validate()

    def validate(self) -> None:
        """Dtypes and shapes as documented, finite geometry, non-negative indices; a HipadInputError naming the
        field otherwise."""
        require("StepBoxes.sample", self.sample, "i8", (None,))
        n = len(self.sample)
        require("StepBoxes.step", self.step, "i8", (n,))
        require("StepBoxes.center_m", self.center_m, "f8", (n, 2), finite=True)
        for name in ("length_m", "width_m", "yaw_rad"):
            require(f"StepBoxes.{name}", getattr(self, name), "f8", (n,), finite=True)
        if self.category is not None:
            require("StepBoxes.category", self.category, "U", (n,))
        if self.num_lidar_pts is not None:
            require("StepBoxes.num_lidar_pts", self.num_lidar_pts, "i8", (n,))
        require_range("StepBoxes.sample", self.sample)
        require_range("StepBoxes.step", self.step)

    def __len__(self) -> int:
        return len(self.sample)

    def take(self, keep: B | I64) -> StepBoxes:
        """The boxes selected by a boolean mask (N,) or an index array, in that order."""
        return StepBoxes(self.sample[keep], self.step[keep], self.center_m[keep], self.length_m[keep],
                         self.width_m[keep], self.yaw_rad[keep],
                         None if self.category is None else self.category[keep],
                         None if self.num_lidar_pts is None else self.num_lidar_pts[keep])


def trajectory_yaw(traj: F64, heading: Heading = Heading.OFFICIAL) -> F64:
    """The ego heading (S, T) in radians along (S, T, 2) forward-left waypoints (metres), as SparseDrive's
    ``get_yaw`` computes it.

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


def box_corners(center_m: F64, length_m: F64, width_m: F64, yaw_rad: F64) -> F64:
    """(..., 4, 2) rectangle corners (front-left, front-right, rear-right, rear-left) of boxes with centres
    (..., 2) and full sizes / yaws (...), all in one frame, metres and radians."""
    c, s = np.cos(yaw_rad), np.sin(yaw_rad)
    dx = np.stack([c, s], -1) * (length_m / 2)[..., None]
    dy = np.stack([-s, c], -1) * (width_m / 2)[..., None]
    cen = center_m
    return np.stack([cen + dx + dy, cen + dx - dy, cen - dx - dy, cen - dx + dy], axis=-2)


def boxes_intersect(a: F64, b: F64) -> B:
    """Separating-axis test for (N, 4, 2) vs (N, 4, 2) rectangles (corners in order, one frame); (N,) bool,
    touching counts as intersecting (shapely's ``intersects``)."""
    hit = np.ones(a.shape[0], bool)
    for poly in (a, b):
        for e in range(2):
            axis = poly[:, e + 1] - poly[:, e]
            axis = np.stack([-axis[:, 1], axis[:, 0]], -1)
            pa = np.einsum("nkd,nd->nk", a, axis)
            pb = np.einsum("nkd,nd->nk", b, axis)
            hit &= ~((pa.max(1) < pb.min(1)) | (pb.max(1) < pa.min(1)))
    return hit


def sparsedrive_collisions(traj: F64, boxes: StepBoxes, heading: Heading = Heading.OFFICIAL, *,
                           forward_shift_m: float = EGO_FORWARD_SHIFT_M) -> B:
    """(S, T) collisions of the oriented ego box (L 4.084 x W 1.85, centre ``forward_shift_m`` ahead of each
    waypoint along :func:`trajectory_yaw`) with the obstacles of the same (sample, step).

    ``traj`` (S, T, 2): waypoints in metres, forward-left frame of each sample; ``boxes``: in the same frames.
    """
    s_count, t_count = traj.shape[:2]
    yaw = trajectory_yaw(traj, heading)
    centre = traj + forward_shift_m * np.stack([np.cos(yaw), np.sin(yaw)], -1)
    out = np.zeros((s_count, t_count), bool)
    if len(boxes.sample) == 0:
        return out
    # Bounding circles first: only pairs closer than the sum of their half diagonals can touch.
    ego_c = centre[boxes.sample, boxes.step]
    reach = 0.5 * (np.hypot(EGO_LENGTH_M, EGO_WIDTH_M) + np.hypot(boxes.length_m, boxes.width_m))
    d = boxes.center_m - ego_c
    near = np.nonzero(d[:, 0] ** 2 + d[:, 1] ** 2 <= reach ** 2 + 1e-9)[0]
    m = len(near)
    ego = box_corners(ego_c[near], np.full(m, EGO_LENGTH_M), np.full(m, EGO_WIDTH_M),
                      yaw[boxes.sample[near], boxes.step[near]])
    other = box_corners(boxes.center_m[near], boxes.length_m[near], boxes.width_m[near], boxes.yaw_rad[near])
    hit = near[boxes_intersect(ego, other)]
    np.logical_or.at(out, (boxes.sample[hit], boxes.step[hit]), True)
    return out
