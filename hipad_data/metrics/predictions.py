"""The prediction file: loading and validation before any metric runs.

Format (JSON Schema: ``hipad_data/schemas/predictions.schema.json``)::

    {"meta": {...}, "results": {token: {"boxes": [box, ...], "plan": {granularity: [[x, y], ...]}}}}

A box has the nuScenes submission fields: translation (3, global), size (w, l, h), rotation (w, x, y, z,
global), velocity (2, global vx, vy; NaN allowed as the devkit allows it), detection_name (one of the 10
classes), detection_score, attribute_name ('' or a nuScenes attribute). A plain nuScenes detection submission
(``results[token]`` is a list of boxes) is accepted as is. Every problem names the token and the field.
"""

from __future__ import annotations

import json
import math
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import orjson
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.json as pajson
from numpy.typing import NDArray

from hipad_data.categories import DETECTION_CLASSES
from hipad_data.errors import HipadInputError
from hipad_data.metrics.detection.config import ATTRIBUTE_NAMES

SCHEMA_PATH = Path(__file__).resolve().parents[1] / "schemas" / "predictions.schema.json"
MAX_BOXES_PER_SAMPLE = 500
_CLASSES = {n: i for i, n in enumerate(DETECTION_CLASSES)}
_ATTRS = {n: i for i, n in enumerate(ATTRIBUTE_NAMES)}


@dataclass
class Predictions:
    """Columnar boxes (in file order) and plans, keyed by sample token."""

    tokens: list[str]  # samples in file order
    box_sample: NDArray[np.int64] = field(default_factory=lambda: np.zeros(0, np.int64))  # index into tokens
    translation: NDArray[np.float64] = field(default_factory=lambda: np.zeros((0, 3)))
    size_wlh: NDArray[np.float64] = field(default_factory=lambda: np.zeros((0, 3)))
    rotation: NDArray[np.float64] = field(default_factory=lambda: np.zeros((0, 4)))
    velocity: NDArray[np.float64] = field(default_factory=lambda: np.zeros((0, 2)))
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
        if isinstance(v, bool) or not isinstance(v, int | float):
            if allow_nan and v is None:
                out.append(math.nan)
                continue
            raise _err(path, token, fld, f"expected numbers, got {v!r}")
        f = float(v)
        if not allow_nan and not math.isfinite(f):
            raise _err(path, token, fld, "NaN or infinite value")
        out.append(f)
    return out


def _fast_boxes(doc: dict[str, Any], max_boxes: int) -> Predictions | None:
    """Columnar extraction with vectorised checks; None when anything is off (the slow path then names it)."""
    results = doc["results"]
    preds = Predictions(tokens=list(results), meta=dict(doc.get("meta") or {}))
    cols: dict[str, list[Any]] = {k: [] for k in ("translation", "size", "rotation", "velocity", "detection_name",
                                                  "detection_score", "attribute_name", "token")}
    try:
        for token, entry in results.items():
            if isinstance(entry, list):
                boxes, plan = entry, None
            elif isinstance(entry, dict) and set(entry) <= {"boxes", "plan"}:
                boxes, plan = entry.get("boxes", []), entry.get("plan")
            else:
                return None
            if not isinstance(boxes, list) or len(boxes) > max_boxes:
                return None
            if boxes:
                if any(b.get("sample_token", token) != token for b in boxes):
                    return None
                for key in ("translation", "size", "rotation", "detection_name", "detection_score"):
                    cols[key].extend([b[key] for b in boxes])
                cols["velocity"].extend([b.get("velocity", (0.0, 0.0)) for b in boxes])
                cols["attribute_name"].extend([b.get("attribute_name", "") for b in boxes])
                cols["token"].extend([token] * len(boxes))
            if plan is not None:
                if not isinstance(plan, dict):
                    return None
                preds.plans[token] = {}
                for gran, pts in plan.items():
                    arr = np.asarray(pts, dtype=np.float64)
                    if arr.ndim != 2 or arr.shape[1] != 2 or not len(arr) or not np.isfinite(arr).all():
                        return None
                    preds.plans[token][str(gran)] = arr
        n = len(cols["token"])
        tr = np.asarray(cols["translation"], np.float64).reshape(n, 3)
        sz = np.asarray(cols["size"], np.float64).reshape(n, 3)
        rot = np.asarray(cols["rotation"], np.float64).reshape(n, 4)
        vel = np.asarray(cols["velocity"], np.float64).reshape(n, 2)  # None -> NaN
        score = np.asarray(cols["detection_score"], np.float64).reshape(n)
    except (KeyError, TypeError, ValueError, AttributeError):
        return None
    if any(isinstance(s, bool) for s in cols["detection_score"]):
        return None
    if not (np.isfinite(tr).all() and np.isfinite(sz).all() and np.isfinite(rot).all() and np.isfinite(score).all()
            and (sz > 0).all() and ((rot * rot).sum(axis=1) > 0).all() and not np.isinf(vel).any()):
        return None
    cls = [_CLASSES.get(c, -1) if isinstance(c, str) else -1 for c in cols["detection_name"]]
    attr = [(-1 if a == "" else _ATTRS.get(a, -2)) if isinstance(a, str) else -2 for a in cols["attribute_name"]]
    if -1 in cls or -2 in attr:
        return None
    where = {t: i for i, t in enumerate(preds.tokens)}
    preds.box_sample = np.asarray([where[t] for t in cols["token"]], np.int64)
    preds.has_boxes = n > 0
    preds.translation, preds.size_wlh, preds.rotation, preds.velocity = tr, sz, rot, vel
    preds.cls, preds.score, preds.attribute = np.asarray(cls, np.int64), score, np.asarray(attr, np.int64)
    return preds


_META = re.compile(rb'"meta"\s*:\s*(\{[^{}]*\})')
_BOX_SCHEMA = pa.schema([("sample_token", pa.string()), ("translation", pa.list_(pa.float64())),
                         ("size", pa.list_(pa.float64())), ("rotation", pa.list_(pa.float64())),
                         ("velocity", pa.list_(pa.float64())), ("detection_name", pa.string()),
                         ("detection_score", pa.float64()), ("attribute_name", pa.string())])


def _arrow_boxes(raw: bytes, max_boxes: int) -> Predictions | None:
    """Plain nuScenes submissions (boxes only, each with its sample_token), parsed by Arrow's C++ JSON reader.

    The boxes are the only innermost objects that hold "detection_name"; the results' keys and box counts come
    from the document with every innermost object replaced by 0. None when the file does not fit this shape or
    any check fails (the record-by-record path then names the problem)."""
    if b'"plan"' in raw or b"NaN" in raw or b"Infinity" in raw:
        return None
    # Split at every "{": a piece holding a "}" starts with an innermost object's body.
    pieces = raw.split(b"{")
    parts = [p.partition(b"}") for p in pieces[1:]]
    boxes = [h for h, sep, _ in parts if sep and b'"detection_name"' in h]
    try:
        skeleton = orjson.loads(pieces[0] + b"".join([b"0" + t if sep else b"{" + h for h, sep, t in parts]))
        results = skeleton["results"]
        if not isinstance(results, dict) or not all(isinstance(v, list) for v in results.values()):
            return None
        counts = [len(v) for v in results.values()]
        if sum(counts) != len(boxes) or (counts and max(counts) > max_boxes):
            return None
        opts = pajson.ParseOptions(explicit_schema=_BOX_SCHEMA, unexpected_field_behavior="ignore")
        ndjson = b"{" + b"}\n{".join(boxes) + b"}"
        table = pajson.read_json(pa.BufferReader(ndjson), read_options=pajson.ReadOptions(block_size=8 << 20),
                                 parse_options=opts) if boxes else \
            _BOX_SCHEMA.empty_table()
    except (orjson.JSONDecodeError, pa.ArrowInvalid, KeyError, TypeError):
        return None
    tokens = list(results)
    box_sample = np.repeat(np.arange(len(tokens), dtype=np.int64), counts)
    n = table.num_rows
    for name in ("sample_token", "translation", "size", "rotation", "detection_name", "detection_score"):
        if table.column(name).null_count:
            return None
    said = pc.index_in(table.column("sample_token"), value_set=pa.array(tokens, pa.string()))
    if said.null_count or not np.array_equal(said.to_numpy(), box_sample):
        return None
    arrays = {}
    for name, width in (("translation", 3), ("size", 3), ("rotation", 4), ("velocity", 2)):
        col = table.column(name)
        if name == "velocity" and col.null_count:
            return None
        if n and not pc.all(pc.equal(pc.list_value_length(col), width)).as_py():
            return None
        arrays[name] = col.combine_chunks().flatten().to_numpy(zero_copy_only=False).astype(np.float64).reshape(
            n, width)
    score = table.column("detection_score").to_numpy().astype(np.float64)
    tr, sz, rot = arrays["translation"], arrays["size"], arrays["rotation"]
    if not (np.isfinite(tr).all() and np.isfinite(sz).all() and np.isfinite(rot).all() and np.isfinite(score).all()
            and (sz > 0).all() and ((rot * rot).sum(axis=1) > 0).all()):
        return None
    cls_idx = pc.index_in(table.column("detection_name"), value_set=pa.array(list(_CLASSES), pa.string()))
    attr_col = table.column("attribute_name").fill_null("")
    attr_idx = pc.index_in(attr_col, value_set=pa.array(["", *_ATTRS], pa.string()))
    if cls_idx.null_count or attr_idx.null_count:
        return None
    cls = cls_idx.to_numpy().astype(np.int64)
    attr = attr_idx.to_numpy().astype(np.int64) - 1  # '' -> -1
    found = _META.search(raw[:65536])
    meta = orjson.loads(found.group(1)) if found else {}
    return Predictions(tokens=tokens, box_sample=box_sample, translation=tr, size_wlh=sz, rotation=rot,
                       velocity=arrays["velocity"], cls=cls, score=score, attribute=attr, meta=meta,
                       has_boxes=n > 0)


def load_predictions(path: str | Path, max_boxes: int = MAX_BOXES_PER_SAMPLE) -> Predictions:
    """Load and validate; every problem raises a HipadInputError naming the token and the field."""
    p = Path(path)
    try:
        raw = p.read_bytes()
    except OSError as e:
        raise HipadInputError(f"cannot read ({e.strerror})", file=str(p)) from e
    quick = _arrow_boxes(raw, max_boxes)
    if quick is not None:
        return quick
    try:
        doc = orjson.loads(raw)
    except orjson.JSONDecodeError as e:
        try:  # Python's json writes NaN / Infinity, which strict JSON (and orjson) rejects; the devkit reads them
            doc = json.loads(raw)
        except (ValueError, UnicodeDecodeError):
            raise HipadInputError(f"invalid JSON ({e}); the file may be truncated", file=str(p)) from e
    if not isinstance(doc, dict) or not isinstance(doc.get("results"), dict):
        raise HipadInputError('expected an object with "results": {token: ...}', file=str(p), field="results")
    fast = _fast_boxes(doc, max_boxes)
    if fast is not None:
        return fast
    return _validate_slowly(doc, p, max_boxes)


def _validate_slowly(doc: dict[str, Any], p: Path, max_boxes: int) -> Predictions:
    """Record by record, so that the first problem is named precisely."""
    preds = Predictions(tokens=list(doc["results"]), meta=dict(doc.get("meta") or {}))
    tr, sz, rot, vel, cls, score, attr, btok = [], [], [], [], [], [], [], []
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
            vel.append(_vector(p, token, f"{f}.velocity", b.get("velocity", [0.0, 0.0]), 2, allow_nan=True))
            name = b["detection_name"]
            if name not in _CLASSES:
                raise _err(p, token, f"{f}.detection_name", f"unknown class {name!r} (expected one of "
                                                            f"{', '.join(DETECTION_CLASSES)})")
            cls.append(_CLASSES[name])
            s = b["detection_score"]
            if isinstance(s, bool) or not isinstance(s, int | float) or not math.isfinite(float(s)):
                raise _err(p, token, f"{f}.detection_score", f"expected a finite number, got {s!r}")
            score.append(float(s))
            a = b.get("attribute_name", "")
            if a != "" and a not in _ATTRS:
                raise _err(p, token, f"{f}.attribute_name", f"unknown attribute {a!r}")
            attr.append(_ATTRS.get(a, -1))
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
