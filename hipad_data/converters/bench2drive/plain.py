"""Columns of JSON values, accepted only when every value has its plain type, checked at C level.

Reading each value of a Bench2Drive frame through :class:`~hipad_data.converters.bench2drive.fields.Fields` costs
a few Python calls per value, which was a large share of a conversion. The converter first pulls each field out of
every frame or box as one column (``map(dict.get, ...)``) and accepts it when the set of the values' types is
within the plain ones a good file gives: numbers ``int`` or ``float`` (never ``bool``, whose type is not ``int``),
strings ``str``, flags ``bool``, lists ``list``. Everything accepted here is accepted by ``Fields`` with the same
value; when a column is refused the converter reads the values again through ``Fields``, which raises the error
naming the file, the record and the field (or converts a good value of another type, a count of ``3.0``).
"""

from __future__ import annotations

from collections.abc import Iterable
from itertools import chain, repeat
from typing import Any

import numpy as np
from numpy.typing import NDArray

F64 = NDArray[np.float64]
NUMBER = (int, float)
NUMBER_OR_NULL = (int, float, type(None))


class Absent:
    """The default of a field whose absence is not a null: required (``theta``, a box's ``center``) or falling
    back to another field (a box's ``state`` and ``type_id`` to its class, where a null is an error)."""


ABSENT = Absent()


def only(values: Iterable[Any], *types: type) -> bool:
    """Every value is of exactly one of ``types`` (subclasses, ``bool`` for ``int`` included, are not)."""
    return set(map(type, values)) <= set(types)


def column(docs: list[dict[str, Any]], key: str, default: Any) -> list[Any]:
    """``[d.get(key, default) for d in docs]`` as a C-level loop."""
    return list(map(dict.get, docs, repeat(key), repeat(default)))


def plain_numbers(values: list[Any]) -> F64 | None:
    """(m,) float64 from numbers or nulls (NaN); None when one is not."""
    return np.array(values, np.float64).reshape(len(values)) if only(values, *NUMBER_OR_NULL) else None


def plain_triples(values: list[Any]) -> F64 | None:
    """(m, 3) float64 from m lists of 3 numbers (NaN accepted), flattened in C (faster than np.array on nested
    lists); None when one is not."""
    if not (only(values, list, tuple) and set(map(len, values)) <= {3} and only(chain.from_iterable(values), *NUMBER)):
        return None
    return np.fromiter(chain.from_iterable(values), np.float64, 3 * len(values)).reshape(len(values), 3)


def plain_matrices(values: list[Any]) -> F64 | None:
    """(k, 4, 4) float64 from k 4x4 nested lists of finite numbers; None when one is not."""
    rows = list(chain.from_iterable(values)) if only(values, list) and set(map(len, values)) <= {4} else None
    if rows is None or not (only(rows, list) and set(map(len, rows)) <= {4}
                            and only(chain.from_iterable(rows), *NUMBER)):
        return None
    m = np.fromiter(chain.from_iterable(rows), np.float64, 4 * len(rows)).reshape(len(values), 4, 4)
    return m if np.isfinite(m).all() else None
