"""Field types and values of nuScenes records, checked where they are read, so that a wrong record is one line
naming its file, token and field (not a ``KeyError``, a NaN quaternion, or a string timestamp taken as a number).

The small tables are checked record by record (they hold at most ~100k records); the large ones are typed by
Arrow, and when Arrow rejects a chunk, :func:`locate_type_error` finds the record and field it means.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import orjson
import pyarrow as pa
from numpy.typing import NDArray

from hipad_data._values import is_number
from hipad_data.errors import HipadInputError

#: Below this norm a quaternion is "zero": normalising it gives NaN, so it is no rotation at all.
MIN_QUATERNION_NORM = 1e-6

#: The fields the converter reads from each small table, and their kinds.
SMALL_FIELDS: dict[str, dict[str, str]] = {
    "category": {"token": "str", "name": "str"},
    "attribute": {"token": "str", "name": "str"},
    "visibility": {"token": "str"},
    "instance": {"token": "str", "category_token": "str"},
    "sensor": {"token": "str", "channel": "str", "modality": "str"},
    "calibrated_sensor": {"token": "str", "sensor_token": "str", "translation": "vec3", "rotation": "quat"},
    "log": {"token": "str", "location": "str"},
    "scene": {"token": "str", "name": "str", "first_sample_token": "str", "log_token": "str"},
    "sample": {"token": "str", "timestamp": "int", "next": "str"},
    "map": {"token": "str"},
}


def value_problem(kind: str, v: object) -> str:
    """Why ``v`` is not of ``kind`` ('' when it is)."""
    if kind == "str":
        return "" if isinstance(v, str) else f"expected a string, got {v!r}"
    if kind == "int":
        return "" if isinstance(v, int) and not isinstance(v, bool) else f"expected an integer, got {v!r}"
    if kind in ("vec3", "quat"):
        n = 3 if kind == "vec3" else 4
        if not isinstance(v, list) or len(v) != n or not all(is_number(x) for x in v):
            return f"expected {n} numbers, got {v!r}"
        if not all(math.isfinite(x) for x in v):
            return f"non-finite value in {v!r}"
        if kind == "quat" and math.sqrt(sum(x * x for x in v)) < MIN_QUATERNION_NORM:
            return f"zero quaternion {v!r}: not a rotation"
    return ""


def check_records(records: list[Any], name: str, file: str) -> None:
    """Every record of a small table is an object holding the fields the converter reads, of the right kind."""
    fields = SMALL_FIELDS.get(name, {})
    for i, r in enumerate(records):
        if not isinstance(r, dict):
            raise HipadInputError(f"expected an object, got {type(r).__name__}", file=file, record=f"#{i}")
        token = r.get("token")
        record = token if isinstance(token, str) and token else f"#{i}"
        for field, kind in fields.items():
            if field not in r:
                raise HipadInputError("missing field", file=file, record=record, field=field)
            why = value_problem(kind, r[field])
            if why:
                raise HipadInputError(why, file=file, record=record, field=field)


_ARROW_KINDS = {pa.string(): "str", pa.int64(): "int", pa.bool_(): "bool"}


def _arrow_problem(t: pa.DataType, v: object) -> str:
    if v is None:
        return ""  # a null: reported afterwards as a missing field
    if t == pa.bool_():
        return "" if isinstance(v, bool) else f"expected true or false, got {v!r}"
    if pa.types.is_list(t):
        if not isinstance(v, list):
            return f"expected a list, got {v!r}"
        inner = t.value_type
        ok = all(is_number(x) for x in v) if pa.types.is_floating(inner) else all(isinstance(x, str) for x in v)
        return "" if ok else f"expected a list of {'numbers' if pa.types.is_floating(inner) else 'strings'}, got {v!r}"
    return value_problem(_ARROW_KINDS.get(t, ""), v)


def locate_type_error(chunk: bytes, schema: pa.Schema, file: str) -> HipadInputError | None:
    """The first record of ``chunk`` (records separated by commas, no brackets) whose field does not have the
    schema's type, as an error; None when the chunk is not valid JSON at all (then it is truncated or corrupt)."""
    try:
        records = orjson.loads(b"[" + chunk.strip(b" \t\r\n,") + b"]")
    except orjson.JSONDecodeError:
        return None
    for i, r in enumerate(records):
        if not isinstance(r, dict):
            return HipadInputError(f"expected an object, got {type(r).__name__}", file=file, record=f"#{i}")
        token = r.get("token")
        record = token if isinstance(token, str) and token else f"#{i} of a chunk"
        for f in schema:
            if f.name in r:
                why = _arrow_problem(f.type, r[f.name])
                if why:
                    return HipadInputError(why, file=file, record=record, field=f.name)
    return None


def quaternion_problems(q: NDArray[np.float64]) -> tuple[NDArray[np.bool_], NDArray[np.bool_]]:
    """(N, 4) -> (non-finite rows, zero rows)."""
    finite = np.asarray(np.isfinite(q).all(axis=1))
    zero = finite & (np.linalg.norm(np.where(np.isfinite(q), q, 0.0), axis=1) < MIN_QUATERNION_NORM)
    return ~finite, np.asarray(zero)
