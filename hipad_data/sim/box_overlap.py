"""Vectorised overlap of convex quadrilaterals by the separating-axis theorem (numpy, no shapely loop).

Touching counts as overlapping, like shapely's ``intersects`` that NAVSIM uses for collisions.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

F64 = NDArray[np.float64]
BOOL = NDArray[np.bool_]

#: Boxes closer than this (metres) along every axis count as touching (float round-off of the corner maths).
TOUCH_TOL_M = 1e-9


def _axes(corners: F64) -> F64:
    """(..., 2, 2) unit normals of the two edge directions of rectangles (..., 4, 2)."""
    e = np.stack([corners[..., 1, :] - corners[..., 0, :], corners[..., 2, :] - corners[..., 1, :]], axis=-2)
    n = np.linalg.norm(e, axis=-1, keepdims=True)
    return e / np.where(n > 0, n, 1.0)


def _low_high(p: F64) -> tuple[F64, F64]:
    """Min and max over a last axis of length 4, elementwise (numpy's reductions over tiny axes are slow)."""
    a, b, c, d = p[..., 0], p[..., 1], p[..., 2], p[..., 3]
    return np.minimum(np.minimum(a, b), np.minimum(c, d)), np.maximum(np.maximum(a, b), np.maximum(c, d))


def boxes_overlap(a: F64, b: F64) -> BOOL:
    """Whether rectangles ``a`` and ``b`` (broadcastable (..., 4, 2) corners) overlap or touch. Returns (...)."""
    a, b = np.broadcast_arrays(a, b)
    axes = np.concatenate([_axes(a), _axes(b)], axis=-2)  # (..., 4, 2)
    # projections (..., 4 axes, 4 corners), written out: einsum is slow on these tiny trailing dimensions
    pa = axes[..., :, None, 0] * a[..., None, :, 0] + axes[..., :, None, 1] * a[..., None, :, 1]
    pb = axes[..., :, None, 0] * b[..., None, :, 0] + axes[..., :, None, 1] * b[..., None, :, 1]
    (a_lo, a_hi), (b_lo, b_hi) = _low_high(pa), _low_high(pb)
    sep = (a_hi < b_lo - TOUCH_TOL_M) | (b_hi < a_lo - TOUCH_TOL_M)  # (..., 4 axes)
    return np.asarray(~(sep[..., 0] | sep[..., 1] | sep[..., 2] | sep[..., 3]), bool)


def segment_hits_box(p0: F64, p1: F64, box: F64) -> BOOL:
    """Whether segments p0 -> p1 ((..., 2) each) touch rectangles ``box`` (..., 4, 2): SAT on the box axes and the
    segment normal. Leading dimensions broadcast. Returns (...)."""
    seg = np.stack(np.broadcast_arrays(p0, p1), axis=-2)  # (..., 2, 2)
    lead = np.broadcast_shapes(seg.shape[:-2], box.shape[:-2])
    seg = np.broadcast_to(seg, (*lead, 2, 2))
    box = np.broadcast_to(box, (*lead, 4, 2))
    d = seg[..., 1, :] - seg[..., 0, :]
    n = np.stack([-d[..., 1], d[..., 0]], axis=-1)
    nn = np.linalg.norm(n, axis=-1, keepdims=True)
    n = n / np.where(nn > 0, nn, 1.0)
    axes = np.concatenate([_axes(box), n[..., None, :]], axis=-2)  # (..., 3, 2)
    ps = np.einsum("...kc,...jc->...kj", axes, seg)
    pb = np.einsum("...kc,...jc->...kj", axes, box)
    sep = (ps.max(-1) < pb.min(-1) - TOUCH_TOL_M) | (pb.max(-1) < ps.min(-1) - TOUCH_TOL_M)
    return np.asarray(~sep.any(-1), bool)


def circumradius(corners: F64) -> F64:
    """(...,) radius of the circle around each rectangle's centre through its corners (..., 4, 2)."""
    c = corners.mean(-2)
    return np.asarray(np.linalg.norm(corners[..., 0, :] - c, axis=-1), float)


def boxes_overlap_sparse(a: F64, b: F64) -> BOOL:
    """:func:`boxes_overlap` of broadcastable (..., 4, 2) rectangles, running the separating-axis test only on
    pairs whose circumcircles meet (most pairs of a driving scene are far apart). Returns (...)."""
    shape = np.broadcast_shapes(a.shape, b.shape)[:-2]
    ca, cb = a.mean(-2), b.mean(-2)
    near = np.linalg.norm(ca - cb, axis=-1) <= circumradius(a) + circumradius(b) + TOUCH_TOL_M
    near = np.broadcast_to(near, shape)
    out = np.zeros(shape, bool)
    if near.any():
        idx = np.nonzero(near)
        aa = np.broadcast_to(a, (*shape, 4, 2))[idx]
        bb = np.broadcast_to(b, (*shape, 4, 2))[idx]
        out[idx] = boxes_overlap(aa, bb)
    return out
