"""Per-prediction and per-sample detection tables (``hipad-eval --csv``), from the metric's own matching.

``detection_boxes``: one row per prediction, in file order: its sample token, its index in that sample's list
(``box``), class, score, ``kept`` (it passed the devkit's range / bike-rack filter), ``tp@<d>`` for each
distance threshold (the greedy matching the metric itself made; a dropped box is never a TP), and the five TP
errors of its match at the TP threshold (2 m; NaN otherwise).

``detection_per_sample``: one row per sample and class with a kept GT box or prediction: ``gt`` and ``pred``
counts after the filters, and ``tp@<d>`` counts.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from hipad_data.categories import DETECTION_CLASSES
from hipad_data.metrics.detection.boxes import DetBoxes
from hipad_data.metrics.detection.config import TP_METRICS, DetectionConfig
from hipad_data.metrics.detection.evaluate import Matching, match_errors

#: Column tables by name: column name -> (rows,) array.
Table = dict[str, Any]


def _th(d: float) -> str:
    return f"tp@{d:.1f}"


def index_in_sample(sample: NDArray[np.int64]) -> NDArray[np.int64]:
    """(N,) each box's index among the boxes of its sample, in the given order (for a file: the position in
    its sample's list)."""
    order = np.argsort(sample, kind="stable")
    ranked = sample[order]
    out = np.empty(len(sample), np.int64)
    out[order] = np.arange(len(sample)) - np.searchsorted(ranked, ranked)
    return out


def detection_tables(gt: DetBoxes, pred: DetBoxes, kept: NDArray[np.bool_], matches: Matching,
                     cfg: DetectionConfig, tokens: list[str]) -> dict[str, Table]:
    """``{"detection_boxes": ..., "detection_per_sample": ...}`` (see the module docstring). ``gt``: the
    filtered GT; ``pred``: every prediction, in the given (file) order; ``kept``: (N,) the filter's mask over
    them; ``matches``: :func:`class_metrics`'s matching on ``gt`` and ``pred[kept]``; ``tokens``: (S,) the
    sample tokens that ``sample`` indexes."""
    n = len(pred)
    box_in_sample = index_in_sample(pred.sample)
    kept_idx = np.flatnonzero(kept)
    pred_f = pred.take(kept_idx)
    tp = {th: np.zeros(n, bool) for th in cfg.dist_ths}
    errors = {m: np.full(n, np.nan) for m in TP_METRICS}
    for (ci, th), (order, matched) in matches.items():
        sel = np.flatnonzero(pred_f.cls == ci)  # the class's predictions, as class_metrics took them
        hit = matched >= 0
        rows = kept_idx[sel[order]]
        tp[th][rows] = hit
        if th == cfg.dist_th_tp and hit.any():
            g_c, p_c = gt.take(gt.cls == ci), pred_f.take(sel)
            for m, v in match_errors(g_c, p_c, matched[hit], order[hit], DETECTION_CLASSES[ci]).items():
                errors[m][rows[hit]] = v
    names = np.asarray(DETECTION_CLASSES, dtype=object)  # box.cls is the CLASS_INDEX
    token_arr = np.asarray(tokens, dtype=object)
    boxes: dict[str, Any] = {"token": token_arr[pred.sample], "box": box_in_sample, "class": names[pred.cls],
                             "score": pred.score, "kept": kept, **{_th(th): tp[th] for th in cfg.dist_ths},
                             **errors}
    n_cls = len(DETECTION_CLASSES)
    size = len(tokens) * n_cls
    key_p = pred_f.sample * n_cls + pred_f.cls
    counts = {"gt": np.bincount(gt.sample * n_cls + gt.cls, minlength=size),
              "pred": np.bincount(key_p, minlength=size),
              **{_th(th): np.bincount(key_p, weights=tp[th][kept_idx], minlength=size).astype(np.int64)
                 for th in cfg.dist_ths}}
    cells = np.flatnonzero((counts["gt"] > 0) | (counts["pred"] > 0))
    samples: dict[str, Any] = {"token": token_arr[cells // n_cls], "class": names[cells % n_cls],
                               **{k: v[cells] for k, v in counts.items()}}
    return {"detection_boxes": boxes, "detection_per_sample": samples}
