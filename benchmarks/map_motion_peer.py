"""Loop-by-loop restatements of the reference evaluation functions (MapTR a6872d8 ``get_cls_results`` +
``custom_tpfp_gen`` + ``custom_polyline_score`` + ``eval_map``; SparseDrive ec0225d / UniAD ``accumulate`` and
``prediction_metrics`` / ``traj_fde`` with the devkit's ``calc_tp``), as they run: per sample, per class, per
line, shapely ``interpolate`` point by point, ``scipy.spatial.distance.cdist``, the STRtree buffer gate. The
peer of ``bench_map_motion.py`` and the independent side of ``tests/test_map_motion_peer.py``. Written from the
sources (read with git, see reference/perception-metrics.md), not copied; shapely 2's ``STRtree.query`` with
``predicate="intersects"`` stands in for 1.x's geometry-returning query + ``intersects``.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from scipy.spatial import distance
from shapely.geometry import LineString
from shapely.strtree import STRtree


def _interp(line: np.ndarray, n: int) -> np.ndarray:
    ls = LineString(line)
    return np.array([list(ls.interpolate(d).coords) for d in np.linspace(0, ls.length, n)]).reshape(-1, 2)


def _average_precision(recalls: np.ndarray, precisions: np.ndarray) -> Any:
    recalls, precisions = recalls[np.newaxis, :], precisions[np.newaxis, :]
    ap = np.zeros(1, dtype=np.float32)
    zeros = np.zeros((1, 1), dtype=recalls.dtype)
    ones = np.ones((1, 1), dtype=recalls.dtype)
    mrec = np.hstack((zeros, recalls, ones))
    mpre = np.hstack((zeros, precisions, zeros))
    for i in range(mpre.shape[1] - 1, 0, -1):
        mpre[:, i - 1] = np.maximum(mpre[:, i - 1], mpre[:, i])
    ind = np.where(mrec[0, 1:] != mrec[0, :-1])[0]
    ap[0] = np.sum((mrec[0, ind + 1] - mrec[0, ind]) * mpre[0, ind + 1])
    return ap[0]


def maptr_ap(samples: list[tuple[list[tuple[int, float, np.ndarray]], list[tuple[int, np.ndarray]]]],
             threshold: float, n_classes: int = 3, num_sample: int = 100) -> list[float]:
    """Per class AP at one threshold. ``samples``: per sample (predictions (class, score, (n, 2)), GT (class,
    (n, 2)))."""
    out = []
    for c in range(n_classes):
        tps, fps, scores, num_gts = [], [], [], 0
        for preds, gts in samples:
            gen = [(_interp(p, num_sample), s) for k, s, p in preds if k == c and len(p) >= 2]
            gt = [_interp(g, num_sample) for k, g in gts if k == c]
            num_gts += len(gt)
            tp = np.zeros(len(gen), dtype=np.float32)
            fp = np.zeros(len(gen), dtype=np.float32)
            scores += [s for _, s in gen]
            if not gt:
                fp[...] = 1
            elif gen:
                pl = np.stack([g for g, _ in gen])
                gl = np.stack(gt)
                pb = [LineString(x).buffer(2.0, cap_style="flat", join_style="mitre") for x in pl]
                gb = [LineString(x).buffer(2.0, cap_style="flat", join_style="mitre") for x in gl]
                tree = STRtree(pb)
                m = np.full((len(pl), len(gl)), -100.0)
                for i, g in enumerate(gb):
                    for o in tree.query(g, predicate="intersects"):
                        d = distance.cdist(pl[o], gl[i], "euclidean")
                        m[o, i] = -(d.min(-2).mean() + d.min(-1).mean()) / 2
                mmax, marg = m.max(axis=1), m.argmax(axis=1)
                covered = np.zeros(len(gl), bool)
                for i in np.argsort(-np.array([s for _, s in gen])):
                    if mmax[i] >= -threshold and not covered[marg[i]]:
                        covered[marg[i]] = True
                        tp[i] = 1
                    else:
                        fp[i] = 1
            tps.append(tp)
            fps.append(fp)
        order = np.argsort(-np.array(scores, dtype=np.float64))
        tp_c = np.cumsum(np.hstack(tps)[order], axis=0)
        fp_c = np.cumsum(np.hstack(fps)[order], axis=0)
        eps = np.finfo(np.float32).eps
        rec = tp_c / np.maximum(np.float32(num_gts), eps)
        prec = tp_c / np.maximum(tp_c + fp_c, eps)
        out.append(float(_average_precision(rec, prec)))
    return out


def _cummean(x: np.ndarray) -> np.ndarray:
    if np.isnan(x).sum() == len(x):
        return np.ones(len(x))
    s = np.nancumsum(x.astype(float))
    n = np.cumsum(~np.isnan(x))
    return np.divide(s, n, out=np.zeros_like(s), where=n != 0)


def uniad_motion(gt: list[list[tuple[np.ndarray, np.ndarray]]], pred: list[tuple[int, float, np.ndarray, np.ndarray]],
                 steps: int = 12) -> dict[str, float]:
    """One class: ``gt`` per sample a list of (centre (2,), future (L, 2)); ``pred`` (sample, score, centre (2,),
    trajs (K, T, 2)), submission order. Returns minADE, minFDE, MR (TP curve) and EPA."""
    npos = sum(len(g) for g in gt)
    confs = [p[1] for p in pred]
    sortind = [i for (v, i) in sorted((v, i) for (i, v) in enumerate(confs))][::-1]
    tp, fp, conf, mdata = [], [], [], {"conf": [], "ade": [], "fde": [], "mr": []}
    taken: set[tuple[int, int]] = set()
    for ind in sortind:
        s, score, c, tr = pred[ind]
        best, match = np.inf, None
        for gi, (gc, _) in enumerate(gt[s]):
            if (s, gi) not in taken:
                d = float(np.linalg.norm(gc - c))
                if d < best:
                    best, match = d, gi
        if best < 2.0:
            assert match is not None
            taken.add((s, match))
            tp.append(1), fp.append(0), conf.append(score)
            fut = gt[s][match][1]
            L = fut.shape[0]
            if L <= 0:
                ade, fde, mr = 0.0, 0.0, 0.0
            else:
                dist = np.linalg.norm(tr[:, :L] - fut[np.newaxis], axis=2)
                ade, fde, mr = dist.mean(axis=1).min(), dist[:, -1].min(), float(dist.max(axis=1).min() > 2)
            mdata["conf"].append(score), mdata["ade"].append(ade), mdata["fde"].append(fde), mdata["mr"].append(mr)
        else:
            tp.append(0), fp.append(1), conf.append(score)
    if not mdata["ade"]:
        return {"minADE": 1.0, "minFDE": 1.0, "MR": 1.0, "EPA": 0.0}
    n_fp = int(np.sum(fp))
    rec = np.cumsum(tp).astype(float) / float(npos)
    conf_i = np.interp(np.linspace(0, 1, 101), rec, np.array(conf), right=0)
    out = {}
    nz = np.nonzero(conf_i)[0]
    last = nz[-1] if len(nz) else 0
    for key, name in (("ade", "minADE"), ("fde", "minFDE"), ("mr", "MR")):
        curve = np.interp(conf_i[::-1], np.array(mdata["conf"])[::-1], _cummean(np.array(mdata[key]))[::-1])[::-1]
        out[name] = 1.0 if last < 11 else float(np.mean(curve[11:last + 1]))
    pairs = 0
    taken = set()
    for ind in sortind:
        s, score, c, tr = pred[ind]
        best, match, fde_d = np.inf, None, np.inf
        for gi, (gc, fut) in enumerate(gt[s]):
            if (s, gi) not in taken:
                d = float(np.linalg.norm(gc - c))
                if d < best:
                    best, match = d, gi
                    if fut.shape[0] <= 0:
                        fde_d = np.inf
                    else:
                        k = min(fut.shape[0], steps)
                        fde_d = float(np.min(np.sqrt(np.sum(np.square(fut[None, k - 1] - tr[:, k - 1]), axis=-1))))
        if best < 2.0 and fde_d < 2.0:
            taken.add((s, match))  # type: ignore[arg-type]
            pairs += 1
    out["EPA"] = (pairs - 0.5 * n_fp) / npos
    return out
