"""The lite foxglove.SceneUpdate decoder and its bulk cube parser (``converters/mcap/scene_update_lite.py``).

The reference for every number is protobuf itself: the log's (here foxglove's) CubePrimitive class decoding the
same bytes. The bulk parser must give the same 64 bits (zeros, -0.0, NaN payloads, subnormals, huge values,
fields left out, merged duplicates, unknown fields, other field orders), and a log must convert to the same
clip through the lite decoder as through full decoding.
"""

from __future__ import annotations

import random
import struct
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
import pytest
from cli_checks import assert_convert_mcap_fails

from hipad_data.clip import Clip, clip_differences
from hipad_data.converters.mcap import nuscenes2mcap, scene_update_lite
from hipad_data.converters.mcap.scene_update_lite import CubeDecodeError, cube_numbers, lite_decoder

pytest.importorskip("mcap_protobuf")
from foxglove_schemas_protobuf.CubePrimitive_pb2 import CubePrimitive


def _varint(n: int) -> bytes:
    out = bytearray()
    while n >= 0x80:
        out.append(n & 0x7F | 0x80)
        n >>= 7
    return bytes(out) + bytes([n])


def _ld(field: int, payload: bytes) -> bytes:  # a length-delimited field
    return _varint(field << 3 | 2) + _varint(len(payload)) + payload


def _f64(field: int, x: float) -> bytes:
    return _varint(field << 3 | 1) + struct.pack("<d", x)


def _float(bits: int) -> float:
    return float(struct.unpack("<d", struct.pack("<Q", bits))[0])


# 0, -0.0, quiet NaN, negative NaN with a payload, signalling NaN, +-inf, the smallest and largest subnormal,
# the largest double, 1.0.
_BITS = [0, 1 << 63, 0x7FF8000000000000, 0xFFF8000000000123, 0x7FF0000000000001, 0x7FF0000000000000,
         0xFFF0000000000000, 1, 0x000FFFFFFFFFFFFF, 0x7FEFFFFFFFFFFFFF, 0x3FF0000000000000]


def _numbers(c: Any) -> tuple[float, ...]:
    p, s, q = c.pose.position, c.size, c.pose.orientation
    return p.x, p.y, p.z, s.x, s.y, s.z, q.w, q.x, q.y, q.z


def _bits(cubes: list[bytes]) -> np.ndarray:
    """What protobuf reads from each cube, as the 64 bits of each of the ten numbers."""
    raw = b"".join(struct.pack("<10d", *_numbers(CubePrimitive.FromString(b))) for b in cubes)
    return np.frombuffer(raw, np.uint64).reshape(len(cubes), 10)


def _random_cubes(rng: random.Random, n: int, special: list[int], exp: int = 300) -> tuple[list[bytes], int]:
    """``n`` serialised CubePrimitives of mixed layouts (values: zeros, ``special`` bit patterns, random up to
    1e``exp``), and how many of them the bulk parser must leave to protobuf (a known field with another wire
    type, or a group: protobuf reads those as unknown fields)."""

    def value() -> float:
        r = rng.random()
        if r < 0.3:
            return 0.0  # proto3 leaves it out
        if r < 0.6:
            return _float(rng.choice(special))
        return rng.uniform(-1.0, 1.0) * 10.0 ** rng.randint(-exp, exp)

    cubes, declined = [], 0
    for _ in range(n):
        c = CubePrimitive()
        p, s, q = c.pose.position, c.size, c.pose.orientation
        p.x, p.y, p.z, s.x, s.y, s.z, q.w, q.x, q.y, q.z = (value() for _ in range(10))
        if rng.random() < 0.5:
            c.color.r, c.color.g, c.color.b, c.color.a = (value() for _ in range(4))
        b = c.SerializeToString()
        r = rng.random()
        if r < 0.1:  # a second pose merged in: its orientation w overrides (an explicit zero too)
            b += _ld(1, _ld(2, _f64(4, value())))
        elif r < 0.2:  # unknown fields: varint, fixed32, length-delimited, in the cube and in its position
            b += _varint(15 << 3) + _varint(rng.getrandbits(60)) + _varint(16 << 3 | 5) + b"\x01\x02\x03\x04"
            b += _ld(17, bytes(rng.getrandbits(8) for _ in range(rng.randint(0, 5))))
            b += _ld(1, _ld(1, _varint(9 << 3) + _varint(7)))
        elif r < 0.3:  # every field in reverse order, written by hand
            b = (_ld(2, _f64(3, s.z) + _f64(2, s.y) + _f64(1, s.x))
                 + _ld(1, _ld(2, _f64(4, q.w) + _f64(3, q.z) + _f64(2, q.y) + _f64(1, q.x))
                       + _ld(1, _f64(3, p.z) + _f64(2, p.y) + _f64(1, p.x))))
        elif r < 0.35:  # the same field twice: the last wins
            b += _ld(2, _f64(1, value()))
        elif r < 0.4:  # size as a varint: not a Vector3 to protobuf, an unknown field
            b += bytes([2 << 3 | 0, 7])
            declined += 1
        elif r < 0.43:  # a group (field 10, holding a varint field 11)
            b += bytes([10 << 3 | 3, 11 << 3 | 0, 1, 10 << 3 | 4])
            declined += 1
        elif r < 0.45:
            b = b""  # every field left out
        cubes.append(b)
    return cubes, declined


class _Counting:
    """The foxglove CubePrimitive, counting the cubes the bulk parser leaves to it."""

    DESCRIPTOR = CubePrimitive.DESCRIPTOR
    decoded: ClassVar[list[bytes]] = []

    @classmethod
    def FromString(cls, b: bytes) -> Any:
        cls.decoded.append(b)
        return CubePrimitive.FromString(b)


def test_cube_numbers_bit_for_bit_as_protobuf(monkeypatch: pytest.MonkeyPatch) -> None:
    cubes, declined = _random_cubes(random.Random(11), 3000, _BITS)
    assert declined > 50 and len({len(b) for b in cubes}) > 30  # test precondition: many layouts
    want = _bits(cubes)
    assert (want == 0x7FF0000000000001).any() and (want == 1 << 63).any()  # the signalling NaN and -0.0 survive
    monkeypatch.setattr(scene_update_lite, "_MAX_LAYOUTS", 10**6)
    _Counting.decoded = []
    got = cube_numbers(cubes, _Counting)
    assert got.dtype == np.float64 and got.shape == (3000, 10)
    np.testing.assert_array_equal(got.view(np.uint64), want)
    assert len(_Counting.decoded) == declined  # everything else was read in bulk
    # Past the cap on layouts per length the rest go to protobuf: the same numbers.
    monkeypatch.setattr(scene_update_lite, "_MAX_LAYOUTS", 2)
    _Counting.decoded = []
    np.testing.assert_array_equal(cube_numbers(cubes, _Counting).view(np.uint64), want)
    assert len(_Counting.decoded) > declined
    assert cube_numbers([], CubePrimitive).shape == (0, 10)
    # One corrupt cube (a pose whose length runs past the cube): protobuf's error, with the cube's index.
    with pytest.raises(CubeDecodeError) as e:
        cube_numbers([*cubes[:5], b"\x0a\x05\x0a\x03", *cubes[5:]], CubePrimitive)
    assert e.value.index == 5 and "CubePrimitive" in e.value.reason


def test_one_layout_read_through_its_offsets() -> None:
    """A hand-worked layout: position (1, 2, 3), size (4, 5, 6), orientation w = 1 (x, y, z left out)."""
    c = CubePrimitive()
    c.pose.position.x, c.pose.position.y, c.pose.position.z = 1.0, 2.0, 3.0
    c.size.x, c.size.y, c.size.z = 4.0, 5.0, 6.0
    c.pose.orientation.w = 1.0
    b = c.SerializeToString()
    # Tag bytes are field << 3 | wire type (1: 8 bytes, 2: a length follows). Position: 0a 1b (27 bytes), then
    # 09 <x> 11 <y> 19 <z> at 4, 13, 22 (payloads at 5, 14, 23); orientation: 12 09 at 31, 21 <w> at
    # 33 (payload 34); so the pose is 29 + 11 = 40 bytes (0a 28 at 0). Size: 12 1b at 42, 09 / 11 / 19 at 44, 53,
    # 62 (payloads 45, 54, 63). 71 bytes in all.
    assert b[:4] == bytes([0x0A, 0x28, 0x0A, 0x1B]) and b[31:34] == bytes([0x12, 0x09, 0x21]) and len(b) == 71
    desc = CubePrimitive.DESCRIPTOR
    layout = scene_update_lite._layout(b, desc, scene_update_lite._field_paths(desc))
    assert layout is not None and layout.dtype is not None and layout.columns == [0, 1, 2, 3, 4, 5, 6]
    assert [layout.dtype.fields[nm][1] for nm in layout.dtype.names] == [5, 14, 23, 45, 54, 63, 34]
    assert layout.structure.tolist() == [0, 1, 2, 3, 4, 13, 22, 31, 32, 33, 42, 43, 44, 53, 62]
    second = CubePrimitive()
    second.CopyFrom(c)
    second.pose.position.y = -7.5
    got = cube_numbers([b, second.SerializeToString()], CubePrimitive)
    np.testing.assert_array_equal(got, [[1, 2, 3, 4, 5, 6, 1, 0, 0, 0], [1, -7.5, 3, 4, 5, 6, 1, 0, 0, 0]])


def _schema(edit: str = "") -> Any:
    from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate
    from mcap.records import Schema
    from mcap_protobuf.schema import build_file_descriptor_set

    fds = build_file_descriptor_set(SceneUpdate)
    name = "foxglove.SceneUpdate"
    for fd in fds.file:
        for m in fd.message_type:
            for f in m.field:
                if edit == "rename" and f.type_name.startswith(".foxglove."):
                    f.type_name = ".acme." + f.type_name[len(".foxglove."):]
                if edit == "cubes_number" and (m.name, f.name) == ("SceneEntity", "cubes"):
                    f.number = 15
                if edit == "x_float" and (m.name, f.name) == ("Vector3", "x"):
                    f.type = f.TYPE_FLOAT
                if edit == "value_bytes" and (m.name, f.name) == ("KeyValuePair", "value"):
                    f.type = f.TYPE_BYTES
        if edit == "rename" and fd.package == "foxglove":
            fd.package, name = "acme", "acme.SceneUpdate"
        if edit == "proto2" and fd.name == "foxglove/KeyValuePair.proto":
            fd.syntax = "proto2"
    return Schema(id=1, name=name, encoding="protobuf", data=fds.SerializeToString())


@pytest.mark.parametrize("edit", ["", "rename", "cubes_number", "x_float", "value_bytes", "proto2"])
def test_lite_decoder_only_for_foxglove_scene_update(edit: str) -> None:
    """Only a schema that is foxglove.SceneUpdate, with every field read declared as foxglove declares it, gets
    the lite decoder; anything else (another name, field number or type, proto2 strings) is decoded in full."""
    from mcap_protobuf.decoder import DecoderFactory

    schema = _schema(edit)
    full = DecoderFactory().decoder_for("protobuf", schema)
    assert full is not None
    lite = lite_decoder(full, schema.name)
    assert (lite is None) == bool(edit)
    if lite is not None:
        assert lite.cube_class.DESCRIPTOR.full_name == "foxglove.CubePrimitive"


def _cube_log(path: Path, frames: list[list[bytes]], schema: Any, other: Any = None) -> list[int]:
    """A log with one annotation message per frame (one entity per cube given, ids ``e<k>``, the layout's
    metadata) written raw under ``schema`` (with ``other``: every second frame on a second annotation channel,
    ``/MARKERS/ANNOTATIONS``, under that schema), a still ego at every keyframe; returns the log times."""
    from foxglove_schemas_protobuf.FrameTransform_pb2 import FrameTransform
    from foxglove_schemas_protobuf.KeyValuePair_pb2 import KeyValuePair
    from foxglove_schemas_protobuf.SceneEntity_pb2 import SceneEntity
    from google.protobuf.timestamp_pb2 import Timestamp
    from mcap.writer import Writer
    from mcap_protobuf.schema import build_file_descriptor_set

    stamps = [1_600_000_000_000_000_000 + k * 500_000_000 for k in range(len(frames))]
    with open(path, "wb") as f:
        w = Writer(f)
        w.start()
        tf_schema = w.register_schema("foxglove.FrameTransform", "protobuf",
                                      build_file_descriptor_set(FrameTransform).SerializeToString())
        tf = w.register_channel("/tf", "protobuf", tf_schema)
        ann = [w.register_channel(topic, "protobuf", w.register_schema(sch.name, "protobuf", sch.data))
               for topic, sch in (("/markers/annotations", schema), ("/MARKERS/ANNOTATIONS", other or schema))]
        for i, (ns, cubes) in enumerate(zip(stamps, frames, strict=True)):
            stamp = Timestamp(seconds=ns // 10**9, nanos=ns % 10**9)
            msg = FrameTransform(timestamp=stamp, parent_frame_id="map", child_frame_id="base_link")
            msg.rotation.w = 1.0
            w.add_message(tf, ns, msg.SerializeToString(), ns)
            payload = b""
            for k, cube in enumerate(cubes):
                ent = SceneEntity(timestamp=stamp, frame_id="map", id=f"e{k}", metadata=[
                    KeyValuePair(key="category", value="vehicle.car"), KeyValuePair(key="unified_category",
                                                                                    value="car"),
                    KeyValuePair(key="token", value=f"t{ns}-{k}")])
                payload += _ld(2, ent.SerializeToString() + _ld(8, cube))
            w.add_message(ann[i % 2 if other is not None else 0], ns, payload, ns)
        w.finish()
    return stamps


def _convert(path: Path) -> Clip:
    (u,) = nuscenes2mcap.list_units([path])
    return nuscenes2mcap.convert(u)


def test_log_round_trip_lite_equals_full_decoding(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """Cubes of mixed layouts with edge values (finite: a clip holds finite boxes; orientations not all zero):
    the clip through the lite decoder equals the clip through full decoding (the lite decoder switched off, and
    a schema under another name), and its numbers are protobuf's, bit for bit."""
    huge = int(np.float64(1e15).view(np.uint64))
    finite = [0, 1 << 63, 1, 0x000FFFFFFFFFFFFF, 0x3FF0000000000000, huge]  # 0, -0.0, subnormals, 1, 1e15
    cubes, _ = _random_cubes(random.Random(5), 400, finite, exp=12)
    fixed = []
    for b in cubes:  # finite values, sizes >= 0 and a usable orientation: rewrite those fields, keep the layout
        c = CubePrimitive.FromString(b)
        nums = np.array(_numbers(c))
        if not np.isfinite(nums).all() or (nums[3:6] < 0).any() or not np.linalg.norm(nums[6:]) > 0:
            c.size.x, c.size.y, c.size.z = (abs(v) if np.isfinite(v) else 1.0 for v in nums[3:6])
            p = c.pose.position
            p.x, p.y, p.z = (v if np.isfinite(v) else 2.0 for v in nums[:3])
            c.pose.orientation.w = 0.5
            b = c.SerializeToString()
        fixed.append(b)
    frames = [fixed[i:i + 40] for i in range(0, len(fixed), 40)]
    path = tmp_path / "a" / "edge.mcap"
    path.parent.mkdir()
    _cube_log(path, frames, _schema())
    calls: list[int] = []
    real = nuscenes2mcap.cube_numbers
    monkeypatch.setattr(nuscenes2mcap, "cube_numbers", lambda c, k: (calls.append(len(c)), real(c, k))[1])
    lite = _convert(path)
    assert calls == [400]  # the lite decoder was used
    want = _bits(fixed)
    a = lite.agents
    np.testing.assert_array_equal(a.center_m.view(np.uint64), want[:, :3])
    np.testing.assert_array_equal(a.size_m.view(np.uint64), want[:, 3:6])
    assert (want == 1 << 63).any() and (want == 1).any()  # -0.0 and the smallest subnormal are in there
    monkeypatch.setattr(nuscenes2mcap, "lite_decoder", lambda full, name: None)
    full = _convert(path)
    assert calls == [400] and clip_differences(lite, full) == []
    for name in ("center_m", "size_m", "rotation_wxyz", "yaw_rad"):
        assert getattr(lite.agents, name).tobytes() == getattr(full.agents, name).tobytes(), name
    monkeypatch.undo()
    other = tmp_path / "b" / "edge.mcap"  # the same log, its schema under another name: decoded in full
    other.parent.mkdir()
    _cube_log(other, frames, _schema("rename"))
    renamed = _convert(other)
    assert [d for d in clip_differences(lite, renamed) if not d.startswith("provenance")] == []


@pytest.mark.parametrize("other", ["", "rename"])
def test_two_annotation_channels(tmp_path: Path, monkeypatch: pytest.MonkeyPatch, other: str) -> None:
    """Annotations on two channels, in turn: both lite, or one lite and one (another schema name) in full. The
    boxes come out in message order either way, as through full decoding."""
    cubes, _ = _random_cubes(random.Random(8), 60, [0, 1 << 63, 0x3FF0000000000000], exp=3)
    fixed = []
    for b in cubes:
        c = CubePrimitive.FromString(b)
        c.size.x, c.size.y, c.size.z = abs(c.size.x), abs(c.size.y), abs(c.size.z)
        c.pose.orientation.w = 1.0
        fixed.append(c.SerializeToString())
    path = tmp_path / "two.mcap"
    _cube_log(path, [fixed[i:i + 6] for i in range(0, 60, 6)], _schema(), _schema(other))
    got = _convert(path)
    np.testing.assert_array_equal(got.agents.center_m.view(np.uint64), _bits(fixed)[:, :3])
    monkeypatch.setattr(nuscenes2mcap, "lite_decoder", lambda full, name: None)
    assert clip_differences(got, _convert(path)) == []


def test_undecodable_cube_is_one_line(tmp_path: Path) -> None:
    """A SceneUpdate that parses but holds a corrupt cube (found when the cubes are parsed, after the pass over
    the log) still names the file, the topic and the log time of its message."""
    good = CubePrimitive()
    good.size.x = 1.0
    good.pose.orientation.w = 1.0
    ok = good.SerializeToString()
    path = tmp_path / "in" / "bad_cube.mcap"
    path.parent.mkdir()
    stamps = _cube_log(path, [[ok, ok], [ok], [ok, b"\x0a\x05\x0a\x03", ok], [ok]], _schema())
    assert_convert_mcap_fails(tmp_path / "out", path, "undecodable protobuf message", "CubePrimitive",
                              f"record /markers/annotations@{stamps[2]}", "field /markers/annotations")
