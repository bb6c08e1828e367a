"""Predictions from a model's arrays (:meth:`Predictions.from_arrays`) and the structural checks of
:meth:`Predictions.validate`.

``from_arrays`` applies the file readers' rules (:mod:`hipad_data.metrics.predictions`) to whole arrays at once
and reports the problem the record-by-record reader would meet first on the same predictions written as a file:
tokens in order; within a token the box count, then its boxes in order (each box's fields in the reader's order:
translation, size, rotation, class, score, attribute), then its plan. So an error names the token and the field
(``boxes[2].size``: the token's third box) exactly as for a file.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from hipad_data._arrays import Problem, check_array
from hipad_data.categories import DETECTION_CLASSES
from hipad_data.errors import HipadInputError
from hipad_data.metrics.detection.config import ATTRIBUTE_INDEX, ATTRIBUTE_NAMES, CLASS_INDEX
from hipad_data.metrics.detection.tables import index_in_sample
from hipad_data.metrics.predictions import (
    NON_FINITE,
    SIZE_RULE,
    ZERO_QUATERNION,
    Predictions,
    too_many,
    unknown_class,
)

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
                            max_boxes: int) -> Predictions:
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
    if len(absent) == len(REQUIRED) and (velocity_mps is not None or attribute_name is not None):
        raise HipadInputError("a box array without boxes (give box_sample and the other box arrays)",
                              field="velocity_mps" if velocity_mps is not None else "attribute_name")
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
    plan_arrays = _plans(plans or {}, toks, problems)
    if problems:
        (s, *_), fld, reason = min(problems, key=lambda p: p[0])
        raise HipadInputError(reason, record=toks[s], field=fld)
    by_token = {t: {g: a[i] for g, a in plan_arrays.items()} for i, t in enumerate(toks)} if plan_arrays else {}
    preds = Predictions(tokens=toks, plans=by_token, meta=dict(meta or {}),
                        has_boxes=bool(boxes) and len(boxes["box_sample"]) > 0, **boxes)
    preds.validate()
    return preds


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
