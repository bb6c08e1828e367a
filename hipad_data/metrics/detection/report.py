"""``hipad-eval --metrics detection``: the cache's GT and the predictions -> ``report["detection"]`` and the tables.

Besides the devkit's numbers the report says how much of the input the devkit's rules could not see, so that a
number is never silently computed on something else than it seems:

- ``gt_boxes``: GT boxes scored (after the range, point and bike-rack filters);
- ``gt_boxes_unknown_points``: of those, the boxes whose point count is unknown (MCAP and ROS clips carry no
  counts, Bench2Drive none for lights and signs), which are kept (see ``boxes.point_counts``);
- ``gt_boxes_without_attribute``: of those, the boxes of a class with attributes that carry none (MCAP, ROS and
  Bench2Drive clips carry no attributes; nuScenes leaves about 0.4 % empty). The devkit gives them an attribute
  error of NaN, left out of AAE, and a class whose matched GT boxes all lack one gets AAE 1.0 (its nan-aware
  running mean of all-NaN is ones). That is reproduced, not corrected;
- ``pred_boxes_without_velocity``: predicted boxes of the file without a velocity, read as NaN (no velocity);
- ``notes``: one sentence for each of these that is not zero.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from hipad_data.clip import Clip
from hipad_data.metrics.detection.boxes import UNKNOWN_POINTS, filter_boxes, filter_mask, gt_from_clips, yaw_of
from hipad_data.metrics.detection.config import CLASS_INDEX, UNDEFINED_TP, DetectionConfig
from hipad_data.metrics.detection.evaluate import DetBoxes, Matches, evaluate_detection
from hipad_data.metrics.detection.tables import detection_tables
from hipad_data.metrics.predictions import Predictions

#: Classes that have attributes (the devkit's attribute error is undefined for the others).
ATTRIBUTE_CLASSES = np.array([CLASS_INDEX[c] for c in CLASS_INDEX if "attr_err" not in UNDEFINED_TP.get(c, ())])


def pred_boxes(preds: Predictions, index: dict[str, int]) -> DetBoxes:
    """The predictions as boxes; ``index`` maps a sample token to its sample index."""
    n = len(preds.box_sample)
    to_cache = np.array([index[t] for t in preds.tokens], np.int64)
    sample = to_cache[preds.box_sample] if n else np.zeros(0, np.int64)
    return DetBoxes(sample, preds.cls, preds.translation, preds.size_wlh, yaw_of(preds.rotation), preds.velocity,
                    preds.attribute, preds.score, np.full(n, UNKNOWN_POINTS, np.int64))


def _notes(counts: dict[str, int]) -> list[str]:
    n = counts["gt_boxes"]
    notes = []
    if counts["gt_boxes_unknown_points"]:
        notes.append(f"{counts['gt_boxes_unknown_points']} of {n} GT boxes have an unknown lidar/radar point count "
                     f"(the source carries none): kept, as the devkit drops only boxes known to hold no point")
    if counts["gt_boxes_without_attribute"]:
        notes.append(f"{counts['gt_boxes_without_attribute']} of {n} GT boxes of classes with attributes have none: "
                     f"as in the devkit their attribute error is NaN and left out of AAE, and a class whose matched "
                     f"GT boxes all lack one gets AAE 1.0")
    if counts["pred_boxes_without_velocity"]:
        notes.append(f"{counts['pred_boxes_without_velocity']} predicted boxes have no velocity: read as NaN (no "
                     f"velocity) and left out of AVE, never as [0, 0] (the devkit rejects such a file)")
    return notes


def detection_report(clips: Sequence[Clip], preds: Predictions, tokens: list[str], cfg: DetectionConfig,
                     tables: bool = False) -> tuple[dict[str, Any], dict[str, Any]]:
    """``report["detection"]`` and, with ``tables``, the ``detection_boxes`` / ``detection_per_sample`` tables.
    ``tokens``: the clips' keyframe tokens in order (the sample index of every box)."""
    index = {t: i for i, t in enumerate(tokens)}
    gt, scene = gt_from_clips(clips, cfg)
    gt_f = filter_boxes(gt, scene, cfg)
    pred_all = pred_boxes(preds, index)
    kept = filter_mask(pred_all, scene, cfg)
    matches: Matches | None = {} if tables else None
    report = evaluate_detection(gt_f, pred_all.take(kept), len(tokens), cfg, matches).to_report()
    counts = {"gt_boxes": len(gt_f), "gt_boxes_unknown_points": int((gt_f.num_pts == UNKNOWN_POINTS).sum()),
              "gt_boxes_without_attribute": int(((gt_f.attribute < 0) & np.isin(gt_f.cls, ATTRIBUTE_CLASSES)).sum()),
              "pred_boxes_without_velocity": int(preds.velocity_missing.sum())}
    report.update(counts)
    report["notes"] = _notes(counts)
    out: dict[str, Any] = {}
    if matches is not None:
        b = preds.box_sample
        in_sample = np.arange(len(b)) - np.searchsorted(b, b)  # boxes are grouped by sample, in file order
        out = detection_tables(gt_f, pred_all, kept, matches, cfg, tokens, in_sample)
    return report, out
