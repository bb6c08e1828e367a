"""Arc-length resampling of many polylines at once, as shapely / GEOS ``line.interpolate`` computes it.

Both references resample every polyline to N points at arc lengths ``np.linspace(0, L, N)`` with
``LineString(pts).interpolate(d)``. GEOS walks the segments summing ``sqrt(dx*dx + dy*dy)`` one after the other,
stops at the first segment whose running end exceeds ``d`` (strictly), and returns ``(p1 - p0) * frac + p0``
(``p0`` for frac <= 0, ``p1`` for frac >= 1; the last vertex past the end). The same operations are done here
in numpy on padded blocks, so the points are the references' to the last bit.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

F64 = NDArray[np.float64]
I64 = NDArray[np.int64]
_BLOCK = 1 << 17  # padded elements per step (small enough to stay in the CPU cache)


def _count_below(t: F64, v: F64) -> I64:
    """(B, m): per element of ``v`` (B, m), how many of its row's ``t`` (B, n; nondecreasing, from 0 to its last
    value at equal steps, as ``np.linspace`` makes them) are < it, i.e. ``np.searchsorted(t[b], v[b],
    side="left")``, exactly: estimated from the step, then corrected by comparisons with ``t`` itself (rows the
    corrections do not settle, if any, are searched one by one)."""
    b, n = t.shape
    rows = np.arange(b)[:, None]
    tp = np.concatenate([t, np.full((b, 1), np.inf)], axis=1)  # t[n] = +inf
    step = t[:, -1:] / max(n - 1, 1)
    with np.errstate(divide="ignore", invalid="ignore"):
        est = np.where(step > 0, np.ceil(v / np.where(step > 0, step, 1.0)), 0.0)
    c = np.clip(est, 0, n).astype(np.int64)
    for _ in range(2):
        c -= (c > 0) & (tp[rows, np.maximum(c - 1, 0)] >= v)
        c += tp[rows, c] < v
    settled = ((c == 0) | (tp[rows, np.maximum(c - 1, 0)] < v)) & (tp[rows, c] >= v)
    for r in np.flatnonzero(~settled.all(axis=1)).tolist():
        c[r] = np.searchsorted(t[r], v[r], side="left")
    return c


def _count_at_most(cum: F64, t: F64) -> I64:
    """(B, n): per element of ``t`` (B, n, linspace rows), how many of its row's ``cum`` (B, w; nondecreasing) are
    <= it (``np.searchsorted(cum[b], t[b], side="right")``), in O(w + n) per row: ``cum[m] <= t[k]`` exactly when
    ``k >= #{t < cum[m]}``, so the answer is the running count of those positions."""
    b, n = t.shape
    first_k = _count_below(t, cum)  # (B, w) in 0..n
    hist = np.bincount((np.arange(b)[:, None] * (n + 1) + first_k).ravel(), minlength=b * (n + 1))
    return np.cumsum(hist.reshape(b, n + 1), axis=1)[:, :n]


def _block(points: F64, starts: I64, counts: I64, width: int, n: int) -> F64:
    """(B, n, 2) resampled points of B lines of at most ``width`` vertices."""
    col = np.minimum(np.arange(width)[None, :], counts[:, None] - 1)  # pad by repeating the last vertex
    idx = starts[:, None] + col
    x, y = points[idx, 0], points[idx, 1]  # (B, w)
    dx, dy = x[:, 1:] - x[:, :-1], y[:, 1:] - y[:, :-1]
    seg = np.sqrt(dx * dx + dy * dy)  # (B, w - 1); padding segments are 0
    cum = np.cumsum(seg, axis=1)  # sequential, as GEOS's running total
    t = np.linspace(0.0, cum[:, -1], n, axis=-1)  # (B, n)
    # first segment whose running end exceeds t: j = #{segments with cum <= t} (searchsorted side="right")
    j = _count_at_most(cum, t)
    jj = np.minimum(j, width - 2)
    before = np.take_along_axis(np.concatenate([np.zeros((len(t), 1)), cum], axis=1), jj, axis=1)
    seg_len = np.take_along_axis(seg, jj, axis=1)
    x0, y0 = np.take_along_axis(x, jj, axis=1), np.take_along_axis(y, jj, axis=1)
    x1, y1 = np.take_along_axis(x, jj + 1, axis=1), np.take_along_axis(y, jj + 1, axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        frac = (t - before) / seg_len
    out = np.stack([(x1 - x0) * frac + x0, (y1 - y0) * frac + y0], axis=-1)
    # GEOS's special cases: p0 at frac <= 0 (and at t <= 0), p1 at frac >= 1, the last vertex past the end.
    low = (frac <= 0.0) | (t <= 0.0)
    out[low] = np.stack([x0[low], y0[low]], axis=-1)
    high = frac >= 1.0
    out[high] = np.stack([x1[high], y1[high]], axis=-1)
    end = j >= width - 1
    out[end] = np.stack([np.broadcast_to(x[:, -1:], end.shape)[end], np.broadcast_to(y[:, -1:], end.shape)[end]],
                        axis=-1)
    first = t <= 0.0
    out[first] = np.stack([np.broadcast_to(x[:, :1], first.shape)[first],
                           np.broadcast_to(y[:, :1], first.shape)[first]], axis=-1)
    return out


def resample_polylines(points_m: F64, offsets: I64, n: int) -> F64:
    """(L, n, 2) each of the L polylines (``points_m[offsets[i]:offsets[i + 1]]``, (P, 2) metres, at least one
    vertex each) resampled to ``n`` points at equal arc-length steps, both end points included."""
    counts = np.diff(offsets)
    out = np.empty((len(counts), n, 2))
    if not len(counts):
        return out
    width = np.maximum(2, 1 << np.ceil(np.log2(np.maximum(counts, 1))).astype(np.int64))
    for w in np.unique(width).tolist():
        rows = np.flatnonzero(width == w)
        step = max(1, _BLOCK // (w + n))  # the block's arrays are (B, w) and (B, n)
        for lo in range(0, len(rows), step):
            r = rows[lo:lo + step]
            out[r] = _block(points_m, offsets[r], counts[r], int(w), n)
    return out
