"""Per-threshold values (the devkit's motmetrics summary) and a class's reported numbers.

Every expression keeps the devkit's arithmetic (same operations, same order), so that the numbers agree to the
last bit where the inputs do: MOTAR ``max(0, 1 - (FN + IDS + FP - (1 - r) GT) / (r GT))`` with ``r = TP / GT``
(algebraically ``1 - FP / TP``), MOTA, MOTP, recall, FAF, MT / ML (``>= 0.8`` / ``< 0.2`` of a GT track's
frames covered), FRAG, TID and LGD (frames x 0.5 s), at each threshold; AMOTA / AMOTP the means over the
``num_thresholds`` target recalls with unachieved ones at their worst; the other numbers read at the threshold
of maximum MOTA (the first, i.e. the lowest threshold, on a tie).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from hipad_data.metrics.tracking.config import TRACKING_METRICS, TrackingConfig

F64 = NDArray[np.float64]
I64 = NDArray[np.int64]
#: The per-threshold metrics (the devkit's ``MOT_METRIC_MAP`` values), in its order.
THRESHOLD_METRICS = ("gt", "tp", "motar", "mota", "motp", "faf", "mt", "ml", "fp", "fn", "ids", "frag", "recall",
                     "tid", "lgd")


@dataclass(frozen=True)
class TrackLayout:
    """A class's GT rows regrouped by track: ``order`` (G,) the rows in (scene, track, sample) order,
    ``starts`` (T,) the first position of each track in ``order``, ``lengths`` (T,) its box count."""

    order: I64
    starts: I64
    lengths: I64


def track_layout(scene: I64, track: I64, sample: I64) -> TrackLayout:
    """The :class:`TrackLayout` of GT rows with these (G,) scene, track and sample indices."""
    order = np.lexsort((sample, track, scene))
    n = len(order)
    if n == 0:
        return TrackLayout(order, np.zeros(0, np.int64), np.zeros(0, np.int64))
    change = np.ones(n, bool)
    change[1:] = (scene[order][1:] != scene[order][:-1]) | (track[order][1:] != track[order][:-1])
    starts = np.flatnonzero(change)
    return TrackLayout(order.astype(np.int64), starts, np.diff(np.append(starts, n)))


def threshold_values(kind: NDArray[np.int8], dist: F64, fp: int, frames: int, layout: TrackLayout) -> dict[str, float]:
    """The devkit's per-threshold values of one class from its GT events (``kind`` (G,) MISS 0 / MATCH 1 /
    SWITCH 2, ``dist`` (G,) metres), the FP count and the frame count. A GT track is continuous in frames (the
    interpolation fills its gaps), so positions within a track are frame offsets."""
    gt = len(kind)
    tp = int((kind == 1).sum())
    ids = int((kind == 2).sum())
    fn = gt - tp - ids
    recall_m = tp / gt
    nominator = (fn + ids + fp) - (1 - recall_m) * gt
    denominator = recall_m * gt
    motar = math.nan if denominator == 0 else max(0.0, 1 - 1.0 * nominator / denominator)
    mota = max(0.0, 1. - (fn + ids + fp) / gt)
    det = tp + ids
    motp = math.nan if det == 0 else float(np.sum(dist[kind > 0])) / det
    cov = kind[layout.order] > 0
    starts, lengths = layout.starts, layout.lengths
    tracked = np.add.reduceat(cov.astype(np.int64), starts)
    ratio = tracked / lengths
    hit = tracked > 0
    pos = np.arange(gt)
    first = np.minimum.reduceat(np.where(cov, pos, gt), starts) - starts
    matched_tracks = int(hit.sum())
    tid = math.nan if matched_tracks == 0 else float(np.sum(first[hit]) * 0.5) / matched_tracks
    unc = ~cov
    run_start = unc.copy()
    run_start[1:] &= cov[:-1]
    run_start[starts] = unc[starts]
    run_id = np.cumsum(run_start) - 1
    gap = np.zeros(len(starts), np.int64)
    if unc.any():
        run_len = np.bincount(run_id[unc], minlength=int(run_start.sum()))
        track_of_pos = np.repeat(np.arange(len(starts)), lengths)
        np.maximum.at(gap, track_of_pos[run_start], run_len)
    lgd = math.nan if matched_tracks == 0 else float(np.sum(gap[hit]) * 0.5) / matched_tracks
    trans = np.zeros(gt, bool)
    trans[1:] = cov[:-1] & unc[1:]
    trans[starts] = False
    ends = starts + lengths - 1
    frag = int(trans.sum()) - int((unc[ends] & hit).sum())
    return {"gt": float(gt), "tp": float(tp), "motar": motar, "mota": mota, "motp": motp,
            "faf": fp / frames * 100, "mt": float((ratio >= 0.8).sum()), "ml": float((ratio < 0.2).sum()),
            "fp": float(fp), "fn": float(fn), "ids": float(ids), "frag": float(frag),
            "recall": det / gt, "tid": tid, "lgd": lgd}


def compute_thresholds(scores: list[float], n_gt: int, cfg: TrackingConfig) -> tuple[list[float], list[float]]:
    """The devkit's ``compute_thresholds``: score thresholds (NaN: unachieved) for the target recalls, both in
    the devkit's (ascending threshold) order, from the scores of the MATCH events of the all-predictions pass."""
    if not scores:
        return [math.nan] * cfg.num_thresholds, [math.nan] * cfg.num_thresholds
    s = np.array(scores)
    s.sort()
    s = s[::-1]
    rec = np.array(range(1, len(s) + 1)) / n_gt
    rec_interp = np.linspace(cfg.min_recall, 1, cfg.num_thresholds).round(12)
    thresholds = np.interp(rec_interp, rec, s, right=0)
    thresholds[rec_interp > np.max(rec)] = np.nan
    th, ri = list(thresholds.tolist()), list(rec_interp.tolist())
    th.reverse()
    ri.reverse()
    return th, ri


def class_values(thresholds: list[float], per_threshold: dict[float, dict[str, float]], n_gt: int, n_tracks: int,
                 cfg: TrackingConfig) -> tuple[dict[str, float], dict[str, F64]]:
    """A class's reported numbers (every metric of :data:`TRACKING_METRICS`) and its per-threshold curves
    ((num_thresholds,) each, the devkit's ``TrackingMetricData``), from the per-threshold values of the
    achieved thresholds. A class without GT gets NaN everywhere (pass ``n_gt`` 0)."""
    nan = {m: math.nan for m in TRACKING_METRICS}
    if n_gt == 0:
        return nan, {m: np.full(cfg.num_thresholds, np.nan) for m in THRESHOLD_METRICS}
    valid = [t for t in thresholds if not math.isnan(t)]
    curves: dict[str, F64] = {}
    for name in THRESHOLD_METRICS:
        if not valid:
            worst = cfg.metric_worst[name]
            if worst == -1:
                worst = float(n_tracks) if name == "ml" else float(n_gt) if name in ("gt", "fn") else math.nan
            curves[name] = np.full(cfg.num_thresholds, worst)
        else:
            vals = [math.nan if math.isnan(t) else per_threshold[t][name] for t in thresholds]
            curves[name] = np.array(vals, np.float64)
    out = dict(nan)
    mota = curves["mota"]
    if not np.all(np.isnan(mota)):
        best = int(np.nanargmax(mota))
        for name in THRESHOLD_METRICS:
            out[name] = float(curves[name][best])
    for name, src in (("amota", "motar"), ("amotp", "motp")):
        v = curves[src].copy()
        if np.all(np.isnan(v)):
            out[name] = math.nan
        else:
            v[np.isnan(v)] = cfg.metric_worst[name]
            out[name] = float(np.nanmean(v))
    return out, curves
