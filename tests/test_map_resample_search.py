"""The resampling's vectorised arc-length search equals ``np.searchsorted`` row by row (exact, ties included)."""

from __future__ import annotations

import numpy as np
import pytest

from hipad_data.metrics.map.resample import _count_at_most


@pytest.mark.parametrize("seed", range(40))
def test_count_at_most_equals_searchsorted(seed: int) -> None:
    rng = np.random.default_rng(seed)
    rows, width, n = 6, int(rng.integers(2, 70)), int(rng.choice([2, 3, 20, 100, 200]))
    seg = rng.exponential(1.0, (rows, width)) * (rng.random((rows, width)) > 0.3)  # zero-length runs too
    seg[0] = 0.0  # a degenerate line (all at one point)
    cum = np.cumsum(seg, axis=1)
    t = np.linspace(0.0, cum[:, -1], n, axis=-1)
    cum[1, : width // 2] = np.minimum(cum[1, : width // 2], t[1, min(1, n - 1)])  # values equal to a t exactly
    cum = np.maximum.accumulate(cum, axis=1)
    t = np.linspace(0.0, cum[:, -1], n, axis=-1)
    want = np.stack([np.searchsorted(cum[r], t[r], side="right") for r in range(rows)])
    np.testing.assert_array_equal(_count_at_most(cum, t), want)
