"""Predictions from a model's arrays (:meth:`Predictions.from_arrays`) and the structural checks of
:meth:`Predictions.validate`.

``from_arrays`` applies the file readers' rules (:mod:`hipad_data.metrics.predictions`) to whole arrays at once
and reports the problem the record-by-record reader would meet first on the same predictions written as a file:
tokens in order; within a token the box count, then its boxes in order (each box's fields in the reader's order:
translation, size, rotation, class, score, attribute), then its plan. So an error names the token and the field
(``boxes[2].size``: the token's third box) exactly as for a file.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from hipad_data._arrays import Problem, check_array
from hipad_data._values import is_number
from hipad_data.categories import DETECTION_CLASSES
from hipad_data.errors import HipadInputError
from hipad_data.metrics.detection.config import ATTRIBUTE_INDEX, ATTRIBUTE_NAMES, CLASS_INDEX
from hipad_data.metrics.detection.tables import index_in_sample
from hipad_data.metrics.map.config import MAP_CLASSES
from hipad_data.metrics.map.polylines import MapPolylines
from hipad_data.metrics.prediction_extras import TRAJ_TYPES
from hipad_data.metrics.predictions import (
    NON_FINITE,
    SIZE_RULE,
    TRACKING_FIELDS,
    ZERO_QUATERNION,
    Predictions,
    too_many,
    unknown_class,
)
from hipad_data.metrics.tracking.boxes import TRACKING_INDEX

F64 = NDArray[np.float64]
I64 = NDArray[np.int64]
#: The box arrays that come all together or not at all.
REQUIRED = ("box_sample", "translation_m", "size_wlh_m", "rotation_wxyz", "detection_name", "detection_score")
_NO_LABEL = -2  # an index no lookup holds


def _numbers(name: str, value: ArrayLike, width: int | None, n: int) -> F64:
    """``value`` as float64 of shape (n,) or (n, width)."""
    arr = np.asarray(value)
    if arr.dtype.kind not in "iuf" or arr.dtype == np.bool_:
        raise HipadInputError(f"expected numbers, got dtype {arr.dtype}", field=name)
    want = (n, width) if width else (n,)
    if arr.shape != want and not (n == 0 and arr.size == 0):
        raise HipadInputError(f"expected an array of shape {want}, got {arr.shape}", field=name)
    return arr.astype(np.float64).reshape(want)


def _labels(name: str, value: ArrayLike, lookup: dict[str, int], n_labels: int, n: int) -> tuple[I64, Any]:
    """(N,) indices (``_NO_LABEL`` where unknown) and the given values (names or indices), for the messages."""
    arr = np.asarray(value)
    if arr.shape != (n,):
        raise HipadInputError(f"expected an array of shape ({n},), got {arr.shape}", field=name)
    if arr.dtype.kind in "USO":
        uniq, inverse = np.unique(arr.astype(str), return_inverse=True)
        codes = np.array([lookup.get(u, _NO_LABEL) for u in uniq.tolist()], np.int64)
        return codes[inverse.reshape(n)] if n else np.zeros(0, np.int64), arr
    if n and (arr.dtype.kind not in "iu"):
        raise HipadInputError(f"expected names or integer indices, got dtype {arr.dtype}", field=name)
    idx = arr.astype(np.int64)
    low = -1 if name == "attribute_name" else 0
    return np.where((idx >= low) & (idx < n_labels), idx, _NO_LABEL), arr


def predictions_from_arrays(tokens: Sequence[str], *, box_sample: ArrayLike | None, translation_m: ArrayLike | None,
                            size_wlh_m: ArrayLike | None, rotation_wxyz: ArrayLike | None,
                            detection_name: ArrayLike | None, detection_score: ArrayLike | None,
                            velocity_mps: ArrayLike | None, attribute_name: ArrayLike | None,
                            plans: Mapping[str, ArrayLike] | None, meta: Mapping[str, Any] | None,
                            max_boxes: int, tracking_id: ArrayLike | None = None,
                            tracking_name: ArrayLike | None = None, tracking_score: ArrayLike | None = None,
                            trajs_m: ArrayLike | None = None, traj_scores: ArrayLike | None = None,
                            traj_type: str = "global", map_lines: MapPolylines | None = None) -> Predictions:
    """:meth:`Predictions.from_arrays` (arguments documented there)."""
    toks = list(tokens) if not isinstance(tokens, str) else None
    if toks is None or not all(isinstance(t, str) for t in toks):
        raise HipadInputError("expected a sequence of token strings", field="tokens")
    seen: set[str] = set()
    for t in toks:
        if t in seen:
            raise HipadInputError("duplicated token", record=t, field="tokens")
        seen.add(t)
    given = {"box_sample": box_sample, "translation_m": translation_m, "size_wlh_m": size_wlh_m,
             "rotation_wxyz": rotation_wxyz, "detection_name": detection_name, "detection_score": detection_score}
    absent = [k for k, v in given.items() if v is None]
    arrays: dict[str, ArrayLike] = {k: v for k, v in given.items() if v is not None}
    if absent and len(absent) < len(REQUIRED):
        raise HipadInputError("missing (give every box array, or none)", field=absent[0])
    per_box = {"velocity_mps": velocity_mps, "attribute_name": attribute_name, "tracking_id": tracking_id,
               "tracking_name": tracking_name, "tracking_score": tracking_score, "trajs_m": trajs_m,
               "traj_scores": traj_scores}
    stray = next((k for k, v in per_box.items() if v is not None), None)
    if len(absent) == len(REQUIRED) and stray is not None:
        raise HipadInputError("a box array without boxes (give box_sample and the other box arrays)", field=stray)
    boxes: dict[str, Any] = {}
    problems: list[tuple[tuple[int, int, int, int], str, str]] = []  # (order key, field, reason)
    n_s = len(toks)
    if not absent:
        sample = np.asarray(arrays["box_sample"])
        if sample.ndim != 1 or (sample.dtype.kind not in "iu" and sample.size):
            raise HipadInputError(f"expected (N,) integer indices into tokens, got {sample.dtype} {sample.shape}",
                                  field="box_sample")
        sample = sample.astype(np.int64)
        n = len(sample)
        if n and (sample.min() < 0 or sample.max() >= n_s):
            row = int(np.argmax((sample < 0) | (sample >= n_s)))
            raise HipadInputError(f"row {row} is {int(sample[row])}, not an index into the {n_s} tokens",
                                  field="box_sample")
        tr = _numbers("translation_m", arrays["translation_m"], 3, n)
        sz = _numbers("size_wlh_m", arrays["size_wlh_m"], 3, n)
        rot = _numbers("rotation_wxyz", arrays["rotation_wxyz"], 4, n)
        vel = np.full((n, 2), np.nan) if velocity_mps is None else _numbers("velocity_mps", velocity_mps, 2, n)
        score = _numbers("detection_score", arrays["detection_score"], None, n)
        cls, names = _labels("detection_name", arrays["detection_name"], CLASS_INDEX, len(DETECTION_CLASSES), n)
        attr_given: Any = np.full(n, "", dtype=object)
        if attribute_name is None:
            attr = np.full(n, -1, np.int64)
        else:
            attr, attr_given = _labels("attribute_name", attribute_name, {"": -1, **ATTRIBUTE_INDEX},
                                       len(ATTRIBUTE_NAMES), n)
        with np.errstate(over="ignore"):
            norm2 = (rot * rot).sum(axis=1)
        finite_sz = np.asarray(np.isfinite(sz).all(axis=1), bool)
        finite_rot = np.asarray(np.isfinite(rot).all(axis=1), bool)
        checks: list[tuple[Any, str, Any]] = [
            (~np.isfinite(tr).all(axis=1), "translation", NON_FINITE),
            (~finite_sz, "size", NON_FINITE), (finite_sz & (sz <= 0).any(axis=1), "size", SIZE_RULE),
            (~finite_rot, "rotation", NON_FINITE), (finite_rot & (norm2 == 0), "rotation", ZERO_QUATERNION),
            (cls == _NO_LABEL, "detection_name", lambda r: unknown_class(_value(names[r]))),
            (~np.isfinite(score), "detection_score", lambda r: f"expected a finite number, got {float(score[r])!r}"),
            (attr == _NO_LABEL, "attribute_name", lambda r: f"unknown attribute {_value(attr_given[r])!r}")]
        k_in = index_in_sample(sample)
        for order, (bad, fld, reason) in enumerate(checks):
            if bad.any():
                rows = np.flatnonzero(bad)
                r = int(rows[np.lexsort((k_in[rows], sample[rows]))[0]])
                problems.append(((int(sample[r]), 1, int(k_in[r]), order), f"boxes[{int(k_in[r])}].{fld}",
                                 reason(r) if callable(reason) else reason))
        counts = np.bincount(sample, minlength=n_s)
        over = np.flatnonzero(counts > max_boxes)
        if len(over):
            problems.append(((int(over[0]), 0, 0, 0), "boxes", too_many(int(counts[over[0]]), max_boxes)))
        boxes = {"box_sample": sample, "translation_m": tr, "size_wlh_m": sz, "rotation_wxyz": rot,
                 "velocity_mps": vel, "velocity_missing": np.isnan(vel).all(axis=1), "cls": cls, "score": score,
                 "attribute": attr}
        boxes.update(_tracking(tracking_id, tracking_name, tracking_score, sample, k_in, problems))
        boxes.update(_forecasts(trajs_m, traj_scores, traj_type, tr, sample, k_in, problems))
    if map_lines is not None:
        boxes["map_lines"] = _map_lines(map_lines, n_s)
    plan_arrays = _plans(plans or {}, toks, problems)
    if problems:
        (s, *_), fld, reason = min(problems, key=lambda p: p[0])
        raise HipadInputError(reason, record=toks[s], field=fld)
    by_token = {t: {g: a[i] for g, a in plan_arrays.items()} for i, t in enumerate(toks)} if plan_arrays else {}
    preds = Predictions(tokens=toks, plans=by_token, meta=dict(meta or {}),
                        has_boxes=bool(boxes) and len(boxes["box_sample"]) > 0, **boxes)
    preds.validate()
    return preds


def _first_bad(bad: NDArray[np.bool_], sample: I64, k_in: I64) -> int:
    """The row of the first True of ``bad`` in file order (token, then box within the token)."""
    rows = np.flatnonzero(bad)
    return int(rows[np.lexsort((k_in[rows], sample[rows]))[0]])


def _tracking(tracking_id: ArrayLike | None, tracking_name: ArrayLike | None, tracking_score: ArrayLike | None,
              sample: I64, k_in: I64, problems: list[tuple[tuple[int, int, int, int], str, str]]) -> dict[str, Any]:
    """The tracking columns as the file reader makes them (all three arrays or none; a box whose id is '' or None
    carries no tracking fields, as a file's box without them)."""
    given = {"tracking_id": tracking_id, "tracking_name": tracking_name, "tracking_score": tracking_score}
    have = [k for k, v in given.items() if v is not None]
    if not have:
        return {}
    if len(have) < 3:
        missing = next(k for k in given if given[k] is None)
        raise HipadInputError(f"missing (with {have[0]} give all of {', '.join(TRACKING_FIELDS)})", field=missing)
    n = len(sample)
    ids = np.asarray(tracking_id, dtype=object)
    if ids.shape != (n,):
        raise HipadInputError(f"expected ({n},) ids (strings or integers; '' or None for an untracked box), got "
                              f"shape {ids.shape}", field="tracking_id")
    bad_id = np.array([not (v is None or isinstance(v, str) or (isinstance(v, int | np.integer)
                                                                and not isinstance(v, bool))) for v in ids], bool)
    if bad_id.any():
        r = int(np.argmax(bad_id))
        raise HipadInputError(f"row {r}: expected a string or integer id, got {ids[r]!r}", field="tracking_id")
    ids_str = np.array(["" if v is None else str(v) for v in ids], dtype=object) if n else np.zeros(0, object)
    tracked = ids_str != ""
    if not tracked.any():
        return {}
    names = np.asarray(tracking_name, dtype=object)
    if names.shape != (n,):
        raise HipadInputError(f"expected ({n},) tracking class names, got shape {names.shape}", field="tracking_name")
    codes = np.array([TRACKING_INDEX.get(v, -2) if isinstance(v, str) else
                      (int(v) if isinstance(v, int | np.integer) and int(v) in TRACKING_INDEX.values() else -2)
                      for v in names.tolist()], np.int64)
    tscore = np.full(n, np.nan)
    raw = np.asarray(tracking_score, dtype=object)
    if raw.shape != (n,):
        raise HipadInputError(f"expected ({n},) scores, got shape {raw.shape}", field="tracking_score")
    ok_score = np.zeros(n, bool)
    for r in np.flatnonzero(tracked).tolist():
        v = raw[r]
        if is_number(v) and math.isfinite(float(v)):
            tscore[r], ok_score[r] = float(v), True
    checks: list[tuple[Any, str, Any]] = [
        (tracked & (codes < 0), "tracking_name", lambda r: f"unknown tracking class {_value(names[r])!r} (expected "
                                                           f"one of {', '.join(TRACKING_INDEX)})"),
        (tracked & ~ok_score, "tracking_score", lambda r: f"expected a finite number, got {_value(raw[r])!r}")]
    for order, (bad, fld, reason) in enumerate(checks):
        if bad.any():
            r = _first_bad(bad, sample, k_in)
            problems.append(((int(sample[r]), 1, int(k_in[r]), 10 + order), f"boxes[{int(k_in[r])}].{fld}",
                             reason(r)))
    return {"tracking_id": ids_str, "tracking_cls": np.where(tracked, codes, -1).astype(np.int64),
            "tracking_score": tscore}


def _forecasts(trajs_m: ArrayLike | None, traj_scores: ArrayLike | None, traj_type: str, translation: F64,
               sample: I64, k_in: I64, problems: list[tuple[tuple[int, int, int, int], str, str]]) -> dict[str, Any]:
    """``trajs_m`` (N, K, T, 2) as world positions (``traj_type`` "offset": added to the box centre) and
    ``traj_scores`` (N, K) (NaN when not given)."""
    if trajs_m is None:
        if traj_scores is not None:
            raise HipadInputError("given without trajs_m", field="traj_scores")
        return {}
    if traj_type not in TRAJ_TYPES:
        raise HipadInputError(f"expected one of {', '.join(TRAJ_TYPES)}, got {traj_type!r}", field="traj_type")
    n = len(sample)
    t = np.asarray(trajs_m)
    if t.dtype.kind not in "iuf" or t.dtype == np.bool_:
        raise HipadInputError(f"expected numbers, got dtype {t.dtype}", field="trajs_m")
    if t.ndim != 4 or t.shape[0] != n or t.shape[1] < 1 or t.shape[2] < 1 or t.shape[3] != 2:
        raise HipadInputError(f"expected shape (N, K, T, 2) with N = {n}, K, T >= 1, got {t.shape}", field="trajs_m")
    t = t.astype(np.float64)
    if traj_type == "offset":
        t = t + translation[:, None, None, :2]
    scores = np.full(t.shape[:2], np.nan)
    if traj_scores is not None:
        scores = _numbers("traj_scores", traj_scores, t.shape[1], n)
    for order, (bad, fld) in enumerate(((~np.isfinite(t).all(axis=(1, 2, 3)), "trajs"),
                                        (~np.isfinite(scores).all(axis=1) if traj_scores is not None
                                         else np.zeros(n, bool), "traj_scores"))):
        if n and bad.any():
            r = _first_bad(bad, sample, k_in)
            problems.append(((int(sample[r]), 1, int(k_in[r]), 20 + order), f"boxes[{int(k_in[r])}].{fld}",
                             NON_FINITE))
    return {"trajs_m": t, "traj_scores": scores}


def _map_lines(lines: MapPolylines, n_tokens: int) -> MapPolylines:
    """``lines`` (its ``sample`` indexing the tokens), checked: a :class:`MapPolylines` whose lines have at least 2
    finite points and known classes (build it with :meth:`MapPolylines.from_lines`)."""
    if not isinstance(lines, MapPolylines):
        raise HipadInputError(f"expected a MapPolylines (MapPolylines.from_lines), got {type(lines).__name__}",
                              field="map_lines")
    if len(lines) and (lines.sample.min() < 0 or lines.sample.max() >= n_tokens):
        row = int(np.argmax((lines.sample < 0) | (lines.sample >= n_tokens)))
        raise HipadInputError(f"line {row} has sample {int(lines.sample[row])}, not an index into the {n_tokens} "
                              f"tokens", field="map_lines.sample")
    n = len(lines)
    off, pts = np.asarray(lines.offsets), np.asarray(lines.points_m)
    counts = np.diff(off) if off.shape == (n + 1,) else None
    for bad, fld, reason in (
            (counts is None or off[0] != 0 or off[-1] != len(pts), "offsets", f"expected ({n + 1},) offsets from 0 "
                                                                             f"to the point count"),
            (counts is not None and bool((counts < 2).any()), "offsets", "a polyline needs at least 2 points"),
            (pts.ndim != 2 or pts.shape[1:] != (2,) or not np.isfinite(pts).all(), "points_m",
             "expected (P, 2) finite metres"),
            (np.shape(lines.cls) != (n,) or bool(((lines.cls < 0) | (lines.cls >= len(MAP_CLASSES))).any()), "cls",
             f"expected ({n},) indices into {', '.join(MAP_CLASSES)}"),
            (np.shape(lines.score) != (n,) or not np.isfinite(lines.score).all(), "score",
             f"expected ({n},) finite scores")):
        if bad:
            raise HipadInputError(reason, field=f"map_lines.{fld}")
    return lines


def _value(v: Any) -> Any:
    return v.item() if isinstance(v, np.generic) else v


def _plans(plans: Mapping[str, ArrayLike], tokens: list[str],
           problems: list[tuple[tuple[int, int, int, int], str, str]]) -> dict[str, F64]:
    """Granularity -> (S, n, 2) float64 copies; a non-finite point is a problem of its token."""
    out: dict[str, F64] = {}
    for g_order, (gran, value) in enumerate(plans.items()):
        if not isinstance(gran, str) or not gran:
            raise HipadInputError(f"expected a granularity name, got {gran!r}", field="plans")
        try:
            arr = np.array(value)
        except ValueError as e:  # ragged lists
            raise HipadInputError(f"expected an (S, n, 2) array ({e})", field=f"plan.{gran}") from e
        if arr.dtype.kind not in "iuf" or arr.dtype == np.bool_:
            raise HipadInputError(f"expected numbers, got dtype {arr.dtype}", field=f"plan.{gran}")
        if arr.ndim != 3 or arr.shape[0] != len(tokens) or arr.shape[1] < 1 or arr.shape[2] != 2:
            raise HipadInputError(f"expected an array of shape ({len(tokens)}, n, 2) with n >= 1 (one plan per "
                                  f"token), got {arr.shape}", field=f"plan.{gran}")
        arr = arr.astype(np.float64, copy=False)
        bad = ~np.isfinite(arr).all(axis=2)
        if bad.any():
            s, k = (int(v[0]) for v in np.nonzero(bad))
            problems.append(((s, 2, g_order, k), f"plan.{gran}[{k}]", NON_FINITE))
        out[gran] = arr
    return out


def prediction_problems(p: Predictions) -> list[Problem]:
    """Structural problems of ``p`` (see :meth:`Predictions.problems`)."""
    out: list[Problem] = []
    if not isinstance(p.tokens, list) or not all(isinstance(t, str) for t in p.tokens):
        return [Problem("metrics.dtype", "tokens", "expected a list of token strings")]
    if len(set(p.tokens)) != len(p.tokens):
        return [Problem("metrics.duplicate", "tokens", "tokens must be distinct")]
    n = p.box_sample.shape[0] if isinstance(p.box_sample, np.ndarray) and p.box_sample.ndim == 1 else 0
    specs: tuple[tuple[str, str, tuple[int, ...], bool], ...] = (
        ("box_sample", "i8", (n,), False), ("translation_m", "f8", (n, 3), True), ("size_wlh_m", "f8", (n, 3), True),
        ("rotation_wxyz", "f8", (n, 4), True), ("velocity_mps", "f8", (n, 2), False),
        ("velocity_missing", "b", (n,), False), ("cls", "i8", (n,), False), ("score", "f8", (n,), True),
        ("attribute", "i8", (n,), False))
    ok = {name: check_array(out, name, getattr(p, name), dtype, shape, finite=finite)
          for name, dtype, shape, finite in specs}
    rules: tuple[tuple[str, Callable[[Any], Any], str], ...] = (
             ("box_sample", lambda v: (v < 0) | (v >= len(p.tokens)), "not an index into tokens"),
             ("size_wlh_m", lambda v: (v <= 0).any(axis=1), SIZE_RULE),
             ("rotation_wxyz", lambda v: (v * v).sum(axis=1) == 0, ZERO_QUATERNION),
             ("cls", lambda v: (v < 0) | (v >= len(DETECTION_CLASSES)), "not a CLASS_INDEX"),
             ("attribute", lambda v: (v < -1) | (v >= len(ATTRIBUTE_NAMES)), "not an ATTRIBUTE_INDEX or -1"))
    for name, rule, message in rules:
        if ok[name]:
            bad = rule(getattr(p, name))
            if bad.any():
                out.append(Problem("metrics.range", name, f"row {int(np.argmax(bad))}: {message}"))
    if p.has_boxes != (n > 0):
        out.append(Problem("metrics.consistency", "has_boxes", f"says {p.has_boxes} for {n} boxes"))
    if not isinstance(p.plans, dict):
        return [*out, Problem("metrics.dtype", "plans", "expected {token: {granularity: (n, 2) array}}")]
    known = set(p.tokens)
    for token, by_gran in p.plans.items():
        if token not in known:
            out.append(Problem("metrics.range", "plans", f"a plan for {token!r}, which is not among the tokens"))
        if not isinstance(by_gran, dict):
            out.append(Problem("metrics.dtype", f"plans[{token!r}]", "expected {granularity: (n, 2) array}"))
            continue
        for gran, arr in by_gran.items():
            check_array(out, f"plans[{token!r}][{gran!r}]", arr, "f8", (None, 2), finite=True)
            if isinstance(arr, np.ndarray) and arr.ndim == 2 and not len(arr):
                out.append(Problem("metrics.shape", f"plans[{token!r}][{gran!r}]", "expected at least one point"))
    return out
