"""Plans for the PDM score: 2 Hz / 8-pose NAVSIM trajectories resampled to the 10 Hz scoring grid, and the
explicit conversions a 6-point headless plan needs (reference/simulation.md 1.1).

Every pose is (x, y, heading) of the rear axle in the frame of the rear axle at t = 0 (x forward, y left).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

F64 = NDArray[np.float64]

PLAN_DT_S = 0.5
SCORE_DT_S = 0.1
SCORE_STEPS = 40  # 41 states, t = 0 ... 4.0 s
#: A step shorter than this keeps the previous heading (proposed rule for headless plans).
MIN_HEADING_STEP_M = 0.1


def interpolation_matrix(knot_t_s: NDArray[np.floating], query_t_s: NDArray[np.floating]) -> F64:
    """(Q, K) weights of linear interpolation in time from knots (K,) to queries (Q,) (clipped to the span)."""
    q = np.clip(query_t_s, knot_t_s[0], knot_t_s[-1])
    hi = np.clip(np.searchsorted(knot_t_s, q, side="right"), 1, len(knot_t_s) - 1)
    lo = hi - 1
    w = (q - knot_t_s[lo]) / (knot_t_s[hi] - knot_t_s[lo])
    m = np.zeros((len(q), len(knot_t_s)))
    m[np.arange(len(q)), lo] += 1 - w
    m[np.arange(len(q)), hi] += w
    return m


def resample_plan(plan: F64, plan_dt_s: float = PLAN_DT_S, dt_s: float = SCORE_DT_S,
                  n_steps: int = SCORE_STEPS) -> F64:
    """Prepend the origin (the current state) to ``plan`` (B, K, 3) poses at plan_dt_s, 2 * plan_dt_s, ... and
    sample them linearly in time (heading unwrapped) at 0, dt_s, ..., n_steps * dt_s. Returns (B, n_steps + 1, 3).
    """
    b, k, _ = plan.shape
    knots = np.concatenate([np.zeros((b, 1, 3)), plan], axis=1)
    knots[:, :, 2] = np.unwrap(knots[:, :, 2], axis=1)
    m = interpolation_matrix(np.arange(k + 1) * plan_dt_s, np.arange(n_steps + 1) * dt_s)
    return np.asarray(np.einsum("qk,bkc->bqc", m, knots), float)


def headings_from_points(points: F64) -> F64:
    """Headings (B, K) for headless plan points (B, K, 2) after the origin: atan2 of p_{k+1} - p_{k-1} (central),
    p_0 = origin, the last pose uses p_K - p_{K-1}; a step shorter than 0.1 m keeps the previous heading (the
    initial heading is 0)."""
    b, k, _ = points.shape
    p = np.concatenate([np.zeros((b, 1, 2)), points], axis=1)  # (B, K + 1, 2)
    nxt = np.concatenate([p[:, 2:], p[:, -1:]], axis=1)
    prv = p[:, :-1]
    d = nxt - prv  # (B, K, 2)
    d[:, -1] = p[:, -1] - p[:, -2]
    yaw = np.arctan2(d[..., 1], d[..., 0])
    short = np.linalg.norm(d, axis=-1) < MIN_HEADING_STEP_M
    out = np.empty((b, k))
    prev = np.zeros(b)
    for i in range(k):
        prev = np.where(short[:, i], prev, yaw[:, i])
        out[:, i] = prev
    return out


def extend_plan(poses: F64, plan_dt_s: float, horizon_s: float = 4.0) -> tuple[F64, float]:
    """Extend poses (B, K, 3) at plan_dt_s spacing to ``horizon_s`` by repeating the last segment's displacement
    (heading kept). Returns the (B, K', 3) poses and the extrapolated seconds."""
    b, k, _ = poses.shape
    n_total = round(horizon_s / plan_dt_s)
    if n_total <= k:
        return poses[:, :n_total], 0.0
    prev = poses[:, -2] if k >= 2 else np.zeros((b, 3))
    step = poses[:, -1, :2] - prev[:, :2]
    extra = np.arange(1, n_total - k + 1)
    xy = poses[:, -1, None, :2] + extra[None, :, None] * step[:, None, :]
    hd = np.repeat(poses[:, -1, None, 2], len(extra), axis=1)
    ext = np.concatenate([xy, hd[..., None]], axis=-1)
    return np.concatenate([poses, ext], axis=1), float((n_total - k) * plan_dt_s)


def points_to_plan(points_ego: F64, plan_dt_s: float = PLAN_DT_S, horizon_s: float = 4.0) -> tuple[F64, float]:
    """A headless ego-frame plan (B, K, 2) at plan_dt_s -> (B, horizon_s / plan_dt_s, 3) poses with headings, and
    the seconds extrapolated (1.0 for a 6-point 3 s plan)."""
    yaw = headings_from_points(points_ego)
    return extend_plan(np.concatenate([points_ego, yaw[..., None]], axis=-1), plan_dt_s, horizon_s)
