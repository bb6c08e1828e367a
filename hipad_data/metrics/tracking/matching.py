"""The devkit's frame-by-frame matching (motmetrics 1.4.0 ``MOTAccumulator.update``), per class and scene.

Per frame (a sample with a GT box or a kept prediction of the class; other samples are no frame):

1. every GT id whose previous partner is present (and not yet taken) at a distance below ``dist_th_tp`` is
   matched to it again (MATCH), GT ids in frame order;
2. the rest are assigned by ``scipy.optimize.linear_sum_assignment`` on the frame's whole distance matrix with
   the matched rows and columns and the pairs at ``>= dist_th_tp`` set to NaN, each NaN replaced by motmetrics'
   large constant ``2 * min(n, m) * (max |finite| + 1) + 1`` (``add_expensive_edges``): the result maximises
   the number of finite pairs, then minimises their total distance; assigned pairs that are not finite are
   dropped. An assigned GT whose last partner was another id is a SWITCH (no time limit), else a MATCH;
3. unassigned GT boxes are MISSes, unassigned predictions FPs.

Distances are sklearn's ``euclidean_distances`` as the devkit calls it, reproduced to the bit:
``sqrt(max(-2 * X @ Y.T + |X|^2 + |Y|^2, 0))`` with numpy's BLAS ``matmul`` and ``einsum`` norms (the dot-product
form; a direct ``hypot`` differs by up to 5e-9 m on global coordinates, which would move MOTP and ties).

Ties: when the finite pairs left for step 2 form a partial matching (no row or column with two of them) the
assignment is unique and the solver is not called; otherwise scipy solves the same matrix motmetrics builds.
The devkit's result there depends on motmetrics' solver: the first of lapsolver, lap, scipy that is installed.
With scipy (the devkit venv here) the two agree exactly; with lapsolver or lap installed beside the devkit, a
frame with two equally good assignments (equal sums of distances, e.g. symmetric layouts) may be broken
differently, changing MATCH / SWITCH / FP counts in such frames only.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.optimize import linear_sum_assignment

F64 = NDArray[np.float64]
I64 = NDArray[np.int64]
MISS, MATCH, SWITCH = 0, 1, 2


@dataclass(frozen=True)
class Frame:
    """One sample of one class: GT rows ``gt_lo:gt_hi`` of the class's GT arrays (frame order), their ids
    ``gt_ids``; the predictions' ids ``pred_ids`` (K,), scores ``pred_scores`` (K,) and rows ``pred_rows`` (K,)
    into the class's prediction arrays; ``dist`` (G, K) centre distances in metres, NaN at ``>= dist_th_tp``."""

    gt_lo: int
    gt_hi: int
    gt_ids: list[int]
    pred_ids: I64
    pred_scores: F64
    pred_rows: I64
    dist: F64


def pairwise_distances(x: F64, y: F64) -> F64:
    """(G, K) Euclidean distances of (G, 2) and (K, 2) points, computed as sklearn's ``euclidean_distances``
    (float64) computes them, bit for bit (module docstring)."""
    xx = np.einsum("ij,ij->i", x, x)[:, None]
    yy = np.einsum("ij,ij->i", y, y)[None, :]
    d = -2 * (x @ y.T)
    d += xx
    d += yy
    np.maximum(d, 0, out=d)
    return np.sqrt(d, out=d)


def motmetrics_lsa(costs: F64) -> tuple[I64, I64]:
    """motmetrics 1.4.0 ``lsa_solve_scipy``: NaN / inf -> the large constant, scipy, non-finite pairs dropped."""
    valid = np.isfinite(costs)
    if valid.all():
        finite = costs.copy()
    elif not valid.any():
        finite = np.zeros_like(costs)
    else:
        c = np.abs(costs[valid]).max() + 1
        finite = np.where(valid, costs, 2 * min(costs.shape) * c + 1)
    rids, cids = linear_sum_assignment(finite)
    keep = valid[rids, cids]
    return rids[keep].astype(np.int64), cids[keep].astype(np.int64)


@dataclass
class SceneOutcome:
    """What one scene's matching gives: per GT row of the scene (its class arrays' rows ``lo:hi``) the event
    ``kind`` (MISS / MATCH / SWITCH), the distance ``dist`` (NaN for a MISS) and the partner ``partner`` (a row
    of the class's predictions, -1 for a MISS); ``fp`` predictions left unassigned, ``fp_rows`` which;
    ``frames`` frames; ``match_scores`` the scores of the predictions of MATCH events (for the thresholds)."""

    kind: NDArray[np.int8]
    dist: F64
    partner: I64
    fp_rows: I64
    frames: int
    match_scores: list[float]


def match_scene(frames: list[Frame], lo: int, hi: int, threshold: float | None) -> SceneOutcome:
    """Run the accumulator over one scene's frames, keeping predictions with score ``>= threshold`` (all for
    None). ``lo:hi``: the scene's GT rows."""
    kind = np.zeros(hi - lo, np.int8)
    dist = np.full(hi - lo, np.nan)
    partner = np.full(hi - lo, -1, np.int64)
    fps: list[I64] = []
    scores: list[float] = []
    m: dict[int, int] = {}
    n_frames = 0
    for f in frames:
        if threshold is None or len(f.pred_scores) == 0:
            keep = None
            pids, prow, psc, d = f.pred_ids, f.pred_rows, f.pred_scores, f.dist
        else:
            keep = f.pred_scores >= threshold
            if keep.all():
                pids, prow, psc, d = f.pred_ids, f.pred_rows, f.pred_scores, f.dist
            else:
                pids, prow, psc, d = f.pred_ids[keep], f.pred_rows[keep], f.pred_scores[keep], f.dist[:, keep]
        ng, nk = f.gt_hi - f.gt_lo, len(pids)
        if ng == 0 and nk == 0:
            continue
        n_frames += 1
        if ng == 0:
            fps.append(prow)
            continue
        if nk == 0:
            continue
        base = f.gt_lo - lo
        pid_list = pids.tolist()
        col = {h: j for j, h in enumerate(pid_list)}
        omask = np.zeros(ng, bool)
        hmask = np.zeros(nk, bool)
        for i, o in enumerate(f.gt_ids):
            h = m.get(o)
            if h is None:
                continue
            j = col.get(h)
            if j is None or hmask[j]:
                continue
            v = float(d[i, j])
            if v == v:
                omask[i] = hmask[j] = True
                kind[base + i] = MATCH
                dist[base + i] = v
                partner[base + i] = prow[j]
                if threshold is None:
                    scores.append(float(psc[j]))
        fin = ~np.isnan(d)
        fin[omask] = False
        fin[:, hmask] = False
        if fin.any():
            if fin.sum(axis=1).max() <= 1 and fin.sum(axis=0).max() <= 1:
                rids, cids = np.nonzero(fin)
            else:
                rids, cids = motmetrics_lsa(np.where(fin, d, np.nan))
            for i, j in zip(rids.tolist(), cids.tolist(), strict=True):
                o, h = f.gt_ids[i], pid_list[j]
                prev = m.get(o)
                switch = prev is not None and prev != h
                kind[base + i] = SWITCH if switch else MATCH
                dist[base + i] = d[i, j]
                partner[base + i] = prow[j]
                m[o] = h
                hmask[j] = True
                if threshold is None and not switch:
                    scores.append(float(psc[j]))
        if not hmask.all():
            fps.append(prow[~hmask])
    return SceneOutcome(kind, dist, partner, np.concatenate(fps) if fps else np.zeros(0, np.int64), n_frames,
                        scores)
