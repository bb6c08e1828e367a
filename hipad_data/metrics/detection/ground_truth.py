"""Detection GT from clips (:func:`gt_boxes`) and the devkit's filters (range, points, bike racks).

Classes are indexed by name through ``CLASS_INDEX`` (never by the position of a key in the config), and class
ranges are looked up by name.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from hipad_data._checks import require, require_range
from hipad_data.categories import DETECTION_CLASSES
from hipad_data.clip import Clip
from hipad_data.errors import HipadInputError
from hipad_data.geometry import quat_normalize, quat_to_matrix, yaw_from_quat
from hipad_data.metrics.detection.boxes import UNKNOWN_POINTS, DetBoxes, concat
from hipad_data.metrics.detection.config import ATTRIBUTE_INDEX, CLASS_INDEX, DetectionConfig

F64 = NDArray[np.float64]
BIKE_RACK = "static_object.bicycle_rack"
CYCLES = (CLASS_INDEX["bicycle"], CLASS_INDEX["motorcycle"])


def point_counts(num_lidar_pts: NDArray[np.integer], num_radar_pts: NDArray[np.integer]) -> NDArray[np.int64]:
    """The devkit's ``num_pts`` (lidar + radar points) of GT boxes whose counts may be unknown (negative; the
    clip model writes -1): ``UNKNOWN_POINTS`` when both counts are unknown, else the sum of the known ones.
    Both arguments (N,) integer counts; returns (N,) int64.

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
    """What filtering needs besides the boxes: per sample the LIDAR_TOP ego position, and the bike racks.

    - ``tokens``: (S,) sample tokens, in evaluation order (``DetBoxes.sample`` indexes them);
    - ``ego_xy_m``: (S, 2) world x, y of the ego (the LIDAR_TOP sample's ego pose);
    - ``rack_sample``: (R,) int64 sample of each bike rack;
    - ``rack_center_m``: (R, 3) world centre; ``rack_wlh_m``: (R, 3) width, length, height;
    - ``world_from_rack``: (R, 3, 3) rotation of each rack box into the world frame.
    """

    tokens: list[str]
    ego_xy_m: F64
    rack_sample: NDArray[np.int64]
    rack_center_m: F64
    rack_wlh_m: F64
    world_from_rack: F64

    @property
    def n_samples(self) -> int:
        """S, the number of samples."""
        return len(self.tokens)

    def validate(self) -> None:
        """Shapes, dtypes and finite values of every array, rack samples inside [0, S); a
        :class:`HipadInputError` naming the first bad field otherwise."""
        if not isinstance(self.tokens, list) or not all(isinstance(t, str) for t in self.tokens):
            raise HipadInputError("expected a list of str tokens", field="EvalScene.tokens")
        s = len(self.tokens)
        require("EvalScene.ego_xy_m", self.ego_xy_m, "f8", (s, 2), finite=True)
        require("EvalScene.rack_sample", self.rack_sample, "i8", (None,))
        r = len(self.rack_sample)
        require_range("EvalScene.rack_sample", self.rack_sample, s)
        require("EvalScene.rack_center_m", self.rack_center_m, "f8", (r, 3), finite=True)
        require("EvalScene.rack_wlh_m", self.rack_wlh_m, "f8", (r, 3), finite=True)
        require("EvalScene.world_from_rack", self.world_from_rack, "f8", (r, 3, 3), finite=True)


@dataclass(frozen=True)
class DetectionGT:
    """The GT of a detection evaluation: ``boxes``, the GT boxes that pass the devkit's filters (global frame,
    ``boxes.sample`` indexes ``scene.tokens``), and ``scene``, what filtering the predictions needs."""

    boxes: DetBoxes
    scene: EvalScene

    @property
    def tokens(self) -> list[str]:
        """(S,) the sample tokens, in evaluation order: prediction box ``sample`` indices point into it."""
        return self.scene.tokens

    def validate(self) -> None:
        """The boxes (:meth:`DetBoxes.validate`) and the scene (:meth:`EvalScene.validate`) are well formed and
        every box's ``sample`` indexes ``scene.tokens``; a :class:`HipadInputError` naming the field otherwise."""
        self.boxes.validate()
        self.scene.validate()
        require_range("DetectionGT.boxes.sample", self.boxes.sample, self.scene.n_samples)


def gt_from_clips(clips: Sequence[Clip]) -> tuple[DetBoxes, EvalScene]:
    """Every GT box of the detection classes of every keyframe of the clips, unfiltered, in clip then sample then
    annotation order (the sample index counts keyframes over all clips), and the scene."""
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
        vel = a.velocity_mps[keep]
        parts.append(DetBoxes(a.frame_index[keep].astype(np.int64) + offset, cls, a.center_m[keep],
                              a.size_m[keep][:, [1, 0, 2]], a.yaw_rad[keep], vel, attr, np.zeros(int(keep.sum())),
                              point_counts(a.num_lidar_pts[keep], a.num_radar_pts[keep]),
                              np.asarray(np.isnan(vel).any(axis=1), bool)))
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


def gt_boxes(clips: Sequence[Clip], config: DetectionConfig) -> DetectionGT:
    """The detection GT of the clips' keyframes (clip then keyframe order): the boxes the devkit's filters keep
    (:func:`filter_mask` with ``config``'s class ranges) and the scene that filters the predictions."""
    gt, scene = gt_from_clips(clips)
    return DetectionGT(gt.take(filter_mask(gt, scene, config)), scene)


def yaw_of(rotation_wxyz: F64) -> F64:
    """(N, 4) quaternions (w, x, y, z) -> (N,) yaw in radians: the devkit's ``quaternion_yaw`` (heading of the
    rotated x axis, on the normalised quaternion)."""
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
        w, length, h = scene.rack_wlh_m[r]
        half = local * np.array([length / 2, w / 2, h / 2])
        corners = half @ scene.world_from_rack[r].T + scene.rack_center_m[r]
        p1, p_y, p_z, p_x = corners[0], corners[1], corners[2], corners[3]
        i, j, k = p_x - p1, p_y - p1, p_z - p1
        v = boxes.translation_m[on] - p1
        iv, jv, kv = v @ i, v @ j, v @ k
        ok = (0 <= iv) & (iv <= i @ i) & (0 <= jv) & (jv <= j @ j) & (0 <= kv) & (kv <= k @ k)
        inside[on[ok]] = True
    return inside


def filter_mask(boxes: DetBoxes, scene: EvalScene, cfg: DetectionConfig) -> NDArray[np.bool_]:
    """(N,) True for the boxes the devkit's ``filter_eval_boxes`` keeps: within the class range of the LIDAR_TOP
    ego pose (xy, strict ``<``), not known to have zero points (predictions and boxes of unknown count carry -1,
    which the devkit's ``num_pts == 0`` test keeps), no bicycle or motorcycle inside a bike rack."""
    d = boxes.translation_m[:, :2] - scene.ego_xy_m[boxes.sample]
    ego_dist = np.sqrt(d[:, 0] * d[:, 0] + d[:, 1] * d[:, 1])
    limit = np.array([cfg.class_range[n] for n in DETECTION_CLASSES], np.float64)[boxes.cls]  # by name
    keep = (ego_dist < limit) & (boxes.num_pts != 0)
    cycles = np.isin(boxes.cls, CYCLES)
    keep &= ~(cycles & _in_racks(boxes, scene))
    return np.asarray(keep, bool)
