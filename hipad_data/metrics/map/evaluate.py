"""Chamfer-distance AP of vector maps, vectorised, reproducing MapTR's and SparseDrive's evaluation.

Steps (reference/perception-metrics.md section 2): resample every line to N points; for each prediction, the
Chamfer distance to every GT line of its sample and class (``maptr``: only pairs whose 2 m buffers intersect;
the others can never match); each prediction looks at its nearest GT only (first on ties); in descending score
order per sample (numpy's default argsort, as both references), it is a TP iff that distance <= threshold and the
GT is still free. Then per class and threshold, over all samples: cumulative TP / FP in descending score,
recall = TP / max(#GT, eps), precision = TP / max(TP + FP, eps), VOC area AP.

Exactness: a pair whose Chamfer distance exceeds the largest threshold can neither match nor be the nearest GT
of a prediction that matches, so such pairs are dropped, which changes no TP / FP decision: first by bounding
boxes (lying farther apart than the threshold), then by a lower bound (each point's distance to boxes around
runs of the other line's points), then by the distance itself; the buffer gate is decided for the remaining pairs only.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import shapely
from numpy.typing import NDArray

from hipad_data.metrics.map.config import MAP_CLASSES, MapConfig, MapVariant
from hipad_data.metrics.map.polylines import MapPolylines

F64 = NDArray[np.float64]
I64 = NDArray[np.int64]
_PAIR_BLOCK = 1 << 17  # point pairs per distance step (small enough to stay in the CPU cache)


@dataclass(frozen=True)
class MapMatching:
    """What the matching found for every prediction (rows in the given order): ``nearest_gt`` (N,) int64 row of
    its nearest GT line, ``chamfer_m`` (N,) the Chamfer distance to it (m), both only within reach (the largest
    threshold; else -1 and inf, as no TP / FP decision depends on which farther line is nearest), and ``tp``
    threshold -> (N,) bool."""

    nearest_gt: I64
    chamfer_m: F64
    tp: dict[float, NDArray[np.bool_]]


def candidate_pairs(pred: MapPolylines, gt: MapPolylines, pred_box: F64, gt_box: F64,
                    reach_m: float) -> tuple[I64, I64]:
    """(K,) prediction rows and (K,) GT rows of the same sample and class whose point bounding boxes
    (``*_box``: (N, 4) min x, min y, max x, max y) are at most ``reach_m`` apart."""
    n_cls = len(MAP_CLASSES)
    key_p = pred.sample * n_cls + pred.cls
    key_g = gt.sample * n_cls + gt.cls
    order_g = np.argsort(key_g, kind="stable")
    sorted_g = key_g[order_g]
    lo = np.searchsorted(sorted_g, key_p, side="left")
    hi = np.searchsorted(sorted_g, key_p, side="right")
    count = hi - lo
    p_rows = np.repeat(np.arange(len(pred), dtype=np.int64), count)
    start = np.repeat(lo - (np.cumsum(count) - count), count)
    g_rows = order_g[start + np.arange(int(count.sum()), dtype=np.int64)] if len(p_rows) else np.zeros(0, np.int64)
    pb, gb = pred_box[p_rows], gt_box[g_rows]
    gap_x = np.maximum(0.0, np.maximum(pb[:, 0] - gb[:, 2], gb[:, 0] - pb[:, 2]))
    gap_y = np.maximum(0.0, np.maximum(pb[:, 1] - gb[:, 3], gb[:, 1] - pb[:, 3]))
    near = (gap_x <= reach_m) & (gap_y <= reach_m)
    return p_rows[near], g_rows[near]


def _near_inside(pts: F64, lines: F64, i: I64, j: I64, r_m: float) -> NDArray[np.bool_]:
    """(K,) does point ``i[k]`` of ``pts[k]`` lie strictly inside the flat-ended rectangle of half width ``r_m``
    around one of the two segments of ``lines[k]`` that meet at its vertex ``j[k]``? (``pts``, ``lines``: (K, n,
    2).) Such a point lies in both buffers (a line lies in its own buffer, a segment's rectangle in its line's
    buffer). A margin of 1e-9 m keeps GEOS's rounding of the buffer outline out of the decision."""
    k = np.arange(len(pts))
    n = lines.shape[1]
    p = pts[k, i]
    out = np.zeros(len(pts), bool)
    for lo_off in (-1, 0):
        lo = np.clip(j + lo_off, 0, n - 2)
        a, d = lines[k, lo], lines[k, lo + 1] - lines[k, lo]
        ll = d[:, 0] * d[:, 0] + d[:, 1] * d[:, 1]
        w = p - a
        with np.errstate(invalid="ignore", divide="ignore"):
            t = (w[:, 0] * d[:, 0] + w[:, 1] * d[:, 1]) / ll
            cross = np.abs(w[:, 0] * d[:, 1] - w[:, 1] * d[:, 0]) / np.sqrt(ll)
        out |= (ll > 0) & (t > 1e-9) & (t < 1 - 1e-9) & (cross < r_m - 1e-9)
    return out


def buffers_intersect(pred_pts: F64, gt_pts: F64, p_rows: I64, g_rows: I64, closest: tuple[I64, I64],
                      buffer_m: float) -> NDArray[np.bool_]:
    """(K,) MapTR's gate: do the resampled lines' buffers (``buffer_m``, flat caps, mitre joins) intersect?
    ``closest``: (K,) the indices of each pair's closest points (prediction point, GT point). When one of them
    lies strictly inside a segment rectangle of the other line, they do (the usual case for lines that can
    match); the rest go to shapely (GEOS buffers and ``intersects``, as MapTR)."""
    if not len(p_rows):
        return np.zeros(0, bool)
    a, b = pred_pts[p_rows], gt_pts[g_rows]
    ia, ib = closest
    out = _near_inside(a, b, ia, ib, buffer_m) | _near_inside(b, a, ib, ia, buffer_m)
    rest = np.flatnonzero(~out)
    if len(rest):
        up, inv_p = np.unique(p_rows[rest], return_inverse=True)
        ug, inv_g = np.unique(g_rows[rest], return_inverse=True)
        kw = {"cap_style": "flat", "join_style": "mitre"}
        bp = shapely.buffer(shapely.linestrings(pred_pts[up]), buffer_m, **kw)
        bg = shapely.buffer(shapely.linestrings(gt_pts[ug]), buffer_m, **kw)
        out[rest] = np.asarray(shapely.intersects(bp[inv_p], bg[inv_g]), bool)
    return out


CHUNKS = 10  # a line's points are bounded by this many boxes for the lower bound


def chunk_boxes(pts: F64) -> F64:
    """(L, CHUNKS, 4) min x, min y, max x, max y of consecutive runs of each resampled line's points ((L, n, 2))."""
    n = pts.shape[1]
    if n % CHUNKS:
        raise ValueError(f"{n} points do not split into {CHUNKS} equal runs")
    runs = pts.reshape(len(pts), CHUNKS, n // CHUNKS, 2)
    lo, hi = runs[:, :, 0].copy(), runs[:, :, 0].copy()
    for k in range(1, n // CHUNKS):  # elementwise over whole arrays: much faster than a min over a middle axis
        np.minimum(lo, runs[:, :, k], out=lo)
        np.maximum(hi, runs[:, :, k], out=hi)
    return np.concatenate([lo, hi], axis=2)


def lower_bound(p_rows: I64, g_rows: I64, pred_chunks: F64, gt_chunks: F64) -> F64:
    """(K,) a lower bound of each pair's Chamfer distance from the boxes around equal runs of each line's points
    (:func:`chunk_boxes`, (L, CHUNKS, 4)): a point is never nearer to the other line's points than its own box
    is to the nearest of the other line's boxes; those box gaps, averaged per direction (the runs are of equal
    length) and halved."""
    out = np.empty(len(p_rows))
    step = max(1, _PAIR_BLOCK // (CHUNKS * CHUNKS))
    for lo in range(0, len(p_rows), step):
        a, g = pred_chunks[p_rows[lo:lo + step]][:, :, None, :], gt_chunks[g_rows[lo:lo + step]][:, None, :, :]
        dx = np.maximum(0.0, np.maximum(a[..., 0] - g[..., 2], g[..., 0] - a[..., 2]))
        dy = np.maximum(0.0, np.maximum(a[..., 1] - g[..., 3], g[..., 1] - a[..., 3]))
        gap = np.sqrt(dx * dx + dy * dy)  # (B, C, C)
        out[lo:lo + step] = (gap.min(axis=2).mean(axis=1) + gap.min(axis=1).mean(axis=1)) / 2
    return out


def chamfer(pred_pts: F64, gt_pts: F64, p_rows: I64, g_rows: I64,
            variant: MapVariant) -> tuple[F64, tuple[I64, I64]]:
    """(K,) Chamfer distances (m) of the pairs: ``maptr`` as scipy's ``cdist`` + ``min().mean()``, halved sum of
    both directions; ``sparsedrive`` as ``torch.cdist``'s matrix-product form (|x|^2 + |y|^2 - 2 x.y, clamped at
    1e-30) and ``(sum + sum) / (2 N)``. ``*_pts``: (L, N, 2) resampled lines. Also returns, per pair, the
    indices of its closest points (prediction point, GT point)."""
    k = len(p_rows)
    n = pred_pts.shape[1] if pred_pts.ndim == 3 else 0
    out = np.empty(k)
    ci, cj = np.zeros(k, np.int64), np.zeros(k, np.int64)
    step = max(1, _PAIR_BLOCK // max(1, n * n))
    # Two work arrays reused by every block: fresh (B, N, N) temporaries cost more than the arithmetic here.
    work, tmp = np.empty((min(step, k), n, n)), np.empty((min(step, k), n, n))
    for lo in range(0, k, step):
        a = pred_pts[p_rows[lo:lo + step]]  # (B, N, 2)
        b = gt_pts[g_rows[lo:lo + step]]
        d2, t2 = work[:len(a)], tmp[:len(a)]
        if variant is MapVariant.MAPTR:  # dx * dx + dy * dy
            np.subtract(a[:, :, None, 0], b[:, None, :, 0], out=d2)
            np.multiply(d2, d2, out=d2)
            np.subtract(a[:, :, None, 1], b[:, None, :, 1], out=t2)
            np.multiply(t2, t2, out=t2)
            np.add(d2, t2, out=d2)
        else:  # ((-2 ax) bx + (-2 ay) by + |a|^2) + |b|^2, clamped at 1e-30
            an = a[..., 0] * a[..., 0] + a[..., 1] * a[..., 1]
            bn = b[..., 0] * b[..., 0] + b[..., 1] * b[..., 1]
            np.multiply(-2.0 * a[:, :, None, 0], b[:, None, :, 0], out=d2)
            np.multiply(-2.0 * a[:, :, None, 1], b[:, None, :, 1], out=t2)
            np.add(d2, t2, out=d2)
            np.add(d2, an[:, :, None], out=d2)
            np.add(d2, bn[:, None, :], out=d2)
            np.maximum(d2, 1e-30, out=d2)
        m_ab = d2.min(axis=2)
        ab = np.sqrt(m_ab)  # each predicted point to the GT line
        ba = np.sqrt(d2.min(axis=1))
        i = m_ab.argmin(axis=1)
        ci[lo:lo + step] = i
        cj[lo:lo + step] = d2[np.arange(len(i)), i].argmin(axis=1)
        if variant is MapVariant.MAPTR:
            out[lo:lo + step] = (ba.mean(axis=1) + ab.mean(axis=1)) / 2
        else:
            out[lo:lo + step] = (ab.sum(axis=1) + ba.sum(axis=1)) / (2 * n)
    return out, (ci, cj)


def _processing_rank(pred: MapPolylines) -> I64:
    """(N,) each prediction's position in its (sample, class)'s visiting order, ``np.argsort(-scores)`` of the
    group's predictions in the given order, as both references sort each sample's lines."""
    n_cls = len(MAP_CLASSES)
    key = pred.sample * n_cls + pred.cls
    order = np.lexsort((-pred.score, key))  # stable: equal to any sort where a group has no tied scores
    rank = np.empty(len(pred), np.int64)
    ks = key[order]
    first = np.searchsorted(ks, ks, side="left")
    rank[order] = np.arange(len(pred)) - first
    tied = (ks[1:] == ks[:-1]) & (pred.score[order][1:] == pred.score[order][:-1])
    for g in np.unique(ks[1:][tied]).tolist():  # a group with ties: the references' own unstable sort
        rows = np.flatnonzero(key == g)
        rank[rows[np.argsort(-pred.score[rows])]] = np.arange(len(rows))
    return rank


def _bounds(x: F64) -> F64:
    """(L, 4) min x, min y, max x, max y of each resampled line ((L, n, 2))."""
    return np.concatenate([x.min(axis=1), x.max(axis=1)], axis=1) if len(x) else np.zeros((0, 4))


def match_lines(pred: MapPolylines, gt: MapPolylines, cfg: MapConfig,
                pred_pts: F64 | None = None, gt_pts: F64 | None = None) -> MapMatching:
    """The greedy per-sample matching of the module docstring, for every threshold of ``cfg``. ``pred_pts`` /
    ``gt_pts``: the lines already resampled to ``cfg.n_points`` ((N, n, 2)), else resampled here."""
    from hipad_data.metrics.map.resample import resample_polylines

    pp = resample_polylines(pred.points_m, pred.offsets, cfg.n_points) if pred_pts is None else pred_pts
    gp = resample_polylines(gt.points_m, gt.offsets, cfg.n_points) if gt_pts is None else gt_pts
    reach = max(cfg.thresholds_m)
    pb, gb = _bounds(pp), _bounds(gp)
    p_rows, g_rows = candidate_pairs(pred, gt, pb, gb, reach)
    near = lower_bound(p_rows, g_rows, chunk_boxes(pp), chunk_boxes(gp)) <= reach + 1e-9
    p_rows, g_rows = p_rows[near], g_rows[near]
    cd, (ci, cj) = chamfer(pp, gp, p_rows, g_rows, cfg.variant)
    within = cd <= reach  # only these can match or be the nearest GT of a match
    p_rows, g_rows, cd = p_rows[within], g_rows[within], cd[within]
    if cfg.buffer_m is not None:  # MapTR compares only pairs whose buffers intersect
        keep = buffers_intersect(pp, gp, p_rows, g_rows, (ci[within], cj[within]), cfg.buffer_m)
        p_rows, g_rows, cd = p_rows[keep], g_rows[keep], cd[keep]
    n = len(pred)
    nearest = np.full(n, -1, np.int64)
    best = np.full(n, np.inf)
    if len(p_rows):
        o = np.lexsort((g_rows, cd, p_rows))  # per prediction: smallest distance, then the first GT
        first = np.ones(len(o), bool)
        first[1:] = p_rows[o][1:] != p_rows[o][:-1]
        nearest[p_rows[o][first]] = g_rows[o][first]
        best[p_rows[o][first]] = cd[o][first]
    far = best > reach  # what lies beyond every threshold is reported as out of reach (it depends on the pruning)
    nearest[far], best[far] = -1, np.inf
    rank = _processing_rank(pred)
    tp: dict[float, NDArray[np.bool_]] = {}
    for th in cfg.thresholds_m:
        hit = np.zeros(n, bool)
        ok = np.flatnonzero(best <= th)
        if len(ok):
            o = ok[np.lexsort((rank[ok], nearest[ok]))]
            first = np.ones(len(o), bool)
            first[1:] = nearest[o][1:] != nearest[o][:-1]
            hit[o[first]] = True
        tp[th] = hit
    return MapMatching(nearest, best, tp)


def average_precision(tp: NDArray[np.bool_], score: F64, n_gt: int, float32: bool) -> float:
    """VOC area AP of one class at one threshold: ``tp`` (N,) and ``score`` (N,) of every prediction of the class,
    in sample order then the given order within a sample (the references' concatenation order), ``n_gt`` GT
    lines. The arithmetic follows mmdet's ``average_precision`` in float32 (MapTR) or float64 (SparseDrive)."""
    dt: type[np.floating[Any]] = np.float32 if float32 else np.float64
    order = np.argsort(-score)
    t: NDArray[Any] = np.cumsum(tp[order].astype(np.float32), axis=0).astype(dt)
    f: NDArray[Any] = np.cumsum((~tp[order]).astype(np.float32), axis=0).astype(dt)
    eps = np.finfo(np.float32).eps
    recalls = (t / np.maximum(dt(n_gt), dt(eps))).astype(dt)
    precisions = (t / np.maximum(t + f, dt(eps))).astype(dt)
    mrec = np.concatenate([np.zeros(1, dt), recalls, np.ones(1, dt)])
    mpre = np.concatenate([np.zeros(1, dt), precisions, np.zeros(1, dt)])
    mpre = np.maximum.accumulate(mpre[::-1])[::-1]
    ind = np.flatnonzero(mrec[1:] != mrec[:-1])
    return float(dt(np.sum((mrec[ind + 1] - mrec[ind]) * mpre[ind + 1])))
