"""``evaluate_tracking(pred, gt, config) -> TrackingResult``: nuscenes-devkit 1.2.0 ``TrackingEval`` in memory.

The pipeline is the devkit's: the range / point / bike-rack filters (shared with detection), the per-track mean
score (predictions), the swapped-weight gap interpolation (GT and predictions), then per class the
all-predictions matching pass, the score thresholds of the target recalls, and a matching per threshold
(:mod:`~hipad_data.metrics.tracking.evaluate`, :mod:`~hipad_data.metrics.tracking.matching`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property
from typing import Any

import numpy as np

from hipad_data.errors import HipadInputError
from hipad_data.metrics.tracking.boxes import TRACKING_INDEX, TrackBoxes
from hipad_data.metrics.tracking.config import SUMMED_METRICS, TRACKING_CLASSES, TRACKING_METRICS, TrackingConfig
from hipad_data.metrics.tracking.evaluate import ClassEvaluation, evaluate_class
from hipad_data.metrics.tracking.ground_truth import TrackingGT, keep_mask
from hipad_data.metrics.tracking.tables import Table, tracking_tables
from hipad_data.metrics.tracking.tracks import check_unique_ids, interpolate, track_mean_scores


@dataclass(frozen=True)
class TrackingResult:
    """One tracking evaluation. ``label_metrics[metric][class]``: the devkit's per-class numbers (AMOTA, MOTAR,
    MOTA, recall in [0, 1]; AMOTP, MOTP metres; TID, LGD seconds; FAF false alarms per 100 frames; counts);
    ``classes``: per class the full evaluation (curves over the thresholds, the events at the best-MOTA
    threshold); the counts: GT boxes after the filters and how many the interpolation added, predicted boxes,
    kept by the filters, added; ``tokens``: (S,) the samples, ``scene_of_sample`` (S,) their scenes and
    ``scene_names`` the scenes' (clips') names."""

    label_metrics: dict[str, dict[str, float]]
    config: TrackingConfig
    classes: dict[str, ClassEvaluation]
    gt_boxes: int
    gt_interpolated: int
    pred_boxes: int
    pred_kept: int
    pred_interpolated: int
    tokens: list[str]
    scene_of_sample: np.ndarray
    scene_names: tuple[str, ...] = ()

    def metric(self, name: str) -> float:
        """The over-class value of ``name`` as the devkit's ``compute_metric``: nansum for mt, ml, tp, fp, fn,
        ids, frag; nanmean otherwise (NaN when every class is NaN)."""
        data = np.array(list(self.label_metrics[name].values()), np.float64)
        if np.all(np.isnan(data)):
            return 0.0 if name in SUMMED_METRICS else math.nan
        return float(np.nansum(data)) if name in SUMMED_METRICS else float(np.nanmean(data))

    def to_report(self) -> dict[str, Any]:
        """``report["tracking"]`` of ``hipad-eval``: every devkit metric over classes (``amota``, ``amotp``,
        ``mota``, ... as ``TrackingMetrics.serialize``), ``per_class`` {class: {metric: value}}, the counts."""
        out: dict[str, Any] = {m: self.metric(m) for m in TRACKING_METRICS}
        out["per_class"] = {c: {m: self.label_metrics[m][c] for m in TRACKING_METRICS} for c in TRACKING_CLASSES}
        out.update(gt_boxes=self.gt_boxes, gt_interpolated=self.gt_interpolated, pred_boxes=self.pred_boxes,
                   pred_kept=self.pred_kept, pred_interpolated=self.pred_interpolated)
        return out

    @cached_property
    def _tables(self) -> dict[str, Table]:
        return tracking_tables(self.classes, self.tokens, self.scene_of_sample, self.scene_names)

    def tables(self) -> dict[str, Table]:
        """The ``hipad-eval --csv`` tables by name, each a dict of columns, at each class's best-MOTA threshold:
        ``tracking_per_sample`` (token, class, gt, pred, tp, ids, fn, fp) and ``tracking_per_track`` (one row
        per GT track: scene, track id, class, frames, tp, ids, fn, covered ratio, mt, ml, frag)."""
        return dict(self._tables)


def _check(pred: TrackBoxes, gt: TrackingGT, config: TrackingConfig) -> None:
    n_s = gt.scene.n_samples
    if len(pred) and int(pred.sample.max()) >= n_s:
        row = int(np.argmax(pred.sample >= n_s))
        raise HipadInputError(f"row {row} is of sample {int(pred.sample[row])}; the GT has {n_s} samples",
                              field="TrackBoxes.sample")
    if len(pred) and not np.isin(pred.cls, list(TRACKING_INDEX.values())).all():
        raise HipadInputError("a box is not of a tracking class", field="TrackBoxes.cls")
    counts = np.bincount(pred.sample, minlength=1)
    if int(counts.max()) > config.max_boxes_per_sample:
        s = int(np.argmax(counts))
        raise HipadInputError(f"{int(counts[s])} boxes; at most {config.max_boxes_per_sample} per sample",
                              record=gt.tokens[s], field="TrackBoxes.sample")
    check_unique_ids(pred, gt.tokens)


def evaluate_tracking(pred: TrackBoxes, gt: TrackingGT, config: TrackingConfig,
                      swap_weights: bool = True) -> TrackingResult:
    """Score tracked boxes as nuscenes-devkit 1.2.0 ``TrackingEval`` (``tracking_nips_2019``) does.

    ``pred``: every predicted box (global frame; ``sample`` indexes ``gt.tokens``; ``track`` ids, unique per
    sample; ``score`` the box's ``tracking_score``), unfiltered. ``gt``: from
    :func:`~hipad_data.metrics.tracking.ground_truth.tracking_gt` with the same ``config``. ``swap_weights``
    False: the corrected linear gap fill instead of the devkit's swapped weights (not the benchmark). Raises
    :class:`HipadInputError` for a sample index outside the GT, a non-tracking class, too many boxes in a
    sample or a track id repeated within a sample."""
    _check(pred, gt, config)
    kept = keep_mask(pred, gt.scene, config)
    p = pred.take(kept)
    p = TrackBoxes(p.sample, p.cls, p.track, p.translation_m, track_mean_scores(p, gt.scene_of_sample), p.num_pts,
                   p.track_names)
    p_all, p_new = interpolate(p, gt.scene_of_sample, gt.timestamp_ns, swap_weights)
    g_all, g_new = interpolate(gt.boxes, gt.scene_of_sample, gt.timestamp_ns, swap_weights)
    classes: dict[str, ClassEvaluation] = {}
    label: dict[str, dict[str, float]] = {m: {} for m in TRACKING_METRICS}
    for c in TRACKING_CLASSES:
        ci = TRACKING_INDEX[c]
        ev = evaluate_class(g_all.take(g_all.cls == ci), p_all.take(p_all.cls == ci), gt.scene_of_sample, config)
        classes[c] = ev
        for m in TRACKING_METRICS:
            label[m][c] = float(ev.values[m])
    return TrackingResult(label, config, classes, len(gt.boxes), int(g_new.sum()), len(pred), int(kept.sum()),
                          int(p_new.sum()), gt.tokens, gt.scene_of_sample, gt.scene_names)
