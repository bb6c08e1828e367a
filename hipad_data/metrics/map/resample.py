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


def _block(points: F64, starts: I64, counts: I64, width: int, n: int) -> F64:
    """(B, n, 2) resampled points of B lines of at most ``width`` vertices."""
    col = np.minimum(np.arange(width)[None, :], counts[:, None] - 1)  # pad by repeating the last vertex
    pts = points[starts[:, None] + col]  # (B, w, 2)
    d = pts[:, 1:] - pts[:, :-1]
    seg = np.sqrt(d[..., 0] * d[..., 0] + d[..., 1] * d[..., 1])  # (B, w - 1); padding segments are 0
    cum = np.cumsum(seg, axis=1)  # sequential, as GEOS's running total
    length = cum[:, -1] if width > 1 else np.zeros(len(pts))
    t = np.linspace(0.0, length, n, axis=-1)  # (B, n)
    j = np.count_nonzero(cum[:, None, :] <= t[:, :, None], axis=-1)  # first segment whose end exceeds t
    end = j >= width - 1
    jj = np.minimum(j, width - 2)
    rows = np.arange(len(pts))[:, None]
    before = np.where(jj > 0, cum[rows, np.maximum(jj - 1, 0)], 0.0)
    seg_len = seg[rows, jj]
    with np.errstate(invalid="ignore", divide="ignore"):
        frac = (t - before) / seg_len
    p0, p1 = pts[rows, jj], pts[rows, jj + 1]
    out = (p1 - p0) * frac[..., None] + p0
    out = np.where((frac <= 0.0)[..., None], p0, out)
    out = np.where((frac >= 1.0)[..., None], p1, out)
    out = np.where(end[..., None], pts[:, -1][:, None, :], out)
    return np.where((t <= 0.0)[..., None], pts[:, 0][:, None, :], out)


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
        step = max(1, _BLOCK // (w * n))
        for lo in range(0, len(rows), step):
            r = rows[lo:lo + step]
            out[r] = _block(points_m, offsets[r], counts[r], int(w), n)
    return out
