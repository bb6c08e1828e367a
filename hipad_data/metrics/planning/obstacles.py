"""Each plan step's obstacles, chosen by time: the GT boxes at t_k + 0.5 (j + 1) s for step j of keyframe k.

The reference metrics (SparseDrive, UniAD, BEV-Planner) take the boxes of keyframe k + 1 + j, which is 0.5 (j + 1)
s ahead only at nuScenes' 2 Hz: on a 10 Hz Bench2Drive clip the six steps would see the boxes of 0.1 ... 0.6 s.
Here step j takes the keyframe within :data:`~hipad_data.gt.waypoints.KEYFRAME_TOLERANCE_S` of its time (on
nuScenes that is keyframe k + 1 + j, the same boxes as the references; at 10 Hz every 5th frame). Without such a
keyframe (a dropped keyframe, a 5 Hz log) the boxes are interpolated along their tracks between the observations
around that time: centre linear, yaw on the shortest arc, size and class of the earlier observation; only
tracks observed on both sides at most :data:`TRACK_MAX_GAP_S` apart. A step later than the clip's last keyframe
(plus the tolerance) is past the scene's end. Everything stays in the world frame; callers move it into each
sample's frame.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from hipad_data._checks import require, require_range
from hipad_data.clip import Clip
from hipad_data.errors import HipadInputError
from hipad_data.gt.waypoints import KEYFRAME_TOLERANCE_S, keyframe_at
from hipad_data.metrics.planning.constants import STEP_S

F64 = NDArray[np.float64]
I64 = NDArray[np.int64]
B = NDArray[np.bool_]

#: A track is interpolated only between two of its observations at most this far apart (the GT agent futures'
#: default ``agent_max_gap_s``): across a longer gap its position is unknown.
TRACK_MAX_GAP_S = 1.0
#: ``FutureObstacles.step_source`` codes.
FROM_KEYFRAME, INTERPOLATED, PAST_END = 0, 1, 2


@dataclass(frozen=True)
class FutureObstacles:
    """Boxes per (sample, step) in the world frame: flat arrays over N boxes with ``sample`` and ``step`` indices.

    ``sample``, ``step`` (N,) int64; ``center_m`` (N, 3) world metres; ``length_m``, ``width_m`` (N,) full sizes in
    metres; ``yaw_rad`` (N,) world yaw; ``category`` (N,) unified class; ``num_lidar_pts`` (N,) int64, -1 where
    unknown (an interpolated box takes the smaller count of its two observations, -1 when either is unknown).
    ``step_source`` (S, T) int8: :data:`FROM_KEYFRAME`, :data:`INTERPOLATED` or :data:`PAST_END` for each step."""

    sample: I64
    step: I64
    center_m: F64
    length_m: F64
    width_m: F64
    yaw_rad: F64
    category: NDArray[np.str_]
    num_lidar_pts: I64
    step_source: NDArray[np.int8]

    @property
    def beyond_end(self) -> B:
        """(S, T) bool: the steps later than the clip's last keyframe (plus the tolerance)."""
        return np.asarray(self.step_source == PAST_END)

    def validate(self) -> None:
        """Shapes, dtypes, finite boxes, ``sample`` / ``step`` inside ``step_source``'s (S, T), and step codes
        among :data:`FROM_KEYFRAME`, :data:`INTERPOLATED`, :data:`PAST_END`; a HipadInputError naming the field."""
        require("FutureObstacles.step_source", self.step_source, "i1", (None, None))
        s, t = self.step_source.shape
        if self.step_source.size and not np.isin(self.step_source, (FROM_KEYFRAME, INTERPOLATED, PAST_END)).all():
            raise HipadInputError("step codes must be 0 (keyframe), 1 (interpolated) or 2 (past the end)",
                                  field="FutureObstacles.step_source")
        require("FutureObstacles.sample", self.sample, "i8", (None,))
        n = len(self.sample)
        require_range("FutureObstacles.sample", self.sample, s)
        require("FutureObstacles.step", self.step, "i8", (n,))
        require_range("FutureObstacles.step", self.step, t)
        require("FutureObstacles.center_m", self.center_m, "f8", (n, 3), finite=True)
        for name in ("length_m", "width_m", "yaw_rad"):
            require(f"FutureObstacles.{name}", getattr(self, name), "f8", (n,), finite=True)
        require("FutureObstacles.category", self.category, "U", (n,))
        require("FutureObstacles.num_lidar_pts", self.num_lidar_pts, "i8", (n,))


def expand_ranges(lo: I64, hi: I64) -> tuple[I64, I64]:
    """For ranges [lo_i, hi_i) given as (R,) int64 bounds: (owner i, index), each (sum of lengths,) int64, of
    every element, in order."""
    count = np.maximum(hi - lo, 0)
    owner = np.repeat(np.arange(len(lo)), count)
    start = np.cumsum(count) - count
    return owner, np.arange(int(count.sum()), dtype=np.int64) - np.repeat(start - lo, count)


def future_obstacles(clips: Sequence[Clip], clip_of_sample: I64, keyframe_of_sample: I64, n_steps: int,
                     step_s: float = STEP_S, tolerance_s: float = KEYFRAME_TOLERANCE_S,
                     max_gap_s: float = TRACK_MAX_GAP_S) -> FutureObstacles:
    """The obstacles of ``n_steps`` steps for each of S samples, given as (S,) int64 clip indices into ``clips``
    and (S,) int64 clip-local keyframe indices; step j lies ``step_s * (j + 1)`` seconds after the sample's
    keyframe, matched to a keyframe within ``tolerance_s`` or interpolated across gaps up to ``max_gap_s``."""
    n_kf = np.array([c.n_frames for c in clips], np.int64)
    kf_start = np.concatenate([[0], np.cumsum(n_kf)]).astype(np.int64)
    kf_t = np.concatenate([c.keyframes.timestamp_ns for c in clips]).astype(np.int64)
    agents = [c.agents for c in clips]
    a_frame = np.concatenate([kf_start[i] + a.frame_index.astype(np.int64) for i, a in enumerate(agents)])
    a_t = kf_t[a_frame]
    center = np.concatenate([a.center_m for a in agents])
    size = np.concatenate([a.size_m for a in agents])
    yaw = np.concatenate([a.yaw_rad for a in agents])
    category = np.concatenate([a.category for a in agents])
    points = np.concatenate([a.num_lidar_pts for a in agents]).astype(np.int64)
    # Agents are sorted by keyframe within a clip and clips follow each other: the rows of global keyframe f are
    # row_lo[f]:row_lo[f + 1].
    row_lo = np.searchsorted(a_frame, np.arange(len(kf_t) + 1), side="left").astype(np.int64)

    s_count = len(clip_of_sample)
    step_ns = np.round(step_s * 1e9 * np.arange(1, n_steps + 1)).astype(np.int64)
    tol_ns, gap_ns = round(tolerance_s * 1e9), round(max_gap_s * 1e9)
    q = kf_t[kf_start[clip_of_sample] + keyframe_of_sample][:, None] + step_ns[None, :]  # (S, T)
    match = np.full((s_count, n_steps), -1, np.int64)
    beyond = np.zeros((s_count, n_steps), bool)
    win_lo = np.zeros((s_count, n_steps), np.int64)  # keyframes observed in [q - max_gap, q): interpolation's
    win_hi = np.zeros((s_count, n_steps), np.int64)  # candidate "before" observations
    for c in np.unique(clip_of_sample):
        rows = clip_of_sample == c
        t_c = kf_t[kf_start[c]:kf_start[c + 1]]
        local = keyframe_at(t_c, q[rows], tol_ns)
        match[rows] = np.where(local >= 0, local + kf_start[c], -1)
        beyond[rows] = q[rows] > t_c[-1] + tol_ns
        win_lo[rows] = kf_start[c] + np.searchsorted(t_c, q[rows] - gap_ns, side="left")
        win_hi[rows] = kf_start[c] + np.searchsorted(t_c, q[rows], side="left")
    match[beyond] = -1
    source = np.where(beyond, PAST_END, np.where(match >= 0, FROM_KEYFRAME, INTERPOLATED)).astype(np.int8)

    # Steps at a keyframe: every box of that keyframe.
    ks, kj = np.nonzero(source == FROM_KEYFRAME)
    kf_sel = match[ks, kj]
    owner, rows_k = expand_ranges(row_lo[kf_sel], row_lo[kf_sel + 1])
    k_sample, k_step = ks[owner], kj[owner]

    # Other steps inside the clip: each track whose observations bracket the step's time within max_gap.
    codes, n_tracks = [], 0
    for a in agents:  # track codes unique across clips
        ids, inverse = np.unique(a.track_id, return_inverse=True)
        codes.append(inverse.astype(np.int64).reshape(-1) + n_tracks)
        n_tracks += len(ids)
    code = np.concatenate(codes)
    order = np.lexsort((a_t, code))
    nxt = np.full(len(a_t), -1, np.int64)
    same = code[order][1:] == code[order][:-1]
    nxt[order[:-1][same]] = order[1:][same]
    is_, ij = np.nonzero(source == INTERPOLATED)
    owner, before = expand_ranges(row_lo[win_lo[is_, ij]], row_lo[win_hi[is_, ij]])
    qi = q[is_, ij][owner]
    after = nxt[before]
    ok = (after >= 0) & (a_t[np.maximum(after, 0)] > qi) & (a_t[np.maximum(after, 0)] - a_t[before] <= gap_ns)
    owner, before, after, qi = owner[ok], before[ok], after[ok], qi[ok]
    frac = ((qi - a_t[before]) / (a_t[after] - a_t[before]))[:, None]
    i_center = center[before] + frac * (center[after] - center[before])
    turn = (yaw[after] - yaw[before] + np.pi) % (2 * np.pi) - np.pi
    i_yaw = yaw[before] + frac[:, 0] * turn
    unknown = (points[before] < 0) | (points[after] < 0)
    i_points = np.where(unknown, -1, np.minimum(points[before], points[after]))

    return FutureObstacles(
        np.concatenate([k_sample, is_[owner]]).astype(np.int64), np.concatenate([k_step, ij[owner]]).astype(np.int64),
        np.concatenate([center[rows_k], i_center]).reshape(-1, 3),
        np.concatenate([size[rows_k, 0], size[before, 0]]), np.concatenate([size[rows_k, 1], size[before, 1]]),
        np.concatenate([yaw[rows_k], i_yaw]), np.concatenate([category[rows_k], category[before]]),
        np.concatenate([points[rows_k], i_points]).astype(np.int64), source)
