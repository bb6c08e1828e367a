"""The map and motion parts of a prediction file, read and checked record by record.

- ``results[token]["map"]``: a list of ``{"points": [[x, y], ...], "label": "divider" | "ped_crossing" |
  "boundary", "score": s}``, in the keyframe's prediction frame (ego: x forward, y left; or LIDAR_TOP with
  ``--pred-frame lidar``), metres; at least 2 points, finite. A ring repeats its first point to close.
- a box may carry ``trajs`` (K x T x 2 forecasts) and ``traj_scores`` (K); ``traj_type`` says what ``trajs``
  holds: ``"global"`` (default) world x, y positions at +1 .. +T steps (2 Hz), or ``"offset"`` displacements
  from the box's centre (world axes), i.e. position = translation[:2] + offset. Every box of a file then carries
  ``trajs`` of the same K x T.

Every problem names the file, the token and the field (``boxes[3].trajs``, ``map[2].label``).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from hipad_data._values import is_number
from hipad_data.errors import HipadInputError
from hipad_data.metrics.map.config import MAP_CLASS_INDEX, MAP_CLASSES

F64 = NDArray[np.float64]
TRAJ_TYPES = ("global", "offset")
TRAJ_KEYS = ("trajs", "traj_scores", "traj_type")


def _err(path: Path | str, token: str, fld: str, reason: str) -> HipadInputError:
    return HipadInputError(reason, file=str(path), record=token, field=fld)


def _numbers(value: Any) -> F64 | None:
    """``value`` as a float64 array when it is a regular (nested) list of numbers, else None (strings, nulls,
    ragged lists). A JSON ``true`` / ``false`` inside reads as 1 / 0 (checking every element for booleans would
    triple the reading time of a forecast file)."""
    try:
        return np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        return None


def read_map(path: Path | str, token: str, value: Any) -> list[tuple[int, float, F64]]:
    """The (class index, score, (n, 2) points) of each map element of one token's ``map`` list."""
    if not isinstance(value, list):
        raise _err(path, token, "map", "expected a list of {points, label, score}")
    out = []
    for i, el in enumerate(value):
        f = f"map[{i}]"
        if not isinstance(el, dict):
            raise _err(path, token, f, "expected an object with points, label, score")
        for key in ("points", "label", "score"):
            if key not in el:
                raise _err(path, token, f"{f}.{key}", "missing")
        unknown = sorted(set(el) - {"points", "label", "score"})
        if unknown:
            raise _err(path, token, f"{f}.{unknown[0]}", "unknown key (expected points, label, score)")
        label = el["label"]
        if not isinstance(label, str) or label not in MAP_CLASS_INDEX:
            raise _err(path, token, f"{f}.label", f"unknown map label {label!r} (expected one of "
                                                  f"{', '.join(MAP_CLASSES)})")
        pts = _numbers(el["points"]) if isinstance(el["points"], list) else None
        if pts is None or pts.ndim != 2 or (pts.size and pts.shape[1] != 2):
            raise _err(path, token, f"{f}.points", "expected a list of [x, y] numbers")
        if len(pts) < 2:
            raise _err(path, token, f"{f}.points", f"a polyline needs at least 2 points, got {len(pts)}")
        if not np.isfinite(pts).all():
            raise _err(path, token, f"{f}.points", "NaN or infinite value")
        s = el["score"]
        if not is_number(s) or not math.isfinite(float(s)):
            raise _err(path, token, f"{f}.score", f"expected a finite number, got {s!r}")
        out.append((MAP_CLASS_INDEX[label], float(s), pts))
    return out


def read_trajs(path: Path | str, token: str, fld: str, box: dict[str, Any],
               shape: tuple[int, int] | None) -> tuple[F64, F64] | None:
    """One box's forecasts as (K, T, 2) world positions and (K,) mode scores (NaN when absent), or None when
    the box has no ``trajs``. ``shape``: the (K, T) of the file's earlier boxes, which every box must share."""
    if "trajs" not in box:
        for key in ("traj_scores", "traj_type"):
            if key in box:
                raise _err(path, token, f"{fld}.{key}", "given without trajs")
        if shape is not None:
            raise _err(path, token, f"{fld}.trajs", "missing (once a box has trajs, every box needs them)")
        return None
    t = _numbers(box["trajs"]) if isinstance(box["trajs"], list) else None
    if t is None:
        raise _err(path, token, f"{fld}.trajs", "expected a K x T x 2 list of numbers")
    if t.ndim != 3 or t.shape[2] != 2 or t.shape[0] < 1 or t.shape[1] < 1:
        raise _err(path, token, f"{fld}.trajs", f"expected shape K x T x 2, got {' x '.join(map(str, t.shape))}")
    if shape is not None and t.shape[:2] != shape:
        raise _err(path, token, f"{fld}.trajs", f"shape {t.shape[0]} x {t.shape[1]} x 2; the file's earlier boxes "
                                                f"have {shape[0]} x {shape[1]} x 2")
    if not np.isfinite(t).all():
        raise _err(path, token, f"{fld}.trajs", "NaN or infinite value")
    kind = box.get("traj_type", "global")
    if kind not in TRAJ_TYPES:
        raise _err(path, token, f"{fld}.traj_type", f"expected one of {', '.join(TRAJ_TYPES)}, got {kind!r}")
    if kind == "offset":
        t = t + np.asarray(box["translation"], np.float64)[:2]
    scores = np.full(t.shape[0], np.nan)
    if "traj_scores" in box:
        s = _numbers(box["traj_scores"]) if isinstance(box["traj_scores"], list) else None
        if s is None or s.shape != (t.shape[0],) or not np.isfinite(s).all():
            raise _err(path, token, f"{fld}.traj_scores", f"expected {t.shape[0]} finite numbers (one per mode)")
        scores = s
    return t, scores
