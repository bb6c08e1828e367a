"""Opening a clip file for random access in microseconds: a :class:`~hipad_data.clip.Clip` whose arrays are read from
the memory-mapped Arrow IPC file on first access (the record batch itself is read then, not at the open), zero-copy
for numbers (strings become numpy ``str`` arrays then), and not validated (clips are validated when they are built,
before they are written, and by ``hipad-data validate``).

Each part is an instance of a subclass of its data-model class (``isinstance`` holds) whose fields are descriptors
that load the column the first time it is read and keep it in the part's own slot.
"""

from __future__ import annotations

import json
from dataclasses import fields
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
from numpy.typing import NDArray

from hipad_data.cache.clip_file import _CALIB, _PARTS, _check_version, _to_numpy, open_ipc
from hipad_data.clip import Clip, Provenance
from hipad_data.errors import CacheError


class _Columns:
    """The open Arrow IPC file of one clip; its record batch is read on the first column access (an open that
    reads nothing pays only for the footer and the header)."""

    __slots__ = ("_batch", "_reader", "_schema", "path")

    def __init__(self, path: Path, reader: pa.ipc.RecordBatchFileReader) -> None:
        self.path = path
        self._reader = reader
        self._schema = reader.schema
        self._batch: pa.RecordBatch | None = None

    @property
    def batch(self) -> pa.RecordBatch:
        """The clip's one record batch (zero-copy over the memory map)."""
        if self._batch is None:
            try:
                self._batch = self._reader.get_batch(0)
            except (pa.ArrowInvalid, OSError) as e:
                raise CacheError(f"unreadable clip file ({e})", file=str(self.path)) from e
        return self._batch

    def array(self, name: str) -> NDArray[Any]:
        i = self._schema.get_field_index(name)  # -1 when absent (names are unique in a clip file)
        if i < 0:
            raise CacheError(f"missing column {name!r}", file=str(self.path))
        try:
            return _to_numpy(self.path, self._schema.field(i), self.batch.column(i))
        except (pa.ArrowInvalid, ValueError, KeyError, json.JSONDecodeError) as e:
            if isinstance(e, CacheError):
                raise
            raise CacheError(f"unreadable column ({e})", file=str(self.path), field=name) from e

    def extra(self, part: str) -> dict[str, NDArray[Any]]:
        prefix = f"{part}.extra."
        return {k[len(prefix):]: self.array(k) for k in self._schema.names if k.startswith(prefix)}


class _LazyField:
    """A data descriptor over a slot: loads ``<part>.<field>`` on first read."""

    def __init__(self, slot: Any, part: str, name: str) -> None:
        self.slot, self.part, self.name = slot, part, name

    def __get__(self, obj: Any, owner: Any = None) -> Any:
        if obj is None:
            return self
        try:
            return self.slot.__get__(obj, owner)
        except AttributeError:
            cols: _Columns = object.__getattribute__(obj, "_columns")
            value = cols.extra(self.part) if self.name == "extra" else cols.array(f"{self.part}.{self.name}")
            self.slot.__set__(obj, value)
            return value

    def __set__(self, obj: Any, value: Any) -> None:
        self.slot.__set__(obj, value)


def _lazy_class(part: str, cls: type[Any]) -> type[Any]:
    ns: dict[str, Any] = {"__slots__": ("_columns",), "__module__": __name__,
                          "__doc__": f"{cls.__name__} read lazily from a clip file (see hipad_data.cache.lazy_clip)."}
    for f in fields(cls):
        ns[f.name] = _LazyField(cls.__dict__[f.name], part, f.name)
    return type(f"Lazy{cls.__name__}", (cls,), ns)


_LAZY = {part: _lazy_class(part, cls) for part, cls in _PARTS}


class _LazyCalibration(_LazyField):
    """``Clip.ego_from_lidar``: the (4, 4) calibration, or None when the file holds none."""

    def __get__(self, obj: Any, owner: Any = None) -> Any:
        if obj is None:
            return self
        try:
            return self.slot.__get__(obj, owner)
        except AttributeError:
            calib = object.__getattribute__(obj, "_columns").array(_CALIB)
            value = np.asarray(calib[0]) if calib.shape[0] else None
            self.slot.__set__(obj, value)
            return value


LazyClip = type("LazyClip", (Clip,), {
    "__slots__": ("_columns",), "__module__": __name__, "__doc__": "Clip read lazily from a clip file.",
    "ego_from_lidar": _LazyCalibration(Clip.__dict__["ego_from_lidar"], "calibration", "ego_from_lidar")})
LazyKeyframes, LazyEgoTrack, LazyAgents, LazyMapElements, LazyCameraRig = (_LAZY[p] for p, _ in _PARTS)


def open_clip(path: str | Path) -> Clip:
    """The clip in the file at ``path``, opened lazily (see the module docstring); raises ``CacheError`` for a
    file that is not a clip file of this schema version. Array errors surface when the array is first read."""
    path = path if isinstance(path, Path) else Path(path)
    try:
        reader = open_ipc(path)
        header = _check_version(path, reader.schema)
        if reader.num_record_batches != 1:
            raise CacheError(f"{reader.num_record_batches} record batches, expected 1", file=str(path))
    except (pa.ArrowInvalid, OSError, json.JSONDecodeError) as e:
        raise CacheError(f"unreadable clip file ({e})", file=str(path)) from e
    cols = _Columns(path, reader)
    parts: dict[str, Any] = {}
    for part, _ in _PARTS:
        obj = object.__new__(_LAZY[part])
        object.__setattr__(obj, "_columns", cols)
        parts[part] = obj
    try:
        prov = Provenance.unchecked(**{k: header["provenance"].get(k, "") for k in
                                       ("source", "source_version", "scene_name", "location", "converter_version",
                                        "split")}, attributes=dict(header["provenance"].get("attributes", {})))
        clip: Clip = object.__new__(LazyClip)
        for name, value in (("clip_id", str(header["clip_id"])), ("provenance", prov), *parts.items()):
            object.__setattr__(clip, name, value)
        object.__setattr__(clip, "_columns", cols)
    except (KeyError, TypeError, AttributeError) as e:
        raise CacheError(f"malformed clip header ({e!r})", file=str(path), field="hipad.clip") from e
    return clip
