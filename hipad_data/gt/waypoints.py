"""Planning waypoints on arrays: temporal (by timestamp), spatial (arc length or official nearest), offsets.

Every function works on one timestamped track of a reference point (the ego origin, or the LIDAR_TOP origin) and
K query origins at once; no cache is needed. Shapes: track times (T,) int64 ns, positions (T, D) world metres
(D = 2 or 3; arc lengths use x and y),
headings (T,) radians; origins (K,) int64 ns; outputs (K, n, 2) in the world frame plus a (K, n) bool mask.
Invalid points are 0, never NaN. Frame changes are left to the caller (``to_frame``).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from hipad_data.kinematics import interpolate, segment_of

F64 = NDArray[np.float64]
I64 = NDArray[np.int64]
B = NDArray[np.bool_]

#: A keyframe is "at" a query time when its timestamp lies within this many seconds of it. Half a 10 Hz frame:
#: at 10 Hz or faster (Bench2Drive, most ROS logs) every 0.5 s step has a keyframe this close, and nuScenes'
#: 2 Hz keyframes stay within milliseconds of the 0.5 s grid, so there the step is the next keyframe by index,
#: as in the reference converters. A step with no keyframe this close (a dropped keyframe, a 5 Hz or 3 Hz log)
#: is interpolated instead of taking a keyframe up to 0.1 s or more away.
KEYFRAME_TOLERANCE_S = 0.05


def keyframe_at(kf_t: I64, q: I64, tolerance_ns: int) -> I64:
    """Index of the keyframe (sorted times ``kf_t``) nearest to each query time ``q`` (any shape), or -1 where
    none lies within ``tolerance_ns`` (inclusive); ties go to the earlier keyframe."""
    if len(kf_t) == 0:
        return np.full(np.shape(q), -1, np.int64)
    hi = np.clip(np.searchsorted(kf_t, q, side="left"), 0, len(kf_t) - 1)
    lo = np.maximum(hi - 1, 0)
    near = np.where(np.abs(q - kf_t[lo]) <= np.abs(kf_t[hi] - q), lo, hi)
    return np.asarray(np.where(np.abs(kf_t[near] - q) <= tolerance_ns, near, -1), dtype=np.int64)


def gaps_between(t: I64, start: I64, stop: I64, max_gap_ns: int) -> B:
    """True where the track has a gap longer than ``max_gap_ns`` somewhere in [start, stop] (broadcast)."""
    if len(t) < 2:
        return np.zeros(np.broadcast(start, stop).shape, bool)
    big = np.diff(t) > max_gap_ns
    cum = np.concatenate([[0], np.cumsum(big)])
    s0 = segment_of(t, start, "right")
    s1 = segment_of(t, stop, "left")
    return np.asarray(cum[np.maximum(s1, s0) + 1] - cum[s0] > 0)


def temporal_waypoints(t: I64, xy: F64, origins: I64, offsets_s: F64, max_gap_s: float) -> tuple[F64, B]:
    """Positions at origin + offset, linear by timestamp. Invalid past the track's end, before its start, or once
    a gap over ``max_gap_s`` lies between the origin and the point (validity is a prefix of the steps)."""
    q = origins[:, None] + np.round(np.asarray(offsets_s) * 1e9).astype(np.int64)[None, :]
    if len(t) == 0:
        return np.zeros((*q.shape, 2)), np.zeros(q.shape, bool)
    valid = (q <= t[-1]) & (origins[:, None] >= t[0])
    valid &= ~gaps_between(t, np.broadcast_to(origins[:, None], q.shape), q, round(max_gap_s * 1e9))
    valid = np.logical_and.accumulate(valid, axis=1)
    pts = interpolate(t, xy, q)
    pts[~valid] = 0.0
    return pts, valid


def spatial_waypoints_arc(t: I64, xy: F64, heading: F64, origins: I64, spacing_m: float, n: int,
                          max_gap_s: float) -> tuple[F64, B]:
    """Points every ``spacing_m`` of arc length along the piecewise-linear future path (the paper's method).

    The path runs through the reference point's position at the origin time and every later track position.
    It ends where the track ends, at a gap over ``max_gap_s``, or where the vehicle starts to reverse (moves
    against its heading by more than 1 cm), so a stationary or reversing ego yields no NaN and no duplicates.
    """
    k_shape = (len(origins), n)
    if len(t) < 2:
        return np.zeros((*k_shape, 2)), np.zeros(k_shape, bool)
    seg = np.diff(xy, axis=0)
    seg_len = np.hypot(seg[:, 0], seg[:, 1])
    cum = np.concatenate([[0.0], np.cumsum(seg_len)])
    fwd = np.stack([np.cos(heading[:-1]), np.sin(heading[:-1])], axis=1)
    reversing = (seg_len > 0.01) & (np.einsum("ij,ij->i", seg[:, :2], fwd) < 0)
    bad = reversing | (np.diff(t) > round(max_gap_s * 1e9))
    # first bad segment at or after j (len(bad) when none)
    idx = np.where(bad, np.arange(len(bad)), len(bad))
    next_bad = np.minimum.accumulate(idx[::-1])[::-1]
    s0 = segment_of(t, origins, "right")
    inside = (origins >= t[0]) & (origins <= t[-1])
    frac0 = np.clip((origins - t[s0]) / (t[s0 + 1] - t[s0]).astype(np.float64), 0.0, 1.0)
    arc0 = cum[s0] + frac0 * seg_len[s0]
    end_seg = next_bad[s0]
    arc_end = np.where(end_seg < len(bad), cum[np.minimum(end_seg, len(cum) - 1)], cum[-1])
    targets = arc0[:, None] + spacing_m * np.arange(1, n + 1)[None, :]
    valid = (targets <= arc_end[:, None] + 1e-9) & inside[:, None]
    j = np.clip(np.searchsorted(cum, targets, side="left") - 1, 0, len(seg_len) - 1)
    with np.errstate(divide="ignore", invalid="ignore"):
        frac = np.where(seg_len[j] > 0, (targets - cum[j]) / seg_len[j], 0.0)
    pts = xy[j] + np.clip(frac, 0.0, 1.0)[..., None] * seg[j]
    pts[~valid] = 0.0
    return pts, valid


def spatial_waypoints_nearest(t: I64, xy_frame: F64, origins: I64, distances_m: F64,
                              tolerance: float) -> tuple[F64, B, I64]:
    """The official HiP-AD rule, on positions already in each origin's frame.

    xy_frame: (K, T, 2) every track position in the frame of origin k. For target distance d_i, take the future
    pose (t > origin) whose |p| is closest to d_i (first on ties); accept it only if its index exceeds the last
    accepted index and the error is below ``tolerance`` times the step to the previous target distance.
    Returns points, mask and chosen indices (-1 when rejected). Offsets are ``official_offsets``' job.
    """
    K, T = xy_frame.shape[:2]
    n = len(distances_m)
    pts = np.zeros((K, n, 2))
    valid = np.zeros((K, n), bool)
    chosen = np.full((K, n), -1, np.int64)
    if T == 0 or K == 0:
        return pts, valid, chosen
    future = t[None, :] > origins[:, None]
    norm = np.hypot(xy_frame[..., 0], xy_frame[..., 1])
    last = np.full(K, -1, np.int64)
    prev_d = 0.0
    rows = np.arange(K)
    for i, d in enumerate(distances_m):
        diff = np.where(future, np.abs(d - norm), np.inf)
        m = np.argmin(diff, axis=1)
        ok = future.any(axis=1) & (m > last) & (diff[rows, m] < (d - prev_d) * tolerance)
        pts[ok, i] = xy_frame[rows[ok], m[ok]]
        valid[:, i] = ok
        chosen[ok, i] = m[ok]
        last = np.where(ok, m, last)
        prev_d = d
    return pts, valid, chosen


def step_offsets(pts: F64, valid: B) -> F64:
    """Per-step offsets p_0 - origin, p_i - p_(i-1) (origin at 0); 0 where invalid (as VAD / HiP-AD store)."""
    prev = np.concatenate([np.zeros_like(pts[:, :1]), pts[:, :-1]], axis=1)
    out = pts - prev
    out[~valid] = 0.0
    return np.asarray(out)


def official_nearest_offsets(pts: F64, valid: B, min_offset_m: float) -> tuple[F64, B]:
    """HiP-AD's spatial offsets, quirks included: a rejected point is (-1, -1) and the next offset is taken from
    it; offsets shorter than ``min_offset_m`` are masked and set to (-1, -1)."""
    traj = np.where(valid[..., None], pts, -1.0)
    prev = np.concatenate([np.zeros_like(traj[:, :1]), traj[:, :-1]], axis=1)
    off = traj - prev
    mask = valid & (np.hypot(off[..., 0], off[..., 1]) >= min_offset_m)
    off = np.where(mask[..., None], off, -1.0)
    return off, mask


def driving_command(pts: F64, valid: B, lateral_axis: int, lateral_sign: float, threshold_m: float) -> NDArray[np.str_]:
    """left / right / straight from the last valid point's lateral coordinate (the nuScenes converters' rule;
    with no valid point the vehicle stays put: straight). ``lateral_sign`` is +1 when the axis points left."""
    k = len(pts)
    last = np.where(valid.any(axis=1), valid.shape[1] - 1 - np.argmax(valid[:, ::-1], axis=1), -1)
    lat = np.where(last >= 0, pts[np.arange(k), np.maximum(last, 0), lateral_axis], 0.0) * lateral_sign
    return np.where(lat >= threshold_m, "left", np.where(lat <= -threshold_m, "right", "straight")).astype(str)


def style_speed(pts: F64, valid: B, dt_s: float, epsilon_s: float) -> F64:
    """HiP-AD's driving-style speed: sum of the valid step lengths / (n_valid * dt + epsilon)."""
    off = step_offsets(pts, valid)
    dist = np.hypot(off[..., 0], off[..., 1]).sum(axis=1)
    denom = valid.sum(axis=1) * dt_s + epsilon_s
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.asarray(np.where(denom > 0, dist / np.where(denom > 0, denom, 1.0), 0.0))
