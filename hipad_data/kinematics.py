"""Derivatives of tracks by timestamp, shared by the converters and the synthetic test clips.

A layer below ``clip``: converters differentiate the tracks they read, and ``testing`` builds clips with the same
rule without importing a converter's internals (DESIGN.md: layers).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray


def centred_difference(values: NDArray[np.float64], t_s: NDArray[np.float64]) -> NDArray[np.float64]:
    """d values / dt by centred differences over the neighbours' timestamps, one-sided at the ends.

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
