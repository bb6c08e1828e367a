"""Tracked boxes as struct-of-arrays (:class:`TrackBoxes`), GT and predictions alike.

``cls`` holds the detection :data:`~hipad_data.metrics.detection.config.CLASS_INDEX` of the box's tracking
class (one of :data:`~hipad_data.metrics.tracking.config.TRACKING_CLASSES`); ``track`` an integer track id
(strings are mapped to integers by :meth:`TrackBoxes.from_arrays`). Only the centre and the score enter the
devkit's metrics (centre distance in xy), so sizes, rotations and velocities are not carried.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from hipad_data.errors import HipadInputError
from hipad_data.metrics.detection.config import CLASS_INDEX
from hipad_data.metrics.tracking.config import TRACKING_CLASSES

F64 = NDArray[np.float64]
I64 = NDArray[np.int64]
#: The detection class indices of the tracking classes.
TRACKING_INDEX = {n: CLASS_INDEX[n] for n in TRACKING_CLASSES}


@dataclass(frozen=True)
class TrackBoxes:
    """N boxes in the global frame (world, z up, metres).

    - ``sample``: (N,) int64, index of the box's sample (keyframe) in the evaluation's samples;
    - ``cls``: (N,) int64, detection ``CLASS_INDEX`` of one of the seven tracking classes;
    - ``track``: (N,) int64, track id; a track is the boxes of one id within one scene (clip);
    - ``translation_m``: (N, 3) float64, box centre;
    - ``score``: (N,) float64, ``tracking_score`` (GT: -1);
    - ``num_pts``: (N,) int64, lidar + radar points, -1 unknown (every prediction).
    - ``track_names``: the id strings, ``track_names[track[i]]`` (for the tables), or None.
    """

    sample: I64
    cls: I64
    track: I64
    translation_m: F64
    score: F64
    num_pts: I64
    track_names: tuple[str, ...] | None = None

    def __len__(self) -> int:
        return int(self.sample.shape[0])

    def take(self, idx: I64 | NDArray[np.bool_]) -> TrackBoxes:
        """The boxes selected by ``idx`` (row indices or an (N,) mask), in that order."""
        return TrackBoxes(self.sample[idx], self.cls[idx], self.track[idx], self.translation_m[idx],
                          self.score[idx], self.num_pts[idx], self.track_names)

    @staticmethod
    def from_arrays(*, sample: ArrayLike, cls: ArrayLike, track: ArrayLike, translation_m: ArrayLike,
                    score: ArrayLike, num_pts: ArrayLike | None = None) -> TrackBoxes:
        """Boxes from arrays, converted and validated. ``cls``: (N,) tracking class names or detection
        ``CLASS_INDEX`` indices of tracking classes; ``track``: (N,) ids (strings or integers); ``score``:
        (N,) finite; ``num_pts``: default -1 (unknown). Shapes, frames and units as in the class docstring.
        Raises :class:`HipadInputError` naming the field."""
        s = np.asarray(sample)
        if s.size == 0:
            s = s.astype(np.int64)
        if s.ndim != 1 or s.dtype.kind not in "iu" or (s < 0).any():
            raise HipadInputError("expected (N,) sample indices >= 0", field="TrackBoxes.sample")
        n = len(s)
        c = np.asarray(cls)
        if c.dtype.kind in "USO":
            bad = [v for v in np.unique(c.astype(str)).tolist() if v not in TRACKING_INDEX]
            if bad:
                raise HipadInputError(f"unknown tracking class {bad[0]!r} (expected one of "
                                      f"{', '.join(TRACKING_CLASSES)})", field="TrackBoxes.cls")
            c = np.array([TRACKING_INDEX[v] for v in c.astype(str).tolist()], np.int64)
        c = c.astype(np.int64) if c.size else np.zeros(0, np.int64)
        if c.shape != (n,) or not np.isin(c, list(TRACKING_INDEX.values())).all():
            raise HipadInputError("expected (N,) tracking classes", field="TrackBoxes.cls")
        t = np.asarray(track)
        names = None
        if t.dtype.kind in "USO":
            uniq, inv = np.unique(t.astype(str), return_inverse=True)
            names, t = tuple(uniq.tolist()), inv.astype(np.int64).reshape(-1)
        t = t.astype(np.int64) if t.size else np.zeros(0, np.int64)
        if t.shape != (n,):
            raise HipadInputError("expected (N,) track ids", field="TrackBoxes.track")
        tr = np.asarray(translation_m, np.float64).reshape(-1, 3) if n else np.zeros((0, 3))
        if tr.shape != (n, 3) or not np.isfinite(tr).all():
            raise HipadInputError("expected (N, 3) finite centres", field="TrackBoxes.translation_m")
        sc = np.asarray(score, np.float64).reshape(-1)
        if sc.shape != (n,) or not np.isfinite(sc).all():
            raise HipadInputError("expected (N,) finite scores", field="TrackBoxes.score")
        pts = np.full(n, -1, np.int64) if num_pts is None else np.asarray(num_pts, np.int64).reshape(-1)
        if pts.shape != (n,):
            raise HipadInputError("expected (N,) point counts", field="TrackBoxes.num_pts")
        return TrackBoxes(s.astype(np.int64), c, t, tr, sc, pts, names)
