"""Typed reads of a Bench2Drive frame's JSON fields.

``float("north")`` or ``int("left")`` deep inside the conversion would surface as a bare ``ValueError`` without
file or frame; a ``True`` theta or a ``1.5`` command would pass silently. Every field is read through
:class:`Fields`, which names the frame file, the frame token and the field on any wrong type.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

from hipad_data._values import is_number
from hipad_data.errors import HipadInputError

_MISSING = object()


class Fields:
    """One JSON object of a frame (the frame itself, a box, a sensor) with the file and record it came from.

    ``prefix`` names the object inside the frame (``bounding_boxes[3]``), so that field names are unambiguous.
    """

    def __init__(self, doc: Any, file: str, record: str, prefix: str = "") -> None:
        self.file, self.record, self.prefix = file, record, prefix
        if not isinstance(doc, dict):
            raise self.error(f"expected a JSON object, got {type(doc).__name__}", "")
        self.doc: dict[str, Any] = doc

    def error(self, reason: str, key: str) -> HipadInputError:
        """A :class:`HipadInputError` for field ``key`` (dotted under this object's prefix) of this file and record."""
        name = f"{self.prefix}.{key}" if self.prefix and key else self.prefix or key
        return HipadInputError(reason, file=self.file, record=self.record, field=name)

    def child(self, doc: Any, name: str) -> Fields:
        """The nested object ``doc`` (found at field ``name``), with ``name`` appended to the field prefix."""
        return Fields(doc, self.file, self.record, f"{self.prefix}.{name}" if self.prefix else name)

    def has(self, key: str) -> bool:
        """Whether the object has the field ``key``."""
        return key in self.doc

    def get(self, key: str, default: Any = _MISSING) -> Any:
        """The raw value of ``key``; ``default`` when it is absent, else a missing-field error."""
        if key not in self.doc:
            if default is _MISSING:
                raise self.error("missing field", key)
            return default
        return self.doc[key]

    def number(self, key: str, default: Any = _MISSING, *, none_ok: bool = False) -> float:
        """A number; with ``none_ok`` a null (and the real files' literal NaN) reads as NaN, to be repaired."""
        v = self.get(key, default)
        if v is None and none_ok:
            return math.nan
        if not is_number(v):
            raise self.error(f"expected a number{' or null' if none_ok else ''}, got {v!r}", key)
        return float(v)

    def optional_number(self, key: str) -> float | None:
        """``key`` as a float, or None when it is absent or null; a non-number is an error naming the field."""
        v = self.get(key, None)
        if v is None:
            return None
        if not is_number(v):
            raise self.error(f"expected a number or null, got {v!r}", key)
        return float(v)

    def integer(self, key: str, default: Any = _MISSING) -> int:
        """``key`` as an int (an integral JSON number); anything else is an error naming the field."""
        v = self.get(key, default)
        if not is_number(v) or not float(v).is_integer():
            raise self.error(f"expected an integer, got {v!r}", key)
        return int(v)

    def string(self, key: str, default: Any = _MISSING) -> str:
        """``key`` as a str; anything else is an error naming the field."""
        v = self.get(key, default)
        if not isinstance(v, str):
            raise self.error(f"expected a string, got {v!r}", key)
        return v

    def numbers(self, key: str, n: int, default: Any = _MISSING) -> NDArray[np.float64]:
        """A list of ``n`` numbers (NaN is accepted: where the source has none, the clip has NaN too)."""
        v = self.get(key, default)
        if not isinstance(v, list | tuple) or len(v) != n or not all(is_number(x) for x in v):
            raise self.error(f"expected {n} numbers, got {v!r}", key)
        return np.asarray(v, np.float64)

    def matrix(self, key: str, shape: tuple[int, int] = (4, 4), *, corner: bool = False) -> NDArray[np.float64]:
        """A ``shape`` matrix of finite numbers; with ``corner`` a larger square one is accepted and its top-left
        ``shape`` block returned (an intrinsic stored padded to 4x4)."""
        v = self.get(key)
        rows = len(v) if isinstance(v, list) else 0
        want = (rows, rows) if corner and rows >= shape[0] else shape
        ok = isinstance(v, list) and len(v) == want[0] and all(
            isinstance(row, list) and len(row) == want[1] and all(is_number(x) for x in row) for row in v)
        if not ok:
            raise self.error(f"expected a {shape[0]}x{shape[1]} matrix of numbers", key)
        m = np.asarray(v, np.float64)[:shape[0], :shape[1]]
        if not np.isfinite(m).all():
            raise self.error("non-finite value", key)
        return m

    def objects(self, key: str, default: Any = _MISSING) -> list[Fields]:
        """A list of JSON objects, each as :class:`Fields` named ``key[i]``."""
        v = self.get(key, default)
        if not isinstance(v, list):
            raise self.error(f"expected a list, got {type(v).__name__}", key)
        return [self.child(x, f"{key}[{i}]") for i, x in enumerate(v)]
