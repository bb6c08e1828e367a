"""nuScenes conversion against the synthetic generator's exact truth (no devkit at test time)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from hipad_data.cache import ClipStore
from hipad_data.categories import DETECTION_CLASSES, IGNORE, NUSCENES_TO_UNIFIED, UNIFIED_CATEGORIES
from hipad_data.converters.nuscenes import box_velocity
from hipad_data.geometry import matrix_from_pose, yaw_from_quat
from hipad_data.kinematics import centred_difference
from hipad_data.testing.nuscenes.constants import CAMERA_MOUNTS, CATEGORIES
from hipad_data.testing.nuscenes.generator import LIDAR_ROTATION, camera_intrinsic


def _clip(cache: ClipStore, spec):  # type: ignore[no-untyped-def]
    return cache.read(f"nuscenes-{spec.name}")


def test_one_clip_per_scene(nuscenes_cache: ClipStore, synth_nuscenes) -> None:  # type: ignore[no-untyped-def]
    _, specs = synth_nuscenes
    assert nuscenes_cache.clip_ids() == sorted(f"nuscenes-{s.name}" for s in specs)


def test_keyframes_and_ego_track_equal_the_truth(nuscenes_cache: ClipStore, synth_nuscenes) -> None:  # type: ignore[no-untyped-def]
    root, specs = synth_nuscenes
    samples = {r["token"]: r for r in json.loads((root / "v1.0-mini" / "sample.json").read_text())}
    for spec in specs:
        clip = _clip(nuscenes_cache, spec)
        np.testing.assert_array_equal(clip.keyframes.timestamp_ns, spec.sample_us * 1000)
        assert [samples[t]["timestamp"] for t in clip.keyframes.token] == spec.sample_us.tolist()
        xy, h = spec.motion.pose(spec.t_s(spec.sample_us))
        np.testing.assert_allclose(clip.keyframes.ego_translation_m[:, :2], xy, atol=1e-9)
        np.testing.assert_allclose(np.cos(yaw_from_quat(clip.keyframes.ego_rotation_wxyz) - h), 1.0, atol=1e-12)
        # The dense track is every LIDAR_TOP sweep (20 Hz), keyframes included.
        np.testing.assert_array_equal(clip.ego.timestamp_ns, spec.sweep_us * 1000)
        xy, h = spec.motion.pose(spec.t_s(spec.sweep_us))
        np.testing.assert_allclose(clip.ego.translation_m[:, :2], xy, atol=1e-9)
        assert 18.0 < len(clip.ego) / ((spec.sweep_us[-1] - spec.sweep_us[0]) * 1e-6) < 21.0


def test_ego_velocity_is_exact_on_constant_speed(nuscenes_cache: ClipStore, synth_nuscenes) -> None:  # type: ignore[no-untyped-def]
    _, specs = synth_nuscenes
    straight = next(s for s in specs if s.kind == "straight")
    clip = _clip(nuscenes_cache, straight)
    expected = 8.0 * np.stack([np.cos(straight.motion.heading_rad), np.sin(straight.motion.heading_rad)])
    np.testing.assert_allclose(clip.ego.velocity_mps[:, :2], np.broadcast_to(expected, (len(clip.ego), 2)),
                               atol=1e-6)
    np.testing.assert_allclose(clip.ego.yaw_rate_radps, 0.0, atol=1e-9)
    stop = next(s for s in specs if s.kind == "stop_and_go")
    clip = _clip(nuscenes_cache, stop)
    t = (clip.ego.timestamp_ns * 1e-3 - stop.t0_us) * 1e-6
    halted = (t > 6.7) & (t < 10.8)
    assert halted.sum() > 50
    np.testing.assert_allclose(np.linalg.norm(clip.ego.velocity_mps[halted], axis=1), 0.0, atol=1e-9)


def test_centred_difference_uses_timestamps() -> None:
    t = np.array([0.0, 0.1, 0.25, 0.3, 0.5])
    x = 3.0 * t + 1.0
    np.testing.assert_allclose(centred_difference(x, t), 3.0)
    assert np.isnan(centred_difference(np.array([1.0]), np.array([0.0]))).all()


def test_agents_equal_the_truth(nuscenes_cache: ClipStore, synth_nuscenes) -> None:  # type: ignore[no-untyped-def]
    _, specs = synth_nuscenes
    spec = specs[2]
    clip = _clip(nuscenes_cache, spec)
    a = clip.agents
    assert len(a) == sum(len(tr.samples) for tr in spec.tracks)
    tracks = {}
    for tr in spec.tracks:  # tracks appear in instance order; match them by their first box's centre
        tracks[tuple(np.round(tr.position(spec.t_s(spec.sample_us[tr.samples[0]])), 6))] = tr
    for track_id in np.unique(a.track_id):
        rows = np.nonzero(a.track_id == track_id)[0]
        tr = tracks[tuple(np.round(a.center_m[rows[0]], 6))]
        assert a.frame_index[rows].tolist() == tr.samples
        np.testing.assert_allclose(a.center_m[rows], tr.position(spec.t_s(spec.sample_us[tr.samples])), atol=1e-9)
        # nuScenes stores size as (w, l, h); the clip holds (length, width, height).
        w, length, h = tr.size_wlh
        np.testing.assert_allclose(a.size_m[rows], np.tile([length, w, h], (len(rows), 1)))
        np.testing.assert_allclose(np.cos(a.yaw_rad[rows] - tr.yaw_rad), 1.0, atol=1e-12)
        assert set(a.source_category[rows]) == {tr.category}
        assert set(a.category[rows]) == {NUSCENES_TO_UNIFIED[tr.category]}
        assert a.num_lidar_pts[rows].tolist() == tr.num_lidar_pts
        assert a.attribute[rows].tolist() == tr.attribute
        assert a.visibility[rows].tolist() == tr.visibility
        v = a.velocity_mps[rows]
        if tr.role == "single":
            assert np.isnan(v).all()
        elif tr.role == "gap":  # samples 0, 4, 7, 8: NaN one-sided 2 s, NaN centred 3.5 s, valid, valid
            assert np.isnan(v[:2]).all()
            np.testing.assert_allclose(v[2:], np.tile(tr.velocity_xy, (2, 1)), atol=1e-6)
        else:
            # The devkit differences 1e-6 * timestamp (float64 seconds since 1970, spacing ~2.4e-7 s), so its
            # velocity is the truth times (exact time step / the devkit's time step): up to 5e-7 relative.
            us = spec.sample_us[tr.samples]
            j = np.arange(len(us))
            lo, hi = np.maximum(j - 1, 0), np.minimum(j + 1, len(us) - 1)
            scale = (us[hi] - us[lo]) * 1e-6 / (1e-6 * us[hi].astype(np.float64) - 1e-6 * us[lo].astype(np.float64))
            np.testing.assert_allclose(v, scale[:, None] * tr.velocity_xy, rtol=0, atol=1e-9)
    assert (a.num_lidar_pts == 0).any(), "the data must hold boxes without lidar points"


@pytest.mark.parametrize(("prev", "nxt", "times", "nan"), [
    ([-1], [-1], [0], [True]),  # a single annotation
    ([-1, 0], [1, -1], [0, 1_500_000], [False, False]),  # exactly 1.5 s one-sided: kept (strict >)
    ([-1, 0], [1, -1], [0, 1_500_001], [True, True]),  # just over
    ([-1, 0, 1], [1, 2, -1], [0, 1_500_000, 3_000_001], [False, True, True]),  # centred 3.000001 s > 3 s
], ids=["single", "one-sided-1.5s", "one-sided-over", "centred-over"])
def test_box_velocity_nan_rules(prev: list[int], nxt: list[int], times: list[int], nan: list[bool]) -> None:
    pos = np.array([[float(i), 0.0, 0.0] for i in range(len(prev))])
    v = box_velocity(pos, np.array(times, np.int64), np.array(prev), np.array(nxt))
    assert np.isnan(v[:, 0]).tolist() == nan


def test_category_map_is_complete_and_devkit_exact() -> None:
    assert set(NUSCENES_TO_UNIFIED) == set(CATEGORIES) and len(CATEGORIES) == 23
    assert set(NUSCENES_TO_UNIFIED.values()) == {*DETECTION_CLASSES, IGNORE}
    assert set(NUSCENES_TO_UNIFIED.values()) <= UNIFIED_CATEGORIES
    mapped = {k for k, v in NUSCENES_TO_UNIFIED.items() if v != IGNORE}
    assert len(mapped) == 14
    assert NUSCENES_TO_UNIFIED["vehicle.bus.bendy"] == "bus"
    assert NUSCENES_TO_UNIFIED["vehicle.emergency.police"] == IGNORE
    assert NUSCENES_TO_UNIFIED["human.pedestrian.stroller"] == IGNORE


def test_cameras_and_lidar_calibration(nuscenes_cache: ClipStore, synth_nuscenes) -> None:  # type: ignore[no-untyped-def]
    _, specs = synth_nuscenes
    spec = specs[1]
    clip = _clip(nuscenes_cache, spec)
    rig = clip.cameras
    assert rig.name.tolist() == ["CAM_FRONT", "CAM_FRONT_RIGHT", "CAM_FRONT_LEFT", "CAM_BACK", "CAM_BACK_LEFT",
                                 "CAM_BACK_RIGHT"]
    assert rig.image_valid.all() and rig.image_path.shape == (20, 6)
    for c, name in enumerate(rig.name):
        np.testing.assert_array_equal(rig.intrinsics[c], camera_intrinsic(str(name)))
        np.testing.assert_allclose(rig.ego_from_camera[c, :3, 3], CAMERA_MOUNTS[str(name)][0])
        # The optical axis (camera z) points along the mount's yaw.
        z_axis = rig.ego_from_camera[c, :3, 2]
        yaw = CAMERA_MOUNTS[str(name)][1]
        np.testing.assert_allclose(z_axis, [np.cos(yaw), np.sin(yaw), 0.0], atol=1e-9)
    t_us = rig.image_timestamp_ns // 1000
    xy, _ = spec.motion.pose(spec.t_s(t_us.reshape(-1)))
    np.testing.assert_allclose(rig.image_ego_translation_m.reshape(-1, 3)[:, :2], xy, atol=1e-9)
    assert not np.array_equal(rig.image_timestamp_ns[:, 0], clip.keyframes.timestamp_ns)
    assert all(p.startswith("samples/CAM_") and p.endswith(".jpg") for p in rig.image_path.reshape(-1))
    expected = matrix_from_pose(np.array([0.943713, 0.0, 1.84023]), np.array(LIDAR_ROTATION))
    np.testing.assert_allclose(clip.ego_from_lidar, expected, atol=1e-12)


def test_map_elements_cropped_to_driven_area(nuscenes_cache: ClipStore, synth_nuscenes) -> None:  # type: ignore[no-untyped-def]
    import shapely

    _, specs = synth_nuscenes
    for spec in specs:
        clip = _clip(nuscenes_cache, spec)
        m = clip.map
        assert {"lane_divider", "road_divider", "ped_crossing", "road_boundary", "lane_centerline"} <= set(m.kind)
        path = shapely.LineString(clip.ego.translation_m[:, :2])
        d = shapely.distance(shapely.points(m.points_m[:, :2]), path)
        assert d.max() <= 60.0 + 0.6  # the margin, plus the path simplification tolerance
        assert np.all(m.points_m[:, 2] == 0.0)
        # Lane centre lines follow the lanes: 0, 3.5 or 7 m from the ego path.
        s = np.linspace(-60, spec.motion.path_length_m, 200_000)
        dense, _ = spec.motion.pose_at_s(s)
        for k in np.nonzero(m.kind == "lane_centerline")[0][:6]:
            p = m.points(int(k))[:, :2]
            near = np.min(np.linalg.norm(p[:, None, :] - dense[None, ::20, :], axis=2), axis=1)
            assert np.all(np.min(np.abs(near[:, None] - np.array([0.0, 3.5, 7.0])[None]), axis=1) < 0.05)
        crossings = np.nonzero(m.kind == "ped_crossing")[0]
        assert m.is_polygon[crossings].all() and not m.is_polygon[m.kind == "lane_divider"].any()


def test_can_bus_aligned_by_timestamp(nuscenes_cache: ClipStore, synth_nuscenes) -> None:  # type: ignore[no-untyped-def]
    _, specs = synth_nuscenes
    for spec in specs:
        clip = _clip(nuscenes_cache, spec)
        speed = clip.keyframes.extra["can_speed_mps"]
        if spec.has_can_bus:
            assert clip.provenance.attributes["can_bus"] == "present"
            np.testing.assert_allclose(speed, spec.motion.speed(spec.t_s(spec.sample_us)), atol=0.05)
        else:
            assert clip.provenance.attributes["can_bus"] == "missing"
            assert np.isnan(speed).all()  # never zeros
    assert not all(s.has_can_bus for s in specs)


def test_provenance(nuscenes_cache: ClipStore, synth_nuscenes) -> None:  # type: ignore[no-untyped-def]
    _, specs = synth_nuscenes
    clip = _clip(nuscenes_cache, specs[0])
    p = clip.provenance
    assert (p.source, p.source_version, p.scene_name, p.location) == ("nuscenes", "v1.0-mini", specs[0].name,
                                                                      specs[0].location)
    assert p.split == "mini_val" and "scene_token" in p.attributes


def test_box_yaw_equals_devkit_quaternion_yaw(tmp_path: Path) -> None:
    """Box yaw against golden values of nuscenes-devkit 1.2.0's own ``quaternion_yaw`` (pyquaternion 0.9.9), on
    unit and non-unit quaternions, with pitch and roll (tests/golden/make_quaternion_yaw.py, run in the devkit's
    venv, wrote tests/golden/quaternion_yaw_devkit.json). Checked through the converter (the golden quaternions
    written into a synthetic scene's sample_annotation.json: the clip's ``yaw_rad``) and through the detection
    metric's ``yaw_of`` (prediction boxes). Angles compare modulo 2 pi: yaw pi and -pi are the same heading."""
    from hipad_data.converters import nuscenes
    from hipad_data.converters.driver import run_conversion
    from hipad_data.metrics.detection import yaw_of
    from hipad_data.testing.nuscenes.generator import SynthConfig, generate

    golden = json.loads((Path(__file__).parent / "golden" / "quaternion_yaw_devkit.json").read_text())
    assert golden["versions"]["nuscenes-devkit"] == "1.2.0"
    q = np.array([c["wxyz"] for c in golden["cases"]])
    want = np.array([c["yaw_rad"] for c in golden["cases"]])

    def same_heading(got: np.ndarray) -> None:
        np.testing.assert_allclose((got - want + np.pi) % (2 * np.pi) - np.pi, 0.0, atol=1e-12)

    same_heading(yaw_of(q))
    generate(tmp_path / "data", SynthConfig(n_scenes=1, samples_per_scene=4, seed=5, tracks_per_scene=len(q)))
    ann_path = tmp_path / "data" / "v1.0-mini" / "sample_annotation.json"
    anns = json.loads(ann_path.read_text())
    assert len(anns) >= len(q)
    for a, rot in zip(anns, q, strict=False):
        a["rotation"] = rot.tolist()
    ann_path.write_text(json.dumps(anns))
    run_conversion(nuscenes.convert, nuscenes.list_units(tmp_path / "data", "v1.0-mini"), tmp_path / "cache",
                   executor="serial")
    store = ClipStore(tmp_path / "cache")
    (clip,) = [store.read(c) for c in store.clip_ids()]
    row = {str(t): i for i, t in enumerate(clip.agents.token)}
    same_heading(clip.agents.yaw_rad[[row[a["token"]] for a in anns[:len(q)]]])


def test_schema2_polygon_layers_from_the_map_expansion(tmp_path: Path) -> None:
    """drivable_area is the union of road segments and lanes (its area = the road band), each lane polygon is
    'lane:<token>' beside its lane_centerline '<token>', and the generator's one intersection segment is there."""
    from shapely.geometry import Polygon

    from hipad_data.converters.nuscenes.map_layers import prepare_map
    from hipad_data.testing.nuscenes.generator import SynthConfig
    from hipad_data.testing.nuscenes.generator import generate as gen

    root = tmp_path / "nus"
    gen(root, SynthConfig(n_scenes=1, samples_per_scene=4, seed=1, tracks_per_scene=2))
    maps = [p for p in sorted((root / "maps" / "expansion").glob("*.json"))
            if '"is_intersection":true' in p.read_text()]
    pm = prepare_map(maps[0], maps[0].stem)
    kinds = set(pm.kinds.tolist())
    assert {"drivable_area", "lane", "intersection", "lane_centerline"} <= kinds
    lane_ids = {str(i)[5:] for i, k in zip(pm.ids, pm.kinds, strict=True) if k == "lane"}
    centre_ids = {str(i) for i, k in zip(pm.ids, pm.kinds, strict=True) if k == "lane_centerline"}
    assert lane_ids == centre_ids
    lanes = [g for g, k in zip(pm.geoms, pm.kinds, strict=True) if k == "lane"]
    drivable = [g for g, k in zip(pm.geoms, pm.kinds, strict=True) if k == "drivable_area"]
    assert all(isinstance(g, Polygon) for g in drivable)
    union = drivable[0]
    for g in drivable[1:]:
        union = union.union(g)
    assert all(union.buffer(1e-6).contains(g) for g in lanes)
    assert sum(k == "intersection" for k in pm.kinds) >= 1
