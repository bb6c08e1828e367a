"""One class of the devkit's ``TrackingEvaluation.accumulate``: frames, the all-predictions pass, the thresholds
and a matching per distinct threshold.

Speed without changing a number: the distance matrices are computed once per frame (thresholds only drop
columns), and a scene is matched again only when a threshold keeps a different set of its predictions
(scores are per-track means, so most thresholds keep the same boxes of most scenes); those repeat the
cached outcome, which the devkit recomputes.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from hipad_data.metrics.tracking.boxes import TrackBoxes
from hipad_data.metrics.tracking.config import TrackingConfig
from hipad_data.metrics.tracking.matching import Frame, SceneOutcome, match_scene, pairwise_distances
from hipad_data.metrics.tracking.summary import (
    TrackLayout,
    class_values,
    compute_thresholds,
    threshold_values,
    track_layout,
)

F64 = NDArray[np.float64]
I64 = NDArray[np.int64]


@dataclass(frozen=True)
class ClassEvaluation:
    """One class: ``values`` the reported numbers, ``curves`` (num_thresholds,) per metric, ``thresholds`` and
    ``recall_hypo`` (the devkit's ``confidence`` / ``recall_hypo``, ascending threshold), ``best`` the index of
    the best-MOTA threshold (None without one); at that threshold ``kind`` / ``dist`` / ``partner`` per GT row
    and ``fp_rows`` (rows of the class's predictions); ``gt`` / ``pred`` the class's interpolated boxes."""

    values: dict[str, float]
    curves: dict[str, F64]
    thresholds: list[float]
    recall_hypo: list[float]
    best: int | None
    kind: NDArray[np.int8]
    dist: F64
    partner: I64
    fp_rows: I64
    gt: TrackBoxes
    pred: TrackBoxes


def class_frames(gt: TrackBoxes, pred: TrackBoxes, scene_of_sample: I64,
                 dist_th: float) -> list[tuple[int, int, list[Frame]]]:
    """Per scene with a box of the class: its GT rows ``lo``, ``hi`` and its frames (samples with a GT box or a
    prediction), in order. Both box sets sorted by sample, in the devkit's frame order."""
    samples = np.union1d(gt.sample, pred.sample)
    g_lo = np.searchsorted(gt.sample, samples, "left")
    g_hi = np.searchsorted(gt.sample, samples, "right")
    p_lo = np.searchsorted(pred.sample, samples, "left")
    p_hi = np.searchsorted(pred.sample, samples, "right")
    gxy, pxy = gt.translation_m[:, :2], pred.translation_m[:, :2]
    scene = scene_of_sample[samples]
    out: list[tuple[int, int, list[Frame]]] = []
    current = -1
    g_track, p_track, p_score = gt.track.tolist(), pred.track.tolist(), pred.score.tolist()
    for k, s in enumerate(scene.tolist()):
        a, b, c, d = int(g_lo[k]), int(g_hi[k]), int(p_lo[k]), int(p_hi[k])
        if s != current:
            lo = int(np.searchsorted(gt.sample, np.searchsorted(scene_of_sample, s, "left"), "left"))
            hi = int(np.searchsorted(gt.sample, np.searchsorted(scene_of_sample, s, "right"), "left"))
            out.append((lo, hi, []))
            current = s
        if b > a and d > c:
            dist = pairwise_distances(gxy[a:b], pxy[c:d])
            dist[dist >= dist_th] = np.nan
            ri, ci = np.nonzero(~np.isnan(dist))
            pairs = list(zip(ri.tolist(), ci.tolist(), dist[ri, ci].tolist(), strict=True))
        else:
            dist, pairs = np.zeros((b - a, d - c)), []
        ids = p_track[c:d]
        out[-1][2].append(Frame(a, b, g_track[a:b], ids, p_score[c:d], list(range(c, d)),
                                {h: j for j, h in enumerate(ids)}, pairs, dist))
    return out


def evaluate_class(gt: TrackBoxes, pred: TrackBoxes, scene_of_sample: I64, cfg: TrackingConfig) -> ClassEvaluation:
    """The devkit's accumulate + the reported numbers for one class; ``gt`` / ``pred``: the class's interpolated
    boxes sorted by sample in frame order (predictions with their track-mean scores)."""
    n_gt = len(gt)
    empty8, emptyf, emptyi = np.zeros(n_gt, np.int8), np.full(n_gt, np.nan), np.full(n_gt, -1, np.int64)
    if n_gt == 0:
        values, curves = class_values([], {}, 0, 0, cfg)
        return ClassEvaluation(values, curves, [math.nan] * cfg.num_thresholds, [math.nan] * cfg.num_thresholds,
                               None, empty8, emptyf, emptyi, np.zeros(0, np.int64), gt, pred)
    scenes = class_frames(gt, pred, scene_of_sample, cfg.dist_th_tp)
    layout: TrackLayout = track_layout(scene_of_sample[gt.sample], gt.track, gt.sample)
    n_tracks = len(layout.starts)
    uniq = [np.unique(np.array([s for f in frames for s in f.pred_scores], np.float64)) for _, _, frames in scenes]
    cache: dict[tuple[int, int], SceneOutcome] = {}
    first = []
    for k, (lo, hi, frames) in enumerate(scenes):
        res = match_scene(frames, lo, hi, None)
        cache[(k, len(uniq[k]))] = res
        first.extend(res.match_scores)
    thresholds, recalls = compute_thresholds(first, n_gt, cfg)
    per_threshold: dict[float, dict[str, float]] = {}
    outcomes: dict[float, tuple[NDArray[np.int8], F64, I64, I64]] = {}
    for t in thresholds:
        if math.isnan(t) or t in per_threshold:
            continue
        kind, dist, partner = empty8.copy(), emptyf.copy(), emptyi.copy()
        fps, frames_n = [], 0
        for k, (lo, hi, frames) in enumerate(scenes):
            key = (k, int(len(uniq[k]) - np.searchsorted(uniq[k], t, "left")))
            res = cache.get(key) or match_scene(frames, lo, hi, t)
            cache[key] = res
            kind[lo:hi], dist[lo:hi], partner[lo:hi] = res.kind, res.dist, res.partner
            fps.append(res.fp_rows)
            frames_n += res.frames
        fp_rows = np.concatenate(fps) if fps else np.zeros(0, np.int64)
        per_threshold[t] = threshold_values(kind, dist, len(fp_rows), frames_n, layout)
        outcomes[t] = (kind, dist, partner, fp_rows)
    values, curves = class_values(thresholds, per_threshold, n_gt, n_tracks, cfg)
    best = None if np.all(np.isnan(curves["mota"])) or not per_threshold else int(np.nanargmax(curves["mota"]))
    if best is not None and not math.isnan(thresholds[best]):
        kind, dist, partner, fp_rows = outcomes[thresholds[best]]
    else:
        best, kind, dist, partner, fp_rows = None, empty8, emptyf, emptyi, np.arange(len(pred), dtype=np.int64)
    return ClassEvaluation(values, curves, thresholds, recalls, best, kind, dist, partner, fp_rows, gt, pred)
