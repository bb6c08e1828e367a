"""Temporal sequences over a cache's keyframes: the order in which a model carries its instance bank.

nuScenes keyframes (2 Hz) form one sequence per clip. Faster keyframes are split into ``group`` interleaved
sequences at about 2 Hz, as HiP-AD's ``split_group=5`` does for Bench2Drive's 10 Hz frames: sequence g holds
frames g, g + group, g + 2 group, ... Optionally each sequence is cut into pieces of ``max_len`` samples.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

#: The rate a temporal model is trained at (HiP-AD, SparseDrive): 2 Hz.
SEQUENCE_HZ = 2.0


@dataclass(frozen=True)
class Sequence:
    """One sequence: ``clip_id`` and its keyframe indices in time order (``frames``, (L,) int64)."""

    clip_id: str
    frames: NDArray[np.int64]


def default_group(timestamp_ns: NDArray[np.int64]) -> int:
    """round(keyframe rate / 2 Hz), at least 1, from the median keyframe interval."""
    if len(timestamp_ns) < 2:
        return 1
    dt_s = float(np.median(np.diff(timestamp_ns))) * 1e-9
    return max(1, round(1.0 / (dt_s * SEQUENCE_HZ)))


def clip_sequences(clip_id: str, timestamp_ns: NDArray[np.int64], group: int | None = None,
                   max_len: int | None = None) -> list[Sequence]:
    """The sequences of one clip of K keyframes (``timestamp_ns`` (K,) increasing): ``group`` interleaved
    strides (None: :func:`default_group`), each cut into pieces of at most ``max_len`` samples."""
    g = default_group(timestamp_ns) if group is None else group
    out: list[Sequence] = []
    for start in range(min(g, len(timestamp_ns))):
        frames = np.arange(start, len(timestamp_ns), g, dtype=np.int64)
        step = max_len or len(frames)
        out.extend(Sequence(clip_id, frames[i:i + step]) for i in range(0, len(frames), step))
    return out
