"""Ground truth of a batch of clips: every granularity, style, command and ego state per keyframe, and agent
futures, computed in one vectorised pass over all the clips' keyframes.

:func:`batch_ground_truth` runs the named steps of ``gt.batch_steps`` in order (time axis, frames, temporal,
spatial, style, command, ego state, offsets) and ``gt.agent_futures``. All outputs are in the frame of each
keyframe: the ego frame (x forward, y left) by default, or the LIDAR_TOP frame (x right, y forward) of the
LIDAR_TOP origin's trajectory with ``frame = "lidar"`` or a preset.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from hipad_data._arrow_numpy import arrow_numbers, arrow_strings
from hipad_data.clip import Clip
from hipad_data.gt.agent_futures import agent_futures, concat_strings
from hipad_data.gt.batch_steps import (
    as_offsets,
    driving_style,
    ego_from_frame,
    ego_state,
    keyframe_frames,
    planning_command,
    spatial_points,
    temporal_points,
    time_axis,
)
from hipad_data.gt.config import GTConfig
from hipad_data.gt.inputs import GTBatch, GTInput

__all__ = ["GTBatch", "GTInput", "batch_ground_truth", "clip_ground_truth"]


def clip_ground_truth(clip: Clip, cfg: GTConfig) -> GTBatch:
    """The ground truth of one clip (K keyframes -> K rows; see :func:`batch_ground_truth`)."""
    return batch_ground_truth([GTInput.from_clip(clip)], cfg)


def _empty_batch(cfg: GTConfig) -> GTBatch:
    sizes = {s.name: s.n for s in cfg.temporal} | {s.name: s.n for s in cfg.spatial}
    z = np.zeros(0)
    none = arrow_strings([])
    agents = agent_futures([], np.zeros((0, 4, 4)), np.zeros(0, np.int64), np.zeros(0, np.int64),
                           np.zeros(0, np.int64), none, cfg)
    return GTBatch(none, np.zeros(0, np.int32), none, np.zeros(0, np.int64),
                   {k: np.zeros((0, n, 2)) for k, n in sizes.items()},
                   {k: np.zeros((0, n), bool) for k, n in sizes.items()}, np.zeros(0, np.int64), z,
                   np.zeros((0, len(cfg.style_bins_mps) * len(cfg.temporal)), bool), np.zeros(0, dtype=str),
                   np.zeros(0, np.int64), z, z, z, agents)


def batch_ground_truth(inputs: Sequence[GTInput], cfg: GTConfig, *, with_agents: bool = True) -> GTBatch:
    """The ground truth of every keyframe of ``inputs`` (C clips, K keyframes in all), as configured by ``cfg``.

    Per keyframe, in its own frame (``cfg.effective_frame``; ego: x forward, y left; lidar: LIDAR_TOP, x right,
    y forward), metres: every temporal granularity ((K, n, 2) positions at fixed times ahead, by timestamp) and
    spatial one ((K, n, 2) points at fixed distances along the future path), with (K, n) masks, as positions or
    (``as_offsets``) per-step offsets; the driving style (speed in m/s, bin, one-hot), the command, the ego speed
    (m/s), longitudinal acceleration (m/s^2) and yaw rate (rad/s). With ``with_agents``, every box's future
    centre ((M, steps, 2) metres) in the frame of its keyframe. No input: an empty batch with the right shapes.
    Raises ``HipadInputError`` for the lidar frame on a clip without a LIDAR_TOP calibration, or a clip that spans
    2^41 ns (about 36 minutes) or more.
    """
    if not inputs or sum(len(x.kf_timestamp_ns) for x in inputs) == 0:
        return _empty_batch(cfg)
    ego_from_out = ego_from_frame(inputs, cfg)
    axis = time_axis(inputs)
    frames = keyframe_frames(inputs, axis, ego_from_out, cfg)
    temporal, temporal_ok = temporal_points(axis, frames, cfg)
    spatial, spatial_ok, nearest_raw = spatial_points(axis, frames, cfg)
    points, valid = {**temporal, **spatial}, {**temporal_ok, **spatial_ok}
    label, speed, active = driving_style(points, valid, cfg)
    command = planning_command(points, valid, cfg)
    ego_speed, ego_acc, yaw_rate = ego_state(inputs, axis, frames)
    if cfg.as_offsets:
        points, valid = as_offsets(points, valid, nearest_raw, cfg)

    source_command = np.concatenate([np.asarray(x.source_command, np.int64) if x.source_command is not None
                                     else np.full(len(x.kf_timestamp_ns), -1, np.int64) for x in inputs])
    clip_ids = arrow_strings([x.clip_id for x in inputs])
    frame_index = np.concatenate([np.arange(n, dtype=np.int32) for n in axis.n_kf])
    kf_clip = axis.clip_of_kf
    return GTBatch(clip_ids.take(arrow_numbers(kf_clip)), frame_index, concat_strings([x.kf_token for x in inputs]),
                   axis.origin_ns - axis.slot_ns[kf_clip] + axis.base_ns[kf_clip], points, valid, label, speed,
                   active, command, source_command, ego_speed, ego_acc, yaw_rate,
                   agent_futures(inputs if with_agents else [], frames.frame_from_world, axis.n_kf, axis.base_ns,
                                 axis.slot_ns, clip_ids, cfg))
