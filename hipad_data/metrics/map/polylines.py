"""Map polylines as struct-of-arrays (:class:`MapPolylines`): GT and predictions alike."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from hipad_data.errors import HipadInputError
from hipad_data.metrics.map.config import MAP_CLASS_INDEX, MAP_CLASSES

F64 = NDArray[np.float64]
I64 = NDArray[np.int64]


@dataclass(frozen=True)
class MapPolylines:
    """N polylines in the frame of their sample (ego: x forward, y left; or LIDAR_TOP), metres.

    - ``sample``: (N,) int64 index of each line's sample (keyframe, evaluation order);
    - ``cls``: (N,) int64 index into :data:`MAP_CLASSES`;
    - ``score``: (N,) float64 confidence (GT: 0);
    - ``offsets``: (N + 1,) int64, line ``i`` owns ``points_m[offsets[i]:offsets[i + 1]]`` (at least 2 points);
    - ``points_m``: (P, 2) float64 vertices, finite. A closed ring repeats its first vertex at the end.

    Build one with :meth:`from_lines` (validated); the plain constructor does not check.
    """

    sample: I64
    cls: I64
    score: F64
    offsets: I64
    points_m: F64

    def __len__(self) -> int:
        return int(self.sample.shape[0])

    def line(self, i: int) -> F64:
        """(n_i, 2) vertices of line ``i``."""
        return self.points_m[self.offsets[i]:self.offsets[i + 1]]

    def take(self, idx: I64) -> MapPolylines:
        """The lines ``idx`` (row indices), in that order."""
        idx = np.asarray(idx, np.int64)
        counts = np.diff(self.offsets)[idx]
        offsets = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
        starts = self.offsets[idx]
        pts = np.repeat(starts - offsets[:-1], counts) + np.arange(int(offsets[-1]))
        return MapPolylines(self.sample[idx], self.cls[idx], self.score[idx], offsets, self.points_m[pts])

    @staticmethod
    def empty() -> MapPolylines:
        """No line."""
        return MapPolylines(np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros(0), np.zeros(1, np.int64),
                            np.zeros((0, 2)))

    @staticmethod
    def from_lines(sample: ArrayLike, cls: ArrayLike, lines: Sequence[ArrayLike],
                   score: ArrayLike | None = None) -> MapPolylines:
        """From per-line arrays: ``sample`` (N,) integers >= 0; ``cls`` (N,) class names or :data:`MAP_CLASSES`
        indices; ``lines`` N arrays of shape (n_i >= 2, 2), metres, finite; ``score`` (N,) finite (default 0).
        Raises :class:`HipadInputError` naming the field and the line."""
        s = np.asarray(sample)
        n = len(lines)
        if s.shape != (n,) or (n and s.dtype.kind not in "iu"):
            raise HipadInputError(f"expected ({n},) integer sample indices", field="MapPolylines.sample")
        c = np.asarray(cls)
        if c.shape != (n,):
            raise HipadInputError(f"expected ({n},) classes", field="MapPolylines.cls")
        if c.dtype.kind in "USO":
            bad = [v for v in c.tolist() if v not in MAP_CLASS_INDEX]
            if bad:
                raise HipadInputError(f"unknown map label {bad[0]!r} (expected one of {', '.join(MAP_CLASSES)})",
                                      field="MapPolylines.cls")
            c = np.array([MAP_CLASS_INDEX[v] for v in c.tolist()], np.int64)
        sc = np.zeros(n) if score is None else np.asarray(score, np.float64)
        arrays = [np.asarray(p, np.float64) for p in lines]
        for i, p in enumerate(arrays):
            if p.ndim != 2 or p.shape[1] != 2 or len(p) < 2:
                raise HipadInputError(f"line {i}: expected (n >= 2, 2) points, got shape {p.shape}",
                                      field="MapPolylines.points_m")
        counts = np.array([len(p) for p in arrays], np.int64)
        out = MapPolylines(s.astype(np.int64), c.astype(np.int64), sc,
                           np.concatenate([[0], np.cumsum(counts)]).astype(np.int64),
                           np.concatenate(arrays) if arrays else np.zeros((0, 2)))
        out.validate()
        return out

    def validate(self) -> None:
        """Raise :class:`HipadInputError` naming the first violated field (shapes, ranges, finiteness)."""
        n = len(self)
        checks = ((self.cls.shape == (n,), "cls", f"expected shape ({n},)"),
                  (self.score.shape == (n,), "score", f"expected shape ({n},)"),
                  (self.offsets.shape == (n + 1,), "offsets", f"expected shape ({n + 1},)"),
                  (self.points_m.ndim == 2 and self.points_m.shape[1:] == (2,), "points_m", "expected (P, 2)"))
        for ok, name, msg in checks:
            if not ok:
                raise HipadInputError(msg, field=f"MapPolylines.{name}")
        if n and (self.sample.min() < 0):
            raise HipadInputError("sample indices must be >= 0", field="MapPolylines.sample")
        if n and ((self.cls < 0) | (self.cls >= len(MAP_CLASSES))).any():
            raise HipadInputError(f"class indices must lie in 0 .. {len(MAP_CLASSES) - 1}", field="MapPolylines.cls")
        if not np.isfinite(self.score).all():
            raise HipadInputError("NaN or infinite score", field="MapPolylines.score")
        if self.offsets[0] != 0 or self.offsets[-1] != len(self.points_m) or (np.diff(self.offsets) < 2).any():
            raise HipadInputError("offsets must start at 0, end at len(points_m), and give each line >= 2 points",
                                  field="MapPolylines.offsets")
        if not np.isfinite(self.points_m).all():
            raise HipadInputError("NaN or infinite point", field="MapPolylines.points_m")


def concat_polylines(parts: Sequence[MapPolylines]) -> MapPolylines:
    """The lines of ``parts`` one after the other."""
    if not parts:
        return MapPolylines.empty()
    counts = np.concatenate([np.diff(p.offsets) for p in parts])
    return MapPolylines(np.concatenate([p.sample for p in parts]), np.concatenate([p.cls for p in parts]),
                        np.concatenate([p.score for p in parts]),
                        np.concatenate([[0], np.cumsum(counts)]).astype(np.int64),
                        np.concatenate([p.points_m for p in parts]))
