"""nuScenes detection metrics (``detection_cvpr_2019``), vectorised, reproducing nuscenes-devkit 1.2.0 exactly.

Boxes are struct-of-arrays (:class:`DetBoxes`). The devkit's greedy matching visits predictions by descending
score (ties: the later prediction first) and gives each the nearest untaken GT of its sample; a match only
depends on the earlier predictions *of the same sample*, so all samples are processed together, one
prediction rank at a time. Everything after the matching (cumulative precision / recall, 101-point
``np.interp`` without a monotone envelope, nan-aware running means resampled at each recall's confidence,
``calc_ap`` / ``calc_tp`` from index 11) follows the devkit's arithmetic step by step.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from hipad_data.metrics.detection.config import CLASS_INDEX, TP_METRICS, UNDEFINED_TP, DetectionConfig

F64 = NDArray[np.float64]
I64 = NDArray[np.int64]
NELEM = 101


@dataclass(frozen=True)
class DetBoxes:
    """N boxes in the global frame. sample: (N,) index of the box's sample; cls: (N,) the class's
    ``CLASS_INDEX``; translation: (N, 3); size_wlh: (N, 3) nuScenes (w, l, h); yaw: (N,) radians (devkit
    ``quaternion_yaw``); velocity: (N, 2), NaN allowed; attribute: (N,) index into ATTRIBUTE_NAMES, -1 for '';
    score: (N,) (GT: 0); num_pts: (N,) lidar + radar points (-1: unknown, and every prediction). Order = the
    devkit's order."""

    sample: I64
    cls: I64
    translation: F64
    size_wlh: F64
    yaw: F64
    velocity: F64
    attribute: I64
    score: F64
    num_pts: I64

    def __len__(self) -> int:
        return int(self.sample.shape[0])

    def take(self, idx: NDArray[np.int64] | NDArray[np.bool_]) -> DetBoxes:
        return DetBoxes(self.sample[idx], self.cls[idx], self.translation[idx], self.size_wlh[idx], self.yaw[idx],
                        self.velocity[idx], self.attribute[idx], self.score[idx], self.num_pts[idx])


@dataclass(frozen=True)
class MetricData:
    """The devkit's DetectionMetricData: 101-point curves."""

    recall: F64
    precision: F64
    confidence: F64
    errors: dict[str, F64]

    @classmethod
    def no_predictions(cls) -> MetricData:
        ones = np.ones(NELEM)
        return cls(np.linspace(0, 1, NELEM), np.zeros(NELEM), np.zeros(NELEM), {m: ones for m in TP_METRICS})

    @property
    def max_recall_ind(self) -> int:
        non_zero = np.nonzero(self.confidence)[0]
        return int(non_zero[-1]) if len(non_zero) else 0


def cummean(x: F64) -> F64:
    """nan-aware running mean (all-NaN input -> ones), as the devkit's ``cummean``."""
    if np.isnan(x).sum() == len(x):
        return np.ones(len(x))
    sums = np.nancumsum(x.astype(float))
    counts = np.cumsum(~np.isnan(x))
    return np.asarray(np.divide(sums, counts, out=np.zeros_like(sums), where=counts != 0))


def angle_diff(x: F64, y: F64, period: float) -> F64:
    diff = (x - y + period / 2) % period - period / 2
    return np.asarray(np.where(diff > np.pi, diff - 2 * np.pi, diff))


def match_class(gt: DetBoxes, pred: DetBoxes, n_samples: int, dist_th: float) -> tuple[I64, I64]:
    """Greedy matching of one class's predictions. Returns the predictions' visiting order and, in that order,
    the matched GT row (-1 for a false positive)."""
    order = np.lexsort((-np.arange(len(pred)), -pred.score))  # score desc, later prediction first on ties
    p_sample = pred.sample[order]
    # Rank of each prediction within its sample, in visiting order.
    by_sample = np.argsort(p_sample, kind="stable")
    starts = np.searchsorted(p_sample[by_sample], np.arange(n_samples))
    rank = np.empty(len(order), np.int64)
    rank[by_sample] = np.arange(len(order)) - starts[p_sample[by_sample]]
    # GT of each sample in a padded table (row order = the devkit's order within the sample).
    g_order = np.argsort(gt.sample, kind="stable")
    g_counts = np.bincount(gt.sample, minlength=n_samples)
    g_max = int(g_counts.max()) if len(gt) else 0
    g_start = np.concatenate([[0], np.cumsum(g_counts)[:-1]])
    table = np.full((n_samples, max(g_max, 1)), -1, np.int64)
    col = np.arange(len(gt)) - g_start[gt.sample[g_order]]
    table[gt.sample[g_order], col] = g_order
    taken = np.zeros(table.shape, bool)
    matched = np.full(len(order), -1, np.int64)
    if g_max == 0:
        return order, matched
    gxy = gt.translation[:, :2]
    pxy = pred.translation[order, :2]
    for r in range(int(rank.max()) + 1 if len(rank) else 0):
        rows = np.nonzero(rank == r)[0]
        s = p_sample[rows]
        cand = table[s]  # (n, g_max) GT rows of each prediction's sample
        free = (cand >= 0) & ~taken[s]
        d = gxy[np.maximum(cand, 0)] - pxy[rows, None, :]
        dist = np.where(free, np.sqrt(d[..., 0] * d[..., 0] + d[..., 1] * d[..., 1]), np.inf)
        best = np.argmin(dist, axis=1)  # first minimum, as the devkit's strict '<' update
        hit = dist[np.arange(len(rows)), best] < dist_th
        matched[rows[hit]] = cand[hit, best[hit]]
        taken[s[hit], best[hit]] = True
    return order, matched


def match_errors(g: DetBoxes, p: DetBoxes, gi: I64, pi: I64, class_name: str) -> dict[str, F64]:
    """The devkit's five TP errors of the matched pairs (GT row ``gi``, prediction row ``pi``)."""
    dxy = p.translation[pi, :2] - g.translation[gi, :2]
    dv = p.velocity[pi] - g.velocity[gi]
    w_min = np.minimum(g.size_wlh[gi], p.size_wlh[pi])
    inter = w_min[:, 0] * w_min[:, 1] * w_min[:, 2]
    vol_g = g.size_wlh[gi, 0] * g.size_wlh[gi, 1] * g.size_wlh[gi, 2]
    vol_p = p.size_wlh[pi, 0] * p.size_wlh[pi, 1] * p.size_wlh[pi, 2]
    period = np.pi if class_name == "barrier" else 2 * np.pi
    attr_g = g.attribute[gi]
    return {
        "trans_err": np.sqrt(dxy[:, 0] * dxy[:, 0] + dxy[:, 1] * dxy[:, 1]),
        "vel_err": np.sqrt(dv[:, 0] * dv[:, 0] + dv[:, 1] * dv[:, 1]),
        "scale_err": 1 - inter / (vol_g + vol_p - inter),
        "orient_err": np.abs(angle_diff(g.yaw[gi], p.yaw[pi], period)),
        "attr_err": np.where(attr_g < 0, np.nan, 1 - (attr_g == p.attribute[pi]).astype(float)),
    }


Matches = dict[tuple[int, float], tuple[I64, I64]]  # (class, threshold) -> match_class's (order, matched)


def accumulate(gt: DetBoxes, pred: DetBoxes, n_samples: int, cls: int, class_name: str,
               dist_th: float, *, filtered: bool = False, matches: Matches | None = None) -> MetricData:
    """One class and one distance threshold: the devkit's ``accumulate``. ``filtered``: the boxes are already
    only those of class ``cls``. ``matches`` receives the greedy matching (none when the class has no GT)."""
    g = gt if filtered else gt.take(gt.cls == cls)
    npos = len(g)
    if npos == 0:
        return MetricData.no_predictions()
    p = pred if filtered else pred.take(pred.cls == cls)
    order, matched = match_class(g, p, n_samples, dist_th)
    if matches is not None:
        matches[(cls, dist_th)] = (order, matched)
    is_tp = matched >= 0
    if not is_tp.any():
        return MetricData.no_predictions()
    conf_all = p.score[order]
    tp = np.cumsum(is_tp).astype(float)
    fp = np.cumsum(~is_tp).astype(float)
    prec = tp / (fp + tp)
    rec = tp / float(npos)
    rec_interp = np.linspace(0, 1, NELEM)
    prec_i = np.interp(rec_interp, rec, prec, right=0)
    conf_i = np.interp(rec_interp, rec, conf_all, right=0)
    gi, pi = matched[is_tp], order[is_tp]
    errors = match_errors(g, p, gi, pi, class_name)
    match_conf = p.score[pi]
    out = {k: np.interp(conf_i[::-1], match_conf[::-1], cummean(v)[::-1])[::-1] for k, v in errors.items()}
    return MetricData(rec_interp, prec_i, conf_i, out)


def calc_ap(md: MetricData, min_recall: float, min_precision: float) -> float:
    prec = np.copy(md.precision)[round(100 * min_recall) + 1:]
    prec -= min_precision
    prec[prec < 0] = 0
    return float(np.mean(prec)) / (1.0 - min_precision)


def calc_tp(md: MetricData, min_recall: float, metric: str) -> float:
    first = round(100 * min_recall) + 1
    last = md.max_recall_ind
    if last < first:
        return 1.0
    return float(np.mean(md.errors[metric][first:last + 1]))


@dataclass(frozen=True)
class DetectionResult:
    label_aps: dict[str, dict[float, float]]
    label_tp: dict[str, dict[str, float]]
    cfg: DetectionConfig

    @property
    def mean_ap(self) -> float:
        return float(np.mean([float(np.mean(list(v.values()))) for v in self.label_aps.values()]))

    @property
    def tp_errors(self) -> dict[str, float]:
        return {m: float(np.nanmean([self.label_tp[c][m] for c in self.cfg.class_names])) for m in TP_METRICS}

    @property
    def nd_score(self) -> float:
        scores = [max(0.0, 1.0 - e) for e in self.tp_errors.values()]
        total = float(self.cfg.mean_ap_weight * self.mean_ap + np.sum(scores))
        return total / float(self.cfg.mean_ap_weight + len(scores))

    def to_report(self) -> dict[str, object]:
        short = {"trans_err": "mATE", "scale_err": "mASE", "orient_err": "mAOE", "vel_err": "mAVE",
                 "attr_err": "mAAE"}
        per_class: dict[str, dict[str, float]] = {}
        for c in self.cfg.class_names:
            row = {"AP": float(np.mean(list(self.label_aps[c].values())))}
            row.update({f"AP@{th:.1f}": self.label_aps[c][th] for th in self.cfg.dist_ths})
            row.update({short[m][1:]: self.label_tp[c][m] for m in TP_METRICS})
            per_class[c] = row
        return {"mAP": self.mean_ap, "NDS": self.nd_score, **{short[m]: v for m, v in self.tp_errors.items()},
                "per_class": per_class}


def evaluate_detection(gt: DetBoxes, pred: DetBoxes, n_samples: int, cfg: DetectionConfig,
                       matches: Matches | None = None) -> DetectionResult:
    """The devkit's ``DetectionEval.evaluate`` on already filtered boxes; ``matches`` (optional) collects each
    class's and threshold's matching, for the per-box tables."""
    label_aps: dict[str, dict[float, float]] = {}
    label_tp: dict[str, dict[str, float]] = {}
    for name in cfg.class_names:
        ci = CLASS_INDEX[name]
        label_aps[name] = {}
        tp_md = None
        g_c, p_c = gt.take(gt.cls == ci), pred.take(pred.cls == ci)
        for th in cfg.dist_ths:
            md = accumulate(g_c, p_c, n_samples, ci, name, th, filtered=True, matches=matches)
            label_aps[name][th] = calc_ap(md, cfg.min_recall, cfg.min_precision)
            if th == cfg.dist_th_tp:
                tp_md = md
        tp_data = tp_md if tp_md is not None else MetricData.no_predictions()
        label_tp[name] = {m: (np.nan if m in UNDEFINED_TP.get(name, ()) else calc_tp(tp_data, cfg.min_recall, m))
                          for m in TP_METRICS}
    return DetectionResult(label_aps, label_tp, cfg)
