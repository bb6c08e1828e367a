"""A lite decoder for foxglove.SceneUpdate annotation messages, and a bulk parser for their cubes.

Why: reading a box's ten numbers through upb message objects from Python (five wrapper objects and ten floats
per cube) costs about as much as decoding the messages. The lite schema, built at run time, is wire-compatible
with foxglove.SceneUpdate but declares only what the converter reads::

    SceneUpdate { repeated SceneEntity entities = 2; }
    SceneEntity { Timestamp timestamp = 1; string id = 3; repeated KeyValuePair metadata = 6;
                  repeated bytes cubes = 8; }           // each a serialised foxglove.CubePrimitive
    Timestamp { int64 seconds = 1; int32 nanos = 2; }
    KeyValuePair { string key = 1; string value = 2; }

Fields it does not declare (deletions, frame ids, lifetimes, the other primitives) are kept by protobuf as
unknown fields, unparsed: so their contents are not checked either (a corrupt arrow no longer fails a log whose
boxes decode). The cubes come out as ``bytes``; ``cube_numbers`` reads their ten doubles in bulk: one cube of
each length is walked through the log's own CubePrimitive schema to find where each double's 8-byte payload
lies, and every cube of that length whose other bytes (tags and lengths) are identical has the same layout, so
the doubles are read with one structured numpy dtype at those offsets. Cubes of other layouts (fields left out
by proto3 when zero, merged duplicates, unknown fields) get their own walk, and whatever the walk does not
vouch for is decoded by the log's CubePrimitive class itself (which also raises on a corrupt cube). A field
left out reads 0.0, as protobuf reads it; repeated fields and merged sub-messages follow protobuf's "last one
wins" by the walk keeping each field's last payload.

``lite_decoder`` gives the lite decoder only for a channel whose schema is foxglove.SceneUpdate with every field
read here declared as foxglove declares it (proto3, same numbers, types and labels); otherwise None, and the
converter reads the full messages.
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

SCENE_UPDATE = "foxglove.SceneUpdate"
# The ten numbers of a box, in the converter's order: position x, y, z; size x, y, z; orientation w, x, y, z.
CUBE_FIELDS = ("pose.position.x", "pose.position.y", "pose.position.z", "size.x", "size.y", "size.z",
               "pose.orientation.w", "pose.orientation.x", "pose.orientation.y", "pose.orientation.z")

_D, _M, _S, _I64, _I32 = "double", "message", "string", "int64", "int32"
# What the converter reads, as foxglove declares it: message -> field -> (number, type, repeated, message type).
_FOXGLOVE: dict[str, dict[str, tuple[int, str, bool, str]]] = {
    "foxglove.SceneUpdate": {"entities": (2, _M, True, "foxglove.SceneEntity")},
    "foxglove.SceneEntity": {"timestamp": (1, _M, False, "google.protobuf.Timestamp"), "id": (3, _S, False, ""),
                             "metadata": (6, _M, True, "foxglove.KeyValuePair"),
                             "cubes": (8, _M, True, "foxglove.CubePrimitive")},
    "google.protobuf.Timestamp": {"seconds": (1, _I64, False, ""), "nanos": (2, _I32, False, "")},
    "foxglove.KeyValuePair": {"key": (1, _S, False, ""), "value": (2, _S, False, "")},
    "foxglove.CubePrimitive": {"pose": (1, _M, False, "foxglove.Pose"), "size": (2, _M, False, "foxglove.Vector3")},
    "foxglove.Pose": {"position": (1, _M, False, "foxglove.Vector3"),
                      "orientation": (2, _M, False, "foxglove.Quaternion")},
    "foxglove.Vector3": {"x": (1, _D, False, ""), "y": (2, _D, False, ""), "z": (3, _D, False, "")},
    "foxglove.Quaternion": {"x": (1, _D, False, ""), "y": (2, _D, False, ""), "z": (3, _D, False, ""),
                            "w": (4, _D, False, "")},
}


class CubeDecodeError(ValueError):
    """A cube that protobuf cannot decode: ``index`` into the cubes given, ``reason`` protobuf's message."""

    def __init__(self, index: int, reason: str) -> None:
        super().__init__(f"cube {index}: {reason}")
        self.index, self.reason = index, reason


@dataclass(frozen=True)
class LiteDecoder:
    """``decode(payload)`` gives a lite SceneUpdate; ``cube_class`` is the log's own CubePrimitive class."""

    decode: Callable[[bytes], Any]
    cube_class: Any


def _type_name(fd: Any) -> str:
    from google.protobuf.descriptor import FieldDescriptor as F

    return {F.TYPE_DOUBLE: _D, F.TYPE_MESSAGE: _M, F.TYPE_STRING: _S, F.TYPE_INT64: _I64,
            F.TYPE_INT32: _I32}.get(fd.type, f"type {fd.type}")


def _proto3(file: Any) -> bool:
    from google.protobuf.descriptor_pb2 import FileDescriptorProto

    proto = FileDescriptorProto()
    file.CopyToProto(proto)
    return bool(proto.syntax == "proto3")


def foxglove_compatible(desc: Any) -> bool:
    """Whether a SceneUpdate descriptor (from a log's schema) declares every field read here as foxglove does:
    same names, numbers, types and labels, in proto3 files (no custom defaults, required fields or unchecked
    strings, which would make the lite decoder read differently)."""
    todo, seen = [desc], set()
    while todo:
        d = todo.pop()
        if d.full_name in seen:
            continue
        seen.add(d.full_name)
        spec = _FOXGLOVE.get(d.full_name)
        if spec is None or not _proto3(d.file):
            return False
        for name, (number, kind, repeated, message) in spec.items():
            fd = d.fields_by_name.get(name)
            if fd is None or fd.number != number or _type_name(fd) != kind or fd.is_repeated != repeated:
                return False
            if kind == _M:
                if fd.message_type.full_name != message:
                    return False
                todo.append(fd.message_type)
    return True


@functools.cache
def _lite_class() -> Any:
    """The lite SceneUpdate class (built once, in its own descriptor pool)."""
    from google.protobuf import descriptor_pb2, descriptor_pool, message_factory

    F = descriptor_pb2.FieldDescriptorProto
    f = descriptor_pb2.FileDescriptorProto(name="hipad_lite/scene_update.proto", package="hipad_lite.foxglove",
                                           syntax="proto3")
    pkg = ".hipad_lite.foxglove."

    def message(name: str, *fields: tuple[str, int, int, int, str]) -> None:
        m = f.message_type.add(name=name)
        for fname, number, ftype, label, tname in fields:
            fd = m.field.add(name=fname, number=number, type=ftype, label=label)
            if tname:
                fd.type_name = tname

    opt, rep = F.LABEL_OPTIONAL, F.LABEL_REPEATED
    message("Timestamp", ("seconds", 1, F.TYPE_INT64, opt, ""), ("nanos", 2, F.TYPE_INT32, opt, ""))
    message("KeyValuePair", ("key", 1, F.TYPE_STRING, opt, ""), ("value", 2, F.TYPE_STRING, opt, ""))
    message("SceneEntity", ("timestamp", 1, F.TYPE_MESSAGE, opt, pkg + "Timestamp"),
            ("id", 3, F.TYPE_STRING, opt, ""), ("metadata", 6, F.TYPE_MESSAGE, rep, pkg + "KeyValuePair"),
            ("cubes", 8, F.TYPE_BYTES, rep, ""))
    message("SceneUpdate", ("entities", 2, F.TYPE_MESSAGE, rep, pkg + "SceneEntity"))
    pool = descriptor_pool.DescriptorPool()
    pool.Add(f)
    return message_factory.GetMessageClass(pool.FindMessageTypeByName("hipad_lite.foxglove.SceneUpdate"))


def lite_decoder(full_decoder: Callable[[bytes], Any], schema_name: str) -> LiteDecoder | None:
    """The lite decoder for a channel whose full decoder (``mcap_protobuf``'s, from the log's schema) decodes
    foxglove.SceneUpdate as foxglove declares it; None otherwise."""
    if schema_name != SCENE_UPDATE:
        return None
    desc = full_decoder(b"").DESCRIPTOR
    if desc.full_name != SCENE_UPDATE or not foxglove_compatible(desc):
        return None
    from google.protobuf.message_factory import GetMessageClass

    cube = desc.fields_by_name["entities"].message_type.fields_by_name["cubes"].message_type
    return LiteDecoder(_lite_class().FromString, GetMessageClass(cube))


# --- the cubes' doubles in bulk ---------------------------------------------------------------------------------


def _varint(buf: bytes, pos: int, end: int) -> tuple[int, int]:
    """(value, next position) of the varint at ``pos``; (-1, pos) where it runs past ``end`` or 10 bytes."""
    value = shift = 0
    for i in range(pos, min(end, pos + 10)):
        b = buf[i]
        value |= (b & 0x7F) << shift
        if b < 0x80:
            return value, i + 1
        shift += 7
    return -1, pos


def _walk(buf: bytes, pos: int, end: int, desc: Any, path: tuple[int, ...], doubles: dict[tuple[int, ...], int],
          structure: list[tuple[int, int]]) -> bool:
    """Walk one serialised message of type ``desc``: the offset of the last payload of each (singular) double
    field, by field-number path, into ``doubles``; the byte ranges of everything else (tags, lengths, unknown
    fields) into ``structure``. False where the bytes hold anything but singular doubles, singular messages and
    well-formed unknown fields outside oneofs (protobuf then decides)."""
    from google.protobuf.descriptor import FieldDescriptor as F

    while pos < end:
        start = pos
        tag, pos = _varint(buf, pos, end)
        number, wire = tag >> 3, tag & 7
        if tag < 0 or tag > 0xFFFFFFFF or number == 0 or number > 0x1FFFFFFF:
            return False
        fd = desc.fields_by_number.get(number)
        if fd is not None and fd.containing_oneof is not None:  # setting one member clears the others
            return False
        if fd is None:  # an unknown field: skipped, as protobuf keeps it (its bytes are structure)
            if wire == 0:
                value, pos = _varint(buf, pos, end)
                if value < 0 or value >> 64:
                    return False
            elif wire in (1, 5):
                pos += 8 if wire == 1 else 4
            elif wire == 2:
                n, pos = _varint(buf, pos, end)
                if n < 0:
                    return False
                pos += n
            else:  # groups: rare and deprecated; protobuf decides
                return False
            if pos > end:
                return False
            structure.append((start, pos))
        elif fd.type == F.TYPE_DOUBLE and not fd.is_repeated and wire == 1:
            if pos + 8 > end:
                return False
            structure.append((start, pos))
            doubles[(*path, number)] = pos  # the last one wins, as in protobuf
            pos += 8
        elif fd.type == F.TYPE_MESSAGE and not fd.is_repeated and wire == 2:
            n, pos = _varint(buf, pos, end)
            if n < 0 or pos + n > end:
                return False
            structure.append((start, pos))
            # A repeated sub-message is merged into the earlier one: its fields add to (and override) those.
            if not _walk(buf, pos, pos + n, fd.message_type, (*path, number), doubles, structure):
                return False
            pos += n
        else:
            return False
    return pos == end


def _field_paths(cube_desc: Any) -> list[tuple[int, ...]]:
    """Field-number paths of ``CUBE_FIELDS`` in the log's CubePrimitive."""
    paths = []
    for dotted in CUBE_FIELDS:
        d, path = cube_desc, []
        for name in dotted.split("."):
            fd = d.fields_by_name[name]
            path.append(fd.number)
            d = fd.message_type
        paths.append(tuple(path))
    return paths


@dataclass(frozen=True)
class _Layout:
    structure: np.ndarray  # byte positions that must be identical (tags, lengths, unknown fields)
    dtype: np.dtype[Any] | None  # the wanted doubles present, at their offsets (None: none present)
    columns: list[int]  # the CUBE_FIELDS index of each of the dtype's fields


def _layout(cube: bytes, cube_desc: Any, paths: list[tuple[int, ...]]) -> _Layout | None:
    doubles: dict[tuple[int, ...], int] = {}
    structure: list[tuple[int, int]] = []
    if not _walk(cube, 0, len(cube), cube_desc, (), doubles, structure):
        return None
    at = [(j, doubles[p]) for j, p in enumerate(paths) if p in doubles]
    pos = np.concatenate([np.arange(a, b) for a, b in structure]) if structure else np.zeros(0, np.intp)
    dtype = np.dtype({"names": [f"f{j}" for j, _ in at], "formats": ["<f8"] * len(at),
                      "offsets": [off for _, off in at], "itemsize": len(cube)}) if at else None
    return _Layout(pos, dtype, [j for j, _ in at])


_MAX_LAYOUTS = 64  # per cube length; past that, the rest are decoded by protobuf (correct, slower)


def cube_numbers(cubes: Sequence[bytes], cube_class: Any) -> np.ndarray:
    """(n, 10) float64: the ``CUBE_FIELDS`` of each serialised CubePrimitive, bit for bit as ``cube_class``
    (the log's own CubePrimitive) reads them. Raises CubeDecodeError for a cube protobuf cannot decode."""
    n = len(cubes)
    out = np.zeros((n, len(CUBE_FIELDS)), np.float64)
    if not n:
        return out
    desc = cube_class.DESCRIPTOR
    paths = _field_paths(desc)
    lengths = np.fromiter(map(len, cubes), np.intp, n)
    blob = np.frombuffer(b"".join(cubes), np.uint8)
    slow: list[int] = []
    if lengths.min() == lengths.max():  # one length for all (the common case): a plain reshape
        slow += _read_rows(blob.reshape(n, -1), np.arange(n), desc, paths, out)
    else:
        starts = np.cumsum(lengths) - lengths
        for length in np.unique(lengths).tolist():
            idx = np.flatnonzero(lengths == length)
            slow += _read_rows(blob[starts[idx, None] + np.arange(length)], idx, desc, paths, out)
    if slow:
        _decode_slowly(cubes, sorted(slow), cube_class, out)
    return out


def _read_rows(rows: np.ndarray, idx: np.ndarray, desc: Any, paths: list[tuple[int, ...]],
               out: np.ndarray) -> list[int]:
    """Read cubes of one length (``rows``, one a row; ``idx``: their rows in ``out``) layout by layout: the
    first cube's walk gives a layout, every cube with the same structure bytes is read through its dtype, the
    rest go round again. Returns the cubes left to protobuf."""
    from numpy.lib.recfunctions import structured_to_unstructured

    slow: list[int] = []
    for _ in range(_MAX_LAYOUTS):
        if not len(idx):
            break
        first = rows[0]
        layout = _layout(first.tobytes(), desc, paths)
        if layout is None:  # not one the walk vouches for: this cube by protobuf
            slow.append(int(idx[0]))
            rows, idx = rows[1:], idx[1:]
            continue
        s = layout.structure
        same = (np.take(rows, s, axis=1) == first[s]).all(axis=1)
        every = bool(same.all())
        if layout.dtype is not None:
            hit = rows if every else rows[same]
            values = structured_to_unstructured(hit.view(layout.dtype)[:, 0])  # the columns in dtype order
            out[(idx if every else idx[same])[:, None], layout.columns] = values
        if every:
            break
        rows, idx = rows[~same], idx[~same]
    else:
        slow += idx.tolist()
    return slow


def _decode_slowly(cubes: Sequence[bytes], rows: list[int], cube_class: Any, out: np.ndarray) -> None:
    from google.protobuf.message import DecodeError

    for i in rows:
        try:
            c = cube_class.FromString(cubes[i])
        except DecodeError as e:
            raise CubeDecodeError(i, str(e)) from e
        p, s, q = c.pose.position, c.size, c.pose.orientation
        out[i] = (p.x, p.y, p.z, s.x, s.y, s.z, q.w, q.x, q.y, q.z)
