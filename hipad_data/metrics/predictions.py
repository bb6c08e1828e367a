"""The prediction file: loading and validation before any metric runs.

Format (JSON Schema: ``hipad_data/schemas/predictions.schema.json``)::

    {"meta": {...}, "results": {token: {"boxes": [box, ...], "plan": {granularity: [[x, y], ...]}}}}

A box has the nuScenes submission fields: translation (3, global), size (w, l, h), rotation (w, x, y, z,
global), velocity (2, global vx, vy; NaN allowed as the devkit allows it), detection_name (one of the 10
classes), detection_score, attribute_name ('' or a nuScenes attribute). A box without ``velocity`` (the key
absent, or ``null``) has *no velocity*: NaN, the devkit's value for a GT box without neighbours, which leaves
the box out of AVE. It is never read as [0, 0] (that scores a made-up standstill: mAVE 0.50 -> 1.03 on held-out
data); ``Predictions.velocity_missing`` marks these boxes and the report counts them. (The devkit itself
rejects such a file with a KeyError.) A plain nuScenes detection submission
(``results[token]`` is a list of boxes) is accepted as is. Every problem names the token and the field.

Files with boxes go through the fast columnar reader (:mod:`hipad_data.metrics.prediction_scan`); it declines
anything unusual or wrong, and those files (and plan-only ones) are read here record by record.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import orjson
from numpy.typing import NDArray

from hipad_data._values import is_number
from hipad_data.categories import DETECTION_CLASSES
from hipad_data.errors import HipadInputError
from hipad_data.metrics.detection.config import ATTRIBUTE_INDEX, CLASS_INDEX
from hipad_data.metrics.prediction_scan import read_writable, scan_boxes

SCHEMA_PATH = Path(__file__).resolve().parents[1] / "schemas" / "predictions.schema.json"
MAX_BOXES_PER_SAMPLE = 500


@dataclass
class Predictions:
    """Columnar boxes (in file order) and plans, keyed by sample token."""

    tokens: list[str]  # samples in file order
    box_sample: NDArray[np.int64] = field(default_factory=lambda: np.zeros(0, np.int64))  # index into tokens
    translation: NDArray[np.float64] = field(default_factory=lambda: np.zeros((0, 3)))
    size_wlh: NDArray[np.float64] = field(default_factory=lambda: np.zeros((0, 3)))
    rotation: NDArray[np.float64] = field(default_factory=lambda: np.zeros((0, 4)))
    velocity: NDArray[np.float64] = field(default_factory=lambda: np.zeros((0, 2)))
    velocity_missing: NDArray[np.bool_] = field(default_factory=lambda: np.zeros(0, bool))  # no velocity given
    cls: NDArray[np.int64] = field(default_factory=lambda: np.zeros(0, np.int64))
    score: NDArray[np.float64] = field(default_factory=lambda: np.zeros(0))
    attribute: NDArray[np.int64] = field(default_factory=lambda: np.zeros(0, np.int64))
    plans: dict[str, dict[str, NDArray[np.float64]]] = field(default_factory=dict)  # token -> granularity -> (n, 2)
    meta: dict[str, Any] = field(default_factory=dict)
    has_boxes: bool = False


def _err(path: Path, token: str, fld: str, reason: str) -> HipadInputError:
    return HipadInputError(reason, file=str(path), record=token, field=fld)


def _vector(path: Path, token: str, fld: str, value: Any, n: int, allow_nan: bool = False) -> list[float]:
    if not isinstance(value, list) or len(value) != n:
        raise _err(path, token, fld, f"expected a list of {n} numbers")
    out = []
    for v in value:
        if not is_number(v):
            if allow_nan and v is None:
                out.append(math.nan)
                continue
            raise _err(path, token, fld, f"expected numbers, got {v!r}")
        f = float(v)
        if not allow_nan and not math.isfinite(f):
            raise _err(path, token, fld, "NaN or infinite value")
        out.append(f)
    return out


def load_predictions(path: str | Path, max_boxes: int = MAX_BOXES_PER_SAMPLE) -> Predictions:
    """Load and validate; every problem raises a HipadInputError naming the token and the field."""
    p = Path(path)
    try:
        with open(p, "rb") as f:  # opened once: a pipe (--pred <(zcat preds.json.gz)) can be read only once
            if f.seekable():
                quick = scan_boxes(read_writable(f), max_boxes)
                if quick is None:  # the scan rewrote its buffer: read the file again for the slow reader
                    f.seek(0)
                    raw = f.read()
            else:
                raw = f.read()
                quick = scan_boxes(np.frombuffer(raw, np.uint8).copy(), max_boxes)
        if quick is not None:
            return Predictions(**quick)
    except OSError as e:
        raise HipadInputError(f"cannot read ({e.strerror})", file=str(p)) from e
    try:
        doc = orjson.loads(raw)
    except orjson.JSONDecodeError as e:
        try:  # Python's json writes NaN / Infinity, which strict JSON (and orjson) rejects; the devkit reads them
            doc = json.loads(raw)
        except (ValueError, UnicodeDecodeError):
            raise HipadInputError(f"invalid JSON ({e}); the file may be truncated", file=str(p)) from e
    if not isinstance(doc, dict) or not isinstance(doc.get("results"), dict):
        raise HipadInputError('expected an object with "results": {token: ...}', file=str(p), field="results")
    return _validate_slowly(doc, p, max_boxes)


def _validate_slowly(doc: dict[str, Any], p: Path, max_boxes: int) -> Predictions:
    """Record by record, so that the first problem is named precisely."""
    preds = Predictions(tokens=list(doc["results"]), meta=dict(doc.get("meta") or {}))
    tr, sz, rot, vel, cls, score, attr, btok = [], [], [], [], [], [], [], []
    no_vel: list[bool] = []
    for token, entry in doc["results"].items():
        if isinstance(entry, list):
            boxes, plan = entry, None
        elif isinstance(entry, dict):
            unknown = set(entry) - {"boxes", "plan"}
            if unknown:
                raise _err(p, token, sorted(unknown)[0], 'unknown key (expected "boxes" and "plan")')
            boxes, plan = entry.get("boxes", []), entry.get("plan")
        else:
            raise _err(p, token, "results", "expected a list of boxes or an object with boxes / plan")
        if not isinstance(boxes, list):
            raise _err(p, token, "boxes", "expected a list")
        if boxes:
            preds.has_boxes = True
        if len(boxes) > max_boxes:
            raise _err(p, token, "boxes", f"{len(boxes)} boxes; at most {max_boxes} per sample")
        for i, b in enumerate(boxes):
            f = f"boxes[{i}]"
            if not isinstance(b, dict):
                raise _err(p, token, f, "expected an object")
            if b.get("sample_token", token) != token:
                raise _err(p, token, f"{f}.sample_token", f"says {b.get('sample_token')!r}")
            for key in ("translation", "size", "rotation", "detection_name", "detection_score"):
                if key not in b:
                    raise _err(p, token, f"{f}.{key}", "missing")
            tr.append(_vector(p, token, f"{f}.translation", b["translation"], 3))
            size = _vector(p, token, f"{f}.size", b["size"], 3)
            if min(size) <= 0:
                raise _err(p, token, f"{f}.size", "sizes must be > 0")
            sz.append(size)
            q = _vector(p, token, f"{f}.rotation", b["rotation"], 4)
            if sum(v * v for v in q) == 0:
                raise _err(p, token, f"{f}.rotation", "zero quaternion")
            rot.append(q)
            v = b.get("velocity")  # absent or null: no velocity (NaN), never [0, 0]
            no_vel.append(v is None)
            vel.append([math.nan, math.nan] if v is None else _vector(p, token, f"{f}.velocity", v, 2, allow_nan=True))
            name = b["detection_name"]
            if name not in CLASS_INDEX:
                raise _err(p, token, f"{f}.detection_name", f"unknown class {name!r} (expected one of "
                                                            f"{', '.join(DETECTION_CLASSES)})")
            cls.append(CLASS_INDEX[name])
            s = b["detection_score"]
            if not is_number(s) or not math.isfinite(float(s)):
                raise _err(p, token, f"{f}.detection_score", f"expected a finite number, got {s!r}")
            score.append(float(s))
            a = b.get("attribute_name", "")
            if a != "" and a not in ATTRIBUTE_INDEX:
                raise _err(p, token, f"{f}.attribute_name", f"unknown attribute {a!r}")
            attr.append(ATTRIBUTE_INDEX.get(a, -1))
            btok.append(token)
        if plan is not None:
            if not isinstance(plan, dict):
                raise _err(p, token, "plan", "expected {granularity: [[x, y], ...]}")
            preds.plans[token] = {}
            for gran, pts in plan.items():
                if not isinstance(pts, list) or not pts:
                    raise _err(p, token, f"plan.{gran}", "expected a non-empty list of [x, y]")
                arr = [_vector(p, token, f"plan.{gran}[{k}]", xy, 2) for k, xy in enumerate(pts)]
                preds.plans[token][str(gran)] = np.asarray(arr, dtype=np.float64)
    where = {t: i for i, t in enumerate(preds.tokens)}
    preds.box_sample = np.asarray([where[t] for t in btok], np.int64)
    if tr:
        preds.translation, preds.size_wlh = np.asarray(tr), np.asarray(sz)
        preds.rotation, preds.velocity = np.asarray(rot), np.asarray(vel)
        preds.cls, preds.score = np.asarray(cls, np.int64), np.asarray(score)
        preds.attribute = np.asarray(attr, np.int64)
        preds.velocity_missing = np.asarray(no_vel, bool)
    return preds


def check_tokens(preds: Predictions, known: list[str], path: str | Path, allow_missing: bool) -> None:
    """Unknown tokens are always an error; missing ones unless ``allow_missing`` (no boxes, no plan)."""
    known_set = set(known)
    for t in preds.tokens:
        if t not in known_set:
            raise HipadInputError("unknown sample token (not a keyframe of the cache)", file=str(path), record=t,
                                  field="results")
    if not allow_missing:
        have = set(preds.tokens)
        missing = [t for t in known if t not in have]
        if missing:
            raise HipadInputError(f"{len(missing)} keyframe(s) have no prediction (use --allow-missing to score "
                                  f"them as 'no boxes, no plan')", file=str(path), record=missing[0],
                                  field="results")
