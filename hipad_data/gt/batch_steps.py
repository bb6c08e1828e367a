"""The named steps of :func:`~hipad_data.gt.clip_gt.batch_ground_truth`, in the order it runs them: the shared
time axis, the keyframes' frames, temporal and spatial waypoints, driving style, command, ego state, offsets.

Clips are laid end to end on one time axis (each shifted to its own ``CLIP_STRIDE_NS`` slot), so the gap between
two clips is longer than any ``max_gap_s`` and no waypoint or path can cross from one clip into the next. C clips,
K keyframes and T ego poses in all, clip after clip. Points come out in the frame of each keyframe (ego: x forward,
y left; lidar: the LIDAR_TOP origin's trajectory, x right, y forward), metres.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from hipad_data.errors import HipadInputError
from hipad_data.geometry import invert_rigid, matrix_from_pose, quat_to_matrix, yaw_from_quat
from hipad_data.gt.config import GTConfig, SpatialSpec
from hipad_data.gt.inputs import GTInput
from hipad_data.gt.waypoints import (
    KEYFRAME_TOLERANCE_S,
    driving_command,
    keyframe_at,
    official_nearest_offsets,
    spatial_waypoints_arc,
    spatial_waypoints_nearest,
    step_offsets,
    style_speed,
    temporal_waypoints,
)
from hipad_data.kinematics import interpolate

F64 = NDArray[np.float64]
I64 = NDArray[np.int64]
B = NDArray[np.bool_]
Granularities = dict[str, F64]
Masks = dict[str, B]
#: Each clip gets its own slot on the shared time axis; a clip may span at most 2^41 ns (about 36 minutes).
CLIP_STRIDE_NS = 1 << 44
#: The reference converters' ego future (``--preset``): 6 points 0.5 s apart (their "next 6 keyframes" at 2 Hz).
PRESET_STEP_S = 0.5
PRESET_STEPS = 6


def to_frame(frame_from_world: F64, pts: F64) -> F64:
    """(K, 4, 4) transforms applied to (K, n, 3) world points (metres) -> (K, n, 2): x and y only, written out
    (einsum is several times slower for 3 x 3 matrices)."""
    m = frame_from_world[:, None]
    x, y, z = pts[..., 0], pts[..., 1], pts[..., 2]
    out = np.empty((*pts.shape[:-1], 2))
    out[..., 0] = m[..., 0, 0] * x + m[..., 0, 1] * y + m[..., 0, 2] * z + m[..., 0, 3]
    out[..., 1] = m[..., 1, 0] * x + m[..., 1, 1] * y + m[..., 1, 2] * z + m[..., 1, 3]
    return out


@dataclass(frozen=True)
class TimeAxis:
    """The batch's clips on one int64 nanosecond axis, each shifted into its own ``CLIP_STRIDE_NS`` slot."""

    n_kf: I64  # (C,) keyframes per clip
    n_ego: I64  # (C,) ego poses per clip
    base_ns: I64  # (C,) each clip's first timestamp (its ego track's, else its first keyframe's), source time
    slot_ns: I64  # (C,) where each clip's base lands on the shared axis
    clip_of_kf: I64  # (K,)
    clip_of_ego: I64  # (T,)
    ego_t_ns: I64  # (T,) ego pose times on the shared axis
    origin_ns: I64  # (K,) keyframe times on the shared axis
    own: B  # (K,) at or after its clip's first ego pose: earlier keyframes have no track to sample


def ego_from_frame(inputs: Sequence[GTInput], cfg: GTConfig) -> F64:
    """(C, 4, 4) per clip: the output frame in the ego frame (identity for ``ego``, the LIDAR_TOP calibration
    for ``lidar``, which every clip must then have)."""
    lidar = cfg.effective_frame == "lidar"
    eye = np.eye(4)
    out: list[F64] = []
    for x in inputs:
        if lidar and x.ego_from_lidar is None:
            raise HipadInputError("the lidar frame needs a LIDAR_TOP calibration, which this clip lacks",
                                  record=x.clip_id, field="ego_from_lidar")
        out.append(x.ego_from_lidar if lidar and x.ego_from_lidar is not None else eye)
    return np.stack(out)


def time_axis(inputs: Sequence[GTInput]) -> TimeAxis:
    """Step 1: lay the (non-empty list of) clips end to end on one time axis; a clip spanning 2^41 ns or more is
    an input error."""
    n_kf = np.array([len(x.kf_timestamp_ns) for x in inputs], np.int64)
    n_ego = np.array([len(x.ego_timestamp_ns) for x in inputs], np.int64)
    clip_of_kf = np.repeat(np.arange(len(inputs)), n_kf)
    clip_of_ego = np.repeat(np.arange(len(inputs)), n_ego)
    base = np.array([x.ego_timestamp_ns[0] if len(x.ego_timestamp_ns) else
                     (x.kf_timestamp_ns[0] if len(x.kf_timestamp_ns) else 0) for x in inputs], np.int64)
    for x, b in zip(inputs, base, strict=True):
        kf_t, ego_t = x.kf_timestamp_ns, x.ego_timestamp_ns
        span = max(int(ego_t[-1] - b) if len(ego_t) else 0, int(kf_t[-1] - b) if len(kf_t) else 0)
        if span >= (1 << 41) or (len(kf_t) and kf_t[0] < b - (1 << 40)):
            raise HipadInputError("clip spans too long a time for ground truth", record=x.clip_id, field="timestamp")
    slot = np.arange(len(inputs), dtype=np.int64) * CLIP_STRIDE_NS + CLIP_STRIDE_NS // 4
    t = np.concatenate([x.ego_timestamp_ns - b + s for x, b, s in zip(inputs, base, slot, strict=True)])
    origins = np.concatenate([x.kf_timestamp_ns - b + s for x, b, s in zip(inputs, base, slot, strict=True)])
    clip_t0 = np.where(n_ego > 0, slot, np.iinfo(np.int64).max)
    own = origins >= clip_t0[clip_of_kf] if len(origins) else np.zeros(0, bool)
    return TimeAxis(n_kf, n_ego, base, slot, clip_of_kf, clip_of_ego, t, origins, own)


@dataclass(frozen=True)
class KeyframeFrames:
    """Where the waypoints are measured from: per keyframe its output frame, per ego pose the reference point."""

    world_from_frame: F64  # (K, 4, 4) the keyframe's output frame in the world, metres
    frame_from_world: F64  # (K, 4, 4)
    ref_m: F64  # (T, 3) world track of the reference point (the ego origin, or the LIDAR_TOP origin)
    heading_rad: F64  # (T,) ego yaw in the world
    kf_rotation_wxyz: F64  # (K, 4) world_from_ego rotation at each keyframe


def keyframe_frames(inputs: Sequence[GTInput], axis: TimeAxis, ego_from_out: F64, cfg: GTConfig) -> KeyframeFrames:
    """Step 2: each keyframe's output frame (world_from_ego @ ``ego_from_out`` of its clip, (C, 4, 4)) and the
    reference point's world track: the ego origin, or for the lidar frame the LIDAR_TOP origin, whose trajectory
    the reference converters sample."""
    ego_trans = np.concatenate([x.ego_translation_m for x in inputs])
    ego_rot = np.concatenate([x.ego_rotation_wxyz for x in inputs])
    kf_trans = np.concatenate([x.kf_translation_m for x in inputs])
    kf_rot = np.concatenate([x.kf_rotation_wxyz for x in inputs])
    world_from_frame = matrix_from_pose(kf_trans, kf_rot) @ ego_from_out[axis.clip_of_kf]
    if cfg.effective_frame == "lidar" and len(axis.ego_t_ns):
        offset = ego_from_out[axis.clip_of_ego, :3, 3]
        ref = ego_trans + np.einsum("tij,tj->ti", quat_to_matrix(ego_rot), offset)
    else:
        ref = ego_trans
    heading = yaw_from_quat(ego_rot) if len(axis.ego_t_ns) else np.zeros(0)
    return KeyframeFrames(world_from_frame, invert_rigid(world_from_frame), ref, heading, kf_rot)


def temporal_points(axis: TimeAxis, frames: KeyframeFrames, cfg: GTConfig) -> tuple[Granularities, Masks]:
    """Step 3: every temporal granularity, (K, n, 2) positions at origin + offset by timestamp, 0 where invalid;
    with a ``preset``, ``temporal_2hz`` is the reference converters' future instead (see
    :func:`reference_converter_future`)."""
    points: Granularities = {}
    valid: Masks = {}
    for spec in cfg.temporal:
        pts, ok = temporal_waypoints(axis.ego_t_ns, frames.ref_m, axis.origin_ns, np.asarray(spec.offsets_s),
                                     cfg.max_gap_s)
        ok &= axis.own[:, None]
        xy = to_frame(frames.frame_from_world, pts)
        xy[~ok] = 0.0
        points[spec.name], valid[spec.name] = xy, ok
    if cfg.preset:
        offsets = PRESET_STEP_S * np.arange(1, PRESET_STEPS + 1, dtype=np.float64)
        between, between_ok = temporal_waypoints(axis.ego_t_ns, frames.ref_m, axis.origin_ns, offsets, cfg.max_gap_s)
        points["temporal_2hz"], valid["temporal_2hz"] = reference_converter_future(
            frames.world_from_frame, frames.frame_from_world, axis.origin_ns, axis.clip_of_kf, axis.n_kf,
            to_frame(frames.frame_from_world, between), between_ok & axis.own[:, None])
    return points, valid


def spatial_points(axis: TimeAxis, frames: KeyframeFrames,
                   cfg: GTConfig) -> tuple[Granularities, Masks, dict[str, tuple[F64, B]]]:
    """Step 4: every spatial granularity, (K, n, 2) positions every ``spacing_m`` along the future path (``arc``)
    or the official nearest-pose rule (``nearest``: the points are its accepted poses, the mask its offsets');
    0 where invalid. Also returns, for ``nearest``, the raw points and mask that its offsets are taken from."""
    points: Granularities = {}
    valid: Masks = {}
    nearest_raw: dict[str, tuple[F64, B]] = {}
    for sspec in cfg.spatial:
        if cfg.spatial_mode == "arc":
            pts, ok = spatial_waypoints_arc(axis.ego_t_ns, frames.ref_m, frames.heading_rad, axis.origin_ns,
                                            sspec.spacing_m, sspec.n, cfg.max_gap_s)
            ok &= axis.own[:, None]
            xy = to_frame(frames.frame_from_world, pts)
        else:
            raw, ok = _nearest(axis, frames, sspec, cfg)
            nearest_raw[sspec.name] = (raw.copy(), ok.copy())
            _, ok = official_nearest_offsets(raw, ok, cfg.nearest_min_offset_m)
            xy = raw
        xy[~ok] = 0.0
        points[sspec.name], valid[sspec.name] = xy, ok
    return points, valid, nearest_raw


def _nearest(axis: TimeAxis, frames: KeyframeFrames, sspec: SpatialSpec, cfg: GTConfig) -> tuple[F64, B]:
    """The official rule looks at every future pose of the clip: one (K_clip, T_clip) problem per clip."""
    dists = sspec.spacing_m * np.arange(1, sspec.n + 1, dtype=np.float64)
    pts = np.zeros((len(axis.origin_ns), sspec.n, 2))
    ok = np.zeros((len(axis.origin_ns), sspec.n), bool)
    for c in np.unique(axis.clip_of_kf):
        ks = np.nonzero(axis.clip_of_kf == c)[0]
        ts = np.nonzero(axis.clip_of_ego == c)[0]
        in_frame = to_frame(frames.frame_from_world[ks], np.broadcast_to(frames.ref_m[ts], (len(ks), len(ts), 3)))
        p, v, _ = spatial_waypoints_nearest(axis.ego_t_ns[ts], in_frame, axis.origin_ns[ks], dists,
                                            cfg.nearest_tolerance)
        pts[ks], ok[ks] = p, v
    return pts, ok


def reference_converter_future(world_from_frame: F64, frame_from_world: F64, origins: I64, clip_of_kf: I64,
                               n_kf: I64, between: F64, between_ok: B) -> tuple[F64, B]:
    """SparseDrive / VAD / UniAD ``gt_ego_fut_trajs`` as positions in the current LIDAR_TOP frame, chosen by time.

    The converters take the LIDAR_TOP origin of the next 6 samples by index, which is 0.5 s apart only at nuScenes'
    2 Hz (on a 10 Hz clip index k + 6 is 0.6 s ahead, not 3 s). Here step j is the keyframe within
    ``KEYFRAME_TOLERANCE_S`` of t_k + 0.5 (j + 1) s: the next keyframe on nuScenes (the same points as the
    converters), every 5th frame at 10 Hz (as HiP-AD's own Bench2Drive GT). Without such a keyframe the point is the
    LIDAR_TOP origin interpolated along the ego track (``between``, ``between_ok``: (K, 6, 2) metres and (K, 6)).
    Past the clip's last keyframe, or from the first step that has neither, the last valid point repeats (the
    current origin when none is valid) with mask 0, as the converters do past the scene's end. Returns (K, 6, 2)
    metres and the (K, 6) mask.
    """
    k_count = len(origins)
    step_ns = np.round(PRESET_STEP_S * 1e9 * np.arange(1, PRESET_STEPS + 1)).astype(np.int64)
    q = origins[:, None] + step_ns[None, :]
    tol = round(KEYFRAME_TOLERANCE_S * 1e9)
    kf = keyframe_at(origins, q, tol)
    # Clips sit hours apart on the shared axis, so a keyframe this close is always of the same clip.
    found = (kf >= 0) & (clip_of_kf[np.maximum(kf, 0)] == clip_of_kf[:, None])
    last = (np.cumsum(n_kf) - 1)[clip_of_kf]
    inside = q <= (origins[last] + tol)[:, None]
    ok = np.logical_and.accumulate(inside & (found | between_ok), axis=1)
    at_kf = to_frame(frame_from_world, world_from_frame[np.where(found, kf, 0), :3, 3])
    pts = np.where(found[..., None], at_kf, between)
    current = to_frame(frame_from_world, world_from_frame[:, None, :3, 3])[:, 0]
    n_ok = ok.sum(axis=1)
    held = np.where((n_ok > 0)[:, None], pts[np.arange(k_count), np.maximum(n_ok - 1, 0)], current)
    return np.where(ok[..., None], pts, held[:, None]), ok


def driving_style(points: Granularities, valid: Masks, cfg: GTConfig) -> tuple[I64, F64, B]:
    """Step 5: HiP-AD's driving style from the ``style_source`` granularity's positions: the (K,) style speed
    (m/s), its (K,) bin index in ``style_bins_mps`` and the (K, n_bins * n_temporal) bin-major one-hot."""
    src = next(s for s in cfg.temporal if s.name == cfg.style_source)
    speed = style_speed(points[src.name], valid[src.name], 1.0 / src.hz, cfg.style_epsilon_s)
    label = np.clip(np.searchsorted(np.asarray(cfg.style_bins_mps), speed, side="right") - 1, 0,
                    len(cfg.style_bins_mps) - 1).astype(np.int64)
    n_t = len(cfg.temporal)
    k_count = len(label)
    active = np.zeros((k_count, len(cfg.style_bins_mps) * n_t), bool)
    for j in range(n_t):
        active[np.arange(k_count), label * n_t + j] = True
    return label, speed, active


def planning_command(points: Granularities, valid: Masks, cfg: GTConfig) -> Any:
    """Step 6: (K,) left / right / straight from the last valid point of ``command_source`` (positions, before
    any offsets); with a preset every point counts, as the converters take the repeated last point."""
    cmd_pts, cmd_ok = points[cfg.command_source], valid[cfg.command_source]
    if cfg.preset:  # the converters take the repeated last point, which the preset positions hold
        cmd_ok = np.ones_like(cmd_ok)
    lateral_axis, lateral_sign = (0, -1.0) if cfg.effective_frame == "lidar" else (1, 1.0)
    return driving_command(cmd_pts, cmd_ok, lateral_axis, lateral_sign, cfg.command_lateral_m)


def ego_state(inputs: Sequence[GTInput], axis: TimeAxis, frames: KeyframeFrames) -> tuple[F64, F64, F64]:
    """Step 7: at each keyframe, interpolated by timestamp on the ego track: (K,) planar speed (m/s), (K,)
    longitudinal acceleration along the keyframe's heading (m/s^2, signed), (K,) yaw rate (rad/s); NaN for a
    keyframe before its clip's first pose, and everywhere when the batch has no ego pose."""
    t, origins, own = axis.ego_t_ns, axis.origin_ns, axis.own
    if not len(t):
        nan = np.full(len(origins), np.nan)
        return nan, nan, nan
    vel = interpolate(t, np.concatenate([x.ego_velocity_mps for x in inputs]), origins)
    acc = interpolate(t, np.concatenate([x.ego_acceleration_mps2 for x in inputs]), origins)
    yaw_rate = interpolate(t, np.concatenate([x.ego_yaw_rate_radps for x in inputs])[:, None], origins)[:, 0]
    h = yaw_from_quat(frames.kf_rotation_wxyz)
    ego_speed = np.where(own, np.hypot(vel[:, 0], vel[:, 1]), np.nan)
    ego_acc = np.where(own, acc[:, 0] * np.cos(h) + acc[:, 1] * np.sin(h), np.nan)
    return ego_speed, ego_acc, np.where(own, yaw_rate, np.nan)


def as_offsets(points: Granularities, valid: Masks, nearest_raw: dict[str, tuple[F64, B]],
               cfg: GTConfig) -> tuple[Granularities, Masks]:
    """Step 8 (``as_offsets``): per-step offsets instead of positions: temporal and arc granularities as
    p_0 - origin, p_i - p_(i-1) (0 where invalid); nearest ones as the official code's offsets (masks included).
    Returns new dicts; the inputs are not changed."""
    points, valid = dict(points), dict(valid)
    for spec in cfg.temporal:
        points[spec.name] = step_offsets(points[spec.name], valid[spec.name])
    for sspec in cfg.spatial:
        if cfg.spatial_mode == "nearest":
            points[sspec.name], valid[sspec.name] = official_nearest_offsets(
                *nearest_raw[sspec.name], cfg.nearest_min_offset_m)
        else:
            points[sspec.name] = step_offsets(points[sspec.name], valid[sspec.name])
    return points, valid
