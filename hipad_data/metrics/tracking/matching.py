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

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

F64 = NDArray[np.float64]
I64 = NDArray[np.int64]
MISS, MATCH, SWITCH = 0, 1, 2


@dataclass(frozen=True)
class Frame:
    """One sample of one class: GT rows ``gt_lo:gt_hi`` of the class's GT arrays (frame order) and their ids
    ``gt_ids``; the predictions' ids ``pred_ids`` (K,), scores ``pred_scores`` (K,) and rows ``pred_rows`` (K,)
    into the class's prediction arrays (Python lists: the loop reads them one by one); ``col_of_id`` each
    prediction id's column; ``pairs`` the (row, column, metres) of every pair closer than ``dist_th_tp``, row
    major; ``dist`` (G, K) all centre distances in metres, NaN at ``>= dist_th_tp`` (the solver's matrix)."""

    gt_lo: int
    gt_hi: int
    gt_ids: list[int]
    pred_ids: list[int]
    pred_scores: list[float]
    pred_rows: list[int]
    col_of_id: dict[int, int]
    pairs: list[tuple[int, int, float]]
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
    """motmetrics 1.4.0 ``lsa_solve_scipy``: NaN / inf -> the large constant, scipy, non-finite pairs dropped.
    ``costs`` (G, K) metres, NaN for a forbidden pair; returns the assigned rows and columns (finite pairs)."""
    from scipy.optimize import linear_sum_assignment  # imported when first needed: it costs about a second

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
    None). ``lo:hi``: the scene's GT rows. Pure Python over the few close pairs of each frame; the solver runs
    only where two pairs compete for a row or a column."""
    n = hi - lo
    kind = [MISS] * n
    dist = [math.nan] * n
    partner = [-1] * n
    fps: list[int] = []
    scores: list[float] = []
    m: dict[int, int] = {}
    n_frames = 0
    for f in frames:
        kept: list[bool] | None = None
        if threshold is not None:
            kept = [s >= threshold for s in f.pred_scores]
            if all(kept):
                kept = None
        nk = len(f.pred_scores) if kept is None else sum(kept)
        ng = f.gt_hi - f.gt_lo
        if ng == 0 and nk == 0:
            continue
        n_frames += 1
        if nk == 0:
            continue
        hmask: set[int] = set()
        pairs = f.pairs if kept is None else [p for p in f.pairs if kept[p[1]]]
        if ng and pairs:
            base = f.gt_lo - lo
            close = {(i, j): d for i, j, d in pairs}
            omask: set[int] = set()
            for i, o in enumerate(f.gt_ids):  # 1. previous partners first
                h = m.get(o)
                if h is None:
                    continue
                j = f.col_of_id.get(h)
                if j is None or j in hmask or (kept is not None and not kept[j]):
                    continue
                d = close.get((i, j))
                if d is not None:
                    omask.add(i)
                    hmask.add(j)
                    kind[base + i], dist[base + i], partner[base + i] = MATCH, d, f.pred_rows[j]
                    if threshold is None:
                        scores.append(f.pred_scores[j])
            rest = [p for p in pairs if p[0] not in omask and p[1] not in hmask]
            if rest:  # 2. the optimal assignment of the rest
                if len({p[0] for p in rest}) == len(rest) == len({p[1] for p in rest}):
                    assigned = [(i, j) for i, j, _ in rest]  # a partial matching: the unique optimum
                else:
                    assigned = _solve(f, kept, omask, hmask)
                for i, j in assigned:
                    o, h = f.gt_ids[i], f.pred_ids[j]
                    prev = m.get(o)
                    switch = prev is not None and prev != h
                    kind[base + i] = SWITCH if switch else MATCH
                    dist[base + i], partner[base + i] = close[(i, j)], f.pred_rows[j]
                    m[o] = h
                    hmask.add(j)
                    if threshold is None and not switch:
                        scores.append(f.pred_scores[j])
        fps.extend(r for j, r in enumerate(f.pred_rows) if j not in hmask and (kept is None or kept[j]))
    return SceneOutcome(np.array(kind, np.int8), np.array(dist, np.float64), np.array(partner, np.int64),
                        np.array(fps, np.int64), n_frames, scores)


def _solve(f: Frame, kept: list[bool] | None, omask: set[int], hmask: set[int]) -> list[tuple[int, int]]:
    """Step 2 on motmetrics' matrix: the frame's distances over the kept columns, matched rows and columns NaN."""
    cols = list(range(len(f.pred_ids))) if kept is None else [j for j, k in enumerate(kept) if k]
    d = f.dist[:, cols].copy()
    d[sorted(omask)] = np.nan
    d[:, [c for c, j in enumerate(cols) if j in hmask]] = np.nan
    rids, cids = motmetrics_lsa(d)
    return [(i, cols[c]) for i, c in zip(rids.tolist(), cids.tolist(), strict=True)]
