"""The fast reader of prediction files: numpy locates the boxes, Arrow's C++ JSON reader parses them.

A submission is ``{"meta": ..., "results": {token: [box, ...]}}`` or ``{"results": {token: {"boxes": [box, ...],
"plan": ...}}}``, where every box is an *innermost* object (it holds no object) that is a list element. numpy
finds those objects on the byte buffer (an opening brace whose next brace closes it, preceded by ``[`` or ``,``);
the buffer is then rewritten in place into newline-delimited JSON (the bytes between boxes become blanks, a
newline follows each box) for ``pyarrow.json``, and the bytes between boxes, with a ``0`` standing for each box,
form a small *skeleton* document that orjson parses for the tokens, the box counts, the meta and the plans.

Every step checks its assumption and returns None when one fails: a backslash anywhere (so no brace hides in a
string behind an escaped quote), a brace inside a string (the box text then holds an odd number of quotes and
Arrow rejects it), a box count that differs between the skeleton and Arrow, a box under the wrong token, a
missing field, a wrong length, a non-finite number, an unknown class or attribute. The caller then reads the
file record by record, which names the problem or returns the same numbers. (A missing or null ``velocity`` is
not a problem: it is no velocity, NaN, in both readers.)

Boxes may carry motion forecasts (``trajs``, ``traj_scores``, ``traj_type``: nested lists that Arrow reads as
columns); every box has them or none, with one K x T. A file with ``map`` lines is left to the record-by-record
reader.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, BinaryIO, Literal

import numpy as np
import orjson
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.json as pajson
from numpy.typing import NDArray

from hipad_data._arrow_numpy import as_numpy, buffer_values, valid_mask
from hipad_data.metrics.detection.config import ATTRIBUTE_INDEX, CLASS_INDEX
from hipad_data.metrics.tracking.boxes import TRACKING_INDEX

BOX_SCHEMA = pa.schema([("sample_token", pa.string()), ("translation", pa.list_(pa.float64())),
                        ("size", pa.list_(pa.float64())), ("rotation", pa.list_(pa.float64())),
                        ("velocity", pa.list_(pa.float64())), ("detection_name", pa.string()),
                        ("detection_score", pa.float64()), ("attribute_name", pa.string()),
                        ("tracking_id", pa.string()), ("tracking_name", pa.string()), ("tracking_score", pa.float64()),
                        # motion forecasts (``_forecasts``)
                        ("trajs", pa.list_(pa.list_(pa.list_(pa.float64())))), ("traj_scores", pa.list_(pa.float64())),
                        ("traj_type", pa.string())])
TRACKING_COLUMNS = ("tracking_id", "tracking_name", "tracking_score")
_WHITESPACE = (32, 10, 13, 9)
CHUNK = 1 << 22  # bytes per vectorised scan step
MAX_SKELETON_BYTES = 16 << 20  # the byte offsets of the skeleton take 16x its size
_UNKNOWN = -2  # a code no lookup holds


def read_writable(source: Path | BinaryIO) -> NDArray[np.uint8]:
    """A (seekable) file's bytes in a writable buffer (rewritten in place by :func:`scan_boxes`)."""
    if isinstance(source, Path):
        with open(source, "rb") as f:
            return read_writable(f)
    size = source.seek(0, 2)
    source.seek(0)
    buf = np.empty(size, np.uint8)
    if source.readinto(buf.data) != size:  # type: ignore[attr-defined]
        raise OSError(0, "the file changed while it was read")
    return buf


def _braces(b: NDArray[np.uint8], chunk: int = CHUNK) -> tuple[NDArray[np.int64], NDArray[np.int64]] | None:
    """Offsets of every ``{`` and ``}``; None when the file holds a backslash. In chunks that stay in the CPU
    cache: a comparison over the whole buffer would allocate (and fault in) a mask as large as the file."""
    opens, closes = [], []
    for start in range(0, len(b), chunk):
        part = b[start:start + chunk]
        if (part == ord("\\")).any():
            return None
        opens.append(np.flatnonzero(part == ord("{")) + start)
        closes.append(np.flatnonzero(part == ord("}")) + start)
    return np.concatenate(opens), np.concatenate(closes)


def _box_spans(b: NDArray[np.uint8]) -> tuple[NDArray[np.int64], NDArray[np.int64]] | None:
    """Start and end offsets of the innermost objects that are list elements."""
    braces = _braces(b)
    if braces is None:
        return None
    opens, closes = braces
    if len(opens) != len(closes) or len(opens) < 2:
        return None
    nxt = np.searchsorted(closes, opens)  # the first closing brace after each opening one
    if nxt[-1] >= len(closes):
        return None
    next_open = np.append(opens[1:], len(b))
    inner = closes[nxt] < next_open
    s, e = opens[inner], closes[nxt[inner]]
    s, e = s[s > 0], e[s > 0]
    prev = s - 1
    for _ in range(256):  # step back over whitespace to the byte before each object
        c = b[prev]
        ws = np.isin(c, _WHITESPACE) & (prev > 0)
        if not ws.any():
            break
        prev[ws] -= 1
    else:
        return None
    elem = (c == ord("[")) | (c == ord(","))
    return s[elem], e[elem]


def _gaps(b: NDArray[np.uint8], s: NDArray[np.int64], e: NDArray[np.int64]) -> tuple[NDArray[np.int64], bytes]:
    """The offsets of every byte outside the boxes, and the skeleton (those bytes, ``0`` for each box)."""
    starts = np.concatenate([[0], e + 1])
    lengths = np.concatenate([s, [len(b)]]) - starts
    total = int(lengths.sum())
    before = np.cumsum(lengths) - lengths  # bytes of earlier gaps
    src = np.arange(total, dtype=np.int64) + np.repeat(starts - before, lengths)
    dst = np.arange(total, dtype=np.int64) + np.repeat(np.arange(len(lengths), dtype=np.int64), lengths)
    skeleton = np.empty(total + len(s), np.uint8)
    skeleton[dst] = b[src]
    skeleton[(before + lengths)[:-1] + np.arange(len(s))] = ord("0")
    return src, skeleton.tobytes()


def _plan(plan: Any) -> dict[str, NDArray[np.float64]] | None:
    if not isinstance(plan, dict):
        return None
    out = {}
    for gran, pts in plan.items():
        try:
            arr = np.asarray(pts, dtype=np.float64)
        except (TypeError, ValueError):
            return None
        if arr.ndim != 2 or arr.shape[1] != 2 or not len(arr) or not np.isfinite(arr).all() or \
                any(isinstance(v, bool) for xy in pts for v in xy):
            return None
        out[str(gran)] = arr
    return out


def _layout(skeleton: bytes, n_boxes: int, max_boxes: int) -> tuple[list[str], list[int], dict[str, Any],
                                                                    dict[str, Any]] | None:
    """Tokens, box counts, plans and meta from the skeleton; None unless every placeholder is a box slot."""
    try:
        doc = orjson.loads(skeleton)
    except orjson.JSONDecodeError:
        return None
    if not isinstance(doc, dict) or not isinstance(doc.get("results"), dict):
        return None
    meta = doc.get("meta")
    if meta is not None and not isinstance(meta, dict):
        return None
    tokens, counts, plans = list(doc["results"]), [], {}
    for token, entry in doc["results"].items():
        if isinstance(entry, dict):
            if not set(entry) <= {"boxes", "plan"}:
                return None
            if entry.get("plan") is not None:
                plan = _plan(entry["plan"])
                if plan is None:
                    return None
                plans[token] = plan
            entry = entry.get("boxes", [])
        if not isinstance(entry, list) or entry.count(0) != len(entry) or len(entry) > max_boxes:
            return None
        counts.append(len(entry))
    if sum(counts) != n_boxes:  # a literal 0 among the boxes, or a placeholder outside a box list
        return None
    return tokens, counts, plans, dict(meta or {})


def _codes(col: pa.ChunkedArray, lookup: dict[str, int]) -> NDArray[np.int64] | None:
    """Per-row value of ``lookup`` (dictionary-encoded: only the distinct strings reach Python); None when a
    value is null or not in ``lookup``."""
    enc = pc.dictionary_encode(col).combine_chunks()
    if enc.indices.null_count:
        return None
    table = np.array([lookup.get(v, _UNKNOWN) for v in enc.dictionary.to_pylist()] + [_UNKNOWN], np.int64)
    codes = table[buffer_values(enc.indices)]
    return None if (codes == _UNKNOWN).any() else codes


def _vectors(table: pa.Table, name: str, width: int, nan_ok: bool) -> NDArray[np.float64] | None:
    col = table.column(name).combine_chunks()
    if col.null_count or not (np.diff(buffer_values(col.offsets)) == width).all():
        return None
    return _values(col, width, nan_ok)


def _values(col: pa.ListArray, width: int, nan_ok: bool) -> NDArray[np.float64] | None:
    values = col.flatten()
    if values.null_count and not nan_ok:
        return None
    arr = as_numpy(values, null=np.nan).astype(np.float64, copy=False).reshape(len(col), width)
    if nan_ok:
        return None if np.isinf(arr).any() else arr
    return arr if np.isfinite(arr).all() else None


def _velocities(table: pa.Table) -> tuple[NDArray[np.float64], NDArray[np.bool_]] | None:
    """(N, 2) velocities and which boxes have none: a null row (the key absent or ``null``, which Arrow does not
    tell apart and the slow reader treats alike) is NaN, as :mod:`hipad_data.metrics.predictions` reads it."""
    col = table.column("velocity").combine_chunks()
    missing = ~valid_mask(col) if col.null_count else np.zeros(len(col), bool)
    lengths = np.diff(buffer_values(col.offsets))
    if not (lengths[~missing] == 2).all() or (lengths[missing] != 0).any():
        return None
    given = col.filter(pa.array(~missing)) if missing.any() else col
    values = _values(given, 2, True)
    if values is None:
        return None
    out = np.full((len(col), 2), np.nan)
    out[~missing] = values
    return out, missing


TrackingColumns = tuple[NDArray[np.object_], NDArray[np.int64], NDArray[np.float64]]


def _valid(table: pa.Table, name: str) -> NDArray[np.bool_]:
    return valid_mask(table.column(name).combine_chunks())


def _nullable_codes(col: pa.ChunkedArray, lookup: dict[str, Any], missing: Any) -> NDArray[Any] | None:
    """Per-row value of ``lookup`` (``missing`` for a null row), through the dictionary encoding (no Arrow array is
    built from Python objects, which would import pandas); None when a non-null value is not in ``lookup``."""
    enc = pc.dictionary_encode(col).combine_chunks()
    values = enc.dictionary.to_pylist()
    if any(v not in lookup for v in values):
        return None
    table = np.array([lookup[v] for v in values] + [missing], dtype=object if isinstance(missing, str) else None)
    idx = buffer_values(enc.indices).astype(np.int64)
    if enc.indices.null_count:
        idx = np.where(valid_mask(enc.indices), idx, len(values))
    return table[idx]


def _tracking(table: pa.Table) -> tuple[TrackingColumns, NDArray[np.bool_]] | Literal[False] | None:
    """The tracking columns (ids, '' for none; class indices, -1 for none; scores, NaN for none) and which boxes
    lack the detection fields (tracked boxes only: their tracking class and score stand in); None when no box
    has tracking fields; False when a box has some of the three, or one of the two detection fields, or a bad
    value (the slow reader names it)."""
    has = [_valid(table, c) for c in TRACKING_COLUMNS]
    if not any(h.any() for h in has):
        return None
    tracked = has[0]
    det = _valid(table, "detection_name")
    if not (np.array_equal(tracked, has[1]) and np.array_equal(tracked, has[2])) or \
            not np.array_equal(det, _valid(table, "detection_score")) or not (det | tracked).all():
        return False
    ids_col = table.column("tracking_id")
    ids = _nullable_codes(ids_col, {v: v for v in pc.unique(ids_col.combine_chunks()).to_pylist() if v}, "")
    cls = _nullable_codes(table.column("tracking_name"), TRACKING_INDEX, -1)
    score = as_numpy(table.column("tracking_score"), null=np.nan).astype(np.float64)
    if ids is None or cls is None or (ids[tracked] == "").any() or not np.isfinite(score[tracked]).all():
        return False
    return (ids.astype(object), cls.astype(np.int64), score), ~det


def scan_boxes(source: Path | NDArray[np.uint8], max_boxes: int) -> dict[str, Any] | None:
    """The :class:`~hipad_data.metrics.predictions.Predictions` fields of a submission, by name (boxes in file
    order), or None (see the module docstring). At most ``max_boxes`` boxes per sample.

    ``source`` is a file or its bytes in a writable buffer, which is then rewritten."""
    b = read_writable(source) if isinstance(source, Path) else source
    if b'"map"' in b.tobytes():  # map lines: read record by record
        return None
    spans = _box_spans(b) if len(b) else None
    if spans is None or not len(spans[0]):
        return None
    s, e = spans
    if len(b) - int((e - s + 1).sum()) > max(MAX_SKELETON_BYTES, len(b) // 4):
        return None  # mostly not boxes (long plans, a large meta): orjson is the better reader
    gap_bytes, skeleton = _gaps(b, s, e)
    layout = _layout(skeleton, len(s), max_boxes)
    if layout is None:
        return None
    tokens, counts, plans, meta = layout
    b[gap_bytes] = ord(" ")
    after = e[e + 1 < len(b)] + 1
    b[after] = ord("\n")
    newlines = sum(int(np.count_nonzero(b[i:i + CHUNK] == ord("\n"))) for i in range(0, len(b), CHUNK))
    newlines_inside = newlines != len(after)  # an indented file
    opts = pajson.ParseOptions(explicit_schema=BOX_SCHEMA, unexpected_field_behavior="ignore",
                               newlines_in_values=newlines_inside)
    try:
        table = pajson.read_json(pa.BufferReader(pa.py_buffer(b)), parse_options=opts,
                                 read_options=pajson.ReadOptions(block_size=8 << 20))
    except pa.ArrowInvalid:
        return None
    n = table.num_rows
    if n != len(s):
        return None
    tracking = _tracking(table)
    if tracking is False:
        return None
    no_det = np.zeros(n, bool) if tracking is None else tracking[1]
    forecasts = _forecasts(table, n)
    if forecasts is None or table.column("sample_token").null_count or \
            table.column("detection_name").null_count != no_det.sum():
        return None
    box_sample = np.repeat(np.arange(len(tokens), dtype=np.int64), counts)
    said = _codes(table.column("sample_token"), {t: i for i, t in enumerate(tokens)})
    if said is None or not np.array_equal(said, box_sample):
        return None
    tr, sz = _vectors(table, "translation", 3, False), _vectors(table, "size", 3, False)
    rot, velocities = _vectors(table, "rotation", 4, False), _velocities(table)
    score = as_numpy(table.column("detection_score"), null=np.nan).astype(np.float64, copy=False)
    if tracking is not None and no_det.any():  # a tracked box without detection fields: its tracking score
        score = np.where(no_det, tracking[0][2], score)
    if tr is None or sz is None or rot is None or velocities is None or not np.isfinite(score).all() or \
            not (sz > 0).all() or not ((rot * rot).sum(axis=1) > 0).all():
        return None
    vel, no_vel = velocities
    cls = _nullable_codes(table.column("detection_name"), CLASS_INDEX, _UNKNOWN)
    # A null attribute is missing ('') or null (an error): the two look alike here, so the slow reader decides
    # (a box with tracking fields only has no attribute: '').
    attr = _nullable_codes(table.column("attribute_name"), {"": -1, **ATTRIBUTE_INDEX}, _UNKNOWN)
    if cls is None or attr is None:
        return None
    if tracking is not None and no_det.any():
        cls = np.where(no_det, tracking[0][1], cls)
        attr = np.where(no_det & (attr == _UNKNOWN), -1, attr)
    cls, attr = cls.astype(np.int64), attr.astype(np.int64)
    if (cls == _UNKNOWN).any() or (attr == _UNKNOWN).any():
        return None
    extra = {} if tracking is None else {"tracking_id": tracking[0][0], "tracking_cls": tracking[0][1],
                                         "tracking_score": tracking[0][2]}
    out = {**extra, "tokens": tokens, "box_sample": box_sample, "translation_m": tr, "size_wlh_m": sz,
           "rotation_wxyz": rot, "velocity_mps": vel, "velocity_missing": no_vel, "cls": cls, "score": score,
           "attribute": attr, "plans": plans, "meta": meta, "has_boxes": n > 0}
    if forecasts:
        trajs, scores, offset = forecasts
        trajs[offset] += tr[offset, None, None, :2]  # traj_type offset: displacements from the box centre
        out.update(trajs_m=trajs, traj_scores=scores)
    return out


def _forecasts(table: pa.Table, n: int) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.bool_]] | \
        tuple[()] | None:
    """Every box's (K, T, 2) ``trajs``, (K,) ``traj_scores`` (NaN when absent) and whether ``traj_type`` is
    ``offset``; () when no box has forecasts; None when anything is unusual (some boxes without, ragged or
    non-finite values, a null or unknown ``traj_type``, scores without trajs): the slow reader names it."""
    trajs, scores, kinds = (table.column(c).combine_chunks() for c in ("trajs", "traj_scores", "traj_type"))
    if trajs.null_count == n:
        return () if scores.null_count == n and kinds.null_count == n else None
    if trajs.null_count or scores.null_count not in (0, n) or kinds.null_count not in (0, n):
        return None
    dims = []
    level: pa.Array = trajs
    for _ in range(3):
        lengths = np.diff(buffer_values(level.offsets))
        if level.null_count or not len(lengths) or not (lengths == lengths[0]).all() or lengths[0] < 1:
            return None
        dims.append(int(lengths[0]))
        level = level.flatten()
    if dims[2] != 2 or level.null_count:
        return None
    values = as_numpy(level).astype(np.float64, copy=False).reshape(n, dims[0], dims[1], 2).copy()
    if not np.isfinite(values).all():
        return None
    score_arr = np.full((n, dims[0]), np.nan)
    if scores.null_count == 0:
        if not (np.diff(buffer_values(scores.offsets)) == dims[0]).all() or scores.flatten().null_count:
            return None
        score_arr = as_numpy(scores.flatten()).astype(np.float64, copy=False).reshape(n, dims[0])
        if not np.isfinite(score_arr).all():
            return None
    offset = np.zeros(n, bool)
    if kinds.null_count == 0:
        code = _codes(pa.chunked_array([kinds]), {"global": 0, "offset": 1})
        if code is None:
            return None
        offset = code == 1
    return values, score_arr, offset
