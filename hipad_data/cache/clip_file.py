"""One clip <-> one Arrow IPC (feather v2) file, memory-mapped and zero-copy on read.

Layout (schema version 1): a single record batch with one row. Every array of the data model is one column
named ``<part>.<field>`` (``agents.center_m``, ``keyframes.extra.command``) of type ``large_list<T>`` holding the
array's elements in C order; the column's field metadata ``shape`` gives the array's full shape. Numeric columns
therefore map straight onto numpy without a copy. The schema metadata holds ``hipad.schema_version`` and
``hipad.clip`` (JSON: clip id, provenance, fingerprint, summary counts). Files are uncompressed so that they can
be memory-mapped, and byte-for-byte deterministic for a given clip.
"""

from __future__ import annotations

import json
from dataclasses import fields
from pathlib import Path
from typing import Any

import numpy as np
import orjson
import pyarrow as pa
from numpy.typing import NDArray

from hipad_data._arrow_numpy import as_numpy
from hipad_data.clip import Agents, CameraRig, Clip, EgoTrack, Keyframes, MapElements, Provenance
from hipad_data.errors import CacheError, ClipValidationError
from hipad_data.version import CACHE_SCHEMA_VERSION, __version__

META_VERSION = b"hipad.schema_version"
META_CLIP = b"hipad.clip"
_PARTS: tuple[tuple[str, type[Any]], ...] = (
    ("keyframes", Keyframes), ("ego", EgoTrack), ("agents", Agents), ("map", MapElements), ("cameras", CameraRig),
)
_CALIB = "calibration.ego_from_lidar"


def clip_summary(clip: Clip) -> dict[str, Any]:
    """Counts and time span of a clip, as stored in the file header and the cache index."""
    t = clip.keyframes.timestamp_ns
    cats, counts = np.unique(clip.agents.category, return_counts=True)
    return {
        "n_frames": clip.n_frames, "n_ego_poses": len(clip.ego), "n_agents": len(clip.agents),
        "n_map_elements": len(clip.map), "n_cameras": clip.cameras.n_cameras,
        "t0_ns": int(t[0]) if t.size else 0, "t1_ns": int(t[-1]) if t.size else 0,
        "category_counts": {str(c): int(n) for c, n in zip(cats, counts, strict=True)},
    }


def clip_header(clip: Clip, fingerprint: str = "") -> dict[str, Any]:
    """The JSON header stored in a clip file: id, provenance, fingerprint of its source, summary counts."""
    p = clip.provenance
    return {
        "clip_id": clip.clip_id, "fingerprint": fingerprint, "library_version": __version__,
        "provenance": {"source": p.source, "source_version": p.source_version, "scene_name": p.scene_name,
                       "location": p.location, "converter_version": p.converter_version, "split": p.split,
                       "attributes": dict(sorted(p.attributes.items()))},
        "summary": clip_summary(clip),
    }


def _column(name: str, arr: NDArray[Any]) -> tuple[pa.Field, pa.Array]:
    flat = np.ascontiguousarray(arr).reshape(-1)
    values = pa.array(flat, type=pa.string()) if arr.dtype.kind == "U" else pa.array(flat)
    col = pa.LargeListArray.from_arrays(pa.array([0, len(flat)], pa.int64()), values)
    meta = {b"shape": json.dumps(list(arr.shape)).encode()}
    return pa.field(name, col.type, nullable=False, metadata=meta), col


def clip_to_arrow(clip: Clip, fingerprint: str = "") -> pa.RecordBatch:
    """One record batch of one row: every array of the clip as a flat list column named ``<part>.<field>``
    (its shape in the field metadata), and the header (provenance, summary, ``fingerprint``) in the schema."""
    cols: list[tuple[pa.Field, pa.Array]] = []
    for part_name, cls in _PARTS:
        part = getattr(clip, part_name)
        for f in fields(cls):
            if f.name == "extra":
                for key in sorted(part.extra):
                    cols.append(_column(f"{part_name}.extra.{key}", part.extra[key]))
            else:
                cols.append(_column(f"{part_name}.{f.name}", getattr(part, f.name)))
    calib = clip.ego_from_lidar if clip.ego_from_lidar is not None else np.zeros((0, 4, 4))
    cols.append(_column(_CALIB, calib.reshape(-1, 4, 4)))
    header = clip_header(clip, fingerprint)
    schema = pa.schema([c[0] for c in cols], metadata={
        META_VERSION: str(CACHE_SCHEMA_VERSION).encode(), META_CLIP: json.dumps(header, sort_keys=True).encode()})
    return pa.RecordBatch.from_arrays([c[1] for c in cols], schema=schema)


def clip_to_bytes(clip: Clip, fingerprint: str = "") -> bytes:
    """The clip file's bytes: :func:`clip_to_arrow` as an Arrow IPC file."""
    batch = clip_to_arrow(clip, fingerprint)
    sink = pa.BufferOutputStream()
    with pa.ipc.new_file(sink, batch.schema) as writer:
        writer.write_batch(batch)
    return bytes(sink.getvalue())


def open_ipc(path: Path) -> pa.ipc.RecordBatchFileReader:
    """The Arrow IPC file reader of a clip file over its memory-mapped bytes. The reader reads from the mapped
    *buffer*, not from the ``MemoryMappedFile``: the same zero-copy arrays (every buffer is a slice of the
    mapping, which it keeps alive) for about 60 % of the open's cost (benchmarks/bench_loader.py, "clip open").
    Raises what ``pyarrow`` raises (``ArrowInvalid``, ``OSError``)."""
    return pa.ipc.open_file(pa.memory_map(str(path)).read_buffer())


def _check_version(path: Path, schema: pa.Schema) -> dict[str, Any]:
    meta = schema.metadata or {}
    if META_VERSION not in meta or META_CLIP not in meta:
        raise CacheError("not a hipad-data clip file (no schema version in its header)", file=str(path))
    version = meta[META_VERSION].decode()
    if version != str(CACHE_SCHEMA_VERSION):
        raise CacheError(f"clip file schema version {version} is not supported by hipad-data {__version__} "
                         f"(which reads version {CACHE_SCHEMA_VERSION}); re-convert the cache with --overwrite "
                         "(version 2 added the drivable_area, lane and intersection map layers)",
                         file=str(path), field="hipad.schema_version")
    header: dict[str, Any] = orjson.loads(meta[META_CLIP])
    return header


def read_clip_header(path: Path) -> dict[str, Any]:
    """The JSON header of a clip file (clip id, provenance, fingerprint, summary) without reading its arrays."""
    try:
        return _check_version(path, open_ipc(path).schema)
    except (pa.ArrowInvalid, OSError, json.JSONDecodeError) as e:
        raise CacheError(f"unreadable clip file ({e})", file=str(path)) from e


def _to_numpy(path: Path, field: pa.Field, col: pa.Array) -> NDArray[Any]:
    shape = tuple(orjson.loads((field.metadata or {})[b"shape"]))
    try:
        arr = as_numpy(col.flatten())
    except (ValueError, TypeError) as e:
        raise CacheError(f"unreadable column ({e})", file=str(path), field=field.name) from e
    if arr.size != int(np.prod(shape)):
        raise CacheError(f"column holds {arr.size} values, its shape says {shape}", file=str(path),
                         field=field.name)
    return arr.reshape(shape)


def read_columns(path: Path, names: list[str], optional: tuple[str, ...] = ()) -> tuple[dict[str, Any],
                                                                                         dict[str, Any]]:
    """Selected columns of a clip file, without building a Clip: numeric ones as zero-copy numpy arrays of
    their full shape, string ones as flat Arrow arrays (no Python strings are made). Also returns the header."""
    try:
        reader = open_ipc(path)
        header = _check_version(path, reader.schema)
        batch = reader.get_batch(0)
        out: dict[str, Any] = {}
        for name in names:
            i = batch.schema.get_field_index(name)
            if i < 0:
                if name in optional:
                    continue
                raise CacheError(f"missing column {name!r}", file=str(path))
            field = batch.schema.field(i)
            col = batch.column(i).flatten()
            if pa.types.is_string(col.type) or pa.types.is_large_string(col.type):
                out[name] = col
            else:
                shape = tuple(orjson.loads((field.metadata or {})[b"shape"]))
                try:
                    out[name] = as_numpy(col).reshape(shape)
                except (ValueError, TypeError) as e:
                    raise CacheError(f"unreadable column ({e})", file=str(path), field=name) from e
        return out, header
    except (pa.ArrowInvalid, OSError, json.JSONDecodeError) as e:
        raise CacheError(f"unreadable clip file ({e})", file=str(path)) from e


def read_clip(path: Path, *, validate: bool = True) -> Clip:
    """Read one clip file, memory-mapped. Numeric arrays are read-only zero-copy views of the file.

    ``validate=False`` skips the data-model checks (``hipad-data validate`` uses it to report every problem).
    """
    try:
        reader = open_ipc(path)
        header = _check_version(path, reader.schema)
        batch = reader.get_batch(0)
        cols = {f.name: _to_numpy(path, f, batch.column(i)) for i, f in enumerate(batch.schema)}
    except (pa.ArrowInvalid, OSError, KeyError, ValueError, json.JSONDecodeError) as e:
        if isinstance(e, CacheError):
            raise
        raise CacheError(f"unreadable clip file ({e})", file=str(path)) from e

    def make(cls: type[Any], **kw: Any) -> Any:
        return cls(**kw) if validate else cls.unchecked(**kw)

    parts: dict[str, Any] = {}
    try:
        for part_name, cls in _PARTS:
            kw: dict[str, Any] = {}
            for f in fields(cls):
                if f.name == "extra":
                    prefix = f"{part_name}.extra."
                    kw["extra"] = {k[len(prefix):]: v for k, v in cols.items() if k.startswith(prefix)}
                else:
                    kw[f.name] = cols[f"{part_name}.{f.name}"]
            parts[part_name] = make(cls, **kw)
        calib = cols[_CALIB]
        prov = header["provenance"]
        clip: Clip = make(Clip, clip_id=header["clip_id"], provenance=make(Provenance, **prov),
                    ego_from_lidar=calib[0] if calib.shape[0] else None, **parts)
        return clip
    except KeyError as e:
        raise CacheError(f"missing column {e.args[0]!r}", file=str(path)) from e
    except ClipValidationError as e:
        raise CacheError(e.reason, file=str(path), record=e.record or str(header.get("clip_id", "")),
                         field=e.field) from e
