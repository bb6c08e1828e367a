"""Array checks for the metric and GT input types' ``validate()``: each raises one HipadInputError naming the field."""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from hipad_data._arrays import Problem, check_array
from hipad_data.errors import HipadInputError


def require(field: str, arr: object, want: str, shape: tuple[int | None, ...], *, finite: bool = False) -> None:
    """``arr`` is a numpy array of dtype ``want`` (``f8``, ``i8``, ``i4``, ``i1``, ``b``,
    ``U``) and ``shape`` (None: any
    length), finite where ``finite``; else a HipadInputError naming ``field``."""
    if want == "i1":  # _arrays knows the clip's dtypes; the int8 step codes are checked here
        if not isinstance(arr, np.ndarray) or arr.dtype != np.int8:
            got = arr.dtype if isinstance(arr, np.ndarray) else type(arr).__name__
            raise HipadInputError(f"expected dtype int8, got {got}", field=field)
        if arr.ndim != len(shape) or any(s is not None and s != a for s, a in zip(shape, arr.shape, strict=False)):
            raise HipadInputError(f"expected shape {_shape(shape)}, got {arr.shape}", field=field)
        return
    problems: list[Problem] = []
    if not check_array(problems, field, arr, want, shape, finite=finite):
        raise HipadInputError(problems[0].message, field=field)


def require_finite_where(field: str, arr: NDArray[np.float64], where: NDArray[np.bool_]) -> None:
    """``arr[where]`` is finite (``where`` broadcasts over ``arr``'s leading axes)."""
    bad = ~np.isfinite(arr).reshape(*where.shape, -1).all(axis=-1) & where
    if bad.any():
        idx = tuple(int(i) for i in np.argwhere(bad)[0])
        raise HipadInputError(f"non-finite value at {idx}", field=field)


def require_range(field: str, arr: NDArray[np.int64], hi: int | None = None) -> None:
    """Every index lies in [0, hi) ([0, inf) without ``hi``)."""
    top = np.iinfo(np.int64).max if hi is None else hi
    if arr.size and (int(arr.min()) < 0 or int(arr.max()) >= top):
        i = int(np.argmax((arr < 0) | (arr >= top)))
        raise HipadInputError(f"index {int(arr[i])} at row {i} is outside [0, {'inf' if hi is None else hi})",
                              field=field)


def require_increasing(field: str, t: NDArray[np.int64]) -> None:
    """Timestamps strictly increasing."""
    if t.size > 1 and (np.diff(t) <= 0).any():
        i = int(np.argmax(np.diff(t) <= 0)) + 1
        raise HipadInputError(f"timestamps not strictly increasing at row {i} ({t[i - 1]} -> {t[i]})", field=field)


def require_number(field: str, value: Any, *, positive: bool) -> None:
    """A finite real number (> 0 if ``positive``)."""
    ok = not isinstance(value, bool) and isinstance(value, int | float) and bool(np.isfinite(value))
    if not ok or (positive and value <= 0):
        raise HipadInputError(f"expected a finite number{' > 0' if positive else ''}, got {value!r}", field=field)


def _shape(shape: tuple[int | None, ...]) -> str:
    return "(" + ", ".join("*" if s is None else str(s) for s in shape) + ")"
