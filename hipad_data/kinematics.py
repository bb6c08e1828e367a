"""Tracks by timestamp: derivatives, linear interpolation, poses at query times (shared by converters and gt).

A layer below ``clip`` (DESIGN.md: layers): converters differentiate and resample the tracks they read, the
ground truth samples the ego track at waypoint times, and ``testing`` builds clips with the same rules without
importing a converter's internals. Every function takes track times as sorted int64 nanoseconds (or float
seconds for derivatives) and interpolates by timestamp, never by index.
"""

from __future__ import annotations

from typing import Literal

import numpy as np
from numpy.typing import NDArray

from hipad_data.geometry import quat_slerp

F64 = NDArray[np.float64]
I64 = NDArray[np.int64]


def centred_difference(values: NDArray[np.float64], t_s: NDArray[np.float64]) -> NDArray[np.float64]:
    """d values / dt by centred differences over the neighbours' timestamps, one-sided at the ends.

    values: (T, ...) any unit u; t_s: (T,) seconds, increasing. Returns (T, ...) in u per second:
    v[i] = (x[i+1] - x[i-1]) / (t[i+1] - t[i-1]); NaN for a single sample.
    """
    out = np.full(values.shape, np.nan)
    n = len(t_s)
    if n < 2:
        return out
    lo = np.concatenate([[0], np.arange(n - 2), [n - 2]])
    hi = np.concatenate([[1], np.arange(2, n), [n - 1]])
    dt = (t_s[hi] - t_s[lo]).reshape(-1, *([1] * (values.ndim - 1)))
    return np.asarray((values[hi] - values[lo]) / dt)


def segment_of(t: I64, x: I64, side: Literal["left", "right"]) -> I64:
    """Index j of the track segment [t[j], t[j+1]] holding each query time.

    t: (T,) sorted int64 ns; x: (...) int64 ns. ``side="right"`` puts a query equal to t[j] into segment j (the
    one starting there), ``"left"`` into segment j - 1 (the one ending there). Returns (...) int64, clipped to
    [0, T - 2] (0 for T < 2), so queries outside the track get the first or last segment.
    """
    j = np.searchsorted(t, x, side=side) - 1
    return np.asarray(np.clip(j, 0, max(len(t) - 2, 0)), dtype=np.int64)


def interpolate(t: I64, values: F64, q: I64) -> F64:
    """Linear interpolation by timestamp of (T, ...) ``values`` at query times ``q``, held constant outside
    the track.

    t: (T,) sorted int64 ns, T >= 1; values: (T, ...) any unit; q: (...) int64 ns. Returns (*q.shape, ...) in the
    unit of ``values``.
    """
    if len(t) == 1:
        return np.broadcast_to(values[0], (*q.shape, *values.shape[1:])).copy()
    j = segment_of(t, q, "right")
    t0, t1 = t[j], t[j + 1]
    frac = np.clip((q - t0).astype(np.float64) / (t1 - t0).astype(np.float64), 0.0, 1.0)
    frac = frac.reshape(*frac.shape, *([1] * (values.ndim - 1)))
    return np.asarray(values[j] + frac * (values[j + 1] - values[j]))


def poses_at(t_ns: I64, pos: F64, quat: F64, query: I64) -> tuple[F64, F64]:
    """Poses of a track at ``query`` times: position linear, rotation by slerp, held constant outside the track.

    t_ns: (T,) sorted int64 ns, T >= 1; pos: (T, 3) metres in any frame (the world frame for an ego track);
    quat: (T, 4) unit quaternions w, x, y, z of the same frame; query: any shape, int64 ns (flattened).
    Returns ((Q, 3) metres, (Q, 4) unit quaternions w, x, y, z) with Q = query.size.
    """
    q = np.asarray(query, np.int64).reshape(-1)
    p = interpolate(t_ns, pos, q)
    last = len(t_ns) - 1
    j = np.clip(np.searchsorted(t_ns, q, side="right") - 1, 0, max(last - 1, 0))
    k = np.minimum(j + 1, last)
    frac = np.clip((q - t_ns[j]) / np.maximum(t_ns[k] - t_ns[j], 1), 0, 1)
    return p, quat_slerp(quat[j], quat[k], frac)
