"""``evaluate_detection(pred, gt, config) -> DetectionResult``: the devkit's numbers, the per-box and per-sample
tables and what the devkit's rules could not see, in memory.

Besides the devkit's numbers the result says how much of the input the devkit's rules could not see, so that a
number is never silently computed on something else than it seems:

- ``gt_boxes``: GT boxes scored (after the range, point and bike-rack filters);
- ``gt_boxes_unknown_points``: of those, the boxes whose point count is unknown (MCAP and ROS clips carry no
  counts, Bench2Drive none for lights and signs), which are kept (see ``ground_truth.point_counts``);
- ``gt_boxes_without_attribute``: of those, the boxes of a class with attributes that carry none (MCAP, ROS and
  Bench2Drive clips carry no attributes; nuScenes leaves about 0.4 % empty). The devkit gives them an attribute
  error of NaN, left out of AAE, and a class whose matched GT boxes all lack one gets AAE 1.0 (its nan-aware
  running mean of all-NaN is ones). That is reproduced, not corrected;
- ``pred_boxes_without_velocity``: predicted boxes without a velocity (``DetBoxes.velocity_missing``), read as
  NaN (no velocity);
- ``notes``: one sentence for each of these that is not zero.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from typing import Any

import numpy as np
from numpy.typing import NDArray

from hipad_data.errors import HipadInputError
from hipad_data.metrics.detection.boxes import UNKNOWN_POINTS, DetBoxes
from hipad_data.metrics.detection.config import CLASS_INDEX, TP_METRICS, UNDEFINED_TP, DetectionConfig
from hipad_data.metrics.detection.evaluate import Matching, class_metrics
from hipad_data.metrics.detection.ground_truth import DetectionGT, filter_mask
from hipad_data.metrics.detection.tables import Table, detection_tables

#: Classes that have attributes (the devkit's attribute error is undefined for the others).
ATTRIBUTE_CLASSES = np.array([CLASS_INDEX[c] for c in CLASS_INDEX if "attr_err" not in UNDEFINED_TP.get(c, ())])
#: The report's short names of the TP errors (``m`` + name: the means over classes).
SHORT = {"trans_err": "mATE", "scale_err": "mASE", "orient_err": "mAOE", "vel_err": "mAVE", "attr_err": "mAAE"}


@dataclass(frozen=True)
class DetectionMatches:
    """What the metric scored and how it matched: ``gt``, the filtered GT boxes; ``pred``, every prediction in
    the given order; ``kept``, (N,) the predictions that passed the devkit's filters; ``matching``, the greedy
    matching of each class with GT and each distance threshold (:data:`~hipad_data.metrics.detection.evaluate.
    Matching`, over the class's kept predictions); ``tokens``, (S,) the samples that ``sample`` indexes."""

    gt: DetBoxes
    pred: DetBoxes
    kept: NDArray[np.bool_]
    matching: Matching
    tokens: list[str]


@dataclass(frozen=True)
class DetectionResult:
    """One detection evaluation. ``label_aps[class][threshold_m]``: AP in [0, 1]; ``label_tp[class][metric]``:
    the TP errors at ``config.dist_th_tp`` (``trans_err`` m, ``scale_err`` 1 - IoU, ``orient_err`` rad,
    ``vel_err`` m/s, ``attr_err`` 1 - accuracy; NaN where the devkit leaves them undefined); the counts are
    described in the module docstring; ``matches``: what was scored and matched, from which the tables
    :attr:`per_box` and :attr:`per_sample` are built when first asked for (they cost a few per cent of an
    evaluation)."""

    label_aps: dict[str, dict[float, float]]
    label_tp: dict[str, dict[str, float]]
    config: DetectionConfig
    gt_boxes: int
    gt_boxes_unknown_points: int
    gt_boxes_without_attribute: int
    pred_boxes_without_velocity: int
    matches: DetectionMatches

    @property
    def mean_ap(self) -> float:
        """mAP: the mean over classes of the mean AP over the distance thresholds."""
        return float(np.mean([float(np.mean(list(v.values()))) for v in self.label_aps.values()]))

    @property
    def tp_errors(self) -> dict[str, float]:
        """The five TP errors, each the nan-aware mean over classes."""
        return {m: float(np.nanmean([self.label_tp[c][m] for c in self.config.class_names])) for m in TP_METRICS}

    @property
    def nd_score(self) -> float:
        """NDS: (``mean_ap_weight`` * mAP + the sum of max(0, 1 - error)) / (``mean_ap_weight`` + 5)."""
        scores = [max(0.0, 1.0 - e) for e in self.tp_errors.values()]
        total = float(self.config.mean_ap_weight * self.mean_ap + np.sum(scores))
        return total / float(self.config.mean_ap_weight + len(scores))

    @property
    def notes(self) -> list[str]:
        """One sentence for each count of the module docstring that is not zero."""
        n = self.gt_boxes
        notes = []
        if self.gt_boxes_unknown_points:
            notes.append(f"{self.gt_boxes_unknown_points} of {n} GT boxes have an unknown lidar/radar point count "
                         f"(the source carries none): kept, as the devkit drops only boxes known to hold no point")
        if self.gt_boxes_without_attribute:
            notes.append(f"{self.gt_boxes_without_attribute} of {n} GT boxes of classes with attributes have none: "
                         f"as in the devkit their attribute error is NaN and left out of AAE, and a class whose "
                         f"matched GT boxes all lack one gets AAE 1.0")
        if self.pred_boxes_without_velocity:
            notes.append(f"{self.pred_boxes_without_velocity} predicted boxes have no velocity: read as NaN (no "
                         f"velocity) and left out of AVE, never as [0, 0] (the devkit rejects such a file)")
        return notes

    def to_report(self) -> dict[str, Any]:
        """``report["detection"]`` of ``hipad-eval``: mAP, NDS, the five mTP errors, ``per_class`` (AP, AP@<d>,
        ATE .. AAE), the counts and the notes."""
        per_class: dict[str, dict[str, float]] = {}
        for c in self.config.class_names:
            row = {"AP": float(np.mean(list(self.label_aps[c].values())))}
            row.update({f"AP@{th:.1f}": self.label_aps[c][th] for th in self.config.dist_ths})
            row.update({SHORT[m][1:]: self.label_tp[c][m] for m in TP_METRICS})
            per_class[c] = row
        return {"mAP": self.mean_ap, "NDS": self.nd_score, **{SHORT[m]: v for m, v in self.tp_errors.items()},
                "per_class": per_class, "gt_boxes": self.gt_boxes,
                "gt_boxes_unknown_points": self.gt_boxes_unknown_points,
                "gt_boxes_without_attribute": self.gt_boxes_without_attribute,
                "pred_boxes_without_velocity": self.pred_boxes_without_velocity, "notes": self.notes}

    @cached_property
    def _tables(self) -> dict[str, Table]:
        m = self.matches
        return detection_tables(m.gt, m.pred, m.kept, m.matching, self.config, m.tokens)

    @property
    def per_box(self) -> Table:
        """One row per prediction, in the given order: token, ``box`` (its index in its sample), class, score,
        ``kept``, ``tp@<d>`` per threshold, the five TP errors at the TP threshold (columns:
        :mod:`hipad_data.metrics.detection.tables`)."""
        return self._tables["detection_boxes"]

    @property
    def per_sample(self) -> Table:
        """One row per sample and class with a kept GT box or prediction: ``gt``, ``pred`` and ``tp@<d>``
        counts."""
        return self._tables["detection_per_sample"]

    def tables(self) -> dict[str, Table]:
        """The ``hipad-eval --csv`` tables by name: ``detection_boxes`` (:attr:`per_box`) and
        ``detection_per_sample`` (:attr:`per_sample`)."""
        return dict(self._tables)


def _check_predictions(pred: DetBoxes, gt: DetectionGT, config: DetectionConfig) -> None:
    found = pred.problems()
    if found:
        raise HipadInputError(found[0].message, field=f"DetBoxes.{found[0].field}")
    if len(pred) and int(pred.sample.max()) >= gt.scene.n_samples:
        row = int(np.argmax(pred.sample >= gt.scene.n_samples))
        raise HipadInputError(f"row {row} is of sample {int(pred.sample[row])}; the GT has {gt.scene.n_samples} "
                              f"samples", field="DetBoxes.sample")
    counts = np.bincount(pred.sample, minlength=1)
    if int(counts.max()) > config.max_boxes_per_sample:
        s = int(np.argmax(counts))
        raise HipadInputError(f"{int(counts[s])} boxes; at most {config.max_boxes_per_sample} per sample",
                              record=gt.tokens[s], field="DetBoxes.sample")


def evaluate_detection(pred: DetBoxes, gt: DetectionGT, config: DetectionConfig) -> DetectionResult:
    """Score predicted boxes against the GT as nuscenes-devkit 1.2.0 ``DetectionEval`` does.

    ``pred``: every predicted box (global frame; ``sample`` indexes ``gt.tokens``), unfiltered: the devkit's
    range and bike-rack filters are applied here (the per-box table keeps the dropped ones, ``kept`` False).
    ``gt``: from :func:`~hipad_data.metrics.detection.ground_truth.gt_boxes` with the same ``config``. Raises
    :class:`HipadInputError` for invalid boxes, a sample index outside the GT, or more than
    ``config.max_boxes_per_sample`` boxes in a sample."""
    _check_predictions(pred, gt, config)
    kept = filter_mask(pred, gt.scene, config)
    g = gt.boxes
    metrics = class_metrics(g, pred.take(kept), gt.scene.n_samples, config)
    return DetectionResult(
        metrics.label_aps, metrics.label_tp, config, gt_boxes=len(g),
        gt_boxes_unknown_points=int((g.num_pts == UNKNOWN_POINTS).sum()),
        gt_boxes_without_attribute=int(((g.attribute < 0) & np.isin(g.cls, ATTRIBUTE_CLASSES)).sum()),
        pred_boxes_without_velocity=int(pred.velocity_missing.sum()),
        matches=DetectionMatches(g, pred, kept, metrics.matching, gt.tokens))
