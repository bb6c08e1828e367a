"""Ground truth of one clip: every granularity, style, command and ego state per keyframe, and agent futures.

All outputs are in the frame of each keyframe: the ego frame (x forward, y left) by default, or the LIDAR_TOP
frame (x right, y forward) of the LIDAR_TOP origin's trajectory with ``frame = "lidar"`` or a preset.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from hipad_data.clip import Clip
from hipad_data.errors import HipadInputError
from hipad_data.geometry import invert_rigid, matrix_from_pose, quat_to_matrix, yaw_from_quat
from hipad_data.gt.config import GTConfig
from hipad_data.gt.waypoints import (
    driving_command,
    interpolate,
    official_nearest_offsets,
    spatial_waypoints_arc,
    spatial_waypoints_nearest,
    step_offsets,
    style_speed,
    temporal_waypoints,
)

F64 = NDArray[np.float64]


@dataclass(frozen=True)
class ClipGT:
    """Per-keyframe arrays: ``points[name]`` (K, n, 2) and ``valid[name]`` (K, n), plus context columns."""

    clip_id: str
    token: NDArray[np.str_]
    timestamp_ns: NDArray[np.int64]
    points: dict[str, F64]
    valid: dict[str, NDArray[np.bool_]]
    style_label: NDArray[np.int64]
    style_speed_mps: F64
    style_active: NDArray[np.bool_]  # (K, n_bins * n_temporal): bin-major, temporal granularities in order
    command: NDArray[np.str_]
    ego_speed_mps: F64
    ego_accel_mps2: F64
    ego_yaw_rate_radps: F64
    agents: dict[str, Any]  # agent futures, see ``agent_futures``


def _to_frame(frame_from_world: F64, pts: F64) -> F64:
    """(K, 4, 4) transforms applied to (K, n, 3) world points -> (K, n, 3)."""
    return np.asarray(np.einsum("kij,knj->kni", frame_from_world[:, :3, :3], pts) + frame_from_world[:, None, :3, 3])


def clip_ground_truth(clip: Clip, cfg: GTConfig) -> ClipGT:
    kf, ego = clip.keyframes, clip.ego
    k_count = len(kf)
    frame = cfg.effective_frame
    if frame == "lidar" and clip.ego_from_lidar is None:
        raise HipadInputError("the lidar frame needs a LIDAR_TOP calibration, which this clip lacks",
                              record=clip.clip_id, field="ego_from_lidar")
    ego_from_frame = clip.ego_from_lidar if frame == "lidar" and clip.ego_from_lidar is not None else np.eye(4)
    world_from_ego_kf = matrix_from_pose(kf.ego_translation_m, kf.ego_rotation_wxyz)
    frame_from_world = invert_rigid(world_from_ego_kf @ ego_from_frame)
    # The tracked reference point: the ego origin, or the LIDAR_TOP origin, along the dense track.
    t = ego.timestamp_ns
    ref = ego.translation_m + (np.einsum("tij,j->ti", quat_to_matrix(ego.rotation_wxyz), ego_from_frame[:3, 3])
                               if frame == "lidar" else 0.0)
    heading = yaw_from_quat(ego.rotation_wxyz) if len(ego) else np.zeros(0)
    origins = kf.timestamp_ns
    points: dict[str, F64] = {}
    valid: dict[str, NDArray[np.bool_]] = {}

    for spec in cfg.temporal:
        pts, ok = temporal_waypoints(t, ref, origins, np.asarray(spec.offsets_s), cfg.max_gap_s)
        xy = _to_frame(frame_from_world, pts)[..., :2]
        xy[~ok] = 0.0
        points[spec.name], valid[spec.name] = xy, ok
    if cfg.preset:
        points["temporal_2hz"], valid["temporal_2hz"] = _reference_converter_future(
            world_from_ego_kf @ ego_from_frame, frame_from_world, 6)

    for sspec in cfg.spatial:
        if cfg.spatial_mode == "arc":
            pts, ok = spatial_waypoints_arc(t, ref, heading, origins, sspec.spacing_m, sspec.n, cfg.max_gap_s)
            xy = _to_frame(frame_from_world, pts)[..., :2]
        else:
            in_frame = _to_frame(frame_from_world, np.broadcast_to(ref, (k_count, *ref.shape)))[..., :2]
            dists = sspec.spacing_m * np.arange(1, sspec.n + 1, dtype=np.float64)
            xy, ok, _ = spatial_waypoints_nearest(t, in_frame, origins, dists, cfg.nearest_tolerance)
            _, ok = official_nearest_offsets(xy, ok, cfg.nearest_min_offset_m)
        xy[~ok] = 0.0
        points[sspec.name], valid[sspec.name] = xy, ok

    src = next(s for s in cfg.temporal if s.name == cfg.style_source)
    speed = style_speed(points[src.name], valid[src.name], 1.0 / src.hz, cfg.style_epsilon_s)
    label = np.clip(np.searchsorted(np.asarray(cfg.style_bins_mps), speed, side="right") - 1, 0,
                    len(cfg.style_bins_mps) - 1).astype(np.int64)
    n_t = len(cfg.temporal)
    active = np.zeros((k_count, len(cfg.style_bins_mps) * n_t), bool)
    for j in range(n_t):
        active[np.arange(k_count), label * n_t + j] = True

    cmd_pts, cmd_ok = points[cfg.command_source], valid[cfg.command_source]
    if cfg.preset:  # the converters take the repeated last point; our preset positions already repeat it
        cmd_ok = np.ones_like(cmd_ok)
    lateral_axis, lateral_sign = (0, -1.0) if frame == "lidar" else (1, 1.0)
    command = driving_command(cmd_pts, cmd_ok, lateral_axis, lateral_sign, cfg.command_lateral_m)

    if len(ego):
        vel = interpolate(t, ego.velocity_mps, origins)
        acc = interpolate(t, ego.acceleration_mps2, origins)
        yaw_rate = interpolate(t, ego.yaw_rate_radps[:, None], origins)[:, 0]
        h = yaw_from_quat(kf.ego_rotation_wxyz)
        ego_speed = np.hypot(vel[:, 0], vel[:, 1])
        ego_acc = acc[:, 0] * np.cos(h) + acc[:, 1] * np.sin(h)
    else:
        ego_speed = ego_acc = yaw_rate = np.full(k_count, np.nan)

    if cfg.as_offsets:
        for spec in cfg.temporal:
            points[spec.name] = step_offsets(points[spec.name], valid[spec.name])
        for sspec in cfg.spatial:
            if cfg.spatial_mode == "nearest":
                raw, ok, _ = spatial_waypoints_nearest(
                    t, _to_frame(frame_from_world, np.broadcast_to(ref, (k_count, *ref.shape)))[..., :2], origins,
                    sspec.spacing_m * np.arange(1, sspec.n + 1, dtype=np.float64), cfg.nearest_tolerance)
                points[sspec.name], valid[sspec.name] = official_nearest_offsets(raw, ok, cfg.nearest_min_offset_m)
            else:
                points[sspec.name] = step_offsets(points[sspec.name], valid[sspec.name])

    return ClipGT(clip.clip_id, kf.token, kf.timestamp_ns, points, valid, label, speed, active, command, ego_speed,
                  ego_acc, yaw_rate, agent_futures(clip, frame_from_world, cfg))


def _reference_converter_future(world_from_frame: F64, frame_from_world: F64, n: int) -> tuple[F64, NDArray[np.bool_]]:
    """SparseDrive / VAD / UniAD ``gt_ego_fut_trajs``: the LIDAR_TOP origin of the next n keyframes, taken by index,
    in the current LIDAR_TOP frame; past the scene's end the last point repeats with mask 0."""
    k_count = len(world_from_frame)
    idx = np.arange(k_count)[:, None] + np.arange(1, n + 1)[None, :]
    ok = idx < k_count
    origin_world = world_from_frame[:, :3, 3]
    pts = origin_world[np.minimum(idx, k_count - 1)]
    xy = _to_frame(frame_from_world, pts)[..., :2]
    return xy, ok


def agent_futures(clip: Clip, frame_from_world: F64, cfg: GTConfig) -> dict[str, Any]:
    """Each box's future centre at +1/hz ... +steps/hz seconds, interpolated by timestamp along its track (gaps
    over ``agent_max_gap_s`` are invalid), in the frame of the box's keyframe. Always positions: the masks of
    occluded steps are not a prefix, so per-step offsets would be ambiguous."""
    a = clip.agents
    m = len(a)
    steps = cfg.agent_future_steps
    if m == 0:
        return {"row": np.zeros(0, np.int64), "future": np.zeros((0, steps, 2)), "valid": np.zeros((0, steps), bool),
                "current": np.zeros((0, 2))}
    t_obs = clip.keyframes.timestamp_ns[a.frame_index]
    _, code = np.unique(a.track_id, return_inverse=True)
    t_rel = t_obs - t_obs.min()
    key = code.astype(np.int64) * (1 << 44) + t_rel
    order = np.argsort(key, kind="stable")
    key_s, code_s, t_s, c_s = key[order], code[order], t_rel[order], a.center_m[order]
    dt = np.round(np.arange(1, steps + 1) / cfg.agent_future_hz * 1e9).astype(np.int64)
    q_rel = t_rel[:, None] + dt[None, :]
    q_key = code[:, None].astype(np.int64) * (1 << 44) + q_rel
    lo = np.searchsorted(key_s, q_key, side="right") - 1
    hi = np.minimum(lo + 1, m - 1)
    same_lo = (lo >= 0) & (code_s[np.maximum(lo, 0)] == code[:, None])
    lo = np.maximum(lo, 0)
    exact = same_lo & (t_s[lo] == q_rel)
    same_hi = (code_s[hi] == code[:, None]) & (t_s[hi] > q_rel)
    gap_ok = (t_s[hi] - t_s[lo]) <= round(cfg.agent_max_gap_s * 1e9)
    ok = exact | (same_lo & same_hi & gap_ok)
    frac = np.where(exact, 0.0, (q_rel - t_s[lo]) / np.maximum(t_s[hi] - t_s[lo], 1).astype(np.float64))
    pos = c_s[lo] + np.clip(frac, 0, 1)[..., None] * (c_s[hi] - c_s[lo])
    ff = frame_from_world[a.frame_index]
    fut = (np.einsum("mij,msj->msi", ff[:, :3, :3], pos) + ff[:, None, :3, 3])[..., :2]
    fut[~ok] = 0.0
    cur = (np.einsum("mij,mj->mi", ff[:, :3, :3], a.center_m) + ff[:, :3, 3])[:, :2]
    return {"row": np.arange(m), "future": fut, "valid": ok, "current": cur}
