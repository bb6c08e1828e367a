"""Arrow arrays to numpy without pyarrow's pandas shim.

``pa.Array.to_numpy`` and ``pa.array`` import pandas on their first call (about 0.2 s), which short commands such
as ``hipad-eval`` pay for nothing. These helpers read the arrays' buffers directly: zero-copy for fixed-width
numbers, bit unpacking for booleans and validity, ``to_pylist`` for strings (faster than ``to_numpy`` there too).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pyarrow as pa
from numpy.typing import NDArray


def _dtype(t: pa.DataType) -> np.dtype[Any] | None:
    if pa.types.is_floating(t):
        return np.dtype(f"<f{t.bit_width // 8}")
    if pa.types.is_signed_integer(t):
        return np.dtype(f"<i{t.bit_width // 8}")
    if pa.types.is_unsigned_integer(t):
        return np.dtype(f"<u{t.bit_width // 8}")
    return None


def _bits(buf: pa.Buffer, offset: int, n: int) -> NDArray[np.bool_]:
    bits = np.unpackbits(np.frombuffer(buf, np.uint8), bitorder="little")
    return bits[offset:offset + n].astype(bool)


def valid_mask(arr: pa.Array) -> NDArray[np.bool_]:
    """True where the value is not null."""
    if arr.null_count == 0:
        return np.ones(len(arr), bool)
    return _bits(arr.buffers()[0], arr.offset, len(arr))


def as_numpy(arr: pa.Array | pa.ChunkedArray, null: float | None = None) -> NDArray[Any]:
    """A numpy array of a flat Arrow array: a read-only zero-copy view for numbers without nulls.

    Nulls become ``null`` (a float, so the result is float64) or raise ValueError when ``null`` is None.
    Strings come back as a numpy ``str`` array."""
    if isinstance(arr, pa.ChunkedArray):
        arr = arr.combine_chunks()
    t, n = arr.type, len(arr)
    if pa.types.is_string(t) or pa.types.is_large_string(t):
        if arr.null_count:
            raise ValueError("null strings")
        return np.array(arr.to_pylist(), dtype=str) if n else np.zeros(0, dtype="<U1")
    if pa.types.is_boolean(t):
        values = _bits(arr.buffers()[1], arr.offset, n) if n else np.zeros(0, bool)
        if arr.null_count:
            raise ValueError("null booleans")
        return values
    out = buffer_values(arr)
    if arr.null_count:
        if null is None:
            raise ValueError("null values")
        out = out.astype(np.float64)
        out[~valid_mask(arr)] = null
    return out


def buffer_values(arr: pa.Array) -> NDArray[Any]:
    """The data buffer of a fixed-width numeric array as a read-only view, nulls holding whatever is there."""
    dtype = _dtype(arr.type)
    if dtype is None:
        raise TypeError(f"unsupported Arrow type {arr.type}")
    if len(arr) == 0:
        return np.zeros(0, dtype)
    return np.frombuffer(arr.buffers()[1], dtype, count=len(arr), offset=arr.offset * dtype.itemsize)


def arrow_strings(values: Any) -> pa.Array:
    """An Arrow string array from Python or numpy strings, built from buffers (``pa.array`` imports pandas).
    ASCII text (the usual tokens and ids) is packed without a per-string loop."""
    data, lengths = _ascii_bytes(values)
    if data is None:  # non-ASCII: encode one by one
        encoded = [str(v).encode() for v in values]
        data, lengths = b"".join(encoded), np.fromiter(map(len, encoded), np.int64, len(encoded))
    offsets = np.zeros(len(lengths) + 1, np.int64)
    np.cumsum(lengths, out=offsets[1:])
    if offsets[-1] >= 1 << 31:  # beyond 32-bit offsets: let pyarrow pick its way
        return pa.array([str(v) for v in values], pa.string())
    return pa.Array.from_buffers(pa.string(), len(lengths), [None, pa.py_buffer(offsets.astype(np.int32)),
                                                             pa.py_buffer(data)])


def _ascii_bytes(values: Any) -> tuple[bytes | None, NDArray[np.int64]]:
    """The concatenated bytes and the lengths of ASCII strings; (None, _) when any is not ASCII."""
    if isinstance(values, np.ndarray) and values.dtype.kind == "U":
        flat = np.ascontiguousarray(values.reshape(-1))
        lengths = np.strings.str_len(flat).astype(np.int64)
        width = flat.dtype.itemsize // 4
        if not len(flat) or width == 0:
            return b"", lengths
        points = flat.view(np.uint32).reshape(len(flat), width)  # UTF-32 code points, NUL-padded
        if points.max() >= 128:
            return None, lengths
        if (lengths == width).all():  # tokens: one width, no padding to drop
            return points.astype(np.uint8).tobytes(), lengths
        return points[np.arange(width) < lengths[:, None]].astype(np.uint8).tobytes(), lengths
    strs = [str(v) for v in values]
    joined = "".join(strs)
    if not joined.isascii():
        return None, np.zeros(0, np.int64)
    return joined.encode(), np.fromiter(map(len, strs), np.int64, len(strs))


def arrow_numbers(values: NDArray[Any]) -> pa.Array:
    """A fixed-width numeric Arrow array of a 1-D numpy array (its buffer, copied only when not contiguous)."""
    arr = np.ascontiguousarray(values)
    if arr.ndim != 1 or arr.dtype.kind not in "iuf":
        raise TypeError(f"expected a 1-D numeric array, got {arr.dtype} with shape {arr.shape}")
    return pa.Array.from_buffers(pa.from_numpy_dtype(arr.dtype), len(arr), [None, pa.py_buffer(arr)])
