"""minADE, minFDE, MR and EPA on matched detections, per protocol (see :mod:`hipad_data.metrics.motion.config`).

Distances are Euclidean in the world xy plane: ``sqrt(dx*dx + dy*dy)`` per step, as ``np.linalg.norm`` of the
references. A GT agent's number of valid steps L is, for ``sparsedrive``, the length of the valid prefix of its
future (the reference's list of following annotations) and, for ``vad``, the count of valid flags (the
reference's quirk: it averages the *first* n steps, where a masked step repeats the position before it, VAD's
zero offset); ``vip3d`` uses every step's flag.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.optimize import linear_sum_assignment

from hipad_data.metrics.detection.config import CLASS_INDEX
from hipad_data.metrics.detection.evaluate import NELEM, cummean
from hipad_data.metrics.motion.config import DYNAMIC_CLASSES, MotionConfig, MotionProtocol
from hipad_data.metrics.motion.data import MotionGT, MotionPreds

F64 = NDArray[np.float64]
I64 = NDArray[np.int64]
BOOL = NDArray[np.bool_]
ERRORS = ("minADE", "minFDE", "MR")


@dataclass(frozen=True)
class ClassMotion:
    """One reported class: ``values`` (minADE m, minFDE m, MR and EPA in [0, 1] or below 0 for EPA; NaN: no GT),
    the counts ``n_gt``, ``n_pred``, ``n_matched``, and per prediction (rows of :class:`MotionPreds`, -1 / NaN
    where not scored): ``matched_gt`` (GT row), ``ade``, ``fde``, ``miss``, ``epa_pair`` (bool)."""

    values: dict[str, float]
    n_gt: int
    n_pred: int
    n_matched: int
    pred_rows: I64
    matched_gt: I64
    ade: F64
    fde: F64
    miss: F64
    epa_pair: BOOL


def _dist(pred: MotionPreds, gt: MotionGT, pi: I64, gi: I64, steps: int) -> F64:
    """(M, K, steps) distances of each pair's modes to the GT future."""
    d = pred.trajs_m[pi, :, :steps] - gt.future_m[gi][:, None, :steps]
    return np.sqrt(d[..., 0] * d[..., 0] + d[..., 1] * d[..., 1])


def prefix_steps(valid: BOOL) -> I64:
    """(M,) the length of each row's leading run of valid steps."""
    return np.asarray(np.where(valid.all(axis=1), valid.shape[1], np.argmin(valid, axis=1)), np.int64)


def pair_errors(dist: F64, n_valid: I64, miss_m: float, mr_over_steps: bool) -> tuple[F64, F64, F64]:
    """(M,) minADE (mean over the first ``n_valid`` steps, min over modes), minFDE (step ``n_valid``) and miss:
    ``mr_over_steps``: min over modes of the max over those steps > ``miss_m``, else minFDE > ``miss_m``.
    ``dist``: (M, K, T); ``n_valid`` 0 gives 0, 0, 0 (the references' empty future)."""
    m = len(dist)
    ade, fde, miss = np.zeros(m), np.zeros(m), np.zeros(m)
    for L in np.unique(n_valid).tolist():
        if L == 0:
            continue
        r = np.flatnonzero(n_valid == L)
        d = np.ascontiguousarray(dist[r, :, :L])
        ade[r] = d.mean(axis=2).min(axis=1)
        fde[r] = d[:, :, -1].min(axis=1)
        miss[r] = (d.max(axis=2).min(axis=1) if mr_over_steps else fde[r]) > miss_m
    return ade, fde, miss


def greedy(gt_sample: I64, gt_xy: F64, p_sample: I64, p_xy: F64, score: F64, n_samples: int,
           accept: Callable[[I64, I64, F64], BOOL]) -> tuple[I64, I64]:
    """The devkit's greedy matching, all samples at once: predictions by descending score (ties: the later one
    first), each takes the nearest free GT of its sample (first on ties) when ``accept(pred_rows, gt_rows,
    distance)`` holds. Returns the (N,) visiting order and, in that order, the matched GT row (-1: none)."""
    order = np.lexsort((-np.arange(len(score)), -score))
    ps = p_sample[order]
    by_sample = np.argsort(ps, kind="stable")
    starts = np.searchsorted(ps[by_sample], np.arange(n_samples))
    rank = np.empty(len(order), np.int64)
    rank[by_sample] = np.arange(len(order)) - starts[ps[by_sample]]
    g_order = np.argsort(gt_sample, kind="stable")
    g_counts = np.bincount(gt_sample, minlength=n_samples)
    g_max = int(g_counts.max()) if len(gt_sample) else 0
    matched = np.full(len(order), -1, np.int64)
    if g_max == 0 or not len(order):
        return order, matched
    g_start = np.concatenate([[0], np.cumsum(g_counts)[:-1]])
    table = np.full((n_samples, g_max), -1, np.int64)
    table[gt_sample[g_order], np.arange(len(g_order)) - g_start[gt_sample[g_order]]] = g_order
    taken = np.zeros(table.shape, bool)
    pxy = p_xy[order]
    for r in range(int(rank.max()) + 1):
        rows = np.flatnonzero(rank == r)
        s = ps[rows]
        cand = table[s]
        free = (cand >= 0) & ~taken[s]
        d = gt_xy[np.maximum(cand, 0)] - pxy[rows, None, :]
        dist = np.where(free, np.sqrt(d[..., 0] * d[..., 0] + d[..., 1] * d[..., 1]), np.inf)
        best = np.argmin(dist, axis=1)
        bd = dist[np.arange(len(rows)), best]
        hit = np.isfinite(bd)
        hit[hit] = accept(order[rows[hit]], cand[hit, best[hit]], bd[hit])
        matched[rows[hit]] = cand[hit, best[hit]]
        taken[s[hit], best[hit]] = True
    return order, matched


def _tp_curve(values: F64, match_conf: F64, conf_all: F64, is_tp: BOOL, npos: int, min_recall: float) -> float:
    """The devkit's TP error through its curve: running mean in score order, read at each recall bin's
    confidence, averaged from bin ``round(100 min_recall) + 1`` to the last bin with a non-zero confidence."""
    rec = np.cumsum(is_tp).astype(float) / float(npos)
    conf = np.interp(np.linspace(0, 1, NELEM), rec, conf_all, right=0)
    curve = np.interp(conf[::-1], match_conf[::-1], cummean(values)[::-1])[::-1]
    first = round(100 * min_recall) + 1
    non_zero = np.nonzero(conf)[0]
    last = int(non_zero[-1]) if len(non_zero) else 0
    return 1.0 if last < first else float(np.mean(curve[first:last + 1]))


def _sparsedrive_class(pred: MotionPreds, gt: MotionGT, g_rows: I64, p_rows: I64, cfg: MotionConfig) -> ClassMotion:
    n_s, steps = len(gt.tokens), cfg.steps
    n_valid = np.minimum(prefix_steps(gt.valid[:, :steps]), steps)
    gs, gxy = gt.sample[g_rows], gt.center_m[g_rows]
    ps, pxy, sc = pred.sample[p_rows], pred.center_m[p_rows], pred.score[p_rows]
    n = len(p_rows)
    out = {k: np.full(n, np.nan) for k in ("ade", "fde", "miss")}
    matched_gt = np.full(n, -1, np.int64)
    npos = len(g_rows)
    nan4 = {k: float("nan") for k in (*ERRORS, "EPA")}
    if npos == 0:
        return ClassMotion(nan4, 0, n, 0, p_rows, matched_gt, out["ade"], out["fde"], out["miss"], np.zeros(n, bool))
    order, m = greedy(gs, gxy, ps, pxy, sc, n_s, lambda pi, gi, d: d < cfg.match_m)
    is_tp = m >= 0
    pi, gi = order[is_tp], g_rows[m[is_tp]]
    dist = _dist(pred, gt, p_rows[pi], gi, steps)
    ade, fde, miss = pair_errors(dist, n_valid[gi], cfg.miss_m, True)
    matched_gt[pi] = gi
    out["ade"][pi], out["fde"][pi], out["miss"][pi] = ade, fde, miss

    def fde_ok(pi2: I64, gi2: I64, d: F64) -> BOOL:
        g = g_rows[gi2]
        last = np.minimum(n_valid[g], steps)
        ok = last > 0
        e = pred.trajs_m[p_rows[pi2], :, np.maximum(last - 1, 0)] - gt.future_m[g, np.maximum(last - 1, 0)][:, None]
        err = np.sqrt(e[..., 0] * e[..., 0] + e[..., 1] * e[..., 1]).min(axis=1)
        return np.asarray((d < cfg.match_m) & ok & (err < cfg.miss_m), bool)

    order2, m2 = greedy(gs, gxy, ps, pxy, sc, n_s, fde_ok)
    pair = np.zeros(n, bool)
    pair[order2[m2 >= 0]] = True
    n_fp = int((~is_tp).sum())
    epa = (int(pair.sum()) - cfg.fp_penalty * n_fp) / npos
    if not is_tp.any():  # UniAD's no-match case (SparseDrive itself raises): errors 1, EPA 0
        values = {"minADE": 1.0, "minFDE": 1.0, "MR": 1.0, "EPA": 0.0}
    else:
        conf_all, match_conf = sc[order], sc[pi]
        values = {k: _tp_curve(v, match_conf, conf_all, is_tp, npos, cfg.min_recall)
                  for k, v in (("minADE", ade), ("minFDE", fde), ("MR", miss))}
        values["EPA"] = epa
    return ClassMotion(values, npos, n, int(is_tp.sum()), p_rows, matched_gt, out["ade"], out["fde"], out["miss"],
                       pair)


def _assign(gt: MotionGT, pred: MotionPreds, g_rows: I64, p_rows: I64, n_s: int, big: float,
            gate: float) -> tuple[I64, I64]:
    """Per sample, minimum-cost assignment of predictions to GT by centre distance (pairs beyond ``gate``
    costed ``big``), pairs kept when within ``gate`` (inclusive). Returns matched (prediction row, GT row)."""
    gi_all, pi_all = [], []
    g_by = np.argsort(gt.sample[g_rows], kind="stable")
    p_by = np.argsort(pred.sample[p_rows], kind="stable")
    g_s, p_s = gt.sample[g_rows][g_by], pred.sample[p_rows][p_by]
    gb = np.searchsorted(g_s, np.arange(n_s + 1))
    pb = np.searchsorted(p_s, np.arange(n_s + 1))
    for s in np.flatnonzero((np.diff(gb) > 0) & (np.diff(pb) > 0)).tolist():
        g = g_rows[g_by[gb[s]:gb[s + 1]]]
        p = p_rows[p_by[pb[s]:pb[s + 1]]]
        d = gt.center_m[g][:, None, :] - pred.center_m[p][None, :, :]
        dist = np.sqrt(d[..., 0] * d[..., 0] + d[..., 1] * d[..., 1])
        r, c = linear_sum_assignment(np.where(dist > gate, big, dist))
        ok = dist[r, c] <= gate
        gi_all.append(g[r[ok]])
        pi_all.append(p[c[ok]])
    if not gi_all:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    return np.concatenate(pi_all), np.concatenate(gi_all)


def _in_region(gt: MotionGT, region: tuple[float, float], strict: bool) -> BOOL:
    d = gt.center_m - gt.ego_xy_m[gt.sample]
    yaw = gt.ego_yaw_rad[gt.sample]
    x = np.cos(yaw) * d[:, 0] + np.sin(yaw) * d[:, 1]
    y = -np.sin(yaw) * d[:, 0] + np.cos(yaw) * d[:, 1]
    if strict:
        return np.asarray((np.abs(x) < region[0]) & (np.abs(y) < region[1]), bool)
    return np.asarray((np.abs(x) <= region[0]) & (np.abs(y) <= region[1]), bool)


def _mean(v: F64) -> float:
    return float(np.mean(v)) if len(v) else float("nan")


def _vip3d(pred: MotionPreds, gt: MotionGT, cfg: MotionConfig) -> dict[str, ClassMotion]:
    dyn = np.array([CLASS_INDEX[c] for c in DYNAMIC_CLASSES])
    g_rows = np.flatnonzero(np.isin(gt.cls, dyn) & _in_region(gt, cfg.region_m, strict=False))
    # ViP3D scores every predicted agent; its tracker only outputs these classes, so predictions of the other
    # detection classes (cones, barriers, construction vehicles) are not agents here.
    p_rows = np.flatnonzero(np.isin(pred.cls, dyn))
    pi, gi = _assign(gt, pred, g_rows, p_rows, len(gt.tokens), 10000.0, cfg.match_m)
    steps = cfg.steps
    valid = gt.valid[gi, :steps]
    dist = _dist(pred, gt, pi, gi, steps)
    n_v = valid.sum(axis=1)
    has = n_v > 0
    ade = (np.where(valid[:, None, :], dist, 0.0).sum(axis=2) / np.maximum(n_v, 1)[:, None]).min(axis=1)
    last = valid[:, steps - 1]
    fde = dist[:, :, steps - 1].min(axis=1)
    miss = fde > cfg.miss_m
    n_gt_last = int(gt.valid[g_rows, steps - 1].sum())
    hits = int((last & ~miss).sum())
    epa = max(0.0, (hits - cfg.fp_penalty * (len(p_rows) - len(pi))) / n_gt_last) if n_gt_last else float("nan")
    values = {"minADE": _mean(ade[has]), "minFDE": _mean(fde[last]), "MR": _mean(miss[last].astype(float)),
              "EPA": epa}
    return {"all": _per_pred(values, len(g_rows), p_rows, pi, gi, np.where(has, ade, np.nan),
                             np.where(last, fde, np.nan), np.where(last, miss, np.nan), last & ~miss)}


def _per_pred(values: dict[str, float], n_gt: int, p_rows: I64, pi: I64, gi: I64, ade: F64, fde: F64, miss: F64,
              pair: BOOL) -> ClassMotion:
    where = np.full(int(p_rows.max()) + 1 if len(p_rows) else 0, -1, np.int64)
    where[p_rows] = np.arange(len(p_rows))
    n = len(p_rows)
    cols = {k: np.full(n, np.nan) for k in ("ade", "fde", "miss")}
    matched_gt = np.full(n, -1, np.int64)
    ep = np.zeros(n, bool)
    loc = where[pi]
    matched_gt[loc], cols["ade"][loc], cols["fde"][loc], cols["miss"][loc], ep[loc] = gi, ade, fde, miss, pair
    return ClassMotion(values, n_gt, n, len(pi), p_rows, matched_gt, cols["ade"], cols["fde"], cols["miss"], ep)


def hold_last(future_m: F64, valid: BOOL, start_m: F64) -> F64:
    """(M, T, 2) ``future_m`` where each invalid step repeats the previous step's position (the first repeats
    ``start_m``, (M, 2))."""
    m, t = valid.shape
    idx = np.where(valid, np.arange(t)[None, :], -1)
    last = np.maximum.accumulate(idx, axis=1)  # the latest valid step at or before each step, -1 for none
    out = future_m[np.arange(m)[:, None], np.maximum(last, 0)]
    return np.where((last >= 0)[..., None], out, start_m[:, None, :])


def _vad(pred: MotionPreds, gt: MotionGT, cfg: MotionConfig) -> dict[str, ClassMotion]:
    dyn = np.array([CLASS_INDEX[c] for c in DYNAMIC_CLASSES])
    g_rows = np.flatnonzero(np.isin(gt.cls, dyn) & _in_region(gt, cfg.region_m, strict=True) & (gt.num_pts != 0))
    keep = np.isin(pred.cls, dyn)
    if cfg.score_above is not None:
        keep &= pred.score > cfg.score_above
    p_rows = np.flatnonzero(keep)
    pi, gi = _assign(gt, pred, g_rows, p_rows, len(gt.tokens), 1e6, cfg.match_m)
    steps = cfg.steps
    valid = gt.valid[gi, :steps]
    n_v = valid.sum(axis=1)
    # VAD stores futures as per-step offsets, zero where masked: a masked step repeats the position before it.
    held = dataclasses.replace(gt, future_m=hold_last(gt.future_m, gt.valid, gt.center_m))
    dist = _dist(pred, held, pi, gi, steps)
    ade = np.full(len(gi), np.nan)
    for n in np.unique(n_v[n_v > 0]).tolist():  # the first n steps, whatever the flags' positions
        r = np.flatnonzero(n_v == n)
        ade[r] = np.ascontiguousarray(dist[r, :, :n]).mean(axis=2).min(axis=1)
    full = n_v == steps
    fde = np.where(full, dist[:, :, steps - 1].min(axis=1), np.nan)
    hit = full & (fde <= cfg.miss_m)
    out: dict[str, ClassMotion] = {}
    all_full: BOOL = np.asarray(gt.valid[:, :steps].all(axis=1), bool)
    for name, members in cfg.classes.items():
        ids = np.array([CLASS_INDEX[c] for c in members])
        g_c = g_rows[np.isin(gt.cls[g_rows], ids)]
        in_c = np.isin(gt.cls[gi], ids)
        p_c = p_rows[np.isin(pred.cls[p_rows], ids)]
        fp = int(len(p_c) - np.isin(pi, p_c).sum())
        n_gt = int(all_full[g_c].sum())
        n_ade, n_fde = int((in_c & (n_v > 0)).sum()), int((in_c & full).sum())
        values = {"minADE": float(np.nansum(ade[in_c])) / n_ade if n_ade else float("nan"),
                  "minFDE": float(np.nansum(fde[in_c])) / n_fde if n_fde else float("nan"),
                  "MR": int((in_c & full & ~hit).sum()) / n_fde if n_fde else float("nan"),
                  "EPA": (int((in_c & hit).sum()) - cfg.fp_penalty * fp) / n_gt if n_gt else float("nan")}
        sel = np.isin(pi, p_c)
        miss = np.where(full, (~hit).astype(float), np.nan)
        out[name] = _per_pred(values, n_gt, p_c, pi[sel], gi[sel], ade[sel], fde[sel], miss[sel], hit[sel])
    return out


def motion_metrics(pred: MotionPreds, gt: MotionGT, cfg: MotionConfig) -> dict[str, ClassMotion]:
    """Every reported class of ``cfg.protocol`` (sparsedrive / vad: car, pedestrian; vip3d: all)."""
    if cfg.protocol is MotionProtocol.VIP3D:
        return _vip3d(pred, gt, cfg)
    if cfg.protocol is MotionProtocol.VAD:
        return _vad(pred, gt, cfg)
    d_g = gt.center_m - gt.ego_xy_m[gt.sample]
    d_p = pred.center_m - gt.ego_xy_m[pred.sample]
    r_g = np.sqrt(d_g[:, 0] * d_g[:, 0] + d_g[:, 1] * d_g[:, 1])
    r_p = np.sqrt(d_p[:, 0] * d_p[:, 0] + d_p[:, 1] * d_p[:, 1])
    out = {}
    for name, members in cfg.classes.items():
        ids = np.array([CLASS_INDEX[c] for c in members])
        lim = cfg.class_range_m[name]
        g_rows = np.flatnonzero(np.isin(gt.cls, ids) & (r_g < lim) & (gt.num_pts != 0))
        p_rows = np.flatnonzero(np.isin(pred.cls, ids) & (r_p < lim))
        out[name] = _sparsedrive_class(pred, gt, g_rows, p_rows, cfg)
    return out
