"""ROS 2 / ROS 1 logs (rosbags): synthetic nuScenes clip -> log -> convert mcap --profile ros2|ros1 -> the clip's
ego poses, boxes and cameras back; TOML profiles; extracted images; broken logs."""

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
from hipad_data.converters.mcap import ros
from hipad_data.converters.mcap.ros_profile import RosProfile, load_profile
from hipad_data.errors import HipadInputError
from hipad_data.testing.nuscenes.generator import SynthConfig, generate
from hipad_data.testing.ros_logs import ROS1_LABELS, ros1_labels_profile, write_ros_log

pytest.importorskip("rosbags")
runner = CliRunner()


@pytest.fixture(scope="module")
def source(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Clip]:
    root = tmp_path_factory.mktemp("ros")
    generate(root / "data", SynthConfig(n_scenes=1, samples_per_scene=10, seed=11, with_images=True))
    run_conversion(nuscenes.convert, nuscenes.list_units(root / "data", "v1.0-mini"), root / "cache", executor="serial")
    store = ClipStore(root / "cache")
    return root / "data", store.read(store.clip_ids()[0])


def _rot_close(a: np.ndarray, b: np.ndarray) -> None:
    np.testing.assert_allclose(np.abs(np.sum(a * b, axis=-1)), 1.0, atol=1e-9)


VARIANTS = [  # flavour, storage, boxes, ego, box frame
    ("ros2", "mcap", "detections", "odometry", "map"),
    ("ros2", "sqlite3", "markers", "tf", "base_link"),
    ("ros2", "bare-mcap", "detections", "tf", "base_link"),
    ("ros1", "bag", "markers", "odometry", "base_link"),
    ("ros1", "bag", "detections", "tf", "map"),  # noetic vision_msgs: integer class ids, tracking_id
]


@pytest.mark.parametrize(("flavour", "storage", "boxes", "ego", "frame"), VARIANTS)
def test_round_trip(source, tmp_path: Path, flavour: str, storage: str, boxes: str, ego: str,  # type: ignore[no-untyped-def]
                    frame: str) -> None:
    data, orig = source
    log = write_ros_log(orig, tmp_path / "log", flavour, storage, boxes, ego, frame, source_root=data)
    prof = RosProfile(name=flavour, ego_source=ego)
    integer_labels = flavour == "ros1" and boxes == "detections"
    if integer_labels:  # the class ids need the profile that maps them
        (tmp_path / "labels.toml").write_text(ros1_labels_profile(ego))
        prof = load_profile(str(tmp_path / "labels.toml"))
    (unit,) = ros.list_units([log], prof)
    back = ros.convert(unit)
    np.testing.assert_array_equal(back.keyframes.timestamp_ns, orig.keyframes.timestamp_ns)
    np.testing.assert_allclose(back.keyframes.ego_translation_m, orig.keyframes.ego_translation_m, atol=1e-6)
    _rot_close(back.keyframes.ego_rotation_wxyz, orig.keyframes.ego_rotation_wxyz)
    np.testing.assert_allclose(back.ego.translation_m, orig.ego.translation_m, atol=1e-6)
    a, b = orig.agents, back.agents
    assert len(a) == len(b)
    np.testing.assert_array_equal(b.frame_index, a.frame_index)
    # Rows keep their order within a message; tracks map one to one.
    pairs = set(zip(a.track_id.tolist(), b.track_id.tolist(), strict=True))
    assert len(pairs) == len(np.unique(a.track_id)) == len(np.unique(b.track_id))
    if boxes == "detections":
        np.testing.assert_array_equal(b.track_id, a.track_id)
    np.testing.assert_allclose(b.center_m, a.center_m, atol=1e-6)  # back in the world frame when given in base_link
    np.testing.assert_allclose(b.size_m, a.size_m, atol=1e-9)
    np.testing.assert_allclose((b.yaw_rad - a.yaw_rad + np.pi) % (2 * np.pi) - np.pi, 0, atol=1e-6)
    labels = [str(ROS1_LABELS[c]) for c in a.source_category] if integer_labels else a.source_category
    np.testing.assert_array_equal(b.source_category, labels)  # ROS 1: the stronger of two hypotheses
    np.testing.assert_array_equal(b.category, a.category)
    order = np.argsort(orig.cameras.name)
    np.testing.assert_array_equal(back.cameras.name, orig.cameras.name[order])
    np.testing.assert_allclose(back.cameras.intrinsics, orig.cameras.intrinsics[order], atol=1e-9)
    np.testing.assert_allclose(back.cameras.ego_from_camera, orig.cameras.ego_from_camera[order], atol=1e-6)
    np.testing.assert_array_equal(back.cameras.image_timestamp_ns, orig.cameras.image_timestamp_ns[:, order])
    assert back.cameras.image_valid.all()


@pytest.mark.parametrize("flavour", ["ros2", "ros1"])
def test_untracked_detections_are_their_own_tracks(source, tmp_path: Path, flavour: str) -> None:  # type: ignore[no-untyped-def]
    _, orig = source
    log = write_ros_log(orig, tmp_path / "log", flavour, "mcap" if flavour == "ros2" else "bag", tracked=False)
    back = ros.convert(ros.list_units([log], RosProfile(name=flavour))[0])
    assert len(back.agents) == len(orig.agents)
    assert len(np.unique(back.agents.track_id)) == len(back.agents)  # no association across messages
    assert np.isnan(back.agents.velocity_mps).all()  # so no velocity either
    np.testing.assert_allclose(back.agents.center_m, orig.agents.center_m, atol=1e-6)


def test_synth_ros1_detections_cli(tmp_path: Path) -> None:
    r = runner.invoke(app, ["synth", "mcap", "--profile", "ros1", "--boxes", "detections", "--scenes", "1",
                            "--samples-per-scene", "4", "--out", str(tmp_path / "logs")])
    assert r.exit_code == 0, r.output
    labels = tmp_path / "logs" / "ros1_labels.toml"
    assert str(labels) in r.output
    r = runner.invoke(app, ["convert", "mcap", "--profile", str(labels), "--input", str(tmp_path / "logs"),
                            "--out", str(tmp_path / "c"), "--executor", "serial"])
    assert r.exit_code == 0 and "1 converted" in r.output, r.output
    clip = ClipStore(tmp_path / "c").read(ClipStore(tmp_path / "c").clip_ids()[0])
    assert {"car", "pedestrian"} <= set(clip.agents.category.tolist())


@pytest.mark.parametrize(("flavour", "boxes"), [("ros2", "detections"), ("ros1", "markers")])
def test_synth_ego_tf_writes_the_matching_profile(tmp_path: Path, flavour: str, boxes: str) -> None:
    """Logs with the ego on /tf have no /odom, so the built-in profile cannot read them: synth writes
    <flavour>_tf.toml beside them, prints its path, and convert mcap reads the logs with it."""
    logs = tmp_path / "logs"
    r = runner.invoke(app, ["synth", "mcap", "--profile", flavour, "--ego", "tf", "--boxes", boxes, "--scenes", "1",
                            "--samples-per-scene", "4", "--out", str(logs)])
    assert r.exit_code == 0, r.output
    prof = logs / f"{flavour}_tf.toml"
    assert f"the ego poses are on /tf: convert with --profile {prof}" in " ".join(r.output.split())
    p = load_profile(str(prof))
    assert (p.ego_source, p.world_frame, p.ego_frame) == ("tf", "map", "base_link")
    r = runner.invoke(app, ["convert", "mcap", "--profile", flavour, "--input", str(logs), "--out",
                            str(tmp_path / "builtin"), "--executor", "serial"])
    assert r.exit_code == 2 and "missing topic" in r.output and "/odom" in r.output, r.output
    r = runner.invoke(app, ["convert", "mcap", "--profile", str(prof), "--input", str(logs), "--out",
                            str(tmp_path / "c"), "--executor", "serial"])
    assert r.exit_code == 0 and "1 converted" in r.output, r.output
    store = ClipStore(tmp_path / "c")
    clip = store.read(store.clip_ids()[0])
    assert clip.n_frames == 4 and len(clip.ego) > 4 and {"car", "pedestrian"} <= set(clip.agents.category.tolist())


def test_synth_odometry_needs_no_profile(tmp_path: Path) -> None:
    r = runner.invoke(app, ["synth", "mcap", "--profile", "ros2", "--scenes", "1", "--samples-per-scene", "4",
                            "--out", str(tmp_path / "logs")])
    assert r.exit_code == 0 and "--profile" not in r.output, r.output
    assert not list((tmp_path / "logs").glob("*.toml"))


def test_extract_images_writes_the_recorded_jpegs(source, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    data, orig = source
    log = write_ros_log(orig, tmp_path / "log", source_root=data)
    r = runner.invoke(app, ["convert", "mcap", "--profile", "ros2", "--input", str(log), "--out", str(tmp_path / "c"),
                            "--extract-images", str(tmp_path / "img")])
    assert r.exit_code == 0 and "1 converted" in r.output, r.output
    clip = ClipStore(tmp_path / "c").read("ros-log")
    order = np.argsort(orig.cameras.name)
    for i in (0, orig.n_frames - 1):
        for c in range(clip.cameras.n_cameras):
            got = Path(str(clip.cameras.image_path[i, c]))
            assert got.parent.parent == tmp_path / "img" / "ros-log"
            assert got.read_bytes() == (data / str(orig.cameras.image_path[i, order[c]])).read_bytes()


def test_toml_profile(tmp_path: Path, source) -> None:  # type: ignore[no-untyped-def]
    _, orig = source
    p = tmp_path / "car_only.toml"
    p.write_text('[ego]\nsource = "tf"\n[boxes]\ntopic = "/detections"\n[categories]\n'
                 '"vehicle.car" = "car"\n"human.pedestrian.adult" = "ignore"\n')
    prof = load_profile(str(p))
    assert prof.ego_source == "tf" and prof.categories["human.pedestrian.adult"] == "ignore"
    log = write_ros_log(orig, tmp_path / "log", ego="tf")
    back = ros.convert(ros.list_units([log], prof)[0])
    adult = back.agents.source_category == "human.pedestrian.adult"
    assert adult.any() and (back.agents.category[adult] == "ignore").all()
    bad = tmp_path / "typo.toml"
    bad.write_text('[ego]\nsorce = "tf"\n')
    with pytest.raises(HipadInputError, match=r"ego\.sorce"):
        load_profile(str(bad))


def test_truncated_bag_and_missing_topic(source, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    _, orig = source
    bag = write_ros_log(orig, tmp_path / "log1", "ros1", "bag", "markers")
    cut = tmp_path / "cut.bag"
    cut.write_bytes(bag.read_bytes()[: bag.stat().st_size // 3])
    assert_convert_mcap_fails(tmp_path / "out", cut, "unreadable log", profile="ros1")
    tf_only = write_ros_log(orig, tmp_path / "log2", ego="tf")  # no /odom: the ros2 profile expects Odometry
    assert_convert_mcap_fails(tmp_path / "out", tf_only, "missing topic", "/odom", profile="ros2")


def _edit_detections(good: Path, bad: Path, nth: int, edit: Any) -> None:
    """Copy a ROS 2 log, passing its ``nth`` (1-based) /detections message through ``edit(msg)``."""
    from rosbags.highlevel import AnyReader
    from rosbags.rosbag2 import StoragePlugin, Writer

    from hipad_data.converters.mcap.ros import typestore

    store = typestore(False)
    with AnyReader([good], default_typestore=store) as r, Writer(bad, version=9,
                                                                  storage_plugin=StoragePlugin.MCAP) as w:
        conns = {c.topic: w.add_connection(c.topic, c.msgtype, typestore=store) for c in r.connections}
        n = 0
        for c, t, raw in r.messages():
            if c.topic == "/detections":
                n += 1
                if n == nth:
                    msg = r.deserialize(raw, c.msgtype)
                    edit(msg)
                    raw = store.serialize_cdr(msg, c.msgtype)
            w.write(conns[c.topic], t, raw)


def test_non_monotonic_box_time(source, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    _, orig = source
    back_to = int(orig.keyframes.timestamp_ns[1])

    def back_in_time(msg: Any) -> None:
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(back_to, 1_000_000_000)

    _edit_detections(write_ros_log(orig, tmp_path / "good"), tmp_path / "bad", 4, back_in_time)
    assert_convert_mcap_fails(tmp_path / "out", tmp_path / "bad", "not strictly increasing", str(back_to),
                              "/detections", profile="ros2")


def test_track_id_twice_in_one_message(source, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    _, orig = source

    def repeat_id(msg: Any) -> None:
        msg.detections[2].id = msg.detections[0].id

    _edit_detections(write_ros_log(orig, tmp_path / "good"), tmp_path / "bad", 3, repeat_id)
    track = str(orig.agents.track_id[orig.agents.frame_index == 2][0])
    assert_convert_mcap_fails(tmp_path / "out", tmp_path / "bad", "twice in one message", track,
                              str(int(orig.keyframes.timestamp_ns[2])), profile="ros2")


def test_detection_fields_of_each_vision_msgs_version() -> None:
    from types import SimpleNamespace as N

    from hipad_data.converters.mcap.ros import _detection_label, _detection_track

    v4 = N(id="t1", results=[N(hypothesis=N(class_id="car", score=0.2)), N(hypothesis=N(class_id="bus", score=0.7))])
    v2 = N(tracking_id="t2", is_tracking=True, results=[N(id="truck", score=0.5)])  # foxy: string id on hyp
    noetic_old = N(results=[N(id=3, score=float("nan")), N(id=5, score=0.1)])  # no tracking fields at all
    tie = N(id="", tracking_id="", results=[N(id=7, score=0.5), N(id=8, score=0.5)])
    assert [_detection_track(d) for d in (v4, v2, noetic_old, tie)] == ["t1", "t2", "", ""]
    assert [_detection_label(d) for d in (v4, v2, noetic_old, tie)] == ["bus", "truck", "5", "7"]
    assert _detection_label(N(results=[])) == ""
