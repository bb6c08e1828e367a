"""Small checks shared by the data-model classes; each returns problems instead of raising."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray


@dataclass(frozen=True, slots=True)
class Problem:
    """One violated rule: ``rule`` is a stable id (``clip.shape``), ``field`` names the array."""

    rule: str
    field: str
    message: str


_KIND_NAMES = {"f8": "float64", "i8": "int64", "i4": "int32", "b": "bool", "U": "str"}


def dtype_ok(arr: NDArray[Any], want: str) -> bool:
    if want == "U":
        return arr.dtype.kind == "U"
    if want == "b":
        return arr.dtype == np.bool_
    return arr.dtype == np.dtype(want)


def check_array(
    out: list[Problem], field: str, arr: object, want: str, shape: tuple[int | None, ...],
    *, finite: bool = False,
) -> bool:
    """Append problems for ``arr`` (type, dtype, shape, finiteness); return True when it is usable."""
    if not isinstance(arr, np.ndarray):
        out.append(Problem("clip.dtype", field, f"expected a numpy array, got {type(arr).__name__}"))
        return False
    if not dtype_ok(arr, want):
        out.append(Problem("clip.dtype", field, f"expected dtype {_KIND_NAMES[want]}, got {arr.dtype}"))
        return False
    if arr.ndim != len(shape) or any(s is not None and s != a for s, a in zip(shape, arr.shape, strict=False)):
        want_s = "(" + ", ".join("*" if s is None else str(s) for s in shape) + ")"
        out.append(Problem("clip.shape", field, f"expected shape {want_s}, got {arr.shape}"))
        return False
    if finite and arr.size and not np.isfinite(arr).all():
        bad = int(np.argmax((~np.isfinite(arr.reshape(arr.shape[0], -1))).any(axis=1)))
        rule = "clip.nan-pose" if "translation" in field or "rotation" in field else "clip.non-finite"
        out.append(Problem(rule, field, f"non-finite value at row {bad}"))
        return False
    return True


def row_name(i: int, tokens: object = None) -> str:
    """'row 3', or 'row 3 (token abc)' when ``tokens`` is a matching array of source tokens."""
    if isinstance(tokens, np.ndarray) and tokens.ndim == 1 and tokens.dtype.kind == "U" and i < len(tokens) and \
            tokens[i]:
        return f"row {i} (token {tokens[i]})"
    return f"row {i}"


def check_increasing(out: list[Problem], field: str, t: NDArray[np.int64], tokens: object = None) -> None:
    if t.size > 1:
        d = np.diff(t)
        if (d <= 0).any():
            i = int(np.argmax(d <= 0))
            out.append(Problem("clip.non-monotonic-time", field, f"timestamps not strictly increasing at "
                               f"{row_name(i + 1, tokens)} ({t[i]} -> {t[i + 1]})"))


def check_unit_quaternion(out: list[Problem], field: str, q: NDArray[np.float64], atol: float = 1e-6) -> None:
    if q.size:
        n = np.linalg.norm(q.reshape(-1, 4), axis=1)
        if (np.abs(n - 1.0) > atol).any():
            i = int(np.argmax(np.abs(n - 1.0) > atol))
            out.append(Problem("clip.quaternion", field, f"quaternion at row {i} has norm {n[i]:.9g}, not 1"))


def check_extra(out: list[Problem], part: str, extra: object, n: int) -> None:
    if not isinstance(extra, dict):
        out.append(Problem("clip.dtype", f"{part}.extra", "expected a dict of named arrays"))
        return
    for name, arr in extra.items():
        field = f"{part}.extra[{name!r}]"
        if not isinstance(name, str) or not name.replace("_", "a").isalnum() or not name.islower():
            out.append(Problem("clip.name", field, "extra column names are lowercase [a-z0-9_]"))
            continue
        if not isinstance(arr, np.ndarray) or arr.dtype.kind not in "biufU" or arr.ndim < 1:
            out.append(Problem("clip.dtype", field, "expected a numpy array of bool, int, float or str"))
            continue
        if arr.shape[0] != n:
            out.append(Problem("clip.shape", field, f"expected {n} rows, got {arr.shape[0]}"))


def strings(values: object) -> NDArray[np.str_]:
    """A numpy unicode array from any sequence of str (empty sequences give dtype '<U1')."""
    arr = np.asarray(values, dtype=str)
    return arr.reshape(-1) if arr.ndim == 0 else arr
