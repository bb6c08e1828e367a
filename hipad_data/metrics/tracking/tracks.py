"""Tracks as the devkit's ``create_tracks`` builds them: per-track mean scores, then the gap interpolation.

Both steps run on whole arrays; the order of the boxes within a frame is the devkit's (it decides the rows and
columns of the assignment, hence its ties): a frame's own boxes in their given order, then its interpolated
boxes in the order in which their tracks first appear in the scene.

- Mean score (predictions): each box's score becomes the mean of its track's scores over the scene, taken
  before interpolation, with ``np.mean`` over the track's boxes in chronological order (as the devkit, so the
  bits agree).
- Interpolation (GT and predictions, class-agnostic per track): at every sample strictly between two
  consecutive boxes of a track a box is inserted with ``w = (t_right - t) / (t_right - t_left)`` and the value
  ``(1 - w) * left + w * right`` -- **the devkit's swapped weights**: the box sits nearer the far end (exact only
  for a one-sample gap). The class is the right box's; the score is interpolated the same way (for equal
  scores it may differ from them in the last bit, which the thresholds then see, as in the devkit).
  ``swap_weights=False`` gives the correct linear fill (a corrected mode; not the benchmark).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from hipad_data.errors import HipadInputError
from hipad_data.metrics.tracking.boxes import TrackBoxes

I64 = NDArray[np.int64]


def _group_starts(keys: list[I64]) -> I64:
    """Start positions of the runs of equal key tuples in sorted key arrays (N,) each."""
    n = len(keys[0])
    if n == 0:
        return np.zeros(0, np.int64)
    change = np.zeros(n, bool)
    change[0] = True
    for k in keys:
        change[1:] |= k[1:] != k[:-1]
    return np.flatnonzero(change)


def track_mean_scores(boxes: TrackBoxes, scene_of_sample: I64) -> NDArray[np.float64]:
    """(N,) each box's score replaced by its track's mean score over the scene (``np.mean`` over the track's
    boxes in chronological then given order, as the devkit's ``create_tracks``)."""
    scene = scene_of_sample[boxes.sample]
    order = np.lexsort((np.arange(len(boxes)), boxes.sample, boxes.track, scene))
    starts = _group_starts([scene[order], boxes.track[order]])
    ends = np.append(starts, len(order))[1:]  # none for no boxes
    sorted_scores = boxes.score[order]
    out = np.empty(len(boxes))
    for a, b in zip(starts.tolist(), ends.tolist(), strict=True):
        out[order[a:b]] = np.mean(sorted_scores[a:b])
    return out


def check_unique_ids(boxes: TrackBoxes, tokens: list[str], what: str = "tracking_id") -> None:
    """Raise :class:`HipadInputError` naming the sample when one track id appears twice in a sample (the
    devkit's matcher assumes unique ids per frame; it would mis-score such a file silently)."""
    if len(boxes) < 2:
        return
    key = boxes.sample * (int(boxes.track.max()) + 1) + boxes.track
    uniq, counts = np.unique(key, return_counts=True)
    if (counts > 1).any():
        k = int(uniq[np.argmax(counts > 1)])
        s, t = divmod(k, int(boxes.track.max()) + 1)
        name = boxes.track_names[t] if boxes.track_names else str(t)
        raise HipadInputError(f"{what} {name!r} appears {int(counts.max())} times in this sample; ids must be "
                              f"unique per sample", record=tokens[s], field=what)


def interpolate(boxes: TrackBoxes, scene_of_sample: I64, timestamp_ns: I64,
                swap_weights: bool = True) -> tuple[TrackBoxes, NDArray[np.bool_]]:
    """The boxes with the devkit's gap interpolation (module docstring), in the devkit's order: by sample, within
    a sample the given boxes in their order, then the interpolated ones by their track's first appearance.
    Returns the boxes and (M,) True for the interpolated ones. ``boxes.translation_m`` and ``score`` are
    interpolated; ``num_pts`` of an inserted box is -1."""
    n = len(boxes)
    scene = scene_of_sample[boxes.sample]
    chrono = np.lexsort((np.arange(n), boxes.sample))  # the devkit's scan: by timestamp, then the given order
    rank_of_box = np.empty(n, np.int64)
    rank_of_box[chrono] = np.arange(n)
    order = np.lexsort((boxes.sample, boxes.track, scene))
    s_sorted, t_sorted, sc_sorted = boxes.sample[order], boxes.track[order], scene[order]
    starts = _group_starts([sc_sorted, t_sorted])
    first_rank = np.minimum.reduceat(rank_of_box[order], starts) if n else np.zeros(0, np.int64)
    group = np.repeat(np.arange(len(starts)), np.diff(np.append(starts, n)))
    same = (sc_sorted[1:] == sc_sorted[:-1]) & (t_sorted[1:] == t_sorted[:-1]) if n else np.zeros(0, bool)
    gap = np.diff(s_sorted) if n else np.zeros(0, np.int64)
    left = np.flatnonzero(same & (gap > 1))
    n_new = gap[left] - 1
    total = int(n_new.sum())
    li = np.repeat(order[left], n_new)
    ri = np.repeat(order[left + 1], n_new)
    offs = np.arange(total) - np.repeat(np.cumsum(n_new) - n_new, n_new) + 1
    t_new = boxes.sample[li] + offs
    ts_l, ts_r, ts_t = timestamp_ns[boxes.sample[li]], timestamp_ns[boxes.sample[ri]], timestamp_ns[t_new]
    w = (ts_r - ts_t) / (ts_r - ts_l)  # the devkit's right_ratio
    if not swap_weights:
        w = 1.0 - w
    tr = (1.0 - w)[:, None] * boxes.translation_m[li] + w[:, None] * boxes.translation_m[ri]
    score = (1.0 - w) * boxes.score[li] + w * boxes.score[ri]
    new_rank = first_rank[np.repeat(group[left], n_new)]
    sample = np.concatenate([boxes.sample, t_new])
    is_new = np.concatenate([np.zeros(n, bool), np.ones(total, bool)])
    within = np.concatenate([rank_of_box, new_rank])
    final = np.lexsort((within, is_new, sample))
    out = TrackBoxes(sample[final], np.concatenate([boxes.cls, boxes.cls[ri]])[final],
                     np.concatenate([boxes.track, boxes.track[ri]])[final],
                     np.concatenate([boxes.translation_m, tr])[final], np.concatenate([boxes.score, score])[final],
                     np.concatenate([boxes.num_pts, np.full(total, -1, np.int64)])[final], boxes.track_names)
    return out, is_new[final]
