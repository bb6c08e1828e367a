"""Detection boxes as struct-of-arrays (:class:`DetBoxes`), the one box type of GT and predictions alike.

Classes and attributes are stored as indices: ``cls`` is the class's :data:`CLASS_INDEX` (the fixed
:data:`~hipad_data.categories.DETECTION_CLASSES` order, never the position of a key in a config), ``attribute``
the attribute's :data:`ATTRIBUTE_INDEX` or -1 for none. Sizes keep the devkit's (w, l, h) order.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from hipad_data._arrays import Problem, check_array
from hipad_data.categories import DETECTION_CLASSES
from hipad_data.errors import HipadInputError
from hipad_data.metrics.detection.config import ATTRIBUTE_INDEX, ATTRIBUTE_NAMES, CLASS_INDEX

F64 = NDArray[np.float64]
I64 = NDArray[np.int64]
BOOL = NDArray[np.bool_]
#: ``DetBoxes.num_pts`` of a box whose point count is unknown (and of every prediction).
UNKNOWN_POINTS = -1


@dataclass(frozen=True)
class DetBoxes:
    """N boxes in the global frame (world, z up, metres), in the devkit's order (GT: clip, sample, annotation;
    predictions: the submission's order).

    - ``sample``: (N,) int64, index of the box's sample (a keyframe, in evaluation order);
    - ``cls``: (N,) int64, the class's :data:`CLASS_INDEX`;
    - ``translation_m``: (N, 3) float64, box centre;
    - ``size_wlh_m``: (N, 3) float64, width, length, height (the devkit's w, l, h order), > 0;
    - ``yaw_rad``: (N,) float64, heading of the box's x (length) axis from the world x axis, counter-clockwise
      (the devkit's ``quaternion_yaw``);
    - ``velocity_mps``: (N, 2) float64, world vx, vy; NaN for no velocity (left out of AVE); like the devkit
      and the prediction file reader, non-finite values are not refused;
    - ``attribute``: (N,) int64, :data:`ATTRIBUTE_INDEX`, -1 for none;
    - ``score``: (N,) float64, detection confidence (GT: 0);
    - ``num_pts``: (N,) int64, lidar + radar points inside the box, ``UNKNOWN_POINTS`` (-1) when unknown (every
      prediction): the devkit drops only GT boxes known to hold no point;
    - ``velocity_missing``: (N,) bool, the box came without a velocity (the report counts these).

    Build one with :meth:`from_arrays` (converted and validated); the plain constructor does not check, for the
    metric's own hot paths.
    """

    sample: I64
    cls: I64
    translation_m: F64
    size_wlh_m: F64
    yaw_rad: F64
    velocity_mps: F64
    attribute: I64
    score: F64
    num_pts: I64
    velocity_missing: BOOL

    def __len__(self) -> int:
        return int(self.sample.shape[0])

    def take(self, idx: I64 | BOOL) -> DetBoxes:
        """The boxes selected by ``idx`` (row indices or an (N,) mask), in that order."""
        return DetBoxes(self.sample[idx], self.cls[idx], self.translation_m[idx], self.size_wlh_m[idx],
                        self.yaw_rad[idx], self.velocity_mps[idx], self.attribute[idx], self.score[idx],
                        self.num_pts[idx], self.velocity_missing[idx])

    @staticmethod
    def from_arrays(*, sample: ArrayLike, cls: ArrayLike, translation_m: ArrayLike, size_wlh_m: ArrayLike,
                    yaw_rad: ArrayLike, score: ArrayLike, velocity_mps: ArrayLike | None = None,
                    attribute: ArrayLike | None = None, num_pts: ArrayLike | None = None) -> DetBoxes:
        """Boxes from arrays (lists or numpy), converted to the field dtypes and validated (:meth:`validate`).

        ``cls``: (N,) integer :data:`CLASS_INDEX` or class names. ``attribute``: (N,) integer
        :data:`ATTRIBUTE_INDEX` (-1: none) or attribute names ('' for none); default: none. ``velocity_mps``:
        (N, 2) world vx, vy in m/s, NaN for no velocity; default: none (NaN); a box whose velocity is all NaN
        counts as without velocity (``velocity_missing``). ``num_pts``: default unknown (-1), as for
        predictions. The other shapes, frames and units as in the class docstring. Raises
        :class:`HipadInputError` naming the field."""
        s = _integers(sample, "sample")
        n = len(s) if s.ndim == 1 else 0
        c = _labels(cls, CLASS_INDEX, "cls", DETECTION_CLASSES)
        attr = np.full(n, -1, np.int64) if attribute is None else _labels(
            attribute, {"": -1, **ATTRIBUTE_INDEX}, "attribute", ATTRIBUTE_NAMES)
        vel = np.full((n, 2), np.nan) if velocity_mps is None else _floats(velocity_mps, "velocity_mps")
        boxes = DetBoxes(s, c, _floats(translation_m, "translation_m"), _floats(size_wlh_m, "size_wlh_m"),
                         _floats(yaw_rad, "yaw_rad"), vel, attr, _floats(score, "score"),
                         np.full(n, UNKNOWN_POINTS, np.int64) if num_pts is None else _integers(num_pts, "num_pts"),
                         np.asarray(np.isnan(vel).all(axis=-1), bool) if vel.ndim == 2 else np.zeros(0, bool))
        boxes.validate()
        return boxes

    def problems(self) -> list[Problem]:
        """Every violated rule (shapes, dtypes, ranges), each naming its field; [] when the boxes are valid."""
        out: list[Problem] = []
        n = self.sample.shape[0] if isinstance(self.sample, np.ndarray) and self.sample.ndim else 0
        specs: tuple[tuple[str, str, tuple[int, ...], bool], ...] = (
            ("sample", "i8", (n,), False), ("cls", "i8", (n,), False), ("translation_m", "f8", (n, 3), True),
            ("size_wlh_m", "f8", (n, 3), True), ("yaw_rad", "f8", (n,), True), ("velocity_mps", "f8", (n, 2), False),
            ("attribute", "i8", (n,), False), ("score", "f8", (n,), True), ("num_pts", "i8", (n,), False),
            ("velocity_missing", "b", (n,), False))
        ok = {name: check_array(out, name, getattr(self, name), dtype, shape, finite=finite)
              for name, dtype, shape, finite in specs}
        ranges = (("sample", 0, None, "sample indices must be >= 0"),
                  ("cls", 0, len(DETECTION_CLASSES) - 1, f"class indices must lie in 0 .. {len(DETECTION_CLASSES) - 1}"
                                                         " (CLASS_INDEX)"),
                  ("attribute", -1, len(ATTRIBUTE_NAMES) - 1,
                   f"attribute indices must lie in -1 .. {len(ATTRIBUTE_NAMES) - 1} (ATTRIBUTE_INDEX, -1: none)"),
                  ("num_pts", UNKNOWN_POINTS, None, "point counts must be >= 0, or -1 (unknown)"))
        for name, lo, hi, message in ranges:
            v = getattr(self, name)
            if ok[name] and ((v < lo).any() or (hi is not None and (v > hi).any())):
                out.append(Problem("metrics.range", name, f"{message}; row {_first(v, lo, hi)} holds "
                                                          f"{v[_first(v, lo, hi)]}"))
        if ok["size_wlh_m"] and (self.size_wlh_m <= 0).any():
            row = int(np.argmax((self.size_wlh_m <= 0).any(axis=1)))
            out.append(Problem("metrics.range", "size_wlh_m", f"sizes must be > 0 m; row {row} holds "
                                                              f"{self.size_wlh_m[row].tolist()}"))
        return out

    def validate(self) -> None:
        """Raise :class:`HipadInputError` naming the first violated field (see :meth:`problems`)."""
        found = self.problems()
        if found:
            raise HipadInputError(found[0].message, field=f"DetBoxes.{found[0].field}")


def concat(parts: Sequence[DetBoxes]) -> DetBoxes:
    """The boxes of ``parts`` one after the other (no part: zero boxes)."""
    if not parts:
        z, zi = np.zeros(0), np.zeros(0, np.int64)
        return DetBoxes(zi, zi, np.zeros((0, 3)), np.zeros((0, 3)), z, np.zeros((0, 2)), zi, z, zi, np.zeros(0, bool))
    return DetBoxes(*(np.concatenate([getattr(p, f) for p in parts]) for f in FIELDS))


FIELDS = ("sample", "cls", "translation_m", "size_wlh_m", "yaw_rad", "velocity_mps", "attribute", "score", "num_pts",
          "velocity_missing")


def _first(v: I64, lo: int, hi: int | None) -> int:
    bad = (v < lo) if hi is None else (v < lo) | (v > hi)
    return int(np.argmax(bad))


def _floats(value: ArrayLike, name: str) -> F64:
    arr = np.asarray(value)
    if arr.dtype.kind not in "iuf" or arr.dtype == np.bool_:
        raise HipadInputError(f"expected numbers, got dtype {arr.dtype}", field=f"DetBoxes.{name}")
    return arr.astype(np.float64, copy=False)


def _integers(value: ArrayLike, name: str) -> I64:
    arr = np.asarray(value)
    if arr.size == 0 and arr.dtype.kind == "f":  # np.asarray([]) is float64: an empty list is no box
        return np.zeros(arr.shape, np.int64)
    if arr.dtype.kind not in "iu":
        raise HipadInputError(f"expected integers, got dtype {arr.dtype}", field=f"DetBoxes.{name}")
    return arr.astype(np.int64, copy=False)


def _labels(value: Any, lookup: dict[str, int], name: str, names: Sequence[str]) -> I64:
    """Indices given as integers, or names mapped through ``lookup``."""
    arr = np.asarray(value)
    if arr.dtype.kind not in "USO":
        return _integers(arr, name)
    if arr.size == 0:
        return np.zeros(arr.shape, np.int64)
    uniq, inverse = np.unique(arr.astype(str), return_inverse=True)
    unknown = [u for u in uniq.tolist() if u not in lookup]
    if unknown:
        raise HipadInputError(f"unknown name {unknown[0]!r} (expected one of {', '.join(names)})",
                              field=f"DetBoxes.{name}")
    return np.array([lookup[u] for u in uniq.tolist()], np.int64)[inverse.reshape(arr.shape)]
