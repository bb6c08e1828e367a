"""MCAP (nuscenes2mcap layout): nuScenes synthetic -> cache -> export-mcap -> convert mcap round trip, entity-id
collisions, the UPPERCASE topic style, and hand-broken logs.

Fields the layout cannot carry (not compared): box velocities (recomputed by centred differences over keyframes),
``num_lidar_pts`` / ``num_radar_pts``, attributes, visibility, sample and instance tokens (the track id is the
entity id), the map (exported as display lines only), CAN bus, the lidar calibration and sweeps.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest
from cli_checks import assert_convert_mcap_fails
from typer.testing import CliRunner

from hipad_data.cache.store import ClipStore
from hipad_data.cli.data_app import app
from hipad_data.clip import Clip
from hipad_data.converters import nuscenes
from hipad_data.converters.driver import run_conversion
from hipad_data.converters.mcap import nuscenes2mcap
from hipad_data.errors import HipadInputError
from hipad_data.export.mcap import export_mcap, write_clip_mcap
from hipad_data.testing.nuscenes.generator import SynthConfig, generate

pytest.importorskip("mcap_protobuf")
runner = CliRunner()


@pytest.fixture(scope="module")
def source(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path, dict[str, Clip]]:
    root = tmp_path_factory.mktemp("mcap")
    generate(root / "data", SynthConfig(n_scenes=2, samples_per_scene=12, seed=7, with_images=True))
    run_conversion(nuscenes.convert, nuscenes.list_units(root / "data", "v1.0-mini"), root / "cache", executor="serial")
    store = ClipStore(root / "cache")
    return root, root / "data", {c: store.read(c) for c in store.clip_ids()}


def _convert(path: Path) -> Clip:
    (u,) = nuscenes2mcap.list_units([path])
    return nuscenes2mcap.convert(u)


def _same_rotation(a: np.ndarray, b: np.ndarray) -> None:
    np.testing.assert_allclose(np.abs(np.sum(a * b, axis=-1)), 1.0, atol=1e-9)


def _check_round_trip(orig: Clip, back: Clip, same_track_ids: bool = True) -> None:
    np.testing.assert_array_equal(back.keyframes.timestamp_ns, orig.keyframes.timestamp_ns)
    np.testing.assert_allclose(back.keyframes.ego_translation_m, orig.keyframes.ego_translation_m, atol=1e-6)
    _same_rotation(back.keyframes.ego_rotation_wxyz, orig.keyframes.ego_rotation_wxyz)
    np.testing.assert_array_equal(back.ego.timestamp_ns, orig.ego.timestamp_ns)
    np.testing.assert_allclose(back.ego.translation_m, orig.ego.translation_m, atol=1e-6)
    _same_rotation(back.ego.rotation_wxyz, orig.ego.rotation_wxyz)
    a, b = orig.agents, back.agents
    assert len(b) == len(a)
    # Boxes are matched by their token (carried in the entity metadata).
    order_a, order_b = np.argsort(a.token, kind="stable"), np.argsort(b.token, kind="stable")
    np.testing.assert_array_equal(b.token[order_b], a.token[order_a])
    for name in ("frame_index", "category", "source_category"):
        np.testing.assert_array_equal(getattr(b, name)[order_b], getattr(a, name)[order_a], err_msg=name)
    for name in ("center_m", "size_m"):
        np.testing.assert_allclose(getattr(b, name)[order_b], getattr(a, name)[order_a], atol=1e-6, err_msg=name)
    dyaw = (b.yaw_rad[order_b] - a.yaw_rad[order_a] + np.pi) % (2 * np.pi) - np.pi
    np.testing.assert_allclose(dyaw, 0, atol=1e-6)
    _same_rotation(b.rotation_wxyz[order_b], a.rotation_wxyz[order_a])
    if same_track_ids:
        np.testing.assert_array_equal(b.track_id[order_b], a.track_id[order_a])
    # Velocities are not in the layout: recomputed, finite wherever the track has a neighbouring keyframe.
    counts = {t: int((b.track_id == t).sum()) for t in np.unique(b.track_id)}
    multi = np.array([counts[t] > 1 for t in b.track_id])
    assert np.isfinite(b.velocity_mps[multi]).all() and np.isnan(b.velocity_mps[~multi]).all()
    r, s = orig.cameras, back.cameras
    order = np.argsort(r.name)
    np.testing.assert_array_equal(s.name, r.name[order])
    np.testing.assert_allclose(s.intrinsics, r.intrinsics[order], atol=1e-9)
    np.testing.assert_allclose(s.ego_from_camera, r.ego_from_camera[order], atol=1e-6)
    np.testing.assert_array_equal(s.image_size, r.image_size[order])


def test_round_trip_poses_boxes_and_cameras(source, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    _, data, clips = source
    files = export_mcap(source[0] / "cache", tmp_path, source_root=data)
    assert len(files) == len(clips)
    for f in files:
        orig = clips[f.stem]
        back = _convert(f)
        _check_round_trip(orig, back)
        order = np.argsort(orig.cameras.name)
        # Images stay in the log: recorded as file#topic@time at the original image timestamps.
        np.testing.assert_array_equal(back.cameras.image_timestamp_ns, orig.cameras.image_timestamp_ns[:, order])
        assert back.cameras.image_valid.all()
        assert str(back.cameras.image_path[0, 0]).startswith(f"{f}#/{back.cameras.name[0]}/image_rect_compressed@")


def test_uppercase_topic_style(source, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    _, _, clips = source
    clip_id, orig = next(iter(clips.items()))
    path = tmp_path / f"{clip_id}.mcap"
    write_clip_mcap(orig, path, uppercase=True)
    from mcap.reader import make_reader

    with open(path, "rb") as f:
        topics = {ch.topic for ch in make_reader(f).get_summary().channels.values()}  # type: ignore[union-attr]
    assert "/MARKERS/ANNOTATIONS" in topics and "/markers/annotations" not in topics
    _check_round_trip(orig, _convert(path))


def test_colliding_entity_ids_are_disambiguated(source, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    _, _, clips = source
    for clip_id, orig in clips.items():
        path = tmp_path / f"{clip_id}.mcap"
        write_clip_mcap(orig, path, id_chars=2)  # foxglove's converter keeps 4 characters; 2 forces collisions
        a = orig.agents
        collide = any(len({str(t) for t in a.track_id[a.frame_index == i]}) >
                      len({str(t)[:2] for t in a.track_id[a.frame_index == i]}) for i in range(orig.n_frames))
        assert collide, "test precondition: some ids collide within one message"
        back = _convert(path)
        _check_round_trip(orig, back, same_track_ids=False)
        # Each recovered track is exactly one original track, and the other way round.
        tok_to_track = dict(zip(a.token.tolist(), a.track_id.tolist(), strict=True))
        pairs = {(str(t), tok_to_track[k])
                 for t, k in zip(back.agents.track_id.tolist(), back.agents.token.tolist(), strict=True)}
        n_tracks = len(np.unique(a.track_id))
        assert len(pairs) == len({p[0] for p in pairs}) == len({p[1] for p in pairs}) == n_tracks


def _rewrite(src: Path, dst: Path, edit: Any) -> None:
    """Copy a log message by message through ``edit(topic, log_time, decoded) -> decoded | None``."""
    from mcap.reader import make_reader
    from mcap_protobuf.decoder import DecoderFactory
    from mcap_protobuf.writer import Writer

    with open(src, "rb") as f, open(dst, "wb") as g:
        w = Writer(g)
        for _, ch, msg, dec in make_reader(f, decoder_factories=[DecoderFactory()]).iter_decoded_messages():
            out = edit(ch.topic, msg.log_time, dec)
            if out is not None:
                w.write_message(ch.topic, out, log_time=msg.log_time, publish_time=msg.publish_time)
        w.finish()  # type: ignore[no-untyped-call]


@pytest.fixture
def good_log(source, tmp_path: Path) -> tuple[Path, Clip]:  # type: ignore[no-untyped-def]
    _, _, clips = source
    clip_id, orig = next(iter(clips.items()))
    path = tmp_path / "good" / f"{clip_id}.mcap"
    path.parent.mkdir()
    write_clip_mcap(orig, path)
    return path, orig


def test_cli_convert_then_truncated_log(good_log, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    path, orig = good_log
    r = runner.invoke(app, ["convert", "mcap", "--input", str(path.parent), "--out", str(tmp_path / "c")])
    assert r.exit_code == 0 and "1 converted" in r.output, r.output
    back = ClipStore(tmp_path / "c").read(f"mcap-{path.stem}")
    _check_round_trip(orig, back)
    bad = tmp_path / "truncated.mcap"
    bad.write_bytes(path.read_bytes()[: path.stat().st_size // 2])
    assert_convert_mcap_fails(tmp_path / "d", bad, "unreadable MCAP")


def test_bad_crc(good_log, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    from mcap.reader import make_reader

    path, _ = good_log
    with open(path, "rb") as f:
        chunk = make_reader(f).get_summary().chunk_indexes[0]  # type: ignore[union-attr]
    raw = bytearray(path.read_bytes())
    # Chunk record: opcode, length, start time, end time, uncompressed size, then the uncompressed CRC.
    crc_at = chunk.chunk_start_offset + 1 + 8 + 8 + 8 + 8
    raw[crc_at] ^= 0xFF
    bad = tmp_path / "crc.mcap"
    bad.write_bytes(bytes(raw))
    assert_convert_mcap_fails(tmp_path / "d", bad, "unreadable MCAP", "CRC")


def test_missing_topic(good_log, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    path, _ = good_log
    bad = tmp_path / "no_annotations.mcap"
    _rewrite(path, bad, lambda topic, t, m: None if topic == "/markers/annotations" else m)
    assert_convert_mcap_fails(tmp_path / "d", bad, "missing topic /markers/annotations")


def test_non_monotonic_time(good_log, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    path, orig = good_log
    t3 = int(orig.keyframes.timestamp_ns[2])

    def back_in_time(topic: str, t: int, m: Any) -> Any:
        if topic == "/markers/annotations" and t == int(orig.keyframes.timestamp_ns[4]):
            for e in m.entities:
                e.timestamp.seconds, e.timestamp.nanos = divmod(t3, 1_000_000_000)
        return m

    bad = tmp_path / "time.mcap"
    _rewrite(path, bad, back_in_time)
    assert_convert_mcap_fails(tmp_path / "d", bad, "not strictly increasing", "/markers/annotations")
    with pytest.raises(HipadInputError, match=str(t3)):
        _convert(bad)


def test_synth_mcap_and_export_cli(tmp_path: Path) -> None:
    r = runner.invoke(app, ["synth", "mcap", "--out", str(tmp_path / "logs"), "--scenes", "1",
                            "--samples-per-scene", "6", "--uppercase"])
    assert r.exit_code == 0, r.output
    (log,) = sorted((tmp_path / "logs").glob("*.mcap"))
    r = runner.invoke(app, ["convert", "mcap", "--input", str(log), "--out", str(tmp_path / "c")])
    assert r.exit_code == 0 and "1 converted" in r.output, r.output
    r = runner.invoke(app, ["export-mcap", str(tmp_path / "c"), "--out", str(tmp_path / "again")])
    assert r.exit_code == 0, r.output
    (again,) = sorted((tmp_path / "again").glob("*.mcap"))
    clip = ClipStore(tmp_path / "c").read(f"mcap-{log.stem}")
    back = _convert(again)
    np.testing.assert_allclose(back.keyframes.ego_translation_m, clip.keyframes.ego_translation_m, atol=1e-6)
    np.testing.assert_allclose(back.agents.center_m, clip.agents.center_m, atol=1e-6)


def test_export_mcap_draws_gt_and_predicted_waypoints(tmp_path: Path) -> None:
    import json

    import pyarrow.parquet as pq
    from mcap.reader import make_reader
    from mcap_protobuf.decoder import DecoderFactory

    data, cache = tmp_path / "data", tmp_path / "cache"
    generate(data, SynthConfig(n_scenes=1, samples_per_scene=12, seed=2))
    run_conversion(nuscenes.convert, nuscenes.list_units(data, "v1.0-mini"), cache, executor="serial")
    assert runner.invoke(app, ["gen-gt", "--cache", str(cache), "--out", str(tmp_path / "GT.parquet"),
                               "--no-agents"]).exit_code == 0
    gt = pq.read_table(tmp_path / "GT.parquet").to_pylist()
    row = gt[2]
    token = row["token"]
    plan = [[1.0, 0.1], [2.0, 0.3], [3.0, 0.6], [4.0, 1.0], [5.0, 1.5], [6.0, 2.1]]
    (tmp_path / "preds.json").write_text(json.dumps({"meta": {"use_camera": True}, "results": {
        token: {"boxes": [], "plan": {"temporal_2hz": plan}}}}))
    r = runner.invoke(app, ["export-mcap", str(cache), "--gt", str(tmp_path / "GT.parquet"), "--pred",
                            str(tmp_path / "preds.json"), "--out", str(tmp_path / "viz")])
    assert r.exit_code == 0, r.output
    (log,) = sorted((tmp_path / "viz").glob("*.mcap"))
    lines: dict[str, list[tuple[int, list[list[float]]]]] = {}
    with open(log, "rb") as f:
        for _, ch, msg, dec in make_reader(f, decoder_factories=[DecoderFactory()]).iter_decoded_messages():
            if ch.topic.startswith("/plan/") or ch.topic == "/map":
                pts = [[p.x, p.y] for p in dec.entities[0].lines[0].points]
                lines.setdefault(ch.topic, []).append((msg.log_time, pts))
    assert {"/plan/gt/temporal_2hz", "/plan/gt/spatial_2m", "/plan/pred/temporal_2hz", "/map"} <= set(lines)
    gt_line = dict(lines["/plan/gt/temporal_2hz"])[row["timestamp_ns"]]
    want = np.asarray(row["temporal_2hz"])[np.asarray(row["temporal_2hz_valid"], bool)]
    np.testing.assert_allclose(gt_line, [[0.0, 0.0], *want.tolist()], atol=1e-9)  # drawn from the ego origin
    ((t, pred_line),) = lines["/plan/pred/temporal_2hz"]
    assert t == row["timestamp_ns"]
    np.testing.assert_allclose(pred_line, [[0.0, 0.0], *plan], atol=1e-9)
    (tmp_path / "bad.json").write_text('{"results": {"x": {"plan": {"temporal_2hz": [[1, "a"]]}}}}')
    r = runner.invoke(app, ["export-mcap", str(cache), "--pred", str(tmp_path / "bad.json"), "--out",
                            str(tmp_path / "viz2")])
    assert r.exit_code == 2 and "bad.json" in r.output


def _hand_log(path: Path, boxes: list[list[tuple[str, str, float, float]]], times_s: list[float]) -> None:
    """A log with one annotation message per entry of ``boxes`` ((entity id, token, x, y) per entity, in message
    order) at ``times_s``, each entity a 4 x 2 x 1.5 m car, and a still ego with a pose at every keyframe."""
    from foxglove_schemas_protobuf.CubePrimitive_pb2 import CubePrimitive
    from foxglove_schemas_protobuf.FrameTransform_pb2 import FrameTransform
    from foxglove_schemas_protobuf.KeyValuePair_pb2 import KeyValuePair
    from foxglove_schemas_protobuf.Pose_pb2 import Pose
    from foxglove_schemas_protobuf.Quaternion_pb2 import Quaternion
    from foxglove_schemas_protobuf.SceneEntity_pb2 import SceneEntity
    from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate
    from foxglove_schemas_protobuf.Vector3_pb2 import Vector3
    from google.protobuf.timestamp_pb2 import Timestamp
    from mcap_protobuf.writer import Writer

    stamps = [1_600_000_000_000_000_000 + round(t * 1e9) for t in times_s]
    with open(path, "wb") as f:
        w = Writer(f)
        for ns in stamps:
            w.write_message("/tf", FrameTransform(timestamp=Timestamp(seconds=ns // 10**9, nanos=ns % 10**9),
                                                  parent_frame_id="map", child_frame_id="base_link",
                                                  translation=Vector3(), rotation=Quaternion(w=1.0)),
                            log_time=ns, publish_time=ns)
        for ns, ents in zip(stamps, boxes, strict=True):
            stamp = Timestamp(seconds=ns // 10**9, nanos=ns % 10**9)
            update = SceneUpdate(entities=[SceneEntity(
                timestamp=stamp, frame_id="map", id=eid,
                metadata=[KeyValuePair(key="category", value="vehicle.car"),
                          KeyValuePair(key="unified_category", value="car"), KeyValuePair(key="token", value=tok)],
                cubes=[CubePrimitive(pose=Pose(position=Vector3(x=x, y=y), orientation=Quaternion(w=1.0)),
                                     size=Vector3(x=4.0, y=2.0, z=1.5))]) for eid, tok, x, y in ents])
            w.write_message("/markers/annotations", update, log_time=ns, publish_time=ns)
        w.finish()  # type: ignore[no-untyped-call]


def test_colliding_ids_hand_worked(tmp_path: Path) -> None:
    """Track names by the rule of ``_assign`` / ``_track_names``, worked by hand. Keyframes at 0, 0.5, 1.0, 1.5,
    1.6 and 2.1 s; the gate for a track last seen dt ago is 2 m + 20 m/s * dt (2 m within one message, 4 m after
    0.1 s, 12 m after 0.5 s, 22 m after 1 s). Each id is on its own line y = const, far from the others.

    - ``aa``: two entities share the id in one message. Frame 0: the first in the message gets ``aa`` (x=0), the
      second ``aa#1`` (x=100). Frame 1 lists them the other way round (x=101, x=1): the assignment matches by
      distance (1 m each), so x=101 stays ``aa#1`` and x=1 ``aa``. Frame 2: one box at x=2, 1 m from ``aa``, 99 m
      from ``aa#1``: ``aa``. Frame 3: x=3 is 1 m from ``aa`` (gate 12 m); x=200 is 99 m from ``aa#1`` (last seen
      at frame 1, gate 22 m): too far, a new track ``aa#2``.
    - ``bb``: once per message but jumps: x=0, 1 (1 m: ``bb``), then x=60 (59 m > 12 m: new track ``bb#1``),
      then x=61: 1 m from ``bb#1`` (gate 12 m) and 60 m from ``bb`` (gate 22 m): ``bb#1``.
    - ``cc``: reused after a gap: x=0 (frame 0), x=1 (frame 1), absent in frames 2-3, x=21 in frame 4: 20 m after
      1.1 s, within the 24 m gate (not within one step's 12 m): still ``cc``.
    - ``dd``: x=0 in frame 0, x=500 in frame 5 (2.1 s, gate 44 m): ``dd`` then ``dd#1``.
    - ``ee``: a unique id moving 1 m per keyframe: ``ee`` throughout (1 m in 0.1 s is within 4 m).
    - ``ff``: twice in one message 1.5 m apart (within the 2 m gate, so only the repeat says it is two objects):
      ``ff`` (x=0), ``ff#1`` (x=1.5); frame 1: x=1.6 is 0.1 m from ``ff#1``: ``ff#1``.
    - ``gg``: 8 m in the 0.1 s from frame 3 to 4 (gate 4 m, though 12 m per 0.5 s keyframe): ``gg``, ``gg#1``.
    - ``hh``: at x=0 (``hh``) and x=3 (``hh#1``), then x=2 and x=5: the nearest-first choice would give x=2 to
      ``hh#1`` (1 m) and x=5 to ``hh`` (5 m), 6 m in all; the optimal assignment gives x=2 to ``hh`` and x=5 to
      ``hh#1``, 2 m each, 4 m in all.
    Velocities (centred differences over each track's keyframes): ``aa`` and ``aa#1`` move 1 m per 0.5 s, 2 m/s;
    ``cc``: (1 - 0) / 0.5 = 2, (21 - 0) / 1.6 = 13.125, (21 - 1) / 1.1 = 18.18 m/s; ``ee``: 1 / 0.5 = 2,
    2 / 1.0 = 2, 2 / 1.0 = 2, 2 / 0.6, 2 / 0.6, 1 / 0.5 = 2; single boxes NaN.
    """
    ee = [("ee", f"e{k}", float(k), 30.0) for k in range(6)]
    boxes = [
        [ee[0], ("aa", "a0", 0.0, 0.0), ("aa", "b0", 100.0, 0.0), ("bb", "j0", 0.0, 50.0), ("cc", "g0", 0.0, -50.0),
         ("dd", "h0", 0.0, -100.0), ("ff", "f0", 0.0, 70.0), ("ff", "f1", 1.5, 70.0), ("hh", "k0", 0.0, 110.0),
         ("hh", "k1", 3.0, 110.0)],
        [("aa", "b1", 101.0, 0.0), ee[1], ("aa", "a1", 1.0, 0.0), ("bb", "j1", 1.0, 50.0), ("cc", "g1", 1.0, -50.0),
         ("ff", "f2", 1.6, 70.0), ("hh", "k2", 2.0, 110.0), ("hh", "k3", 5.0, 110.0)],
        [("bb", "j2", 60.0, 50.0), ("aa", "a2", 2.0, 0.0), ee[2]],
        [("aa", "a3", 3.0, 0.0), ("aa", "c3", 200.0, 0.0), ("bb", "j3", 61.0, 50.0), ee[3], ("gg", "q3", 0.0, 90.0)],
        [ee[4], ("cc", "g4", 21.0, -50.0), ("gg", "q4", 8.0, 90.0)],
        [("dd", "h5", 500.0, -100.0), ee[5]],
    ]
    path = tmp_path / "hand.mcap"
    _hand_log(path, boxes, [0.0, 0.5, 1.0, 1.5, 1.6, 2.1])
    a = _convert(path).agents
    got = dict(zip(a.token.tolist(), a.track_id.tolist(), strict=True))
    want = {"a0": "aa", "a1": "aa", "a2": "aa", "a3": "aa", "b0": "aa#1", "b1": "aa#1", "c3": "aa#2",
            "j0": "bb", "j1": "bb", "j2": "bb#1", "j3": "bb#1", "g0": "cc", "g1": "cc", "g4": "cc",
            "h0": "dd", "h5": "dd#1", "f0": "ff", "f1": "ff#1", "f2": "ff#1", "q3": "gg", "q4": "gg#1",
            "k0": "hh", "k1": "hh#1", "k2": "hh", "k3": "hh#1", **{f"e{k}": "ee" for k in range(6)}}
    assert got == want
    frame = dict(zip(a.token.tolist(), a.frame_index.tolist(), strict=True))
    assert [frame[t] for t in ("a0", "b1", "a2", "c3", "g4", "h5")] == [0, 1, 2, 3, 4, 5]
    vx = dict(zip(a.token.tolist(), a.velocity_mps[:, 0].tolist(), strict=True))
    assert [vx[t] for t in ("a0", "a1", "a2", "a3", "b0", "b1")] == pytest.approx([2.0] * 6)
    assert [vx[t] for t in ("g0", "g1", "g4")] == pytest.approx([2.0, 13.125, 20 / 1.1])
    assert [vx[f"e{k}"] for k in range(6)] == pytest.approx([2.0, 2.0, 2.0, 2 / 0.6, 2 / 0.6, 2.0])
    assert all(np.isnan(vx[t]) for t in ("c3", "h0", "h5", "f0", "q3", "q4"))


def test_undecodable_message_is_one_line(good_log, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    """A payload that is not the protobuf message of its channel's schema names the file, the topic and the
    message's log time (it was a DecodeError traceback)."""
    from mcap.reader import make_reader
    from mcap.writer import Writer

    path, orig = good_log
    bad = tmp_path / "bad" / "undecodable.mcap"
    bad.parent.mkdir()
    target = int(orig.keyframes.timestamp_ns[3])
    hit = None
    with open(path, "rb") as f, open(bad, "wb") as g:
        w = Writer(g)
        w.start()
        schemas: dict[int, int] = {}
        channels: dict[int, int] = {}
        for schema, channel, message in make_reader(f).iter_messages():
            if schema is not None and schema.id not in schemas:
                schemas[schema.id] = w.register_schema(schema.name, schema.encoding, schema.data)
            if channel.id not in channels:
                channels[channel.id] = w.register_channel(channel.topic, channel.message_encoding,
                                                          schemas.get(channel.schema_id, 0))
            data = message.data
            if channel.topic == "/markers/annotations" and hit is None and message.log_time >= target:
                data, hit = b"\xff\xff\xff\xff", message.log_time  # a truncated varint: not a SceneUpdate
            w.add_message(channels[channel.id], message.log_time, data, message.publish_time)
        w.finish()
    assert hit is not None
    assert_convert_mcap_fails(tmp_path / "d", bad, "undecodable protobuf message",
                              f"record /markers/annotations@{hit}", "field /markers/annotations")
