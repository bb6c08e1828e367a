"""Ground truth of a batch of clips: every granularity, style, command and ego state per keyframe, and agent
futures, computed in one vectorised pass over all the clips' keyframes.

Clips are laid end to end on one time axis (each shifted to its own ``CLIP_STRIDE_NS`` slot), so the gap between
two clips is longer than any ``max_gap_s`` and no waypoint, path or agent future can cross from one clip into the
next. All outputs are in the frame of each keyframe: the ego frame (x forward, y left) by default, or the
LIDAR_TOP frame (x right, y forward) of the LIDAR_TOP origin's trajectory with ``frame = "lidar"`` or a preset.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
from numpy.typing import NDArray

from hipad_data._arrow_numpy import arrow_numbers, arrow_strings, buffer_values
from hipad_data.clip import Clip
from hipad_data.errors import HipadInputError
from hipad_data.geometry import invert_rigid, matrix_from_pose, quat_to_matrix, yaw_from_quat
from hipad_data.gt.config import GTConfig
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
#: Each clip gets its own slot on the shared time axis; a clip may span at most 2^41 ns (about 36 minutes).
CLIP_STRIDE_NS = 1 << 44
#: The reference converters' ego future (``--preset``): 6 points 0.5 s apart (their "next 6 keyframes" at 2 Hz).
PRESET_STEP_S = 0.5
PRESET_STEPS = 6


@dataclass(frozen=True)
class GTInput:
    """The arrays of one clip that the ground truth needs (from a Clip, or straight from a cache file)."""

    clip_id: str
    kf_t: I64  # (K,)
    kf_token: Any  # (K,) numpy str or Arrow string array
    kf_trans: F64  # (K, 3) world_from_ego
    kf_rot: F64  # (K, 4)
    ego_t: I64  # (T,)
    ego_trans: F64
    ego_rot: F64
    ego_vel: F64  # (T, 3)
    ego_acc: F64
    ego_yaw_rate: F64  # (T,)
    ego_from_lidar: F64 | None
    agent_frame: NDArray[np.int32]  # (M,)
    agent_track: Any  # (M,) numpy str or Arrow string array
    agent_category: Any
    agent_center: F64  # (M, 3)
    source_command: NDArray[np.int64] | None = None  # (K,) the source's own command (Bench2Drive), else None

    @classmethod
    def from_clip(cls, clip: Clip) -> GTInput:
        k, e, a = clip.keyframes, clip.ego, clip.agents
        return cls(clip.clip_id, k.timestamp_ns, k.token, k.ego_translation_m, k.ego_rotation_wxyz, e.timestamp_ns,
                   e.translation_m, e.rotation_wxyz, e.velocity_mps, e.acceleration_mps2, e.yaw_rate_radps,
                   clip.ego_from_lidar, a.frame_index, a.track_id, a.category, a.center_m,
                   k.extra.get("command_near"))

    #: The cache columns ``from_columns`` needs (see ``hipad_data.cache.clip_file.read_columns``).
    COLUMNS = ("keyframes.timestamp_ns", "keyframes.token", "keyframes.ego_translation_m",
               "keyframes.ego_rotation_wxyz", "ego.timestamp_ns", "ego.translation_m", "ego.rotation_wxyz",
               "ego.velocity_mps", "ego.acceleration_mps2", "ego.yaw_rate_radps", "calibration.ego_from_lidar")
    AGENT_COLUMNS = ("agents.frame_index", "agents.track_id", "agents.category", "agents.center_m")
    OPTIONAL_COLUMNS = ("keyframes.extra.command_near",)

    @classmethod
    def from_columns(cls, cols: dict[str, Any], header: dict[str, Any]) -> GTInput:
        c = cols
        if "agents.frame_index" not in c:  # planning ground truth only
            c = {**c, "agents.frame_index": np.zeros(0, np.int32), "agents.track_id": arrow_strings([]),
                 "agents.category": arrow_strings([]), "agents.center_m": np.zeros((0, 3))}
        calib = c["calibration.ego_from_lidar"]
        return cls(header["clip_id"], c["keyframes.timestamp_ns"], c["keyframes.token"],
                   c["keyframes.ego_translation_m"], c["keyframes.ego_rotation_wxyz"], c["ego.timestamp_ns"],
                   c["ego.translation_m"], c["ego.rotation_wxyz"], c["ego.velocity_mps"], c["ego.acceleration_mps2"],
                   c["ego.yaw_rate_radps"], calib[0] if len(calib) else None, c["agents.frame_index"],
                   c["agents.track_id"], c["agents.category"], c["agents.center_m"],
                   c.get("keyframes.extra.command_near"))


@dataclass(frozen=True)
class GTBatch:
    """Per keyframe (all clips of the batch, in order): ``points[name]`` (K, n, 2), ``valid[name]`` (K, n) and
    context columns; ``agents`` holds one row per box (see ``_agent_futures``)."""

    clip_id: pa.Array  # (K,) string
    frame_index: NDArray[np.int32]
    token: Any
    timestamp_ns: I64
    points: dict[str, F64]
    valid: dict[str, NDArray[np.bool_]]
    style_label: I64
    style_speed_mps: F64
    style_active: NDArray[np.bool_]  # (K, n_bins * n_temporal): bin-major, temporal granularities in order
    command: NDArray[np.str_]
    source_command: NDArray[np.int64]  # the source's own command (Bench2Drive RoadOption), -1 where none
    ego_speed_mps: F64
    ego_accel_mps2: F64
    ego_yaw_rate_radps: F64
    agents: dict[str, Any]


def clip_ground_truth(clip: Clip, cfg: GTConfig) -> GTBatch:
    """The ground truth of one clip (the array API on a single clip)."""
    return batch_ground_truth([GTInput.from_clip(clip)], cfg)


def _to_frame(frame_from_world: F64, pts: F64) -> F64:
    """(K, 4, 4) transforms applied to (K, n, 3) world points -> (K, n, 2): x and y only, written out
    (einsum is several times slower for 3 x 3 matrices)."""
    m = frame_from_world[:, None]
    x, y, z = pts[..., 0], pts[..., 1], pts[..., 2]
    out = np.empty((*pts.shape[:-1], 2))
    out[..., 0] = m[..., 0, 0] * x + m[..., 0, 1] * y + m[..., 0, 2] * z + m[..., 0, 3]
    out[..., 1] = m[..., 1, 0] * x + m[..., 1, 1] * y + m[..., 1, 2] * z + m[..., 1, 3]
    return out


def _concat_strings(parts: Sequence[Any]) -> pa.Array:
    arrays = [p if isinstance(p, pa.Array) else arrow_strings(p) for p in parts]
    return pa.concat_arrays(arrays) if arrays else arrow_strings([])


def _empty_batch(cfg: GTConfig) -> GTBatch:
    sizes = {s.name: s.n for s in cfg.temporal} | {s.name: s.n for s in cfg.spatial}
    z = np.zeros(0)
    none = arrow_strings([])
    agents = _agent_futures([], np.zeros((0, 4, 4)), np.zeros(0, np.int64), np.zeros(0, np.int64),
                            np.zeros(0, np.int64), none, cfg)
    return GTBatch(none, np.zeros(0, np.int32), none, np.zeros(0, np.int64),
                   {k: np.zeros((0, n, 2)) for k, n in sizes.items()},
                   {k: np.zeros((0, n), bool) for k, n in sizes.items()}, np.zeros(0, np.int64), z,
                   np.zeros((0, len(cfg.style_bins_mps) * len(cfg.temporal)), bool), np.zeros(0, dtype=str),
                   np.zeros(0, np.int64), z, z, z, agents)


def batch_ground_truth(inputs: Sequence[GTInput], cfg: GTConfig, *, with_agents: bool = True) -> GTBatch:
    if not inputs or sum(len(x.kf_t) for x in inputs) == 0:
        return _empty_batch(cfg)
    frame = cfg.effective_frame
    n_kf = np.array([len(x.kf_t) for x in inputs], np.int64)
    n_ego = np.array([len(x.ego_t) for x in inputs], np.int64)
    eye = np.eye(4)
    ego_from_frame_c: list[F64] = []
    for x in inputs:
        if frame == "lidar" and x.ego_from_lidar is None:
            raise HipadInputError("the lidar frame needs a LIDAR_TOP calibration, which this clip lacks",
                                  record=x.clip_id, field="ego_from_lidar")
        ego_from_frame_c.append(x.ego_from_lidar if frame == "lidar" and x.ego_from_lidar is not None else eye)
    ego_from_frame = np.stack(ego_from_frame_c) if inputs else np.zeros((0, 4, 4))
    clip_of_kf = np.repeat(np.arange(len(inputs)), n_kf)
    clip_of_ego = np.repeat(np.arange(len(inputs)), n_ego)
    # Shift every clip into its own slot on one time axis.
    base = np.array([x.ego_t[0] if len(x.ego_t) else (x.kf_t[0] if len(x.kf_t) else 0) for x in inputs], np.int64)
    for x, b in zip(inputs, base, strict=True):
        span = max(int(x.ego_t[-1] - b) if len(x.ego_t) else 0, int(x.kf_t[-1] - b) if len(x.kf_t) else 0)
        if span >= (1 << 41) or (len(x.kf_t) and x.kf_t[0] < b - (1 << 40)):
            raise HipadInputError("clip spans too long a time for ground truth", record=x.clip_id, field="timestamp")
    slot = np.arange(len(inputs), dtype=np.int64) * CLIP_STRIDE_NS + CLIP_STRIDE_NS // 4
    cat = np.concatenate
    t = cat([x.ego_t - b + s for x, b, s in zip(inputs, base, slot, strict=True)]) if inputs else np.zeros(0, np.int64)
    origins = cat([x.kf_t - b + s for x, b, s in zip(inputs, base, slot, strict=True)]) if inputs else np.zeros(
        0, np.int64)
    ego_trans = cat([x.ego_trans for x in inputs]) if inputs else np.zeros((0, 3))
    ego_rot = cat([x.ego_rot for x in inputs]) if inputs else np.zeros((0, 4))
    kf_trans = cat([x.kf_trans for x in inputs]) if inputs else np.zeros((0, 3))
    kf_rot = cat([x.kf_rot for x in inputs]) if inputs else np.zeros((0, 4))
    k_count = len(origins)
    # Keyframes before their own clip's first pose have no track to sample.
    clip_t0 = np.where(n_ego > 0, slot, np.iinfo(np.int64).max)
    own = origins >= clip_t0[clip_of_kf] if k_count else np.zeros(0, bool)

    world_from_frame = matrix_from_pose(kf_trans, kf_rot) @ ego_from_frame[clip_of_kf]
    frame_from_world = invert_rigid(world_from_frame)
    if frame == "lidar" and len(t):
        offset = ego_from_frame[clip_of_ego, :3, 3]
        ref = ego_trans + np.einsum("tij,tj->ti", quat_to_matrix(ego_rot), offset)
    else:
        ref = ego_trans
    heading = yaw_from_quat(ego_rot) if len(t) else np.zeros(0)
    points: dict[str, F64] = {}
    valid: dict[str, NDArray[np.bool_]] = {}
    for spec in cfg.temporal:
        pts, ok = temporal_waypoints(t, ref, origins, np.asarray(spec.offsets_s), cfg.max_gap_s)
        ok &= own[:, None]
        xy = _to_frame(frame_from_world, pts)
        xy[~ok] = 0.0
        points[spec.name], valid[spec.name] = xy, ok
    if cfg.preset:
        offsets = PRESET_STEP_S * np.arange(1, PRESET_STEPS + 1, dtype=np.float64)
        between, between_ok = temporal_waypoints(t, ref, origins, offsets, cfg.max_gap_s)
        points["temporal_2hz"], valid["temporal_2hz"] = _reference_converter_future(
            world_from_frame, frame_from_world, origins, clip_of_kf, n_kf, _to_frame(frame_from_world, between),
            between_ok & own[:, None])

    nearest_raw: dict[str, tuple[F64, NDArray[np.bool_]]] = {}
    for sspec in cfg.spatial:
        if cfg.spatial_mode == "arc":
            pts, ok = spatial_waypoints_arc(t, ref, heading, origins, sspec.spacing_m, sspec.n, cfg.max_gap_s)
            ok &= own[:, None]
            xy = _to_frame(frame_from_world, pts)
        else:
            raw, ok = _nearest(t, ref, origins, frame_from_world, clip_of_kf, clip_of_ego, sspec, cfg)
            nearest_raw[sspec.name] = (raw.copy(), ok.copy())
            _, ok = official_nearest_offsets(raw, ok, cfg.nearest_min_offset_m)
            xy = raw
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
    if cfg.preset:  # the converters take the repeated last point, which the preset positions hold
        cmd_ok = np.ones_like(cmd_ok)
    lateral_axis, lateral_sign = (0, -1.0) if frame == "lidar" else (1, 1.0)
    command = driving_command(cmd_pts, cmd_ok, lateral_axis, lateral_sign, cfg.command_lateral_m)

    if len(t):
        vel = interpolate(t, cat([x.ego_vel for x in inputs]), origins)
        acc = interpolate(t, cat([x.ego_acc for x in inputs]), origins)
        yaw_rate = interpolate(t, cat([x.ego_yaw_rate for x in inputs])[:, None], origins)[:, 0]
        h = yaw_from_quat(kf_rot)
        ego_speed = np.where(own, np.hypot(vel[:, 0], vel[:, 1]), np.nan)
        ego_acc = np.where(own, acc[:, 0] * np.cos(h) + acc[:, 1] * np.sin(h), np.nan)
        yaw_rate = np.where(own, yaw_rate, np.nan)
    else:
        ego_speed = ego_acc = yaw_rate = np.full(k_count, np.nan)

    if cfg.as_offsets:
        for spec in cfg.temporal:
            points[spec.name] = step_offsets(points[spec.name], valid[spec.name])
        for sspec in cfg.spatial:
            if cfg.spatial_mode == "nearest":
                points[sspec.name], valid[sspec.name] = official_nearest_offsets(
                    *nearest_raw[sspec.name], cfg.nearest_min_offset_m)
            else:
                points[sspec.name] = step_offsets(points[sspec.name], valid[sspec.name])

    source_command = cat([np.asarray(x.source_command, np.int64) if x.source_command is not None
                          else np.full(len(x.kf_t), -1, np.int64) for x in inputs])
    clip_ids = arrow_strings([x.clip_id for x in inputs])
    frame_index = cat([np.arange(n, dtype=np.int32) for n in n_kf]) if inputs else np.zeros(0, np.int32)
    return GTBatch(clip_ids.take(arrow_numbers(clip_of_kf)), frame_index,
                   _concat_strings([x.kf_token for x in inputs]), origins - slot[clip_of_kf] + base[clip_of_kf],
                   points, valid, label, speed, active, command, source_command, ego_speed, ego_acc, yaw_rate,
                   _agent_futures(inputs if with_agents else [], frame_from_world, n_kf, base, slot, clip_ids, cfg))


def _nearest(t: I64, ref: F64, origins: I64, frame_from_world: F64, clip_of_kf: I64, clip_of_ego: I64,
             sspec: Any, cfg: GTConfig) -> tuple[F64, NDArray[np.bool_]]:
    """The official rule looks at every future pose of the clip: one (K_clip, T_clip) problem per clip."""
    dists = sspec.spacing_m * np.arange(1, sspec.n + 1, dtype=np.float64)
    pts = np.zeros((len(origins), sspec.n, 2))
    ok = np.zeros((len(origins), sspec.n), bool)
    for c in np.unique(clip_of_kf):
        ks = np.nonzero(clip_of_kf == c)[0]
        ts = np.nonzero(clip_of_ego == c)[0]
        in_frame = _to_frame(frame_from_world[ks], np.broadcast_to(ref[ts], (len(ks), len(ts), 3)))
        p, v, _ = spatial_waypoints_nearest(t[ts], in_frame, origins[ks], dists, cfg.nearest_tolerance)
        pts[ks], ok[ks] = p, v
    return pts, ok


def _reference_converter_future(world_from_frame: F64, frame_from_world: F64, origins: I64, clip_of_kf: I64,
                                n_kf: I64, between: F64,
                                between_ok: NDArray[np.bool_]) -> tuple[F64, NDArray[np.bool_]]:
    """SparseDrive / VAD / UniAD ``gt_ego_fut_trajs`` as positions in the current LIDAR_TOP frame, chosen by time.

    The converters take the LIDAR_TOP origin of the next 6 samples by index, which is 0.5 s apart only at nuScenes'
    2 Hz (on a 10 Hz clip index k + 6 is 0.6 s ahead, not 3 s). Here step j is the keyframe within
    ``KEYFRAME_TOLERANCE_S`` of t_k + 0.5 (j + 1) s: the next keyframe on nuScenes (the same points as the
    converters), every 5th frame at 10 Hz (as HiP-AD's own Bench2Drive GT). Without such a keyframe the point is the
    LIDAR_TOP origin interpolated along the ego track (``between``, ``between_ok``). Past the clip's last keyframe,
    or from the first step that has neither, the last valid point repeats (the current origin when none is valid)
    with mask 0, as the converters do past the scene's end.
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
    at_kf = _to_frame(frame_from_world, world_from_frame[np.where(found, kf, 0), :3, 3])
    pts = np.where(found[..., None], at_kf, between)
    current = _to_frame(frame_from_world, world_from_frame[:, None, :3, 3])[:, 0]
    n_ok = ok.sum(axis=1)
    held = np.where((n_ok > 0)[:, None], pts[np.arange(k_count), np.maximum(n_ok - 1, 0)], current)
    return np.where(ok[..., None], pts, held[:, None]), ok


def _agent_futures(inputs: Sequence[GTInput], frame_from_world: F64, n_kf: I64, base: I64, slot: I64,
                   clip_ids: pa.Array, cfg: GTConfig) -> dict[str, Any]:
    """Each box's future centre at +1/hz ... +steps/hz seconds, interpolated by timestamp along its track (gaps
    over ``agent_max_gap_s`` are invalid), in the frame of the box's keyframe. Always positions: the masks of
    occluded steps are not a prefix, so per-step offsets would be ambiguous."""
    steps = cfg.agent_future_steps
    n_ag = np.array([len(x.agent_frame) for x in inputs], np.int64)
    m = int(n_ag.sum())
    kf_start = np.concatenate([[0], np.cumsum(n_kf)[:-1]]) if len(n_kf) else np.zeros(0, np.int64)
    empty = {"clip_id": arrow_strings([]), "frame_index": np.zeros(0, np.int32),
             "token": arrow_strings([]), "track_id": arrow_strings([]),
             "category": arrow_strings([]), "future": np.zeros((0, steps, 2)),
             "valid": np.zeros((0, steps), bool), "current": np.zeros((0, 2))}
    if m == 0:
        return empty
    clip_of_ag = np.repeat(np.arange(len(inputs)), n_ag)
    frame_local = np.concatenate([np.asarray(x.agent_frame, np.int64) for x in inputs])
    kf_global = kf_start[clip_of_ag] + frame_local
    kf_t = np.concatenate([x.kf_t - b + s for x, b, s in zip(inputs, base, slot, strict=True)])
    t_obs = kf_t[kf_global]
    tracks = _concat_strings([x.agent_track for x in inputs])
    # Track codes, unique per clip: dictionary-encode each clip's ids in Arrow, offset by the previous clips'.
    codes, offset = [], 0
    for x in inputs:
        enc = pc.dictionary_encode(x.agent_track if isinstance(x.agent_track, pa.Array)
                                   else arrow_strings(x.agent_track))
        codes.append(buffer_values(enc.indices).astype(np.int64) + offset)
        offset += len(enc.dictionary)
    code = np.concatenate(codes)
    center = np.concatenate([x.agent_center for x in inputs])
    order = np.lexsort((t_obs, code))
    code_s, t_s, c_s = code[order], t_obs[order], center[order]
    dt = np.round(np.arange(1, steps + 1) / cfg.agent_future_hz * 1e9).astype(np.int64)
    q = t_obs[:, None] + dt[None, :]
    # Within a track the observation times are sorted: find the last one at or before q.
    track_start = np.searchsorted(code_s, code, side="left")
    track_end = np.searchsorted(code_s, code, side="right")
    # One sortable int64 key per (track, time): tracks are clip-local, so times relative to the clip's slot fit
    # in 42 bits and codes in the other 21 (a batch holds far fewer than 2 million tracks).
    if offset >= 1 << 20:
        raise HipadInputError("too many tracks in one ground-truth batch", field="agents.track_id")
    rel_s = t_s - slot[clip_of_ag[order]]
    rel_q = q - slot[clip_of_ag][:, None]
    key_s = (code_s << 42) + rel_s
    q_key = (code[:, None] << 42) + rel_q
    lo = np.searchsorted(key_s, q_key, side="right") - 1
    hi = lo + 1
    in_lo = lo >= track_start[:, None]
    in_hi = hi < track_end[:, None]
    lo_c, hi_c = np.clip(lo, 0, m - 1), np.clip(hi, 0, m - 1)
    exact = in_lo & (t_s[lo_c] == q)
    gap_ok = (t_s[hi_c] - t_s[lo_c]) <= round(cfg.agent_max_gap_s * 1e9)
    ok = exact | (in_lo & in_hi & gap_ok)
    span = np.maximum(t_s[hi_c] - t_s[lo_c], 1).astype(np.float64)
    frac = np.where(exact, 0.0, np.clip((q - t_s[lo_c]) / span, 0.0, 1.0))
    pos = c_s[lo_c] + frac[..., None] * (c_s[hi_c] - c_s[lo_c])
    ff = frame_from_world[kf_global]
    fut = _to_frame(ff, pos)
    fut[~ok] = 0.0
    cur = _to_frame(ff, center[:, None, :])[:, 0]
    tokens = _concat_strings([x.kf_token for x in inputs])
    return {"clip_id": clip_ids.take(arrow_numbers(clip_of_ag)), "frame_index": frame_local.astype(np.int32),
            "token": tokens.take(arrow_numbers(kf_global)), "track_id": tracks,
            "category": _concat_strings([x.agent_category for x in inputs]), "future": fut, "valid": ok,
            "current": cur}
