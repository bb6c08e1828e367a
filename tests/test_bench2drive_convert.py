"""Bench2Drive conversion against the synthetic generator's truth (left-handed CARLA -> right-handed)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from hipad_data.cli.data_app import app
from hipad_data.converters import bench2drive
from hipad_data.geometry import invert_rigid, matrix_from_pose, quat_to_matrix, yaw_from_quat
from hipad_data.testing.bench2drive import generate

runner = CliRunner()


@pytest.fixture(scope="module")
def b2d(tmp_path_factory: pytest.TempPathFactory):  # type: ignore[no-untyped-def]
    # 70 frames (6.9 s): the left turn (clip 1) turns from 2.7 s to 6.6 s; the stop-and-go clip (2) brakes from 4 s.
    root = tmp_path_factory.mktemp("b2d")
    specs = generate(root / "data", root / "maps", n_frames=70, seed=4, images=False)
    units = {u.clip_id: u for u in bench2drive.list_units(root / "data", maps=root / "maps")}
    return root, specs, {s.folder: bench2drive.convert(units[f"b2d-{s.folder}"]) for s in specs}


def _wrap(a: np.ndarray) -> np.ndarray:
    return (a + np.pi) % (2 * np.pi) - np.pi


def _same_rotation(q: np.ndarray, rot: np.ndarray) -> None:
    """Quaternions (N, 4) against right-handed rotation matrices (N, 3, 3) or one (3, 3)."""
    np.testing.assert_allclose(quat_to_matrix(q), np.broadcast_to(rot, (len(q), 3, 3)), atol=1e-9)


def test_ego_poses_after_handedness_change(b2d) -> None:  # type: ignore[no-untyped-def]
    """The ego on its tilted ground: position (z included) and the whole attitude (heading, pitch and roll)."""
    _, specs, clips = b2d
    for s in specs:
        clip = clips[s.folder]
        t = np.arange(clip.n_frames) * 0.1
        truth = s.ego_truth(t)
        np.testing.assert_allclose(clip.keyframes.ego_translation_m, truth["position"], atol=1e-9)
        _same_rotation(clip.keyframes.ego_rotation_wxyz, truth["rotation"])
        _, yaw = s.spec.motion.pose(t)
        np.testing.assert_allclose(_wrap(yaw_from_quat(clip.keyframes.ego_rotation_wxyz) - yaw), 0, atol=1e-9)
        pitch = np.arcsin(truth["rotation"][:, 2, 0])
        roll = np.arcsin(truth["rotation"][:, 2, 1] / np.cos(pitch))
        assert min(np.abs(pitch).max(), np.abs(roll).max()) > np.deg2rad(0.7)  # the data really pitches and rolls
        np.testing.assert_array_equal(clip.keyframes.timestamp_ns, np.arange(clip.n_frames) * 100_000_000)
        ok = ~clip.keyframes.extra["speed_repaired"]
        np.testing.assert_allclose(clip.ego.velocity_mps[ok], truth["velocity"][ok], atol=1e-9)


def test_yaw_rate_sign_and_magnitude(b2d) -> None:  # type: ignore[no-untyped-def]
    """CARLA's gyroscope (rad/s, left-handed body axes) -> the right-handed yaw rate: + v kappa in the left turn.

    Hand check: the left turn runs at 6 m/s on a 15 m radius, so the heading turns at 6 / 15 = +0.4 rad/s (the
    ground's tilt changes the rate about the body's up axis by less than 0.2 %)."""
    _, specs, clips = b2d
    s = specs[1]
    assert s.spec.kind == "left_turn"
    clip = clips[s.folder]
    t = np.arange(clip.n_frames) * 0.1
    truth = s.ego_truth(t)["yaw_rate"]
    np.testing.assert_allclose(clip.ego.yaw_rate_radps, truth, atol=1e-9)
    turning = np.abs(truth) > 0.1
    assert 20 <= turning.sum() < len(t)
    np.testing.assert_allclose(clip.ego.yaw_rate_radps[turning], 0.4, rtol=2e-3)
    np.testing.assert_allclose(clip.ego.yaw_rate_radps[~turning], 0.0, atol=1e-12)


def test_imu_acceleration_in_the_world_without_gravity(b2d) -> None:  # type: ignore[no-untyped-def]
    """CARLA's accelerometer (sensor frame, gravity included, at the mount 1.4 m behind the origin) -> the world.

    Hand check on the stop-and-go clip: straight (no rotation, so the mount accelerates like the origin), braking
    from 5 to 0 m/s between 4.0 s and 6.5 s: -2 m/s^2 along the (pitched) forward axis."""
    _, specs, clips = b2d
    for s in specs:
        clip = clips[s.folder]
        t = np.arange(clip.n_frames) * 0.1
        np.testing.assert_allclose(clip.ego.acceleration_mps2, s.ego_truth(t)["imu_acceleration"], atol=1e-9)
    s = specs[2]
    clip = clips[s.folder]
    t = np.arange(clip.n_frames) * 0.1
    fwd = quat_to_matrix(clip.ego.rotation_wxyz)[:, :, 0]
    along = np.einsum("ni,ni->n", clip.ego.acceleration_mps2, fwd)
    braking = (t > 4.05) & (t < 6.45)
    assert braking.sum() == 24
    grade = fwd[braking, 2] / np.linalg.norm(fwd[braking, :2], axis=1)
    # The acceleration is -2 m/s^2 horizontally and follows the ground up: |a| = 2 sqrt(1 + grade^2) along fwd.
    np.testing.assert_allclose(along[braking], -2.0 * np.sqrt(1 + grade ** 2), atol=1e-9)
    np.testing.assert_allclose(clip.ego.acceleration_mps2[t < 3.95], 0.0, atol=1e-9)


def test_nan_theta_and_none_speed_are_repaired_and_flagged(b2d) -> None:  # type: ignore[no-untyped-def]
    _, specs, clips = b2d
    for s in specs:
        e = clips[s.folder].keyframes.extra
        assert np.nonzero(e["theta_repaired"])[0].tolist() == [s.nan_theta_frame]
        assert np.nonzero(e["speed_repaired"])[0].tolist() == [s.none_speed_frame]
        assert np.isfinite(e["speed_mps"]).all()
        t = np.arange(len(e["speed_mps"])) * 0.1
        truth = s.ego_truth(t)["speed"]
        ok = ~e["speed_repaired"]
        np.testing.assert_allclose(e["speed_mps"][ok], truth[ok], atol=1e-12)
        i = s.none_speed_frame  # constant speed there: the neighbours' mean is the truth to the grade's change
        np.testing.assert_allclose(e["speed_mps"][i], truth[i], atol=1e-3)


def test_boxes_static_vehicles_and_walkers(b2d) -> None:  # type: ignore[no-untyped-def]
    _, specs, clips = b2d
    for s in specs:
        clip = clips[s.folder]
        a = clip.agents
        for k, (tr, cls, _) in enumerate(s.boxes):
            rows = np.nonzero(a.track_id == str(2000 + k))[0]
            assert a.frame_index[rows].tolist() == tr.samples
            t = a.frame_index[rows] * 0.1
            centre, rot = s.box_truth(tr, t)
            np.testing.assert_allclose(a.center_m[rows], centre, atol=1e-9)
            _same_rotation(a.rotation_wxyz[rows], rot)  # pitch and roll from Unreal's [pitch, roll, yaw]
            w, length, h = tr.size_wlh
            np.testing.assert_allclose(a.size_m[rows], np.tile([length, w, h], (len(rows), 1)), atol=1e-9)
            np.testing.assert_allclose(_wrap(a.yaw_rad[rows] - tr.yaw_rad), 0, atol=1e-9)
            v = a.velocity_mps[rows]
            if cls == "walker" and len(rows) > 1:  # the source says 0: differentiated positions recover the truth
                np.testing.assert_allclose(v, np.tile(tr.velocity_xy, (len(rows), 1)), atol=1e-6)
            elif cls == "vehicle":  # the forward speed along the pitched axis, seen from above: the truth
                np.testing.assert_allclose(v, np.tile(tr.velocity_xy, (len(rows), 1)), atol=1e-9)
        tilted = [np.arcsin(s.box_truth(tr, np.zeros(1))[1][2, 0]) for tr, _, _ in s.boxes]
        assert np.abs(tilted).max() > np.deg2rad(1.0)
    s = specs[0]
    a = clips[s.folder].agents
    parked = np.nonzero(a.track_id == "3000")[0]
    px, py, pyaw = s.parked_xy_yaw
    rot = s.attitude(pyaw)
    want = np.array([px, py, float(s.ground_z(np.array([px, py])))]) + 0.75 * rot[:, 2]
    np.testing.assert_allclose(a.center_m[parked], np.tile(want, (len(parked), 1)), atol=1e-9)
    _same_rotation(a.rotation_wxyz[parked], rot)  # from world2vehicle, not rotation
    assert set(a.category[parked]) == {"car"} and set(a.extra["state"][parked]) == {"static"}
    light = a.track_id == "4000"
    assert set(a.category[light]) == {"traffic_light"} and a.extra["affects_ego"][light].all()
    assert set(a.category[a.track_id == "5000"]) == {"traffic_sign"}
    assert {"car", "pedestrian"} <= set(a.category)


def test_commands_targets_scenario_and_map(b2d) -> None:  # type: ignore[no-untyped-def]
    _, specs, clips = b2d
    names = {s.folder: clips[s.folder].provenance.attributes["scenario_type"] for s in specs}
    assert sorted(names.values()) == ["ParkingCutIn", "SequentialLaneChange", "T_Junction"]
    s = specs[1]
    clip = clips[s.folder]
    e = clip.keyframes.extra
    assert set(e["command_far"].tolist()) == {1} and set(e["command_near"].tolist()) == {4}
    m = s.spec.motion
    s0 = m.arc_length(np.array([0.0]))[0]
    np.testing.assert_allclose(e["target_near_xy"][0], m.pose_at_s(np.array([s0 + 20.0]))[0][0], atol=1e-9)
    assert clip.provenance.location == "Town05" and clip.provenance.attributes["route_id"] == "2401"
    kinds = set(clip.map.kind.tolist())
    assert kinds == {"lane_line", "stop_sign_trigger", "lane", "intersection", "drivable_area"}
    assert set(clip.map.subtype.tolist()) == {"Solid", "Center", "Broken", "SolidSolid", "NONE", "StopSign", ""}
    centre = clip.map.points(int(np.nonzero(clip.map.subtype == "Center")[0][0]))[:, :2]
    dense, _ = m.pose_at_s(np.linspace(-40, 200, 50_000))
    d = np.min(np.linalg.norm(centre[:, None] - dense[None, ::10], axis=2), axis=1)
    assert d.max() < 0.05  # the Center lane line follows the ego path after the y flip


def test_cameras_project_like_carla(b2d) -> None:  # type: ignore[no-untyped-def]
    """A world point projects to the same pixel with our right-handed calibration as with the source's world2cam
    and Unreal-to-optical axes in the left-handed world."""
    import gzip
    import json

    root, specs, clips = b2d
    s = specs[0]
    clip = clips[s.folder]
    frame = json.loads(gzip.decompress((root / "data" / s.folder / "anno" / "00010.json.gz").read_bytes()))
    p_rh = np.array([clip.keyframes.ego_translation_m[10, 0] + 12.0, clip.keyframes.ego_translation_m[10, 1] + 1.5,
                     0.5])
    for c, name in enumerate(clip.cameras.name):
        k = clip.cameras.intrinsics[c]
        world_from_ego = matrix_from_pose(clip.keyframes.ego_translation_m[10], clip.keyframes.ego_rotation_wxyz[10])
        cam = invert_rigid(world_from_ego @ clip.cameras.ego_from_camera[c]) @ np.append(p_rh, 1.0)
        ue = np.asarray(frame["sensors"][str(name)]["world2cam"]) @ np.array([p_rh[0], -p_rh[1], p_rh[2], 1.0])
        optical = np.array([ue[1], -ue[2], ue[0]])  # Unreal camera (x fwd, y right, z up) -> optical
        if optical[2] <= 0.1:
            continue
        uv = (k @ optical)[:2] / optical[2]
        ours = (k @ cam[:3])[:2] / cam[2]
        np.testing.assert_allclose(ours, uv, atol=1e-6)
        np.testing.assert_allclose(clip.cameras.ego_from_camera[c], s.camera_truth(str(name)), atol=1e-12)
    assert math.isclose(clip.cameras.intrinsics[0, 0, 2], 800.0)


def test_lidar_calibration(b2d) -> None:  # type: ignore[no-untyped-def]
    """lidar2ego, a pitched, yawed and rolled mount, against the generator's right-handed truth; hand check of the
    translation: (-0.39, 0, 1.84) in CARLA's ego frame is (-0.39, -0, 1.84) right-handed."""
    _, specs, clips = b2d
    got = clips[specs[0].folder].ego_from_lidar
    np.testing.assert_allclose(got, specs[0].lidar_truth(), atol=1e-12)
    np.testing.assert_allclose(got[:3, 3], [-0.39, 0.0, 1.84], atol=1e-12)


def test_cli_convert_and_bad_input(tmp_path: Path) -> None:
    data = tmp_path / "data"
    r = runner.invoke(app, ["synth", "bench2drive", "--out", str(data), "--clips", "2", "--frames", "12",
                            "--no-images"])
    assert r.exit_code == 0, r.output
    r = runner.invoke(app, ["convert", "bench2drive", "--root", str(data), "--maps", str(data / "maps"), "--out",
                            str(tmp_path / "c")])
    assert r.exit_code == 0 and "2 converted" in r.output, r.output
    bad = next(iter(sorted(data.glob("*_Town*"))))
    f = bad / "anno" / "00003.json.gz"
    f.write_bytes(f.read_bytes()[:40])
    r = runner.invoke(app, ["convert", "bench2drive", "--root", str(data), "--out", str(tmp_path / "d")])
    assert r.exit_code == 2
    lines = [ln for ln in r.output.splitlines() if ln.startswith("error:")]
    assert len(lines) == 1 and str(f) in lines[0] and "gzip" in lines[0]
    assert not (tmp_path / "d" / "clips" / f"b2d-{bad.name}.arrow").exists()


# (change to box 2 of frame 00007, its field, the reason). The boxes are converted in bulk when every value is of
# its plain type; a bool where a number is wanted (Python's bool is an int) must not pass that fast path either.
MALFORMED_BOXES = {
    "centre-two-numbers": ({"center": [1.0, 2.0]}, "center", "expected 3 numbers, got [1.0, 2.0]"),
    "centre-null": ({"center": None}, "center", "expected 3 numbers, got None"),
    "centre-bool": ({"center": [True, 0.0, 0.0]}, "center", "expected 3 numbers, got [True, 0.0, 0.0]"),
    "centre-nan": ({"center": [math.nan, 0.0, 0.0]}, "center", "non-finite value in [nan, 0.0, 0.0]"),
    "rotation-word": ({"rotation": [0.0, "north", 0.0]}, "rotation", "expected 3 numbers, got [0.0, 'north', 0.0]"),
    "extent-null": ({"extent": None}, "extent", "expected 3 numbers, got None"),
    "class-number": ({"class": 3}, "class", "expected a string, got 3"),
    "state-null": ({"state": None}, "state", "expected a string, got None"),
    "type-id-number": ({"type_id": 5}, "type_id", "expected a string, got 5"),
    "static-matrix-2x2": ({"state": "static", "world2vehicle": [[1, 0], [0, 1]]}, "world2vehicle",
                          "expected a 4x4 matrix of numbers"),
    "static-matrix-infinite": ({"state": "static", "world2vehicle": [[1e400] * 4] * 4}, "world2vehicle",
                               "non-finite value"),
    "speed-bool": ({"speed": True}, "speed", "expected a number or null, got True"),
    "points-bool": ({"num_points": True}, "num_points", "expected an integer, got True"),
    "points-fraction": ({"num_points": 2.5}, "num_points", "expected an integer, got 2.5"),
    "light-number": ({"light_state": 1}, "light_state", "expected a string, got 1"),
    "affects-one": ({"affects_ego": 1}, "affects_ego", "expected true or false, got 1"),
}


@pytest.mark.parametrize("case", list(MALFORMED_BOXES))
def test_malformed_box_names_its_frame_and_field(tmp_path: Path, case: str) -> None:
    """A malformed box gives the error of the field-by-field reader: the frame file, the frame, the box's field."""
    import gzip
    import json

    from hipad_data.errors import HipadInputError

    bad, key, reason = MALFORMED_BOXES[case]
    generate(tmp_path / "data", tmp_path / "maps", n_frames=12, seed=1, images=False, n_clips=1)
    (unit,) = bench2drive.list_units(tmp_path / "data")
    f = Path(unit.clip_dir) / "anno" / "00007.json.gz"
    frame = json.loads(gzip.decompress(f.read_bytes()))
    frame["bounding_boxes"][2].update(bad)
    f.write_bytes(gzip.compress(json.dumps(frame).encode()))
    with pytest.raises(HipadInputError) as e:
        bench2drive.convert(unit)
    assert (e.value.file, e.value.record) == (str(f), f"{Path(unit.clip_dir).name}/00007")
    assert (e.value.field, e.value.reason) == (f"bounding_boxes[2].{key}", reason)


def test_bulk_and_field_by_field_reads_agree(b2d, monkeypatch: pytest.MonkeyPatch) -> None:  # type: ignore[no-untyped-def]
    """Frames and boxes are read in bulk when every value is of its plain type, else through Fields: on the same
    good data (a NaN theta, a null speed, moving and static vehicles with world2vehicle, walkers, a light and a
    sign) both give the same clip, and the bulk readers really accept it."""
    from hipad_data.clip import clip_differences
    from hipad_data.converters.bench2drive import boxes, clip_folder

    root, specs, clips = b2d
    units = {u.clip_id: u for u in bench2drive.list_units(root / "data", maps=root / "maps")}
    for s in specs:
        frames = [f for _, f in clip_folder._read_frames(root / "data" / s.folder)]
        bulk_boxes = boxes._plain_columns(frames)
        assert clip_folder._plain_frame_fields(frames) is not None
        assert clip_folder._plain_world2ego(frames)[1] is not None
        assert bulk_boxes is not None and bulk_boxes.static and len(bulk_boxes.frame) > 100
    assert any(c.keyframes.extra["theta_repaired"].any() for c in clips.values())
    assert any(c.keyframes.extra["speed_repaired"].any() for c in clips.values())
    monkeypatch.setattr(clip_folder, "_plain_frame_fields", lambda frames: None)
    monkeypatch.setattr(clip_folder, "_plain_world2ego", lambda frames: ([], None))
    monkeypatch.setattr(boxes, "_plain_columns", lambda frames: None)
    for s in specs:
        assert clip_differences(bench2drive.convert(units[f"b2d-{s.folder}"]), clips[s.folder]) == []


def test_good_values_of_unplain_types_convert_the_same(tmp_path: Path) -> None:
    """A point count of 7.0 or a command of 4.0 is an integer but not an int: the bulk readers decline it, Fields
    reads it, and the clip equals the one converted from 7 and 4."""
    import gzip
    import json

    from hipad_data.clip import clip_differences

    generate(tmp_path / "data", tmp_path / "maps", n_frames=12, seed=1, images=False, n_clips=1)
    (unit,) = bench2drive.list_units(tmp_path / "data")
    f = Path(unit.clip_dir) / "anno" / "00007.json.gz"
    frame = json.loads(gzip.decompress(f.read_bytes()))
    converted = []
    for change in ({"num_points": 7}, {"num_points": 7.0}, {"command_near": 4.0}):
        key, value = next(iter(change.items()))
        (frame["bounding_boxes"][2] if key == "num_points" else frame)[key] = value
        f.write_bytes(gzip.compress(json.dumps(frame).encode()))
        converted.append(bench2drive.convert(unit))
    row = np.nonzero((converted[0].agents.frame_index == 7)
                     & (converted[0].agents.track_id == str(frame["bounding_boxes"][2]["id"])))[0]
    assert converted[0].agents.num_lidar_pts[row].tolist() == [7]
    assert converted[2].keyframes.extra["command_near"][7] == 4
    frame["command_near"] = 4
    f.write_bytes(gzip.compress(json.dumps(frame).encode()))
    assert clip_differences(converted[1], converted[0]) == []
    assert clip_differences(converted[2], bench2drive.convert(unit)) == []


def test_schema2_lane_intersection_and_drivable_layers(b2d) -> None:  # type: ignore[no-untyped-def]
    """The ego's lane: its left line (Broken, 1.75 m) and no right line (the 1.75-m fallback): area = 3.5 m x
    the Center line's length; its in_junction stretch (20-30 m, 10 m of line) is an intersection. The opposite
    lane (Center 3.5 m left, driven the other way): its (NONE) line 1.75 m away on one side and its SolidSolid
    line 2.25 m away on the other, a 4-m lane from 1.75 to 5.75 m (the +-1.75-m rule would give 1.75 .. 5.25 m).
    The drivable area is their union (one part: the lanes share the line at 1.75 m)."""
    from shapely.geometry import LineString, Point, Polygon

    _, _, clips = b2d
    for clip in clips.values():
        m = clip.map
        by = {k: [i for i in range(len(m)) if m.kind[i] == k] for k in ("lane", "intersection", "drivable_area")}
        assert len(by["lane"]) == 2 and len(by["intersection"]) == 1 and len(by["drivable_area"]) == 1
        ids = [str(m.element_id[i]) for i in by["lane"]]
        assert ids == ["lane:road10_lane-1_0", "lane:road10_lane1_0"]
        centre_ids = [str(m.element_id[i]) for i in np.nonzero(m.subtype == "Center")[0]]
        assert centre_ids == ["road10_lane-1_0", "road10_lane1_0"]
        centre, opposite_centre = (m.points(int(np.nonzero(m.element_id == c)[0][0]))[:, :2] for c in centre_ids)
        lane, opposite = (Polygon(m.points(i)[:, :2]) for i in by["lane"])
        assert lane.area == pytest.approx(3.5 * LineString(centre).length, rel=2e-3)
        t = np.gradient(centre, axis=0)
        t /= np.linalg.norm(t, axis=1, keepdims=True)
        band_mid = centre + 3.75 * np.stack([-t[:, 1], t[:, 0]], -1)  # midway between 1.75 and 5.75 m
        assert opposite.area == pytest.approx(4.0 * LineString(band_mid).length, rel=2e-3)
        assert len(opposite_centre) == len(centre)
        mid = len(centre) // 2
        d = centre[mid + 1] - centre[mid - 1]
        nrm = np.array([-d[1], d[0]]) / np.linalg.norm(d)
        for off, inside in ((5.6, True), (5.9, False), (1.9, True), (1.6, False)):
            assert opposite.contains(Point(centre[mid] + off * nrm)) is inside, off
        junction = Polygon(m.points(by["intersection"][0])[:, :2])
        # points 20, 22, ..., 30 m along; offsets along the vertex normals of the curved line lose up to 0.5 %
        assert junction.area == pytest.approx(3.5 * 10.0, rel=5e-3)
        assert Polygon(m.points(by["drivable_area"][0])[:, :2]).area == pytest.approx(lane.area + opposite.area,
                                                                                      rel=1e-4)
