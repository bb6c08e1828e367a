"""Tracking GT from clips (:func:`tracking_gt`) and the devkit's filters, shared with detection.

A clip is a nuScenes scene; a GT track is one ``Agents.track_id`` (the instance token) within it, of one of
the seven tracking classes (the devkit's ``category_to_tracking_name`` equals the detection mapping on them).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from hipad_data.clip import Clip
from hipad_data.metrics.detection.boxes import DetBoxes
from hipad_data.metrics.detection.config import CLASS_INDEX, DetectionConfig
from hipad_data.metrics.detection.ground_truth import EvalScene, filter_mask, gt_from_clips
from hipad_data.metrics.tracking.boxes import TRACKING_INDEX, TrackBoxes
from hipad_data.metrics.tracking.config import TrackingConfig


@dataclass(frozen=True)
class TrackingGT:
    """The GT of a tracking evaluation.

    - ``boxes``: the GT boxes of the tracking classes that pass the devkit's filters, clip then sample then
      annotation order (``boxes.sample`` indexes ``scene.tokens``);
    - ``scene``: the samples' tokens, LIDAR_TOP ego positions and bike racks (what filtering needs);
    - ``scene_of_sample``: (S,) int64, the clip (scene) of each sample; samples of a scene are consecutive and
      chronological;
    - ``timestamp_ns``: (S,) int64, each sample's timestamp (nanoseconds; the interpolation weights).
    """

    boxes: TrackBoxes
    scene: EvalScene
    scene_of_sample: NDArray[np.int64]
    timestamp_ns: NDArray[np.int64]
    scene_names: tuple[str, ...] = ()

    @property
    def tokens(self) -> list[str]:
        """(S,) the sample tokens: prediction ``sample`` indices point into it."""
        return self.scene.tokens


def detection_view(boxes: TrackBoxes, config: TrackingConfig) -> tuple[DetBoxes, DetectionConfig]:
    """The boxes as :class:`DetBoxes` and a detection config with the tracking class ranges, for
    :func:`~hipad_data.metrics.detection.ground_truth.filter_mask` (the devkit's ``filter_eval_boxes``)."""
    n = len(boxes)
    det = DetBoxes(boxes.sample, boxes.cls, boxes.translation_m, np.ones((n, 3)), np.zeros(n), np.full((n, 2), np.nan),
                   np.full(n, -1, np.int64), boxes.score, boxes.num_pts, np.zeros(n, bool))
    ranges = dict(DetectionConfig().class_range)
    ranges.update(config.class_range)
    return det, DetectionConfig(class_range=ranges)


def keep_mask(boxes: TrackBoxes, scene: EvalScene, config: TrackingConfig) -> NDArray[np.bool_]:
    """(N,) True for the boxes that the devkit's ``filter_eval_boxes`` keeps (range of the class, strict; not
    known to hold no point; no bicycle / motorcycle in a bike rack)."""
    det, cfg = detection_view(boxes, config)
    return filter_mask(det, scene, cfg)


def tracking_gt(clips: Sequence[Clip], config: TrackingConfig) -> TrackingGT:
    """The tracking GT of the clips' keyframes (clip then keyframe order), filtered as the devkit filters it."""
    det, scene = gt_from_clips(clips)
    tracked = np.isin(det.cls, list(TRACKING_INDEX.values()))
    ids = np.concatenate([np.asarray(c.agents.track_id)[np.isin(c.agents.category, list(CLASS_INDEX))]
                          for c in clips]) if clips else np.zeros(0, str)
    ids = ids[tracked]
    uniq, inv = np.unique(ids.astype(str), return_inverse=True) if len(ids) else (np.zeros(0, str),
                                                                                   np.zeros(0, np.int64))
    boxes = TrackBoxes(det.sample[tracked], det.cls[tracked], inv.astype(np.int64).reshape(-1),
                       det.translation_m[tracked], np.full(int(tracked.sum()), -1.0), det.num_pts[tracked],
                       tuple(uniq.tolist()))
    scene_of = np.repeat(np.arange(len(clips), dtype=np.int64), [c.n_frames for c in clips])
    ts = np.concatenate([c.keyframes.timestamp_ns for c in clips]).astype(np.int64) if clips else \
        np.zeros(0, np.int64)
    return TrackingGT(boxes.take(keep_mask(boxes, scene, config)), scene, scene_of, ts,
                      tuple(str(c.clip_id) for c in clips))
