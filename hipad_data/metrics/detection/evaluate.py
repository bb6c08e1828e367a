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

from hipad_data.metrics.detection.boxes import DetBoxes
from hipad_data.metrics.detection.config import CLASS_INDEX, TP_METRICS, UNDEFINED_TP, DetectionConfig

F64 = NDArray[np.float64]
I64 = NDArray[np.int64]
NELEM = 101


@dataclass(frozen=True)
class MetricData:
    """The devkit's DetectionMetricData of one class and threshold: (101,) curves over the recall bins 0, 0.01
    .. 1 of ``precision``, ``confidence`` (the score reaching that recall; 0 past the highest recall) and each TP
    error of ``errors`` (units as in :class:`ClassMetrics`)."""

    recall: F64
    precision: F64
    confidence: F64
    errors: dict[str, F64]

    @classmethod
    def no_predictions(cls) -> MetricData:
        """The devkit's ``no_predictions()``: precision and confidence 0, every error 1."""
        ones = np.ones(NELEM)
        return cls(np.linspace(0, 1, NELEM), np.zeros(NELEM), np.zeros(NELEM), {m: ones for m in TP_METRICS})

    @property
    def max_recall_ind(self) -> int:
        """Index of the last recall bin with a non-zero confidence (0 if none): the highest recall reached."""
        non_zero = np.nonzero(self.confidence)[0]
        return int(non_zero[-1]) if len(non_zero) else 0


def cummean(x: F64) -> F64:
    """(N,) -> (N,) nan-aware running mean (all-NaN input -> ones), as the devkit's ``cummean``."""
    if np.isnan(x).sum() == len(x):
        return np.ones(len(x))
    sums = np.nancumsum(x.astype(float))
    counts = np.cumsum(~np.isnan(x))
    return np.asarray(np.divide(sums, counts, out=np.zeros_like(sums), where=counts != 0))


def angle_diff(x: F64, y: F64, period: float) -> F64:
    """(N,) signed differences of the angles ``x`` - ``y`` (radians) wrapped to ``period`` (2 pi, or pi for the
    symmetric barrier), as the devkit's ``angle_diff``."""
    diff = (x - y + period / 2) % period - period / 2
    return np.asarray(np.where(diff > np.pi, diff - 2 * np.pi, diff))


def match_class(gt: DetBoxes, pred: DetBoxes, n_samples: int, dist_th: float) -> tuple[I64, I64]:
    """Greedy matching of one class's predictions to its GT (global frame; ``sample`` indices below
    ``n_samples``) by centre distance in xy, strictly below ``dist_th`` metres. Returns the (N,) visiting order
    of the predictions and, in that order, the (N,) matched GT row (-1 for a false positive)."""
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
    gxy = gt.translation_m[:, :2]
    pxy = pred.translation_m[order, :2]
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
    """The devkit's five TP errors of the (M,) matched pairs (GT row ``gi``, prediction row ``pi``), each (M,):
    ``trans_err`` xy centre distance (m), ``vel_err`` xy velocity difference (m/s), ``scale_err`` 1 - the IoU of
    the aligned boxes, ``orient_err`` |yaw difference| (rad, modulo pi for barriers), ``attr_err`` 1 - attribute
    agreement (NaN when the GT has none)."""
    dxy = p.translation_m[pi, :2] - g.translation_m[gi, :2]
    dv = p.velocity_mps[pi] - g.velocity_mps[gi]
    w_min = np.minimum(g.size_wlh_m[gi], p.size_wlh_m[pi])
    inter = w_min[:, 0] * w_min[:, 1] * w_min[:, 2]
    vol_g = g.size_wlh_m[gi, 0] * g.size_wlh_m[gi, 1] * g.size_wlh_m[gi, 2]
    vol_p = p.size_wlh_m[pi, 0] * p.size_wlh_m[pi, 1] * p.size_wlh_m[pi, 2]
    period = np.pi if class_name == "barrier" else 2 * np.pi
    attr_g = g.attribute[gi]
    return {
        "trans_err": np.sqrt(dxy[:, 0] * dxy[:, 0] + dxy[:, 1] * dxy[:, 1]),
        "vel_err": np.sqrt(dv[:, 0] * dv[:, 0] + dv[:, 1] * dv[:, 1]),
        "scale_err": 1 - inter / (vol_g + vol_p - inter),
        "orient_err": np.abs(angle_diff(g.yaw_rad[gi], p.yaw_rad[pi], period)),
        "attr_err": np.where(attr_g < 0, np.nan, 1 - (attr_g == p.attribute[pi]).astype(float)),
    }


#: (class index, distance threshold) -> :func:`match_class`'s (visiting order, matched GT row) of that class's
#: predictions (rows of the class's predictions, in their given order); only classes with GT have an entry.
Matching = dict[tuple[int, float], tuple[I64, I64]]


def _accumulate(g: DetBoxes, p: DetBoxes, n_samples: int, class_name: str,
                dist_th: float) -> tuple[MetricData, tuple[I64, I64] | None]:
    """:func:`accumulate` on one class's boxes, and its matching (None when the class has no GT)."""
    npos = len(g)
    if npos == 0:
        return MetricData.no_predictions(), None
    order, matched = match_class(g, p, n_samples, dist_th)
    is_tp = matched >= 0
    if not is_tp.any():
        return MetricData.no_predictions(), (order, matched)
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
    return MetricData(rec_interp, prec_i, conf_i, out), (order, matched)


def accumulate(gt: DetBoxes, pred: DetBoxes, n_samples: int, cls: int, class_name: str,
               dist_th: float, *, filtered: bool = False) -> MetricData:
    """One class and one distance threshold (metres): the devkit's ``accumulate``. ``gt`` and ``pred`` are the
    filtered boxes of every class (or, with ``filtered``, only those of class ``cls``); ``n_samples``: S, the
    number of samples their ``sample`` indices count."""
    g = gt if filtered else gt.take(gt.cls == cls)
    p = pred if filtered else pred.take(pred.cls == cls)
    return _accumulate(g, p, n_samples, class_name, dist_th)[0]


def calc_ap(md: MetricData, min_recall: float, min_precision: float) -> float:
    """The devkit's ``calc_ap``: mean precision above ``min_precision`` over the recall bins past
    ``min_recall`` (both fractions in [0, 1)), normalised to [0, 1]."""
    prec = np.copy(md.precision)[round(100 * min_recall) + 1:]
    prec -= min_precision
    prec[prec < 0] = 0
    return float(np.mean(prec)) / (1.0 - min_precision)


def calc_tp(md: MetricData, min_recall: float, metric: str) -> float:
    """The devkit's ``calc_tp``: the mean of one TP error curve from the bin past ``min_recall`` up to the
    highest recall reached (1.0 when it reaches none)."""
    first = round(100 * min_recall) + 1
    last = md.max_recall_ind
    if last < first:
        return 1.0
    return float(np.mean(md.errors[metric][first:last + 1]))


@dataclass(frozen=True)
class ClassMetrics:
    """The devkit's ``DetectionMetrics`` before the summary: ``label_aps[class][threshold_m]`` (AP in [0, 1]) and
    ``label_tp[class][tp_metric]`` (metres, 1 - IoU, radians, m/s, 1 - accuracy; NaN where undefined), and the
    greedy ``matching`` behind them (for the per-box tables)."""

    label_aps: dict[str, dict[float, float]]
    label_tp: dict[str, dict[str, float]]
    matching: Matching


def class_metrics(gt: DetBoxes, pred: DetBoxes, n_samples: int, cfg: DetectionConfig) -> ClassMetrics:
    """The devkit's ``DetectionEval.evaluate`` on already filtered boxes (global frame; ``sample`` indices below
    ``n_samples``): AP per class and threshold, TP errors per class at ``cfg.dist_th_tp``."""
    label_aps: dict[str, dict[float, float]] = {}
    label_tp: dict[str, dict[str, float]] = {}
    matching: Matching = {}
    for name in cfg.class_names:
        ci = CLASS_INDEX[name]
        label_aps[name] = {}
        tp_md = None
        g_c, p_c = gt.take(gt.cls == ci), pred.take(pred.cls == ci)
        for th in cfg.dist_ths:
            md, match = _accumulate(g_c, p_c, n_samples, name, th)
            if match is not None:
                matching[(ci, th)] = match
            label_aps[name][th] = calc_ap(md, cfg.min_recall, cfg.min_precision)
            if th == cfg.dist_th_tp:
                tp_md = md
        tp_data = tp_md if tp_md is not None else MetricData.no_predictions()
        label_tp[name] = {m: (np.nan if m in UNDEFINED_TP.get(name, ()) else calc_tp(tp_data, cfg.min_recall, m))
                          for m in TP_METRICS}
    return ClassMetrics(label_aps, label_tp, matching)
