"""The supervision arrays of one keyframe, in its ego frame (x forward, y left, z up), metres, radians, m/s:
boxes with labels and track ids (filtered), agent futures, planning waypoints, command, ego status, target."""

from __future__ import annotations

import weakref
from typing import Any

import numpy as np
from numpy.typing import NDArray

from hipad_data.clip import Clip
from hipad_data.geometry import quat_to_matrix
from hipad_data.loader.augment import BevAug
from hipad_data.loader.config import LoaderConfig
from hipad_data.loader.gt_source import ClipGT

F64 = NDArray[np.float64]
#: Bench2Drive / CARLA RoadOption commands 1..6, in the order of the 6-way one-hot (a negative or unknown
#: command is LANEFOLLOW, as HiP-AD's pipeline maps it).
B2D_COMMANDS = ("LEFT", "RIGHT", "STRAIGHT", "LANEFOLLOW", "CHANGELANELEFT", "CHANGELANERIGHT")
NUSCENES_COMMANDS = ("left", "right", "straight")
#: Keyframe extras that hold the steering angle, by preference (nuScenes CAN in rad; Bench2Drive's [-1, 1]).
STEERING_EXTRAS = ("can_steering_rad", "steer")

_TRACK_CODES: weakref.WeakKeyDictionary[Any, NDArray[np.int64]] = weakref.WeakKeyDictionary()


def track_codes(clip: Clip) -> NDArray[np.int64]:
    """(M,) int64 track id of every box of ``clip``: the rank of its ``track_id`` string among the clip's sorted
    unique ids (stable within a clip, computed once per clip object)."""
    codes = _TRACK_CODES.get(clip.agents)
    if codes is None:
        _, inv = np.unique(clip.agents.track_id, return_inverse=True)
        codes = inv.astype(np.int64)
        _TRACK_CODES[clip.agents] = codes
    return codes


def ego_from_world_at(clip: Clip, frame_index: int) -> F64:
    """(4, 4) the keyframe's ego <- world."""
    kf = clip.keyframes
    r = quat_to_matrix(kf.ego_rotation_wxyz[frame_index])
    m = np.eye(4)
    m[:3, :3] = r.T
    m[:3, 3] = -r.T @ kf.ego_translation_m[frame_index]
    return m


def _in_range(xy: F64, box_range: float | tuple[float, float, float, float]) -> NDArray[np.bool_]:
    if isinstance(box_range, (int, float)):
        return np.asarray(np.hypot(xy[:, 0], xy[:, 1]) <= box_range)
    x0, y0, x1, y1 = box_range
    return np.asarray((xy[:, 0] >= x0) & (xy[:, 0] <= x1) & (xy[:, 1] >= y0) & (xy[:, 1] <= y1))


def box_targets(clip: Clip, frame_index: int, gt: ClipGT, cfg: LoaderConfig, ego_from_world: F64,
                bev: BevAug) -> dict[str, NDArray[Any]]:
    """``gt_boxes`` (N, 9) float32 ``x, y, z, length, width, height, yaw, vx, vy`` (unknown velocity: 0),
    ``gt_labels`` (N,) int64 into ``cfg.classes``, ``gt_track_ids`` (N,) int64, ``gt_agent_future`` (N, steps, 2)
    float32 offsets from the box's current centre (0 where invalid), ``gt_agent_future_valid`` (N, steps).
    Filters, in order: class in ``cfg.classes``, ``num_lidar_pts + num_radar_pts >= cfg.min_points`` (unknown
    counts kept), then the range in the (BEV-augmented) ego frame, as mmdet3d filters after its rotation."""
    a = clip.agents
    sl = clip.agents_at(frame_index)
    classes = cfg.classes
    cat = a.category[sl]
    label = np.full(len(cat), -1, np.int64)
    for i, name in enumerate(classes):
        label[cat == name] = i
    lid, rad = a.num_lidar_pts[sl].astype(np.int64), a.num_radar_pts[sl].astype(np.int64)
    known = (lid >= 0) | (rad >= 0)
    pts = np.maximum(lid, 0) + np.maximum(rad, 0)
    keep = (label >= 0) & (~known | (pts >= cfg.min_points))
    rows = np.arange(sl.start, sl.stop)[keep]
    r = ego_from_world[:3, :3]
    centre = a.center_m[rows] @ r.T + ego_from_world[:3, 3]
    heading = quat_to_matrix(a.rotation_wxyz[rows])[:, :, 0] @ r.T
    yaw = np.arctan2(heading[:, 1], heading[:, 0])
    v = np.nan_to_num(a.velocity_mps[rows], nan=0.0) @ r[:2, :2].T
    size = a.size_m[rows].copy()
    fut_valid = gt.future_valid[rows]
    fut = np.where(fut_valid[..., None], gt.future_m[rows] - gt.current_m[rows][:, None, :], 0.0)
    if not bev.identity:
        centre = centre.copy()
        centre[:, :2] = bev.apply_xy(centre[:, :2])
        centre[:, 2] *= bev.scale
        size *= bev.scale
        yaw = yaw + bev.rot_rad
        v = bev.apply_xy(v)
        fut = bev.apply_xy(fut)
    yaw = (yaw + np.pi) % (2 * np.pi) - np.pi
    inside = _in_range(centre[:, :2], cfg.box_range_m)
    boxes = np.concatenate([centre, size, yaw[:, None], v], axis=1)[inside]
    return {"gt_boxes": boxes.astype(np.float32), "gt_labels": label[keep][inside],
            "gt_track_ids": track_codes(clip)[rows][inside],
            "gt_agent_future": fut[inside].astype(np.float32), "gt_agent_future_valid": fut_valid[inside]}


def planning_targets(clip: Clip, frame_index: int, gt: ClipGT, cfg: LoaderConfig, ego_from_world: F64,
                     bev: BevAug) -> dict[str, NDArray[Any]]:
    """``plan_<name>`` (n, 2) float32 ego-frame positions and ``plan_<name>_valid`` (n,) for every GT
    granularity, ``style_label`` (), ``command`` (3 or 6,) float32 one-hot, ``ego_status`` (4,) float32 speed
    (m/s), longitudinal acceleration (m/s^2), yaw rate (rad/s), steering (source units) with
    ``ego_status_valid`` (4,) (0 where invalid), and, where the clip has Bench2Drive's near target,
    ``target_point`` (2,) float32 ego frame (metres) and ``target_valid`` ()."""
    k = frame_index
    out: dict[str, NDArray[Any]] = {}
    for name in gt.names:
        p = gt.points[name][k]
        valid = gt.valid[name][k]
        if not bev.identity:
            p = bev.apply_xy(p)
        out[f"plan_{name}"] = np.where(valid[:, None], p, 0.0).astype(np.float32)
        out[f"plan_{name}_valid"] = valid.copy()
    out["style_label"] = np.asarray(gt.style_label[k], np.int64)
    if cfg.n_commands == 3:
        cmd = np.zeros(3, np.float32)
        c = str(gt.command[k])
        cmd[NUSCENES_COMMANDS.index(c) if c in NUSCENES_COMMANDS else 2] = 1.0
    else:
        cmd = np.zeros(6, np.float32)
        s = int(gt.source_command[k])
        cmd[s - 1 if 1 <= s <= 6 else 3] = 1.0
    out["command"] = cmd
    steer = np.nan
    for key in STEERING_EXTRAS:
        if key in clip.keyframes.extra:
            steer = float(clip.keyframes.extra[key][k])
            break
    status = np.array([gt.ego_speed_mps[k], gt.ego_accel_mps2[k], gt.ego_yaw_rate_radps[k], steer], np.float64)
    ok = np.isfinite(status)
    out["ego_status"] = np.where(ok, status, 0.0).astype(np.float32)
    out["ego_status_valid"] = ok
    target = clip.keyframes.extra.get("target_near_xy")
    if target is not None:
        t = np.asarray(target[k], np.float64)
        z = clip.keyframes.ego_translation_m[k, 2]
        xy = (ego_from_world[:3, :3] @ np.array([t[0], t[1], z]) + ego_from_world[:3, 3])[:2]
        valid = bool(np.isfinite(xy).all())
        if not bev.identity:
            xy = bev.apply_xy(xy)
        out["target_point"] = np.where(valid, xy, 0.0).astype(np.float32)
        out["target_valid"] = np.asarray(valid)
    return out
