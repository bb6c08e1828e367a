"""``evaluate_map(pred, gt, tokens, config) -> MapResult``: per-class AP at each threshold, mAP as each
reference reports it, and the per-line / per-sample tables."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from hipad_data.errors import HipadInputError
from hipad_data.metrics.map.config import MAP_CLASSES, MapConfig, MapVariant
from hipad_data.metrics.map.evaluate import MapMatching, average_precision, match_lines
from hipad_data.metrics.map.polylines import MapPolylines

#: Column tables by name: column name -> (rows,) array.
Table = dict[str, Any]


def _th(t: float) -> str:
    return f"AP@{t:.1f}"


@dataclass(frozen=True)
class MapResult:
    """One vector-map evaluation.

    - ``ap``: class -> threshold (m) -> AP in [0, 1] (float32-rounded under ``maptr``);
    - ``n_gt`` / ``n_pred``: class -> GT / predicted lines scored;
    - ``config``: the settings; ``tokens``: (S,) the samples ``sample`` indexes;
    - ``pred`` / ``gt``: the lines scored; ``matching``: each prediction's nearest GT, its Chamfer distance and
      TP flags (:class:`~hipad_data.metrics.map.evaluate.MapMatching`).
    """

    ap: dict[str, dict[float, float]]
    n_gt: dict[str, int]
    n_pred: dict[str, int]
    config: MapConfig
    tokens: list[str]
    pred: MapPolylines
    gt: MapPolylines
    matching: MapMatching

    def class_ap(self, cls: str) -> float:
        """The mean AP of a class over the thresholds (a class without GT has AP 0)."""
        return float(sum(self.ap[cls].values()) / len(self.ap[cls]))

    @property
    def mean_ap(self) -> float:
        """The reported mAP: MapTR's ``NuscMap_chamfer/mAP`` (mean over classes of the class AP) or SparseDrive's
        ``mAP_normal`` (the sum of every class and threshold AP over their count); a class without GT counts 0."""
        if self.config.variant is MapVariant.SPARSEDRIVE:
            total = 0.0
            for c in MAP_CLASSES:
                for t in self.config.thresholds_m:
                    total += self.ap[c][t]
            return total / (len(MAP_CLASSES) * len(self.config.thresholds_m))
        return float(np.mean([self.class_ap(c) for c in MAP_CLASSES]))

    @property
    def mean_ap_classes_with_gt(self) -> float:
        """The mean class AP over the classes that have GT only (MapTR's printed table); NaN if none has."""
        with_gt = [self.class_ap(c) for c in MAP_CLASSES if self.n_gt[c]]
        return float(np.mean(with_gt)) if with_gt else float("nan")

    def to_report(self) -> dict[str, Any]:
        """``report["map"]`` of ``hipad-eval``: mAP, per class AP and AP@<t>, the counts, the settings."""
        per_class = {c: {"AP": self.class_ap(c), **{_th(t): self.ap[c][t] for t in self.config.thresholds_m},
                         "n_gt": self.n_gt[c], "n_pred": self.n_pred[c]} for c in MAP_CLASSES}
        return {"mAP": self.mean_ap, "mAP_classes_with_gt": self.mean_ap_classes_with_gt,
                "variant": self.config.variant.value, "n_samples": len(self.tokens), "per_class": per_class,
                "config": self.config.to_dict()}

    def tables(self) -> dict[str, Table]:
        """``map_lines``: one row per prediction (given order): token, ``line`` (index among its sample's lines),
        class, score, ``nearest_gt`` (index among the sample's GT lines, -1 none in reach), ``chamfer_m``, ``tp@<t>``.
        ``map_per_sample``: one row per sample and class with a GT or predicted line: ``gt``, ``pred``, ``tp@<t>``."""
        from hipad_data.metrics.detection.tables import index_in_sample

        p, g, m = self.pred, self.gt, self.matching
        tok = np.asarray(self.tokens, dtype=object)
        names = np.asarray(MAP_CLASSES, dtype=object)
        gt_local = index_in_sample(g.sample)
        near = np.where(m.nearest_gt >= 0, gt_local[np.maximum(m.nearest_gt, 0)] if len(g) else -1, -1)
        tp_cols = {f"tp@{t:.1f}": m.tp[t] for t in self.config.thresholds_m}
        lines: Table = {"token": tok[p.sample], "line": index_in_sample(p.sample), "class": names[p.cls],
                        "score": p.score, "nearest_gt": near, "chamfer_m": m.chamfer_m, **tp_cols}
        n_cls = len(MAP_CLASSES)
        size = len(self.tokens) * n_cls
        key_p = p.sample * n_cls + p.cls
        counts = {"gt": np.bincount(g.sample * n_cls + g.cls, minlength=size),
                  "pred": np.bincount(key_p, minlength=size),
                  **{k: np.bincount(key_p, weights=v, minlength=size).astype(np.int64) for k, v in tp_cols.items()}}
        cells = np.flatnonzero((counts["gt"] > 0) | (counts["pred"] > 0))
        per_sample: Table = {"token": tok[cells // n_cls], "class": names[cells % n_cls],
                             **{k: v[cells] for k, v in counts.items()}}
        return {"map_lines": lines, "map_per_sample": per_sample}


def evaluate_map(pred: MapPolylines, gt: MapPolylines, tokens: Sequence[str], config: MapConfig) -> MapResult:
    """Score predicted map lines against the GT lines as the ``config.variant`` reference does.

    ``pred``: every predicted line (frame of its sample; ``sample`` indexes ``tokens``); ``gt``: from
    :func:`~hipad_data.metrics.map.ground_truth.map_gt` (or any lines, same frame); ``tokens``: (S,) the
    evaluated samples. A sample with no prediction simply has none (SparseDrive's alignment by token). GT lines
    are simplified (``config.gt_simplify_m``) here, not by ``map_gt``. Raises :class:`HipadInputError` for
    invalid lines or a sample index outside ``tokens``."""
    pred.validate()
    gt.validate()
    s = len(tokens)
    for name, lines in (("pred", pred), ("gt", gt)):
        if len(lines) and int(lines.sample.max()) >= s:
            raise HipadInputError(f"a line of sample {int(lines.sample.max())}; there are {s} samples",
                                  field=f"{name}.sample")
    if config.gt_simplify_m is not None:
        from hipad_data.metrics.map.ground_truth import simplify_lines

        gt = simplify_lines(gt, config.gt_simplify_m)
    matching = match_lines(pred, gt, config)
    order = np.argsort(pred.sample, kind="stable")  # the references concatenate sample by sample
    ap: dict[str, dict[float, float]] = {}
    n_gt, n_pred = {}, {}
    for ci, c in enumerate(MAP_CLASSES):
        rows = order[pred.cls[order] == ci]
        n_gt[c] = int((gt.cls == ci).sum())
        n_pred[c] = len(rows)
        ap[c] = {t: average_precision(matching.tp[t][rows], pred.score[rows], n_gt[c], config.float32)
                 for t in config.thresholds_m}
    return MapResult(ap, n_gt, n_pred, config, list(tokens), pred, gt, matching)
