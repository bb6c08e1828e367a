"""Detection boxes from a cache (GT) and from predictions, and the devkit's filters (range, points, bike racks).

Classes are indexed by name through ``CLASS_INDEX`` (never by the position of a key in the config), and class
ranges are looked up by name.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from hipad_data.categories import DETECTION_CLASSES
from hipad_data.clip import Clip
from hipad_data.geometry import quat_normalize, quat_to_matrix, yaw_from_quat
from hipad_data.metrics.detection.config import ATTRIBUTE_INDEX, CLASS_INDEX, DetectionConfig
from hipad_data.metrics.detection.evaluate import DetBoxes

F64 = NDArray[np.float64]
BIKE_RACK = "static_object.bicycle_rack"
UNKNOWN_POINTS = -1  # DetBoxes.num_pts of a box whose point count is unknown (and of every prediction)
CYCLES = (CLASS_INDEX["bicycle"], CLASS_INDEX["motorcycle"])


def point_counts(num_lidar_pts: NDArray[np.integer], num_radar_pts: NDArray[np.integer]) -> NDArray[np.int64]:
    """The devkit's ``num_pts`` (lidar + radar points) of GT boxes whose counts may be unknown (negative; the
    clip model writes -1): ``UNKNOWN_POINTS`` when both counts are unknown, else the sum of the known ones.

    Why: the devkit drops a GT box only when it *has* zero points (``num_pts == 0``); a count that a source does
    not carry (MCAP and ROS logs carry none, Bench2Drive none for lights and signs) is no evidence of that, and
    reading it as 0 drops every GT box of such a clip (mAP 0). When one count is known, the source measured that
    sensor and not the other: Bench2Drive gives CARLA's lidar count and has no radar, so its lidar count alone
    decides, as lidar + radar decides on nuScenes (a Bench2Drive box with 0 lidar points is dropped, as a nuScenes
    box with no lidar and no radar point is). Reading a known 0 plus an unknown as unknown instead would keep
    every unseen Bench2Drive box."""
    lidar = np.asarray(num_lidar_pts, np.int64)
    radar = np.asarray(num_radar_pts, np.int64)
    total = np.maximum(lidar, 0) + np.maximum(radar, 0)
    return np.where((lidar >= 0) | (radar >= 0), total, UNKNOWN_POINTS)


@dataclass(frozen=True)
class EvalScene:
    """What filtering needs besides the boxes: per sample the LIDAR_TOP ego position, and the bike racks."""

    tokens: list[str]  # (S,) sample tokens, in evaluation order
    ego_xy: F64  # (S, 2)
    rack_sample: NDArray[np.int64]  # (R,)
    rack_center: F64  # (R, 3)
    rack_wlh: F64  # (R, 3)
    rack_rotation: F64  # (R, 3, 3)


def gt_from_clips(clips: Sequence[Clip], cfg: DetectionConfig) -> tuple[DetBoxes, EvalScene]:
    """GT boxes of every keyframe of the clips, in clip then sample then annotation order."""
    names = CLASS_INDEX  # predictions use the same index: by name, never by the config's key order
    attrs = ATTRIBUTE_INDEX
    parts: list[DetBoxes] = []
    tokens: list[str] = []
    ego_xy, racks = [], []
    offset = 0
    for clip in clips:
        a = clip.agents
        keep = np.isin(a.category, list(names))
        cls = np.array([names[c] for c in a.category[keep]], np.int64)
        attr = np.array([attrs.get(s, -1) if s else -1 for s in a.attribute[keep]], np.int64)
        parts.append(DetBoxes(a.frame_index[keep].astype(np.int64) + offset, cls, a.center_m[keep],
                              a.size_m[keep][:, [1, 0, 2]], a.yaw_rad[keep], a.velocity_mps[keep], attr,
                              np.zeros(int(keep.sum())), point_counts(a.num_lidar_pts[keep], a.num_radar_pts[keep])))
        rack = a.source_category == BIKE_RACK
        racks.append((a.frame_index[rack].astype(np.int64) + offset, a.center_m[rack], a.size_m[rack][:, [1, 0, 2]],
                      quat_to_matrix(a.rotation_wxyz[rack]) if rack.any() else np.zeros((0, 3, 3))))
        tokens += [str(t) for t in clip.keyframes.token]
        ego_xy.append(clip.keyframes.ego_translation_m[:, :2])
        offset += clip.n_frames
    gt = concat(parts)
    scene = EvalScene(tokens, np.concatenate(ego_xy) if ego_xy else np.zeros((0, 2)),
                      np.concatenate([r[0] for r in racks]) if racks else np.zeros(0, np.int64),
                      np.concatenate([r[1] for r in racks]) if racks else np.zeros((0, 3)),
                      np.concatenate([r[2] for r in racks]) if racks else np.zeros((0, 3)),
                      np.concatenate([r[3] for r in racks]) if racks else np.zeros((0, 3, 3)))
    return gt, scene


def concat(parts: Sequence[DetBoxes]) -> DetBoxes:
    if not parts:
        z = np.zeros(0)
        zi = np.zeros(0, np.int64)
        return DetBoxes(zi, zi, np.zeros((0, 3)), np.zeros((0, 3)), z, np.zeros((0, 2)), zi, z, zi)
    return DetBoxes(*(np.concatenate([getattr(p, f) for p in parts]) for f in
                      ("sample", "cls", "translation", "size_wlh", "yaw", "velocity", "attribute", "score",
                       "num_pts")))


def yaw_of(rotation_wxyz: F64) -> F64:
    """The devkit's ``quaternion_yaw`` (heading of the rotated x axis, on the normalised quaternion)."""
    return yaw_from_quat(quat_normalize(rotation_wxyz)) if len(rotation_wxyz) else np.zeros(0)


def _in_racks(boxes: DetBoxes, scene: EvalScene) -> NDArray[np.bool_]:
    """True for boxes whose centre lies in a bike-rack box of their sample (devkit ``points_in_box``: the
    corners' edge vectors, inclusive bounds)."""
    inside = np.zeros(len(boxes), bool)
    if len(scene.rack_sample) == 0 or len(boxes) == 0:
        return inside
    local = np.array([[1, 1, 1], [1, -1, 1], [1, 1, -1], [-1, 1, 1]], np.float64)  # corners 0, 1, 3, 4
    order = np.argsort(boxes.sample, kind="stable")
    bounds = np.searchsorted(boxes.sample[order], np.stack([scene.rack_sample, scene.rack_sample + 1], 1))
    for r in range(len(scene.rack_sample)):
        on = order[bounds[r, 0]:bounds[r, 1]]
        if not len(on):
            continue
        w, length, h = scene.rack_wlh[r]
        half = local * np.array([length / 2, w / 2, h / 2])
        corners = half @ scene.rack_rotation[r].T + scene.rack_center[r]
        p1, p_y, p_z, p_x = corners[0], corners[1], corners[2], corners[3]
        i, j, k = p_x - p1, p_y - p1, p_z - p1
        v = boxes.translation[on] - p1
        iv, jv, kv = v @ i, v @ j, v @ k
        ok = (0 <= iv) & (iv <= i @ i) & (0 <= jv) & (jv <= j @ j) & (0 <= kv) & (kv <= k @ k)
        inside[on[ok]] = True
    return inside


def filter_boxes(boxes: DetBoxes, scene: EvalScene, cfg: DetectionConfig) -> DetBoxes:
    """The devkit's ``filter_eval_boxes``: the boxes that :func:`filter_mask` keeps."""
    return boxes.take(filter_mask(boxes, scene, cfg))


def filter_mask(boxes: DetBoxes, scene: EvalScene, cfg: DetectionConfig) -> NDArray[np.bool_]:
    """True for the boxes the devkit's ``filter_eval_boxes`` keeps: within the class range of the LIDAR_TOP ego
    pose (xy, strict ``<``), not known to have zero points (predictions and boxes of unknown count carry -1, which
    the devkit's ``num_pts == 0`` test keeps), no bicycle or motorcycle inside a bike rack."""
    d = boxes.translation[:, :2] - scene.ego_xy[boxes.sample]
    ego_dist = np.sqrt(d[:, 0] * d[:, 0] + d[:, 1] * d[:, 1])
    limit = np.array([cfg.class_range[n] for n in DETECTION_CLASSES], np.float64)[boxes.cls]  # by name
    keep = (ego_dist < limit) & (boxes.num_pts != 0)
    cycles = np.isin(boxes.cls, CYCLES)
    keep &= ~(cycles & _in_racks(boxes, scene))
    return np.asarray(keep, bool)
