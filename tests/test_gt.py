"""Multi-granularity planning GT: analytic cases, official-code fidelity, properties."""

from __future__ import annotations

import dataclasses

import numpy as np
import pyarrow.parquet as pq
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from reference_hipad_gt import official_spatial, vad_ego_future

from hipad_data.gt import GTConfig, clip_ground_truth, load_config, spatial_waypoints_arc, temporal_waypoints
from hipad_data.gt.config import SpatialSpec, TemporalSpec
from hipad_data.gt.waypoints import style_speed
from hipad_data.testing.clips import make_ego_clip

NS = 1_000_000_000


def straight(v: float, hz: float, seconds: float, yaw: float = 0.0, jitter_ns: int = 0, seed: int = 0):  # type: ignore[no-untyped-def]
    rng = np.random.default_rng(seed)
    n = int(seconds * hz) + 1
    t = (np.arange(n) * (NS / hz)).astype(np.int64)
    if jitter_ns:
        t[1:] += rng.integers(-jitter_ns, jitter_ns, n - 1)
    s = v * t * 1e-9
    xy = np.stack([s * np.cos(yaw), s * np.sin(yaw)], axis=1) + np.array([100.0, -50.0])
    return t, xy, np.full(n, yaw)


def circle(v: float, hz: float, seconds: float, radius: float = 15.0, left: bool = True):  # type: ignore[no-untyped-def]
    n = int(seconds * hz) + 1
    t = (np.arange(n) * (NS / hz)).astype(np.int64)
    ang = v * t * 1e-9 / radius * (1 if left else -1)
    xy = np.stack([radius * np.sin(ang), radius * (1 - np.cos(ang)) * (1 if left else -1)], axis=1)
    return t, xy, ang


def gt_of(t, xy, yaw, every: int, cfg: GTConfig | None = None):  # type: ignore[no-untyped-def]
    clip = make_ego_clip(t, xy, yaw, np.arange(0, len(t), every))
    return clip, clip_ground_truth(clip, cfg or GTConfig())


def test_straight_constant_speed_exact_in_both_modes() -> None:
    t, xy, yaw = straight(5.0, 10.0, 20.0, yaw=0.7)  # 0.5 m between 10 Hz poses
    for mode in ("arc", "nearest"):
        _, gt = gt_of(t, xy, yaw, 5, GTConfig(spatial_mode=mode))
        np.testing.assert_allclose(gt.points_m["spatial_2m"][0], [[2.0 * k, 0.0] for k in range(1, 7)], atol=1e-9)
        np.testing.assert_allclose(gt.points_m["spatial_5m"][0], [[5.0 * k, 0.0] for k in range(1, 7)], atol=1e-9)
        assert gt.valid["spatial_2m"][0].all() and gt.valid["spatial_5m"][0].all()
    np.testing.assert_allclose(gt.points_m["temporal_2hz"][0], [[2.5 * k, 0.0] for k in range(1, 7)], atol=1e-9)
    np.testing.assert_allclose(gt.points_m["temporal_5hz"][0], [[1.0 * k, 0.0] for k in range(1, 7)], atol=1e-9)
    assert (gt.style_label[:-1] == 2).all() and gt.style_label[-1] == 0  # no future at the end: fallback
    assert (gt.command == "straight").all()
    np.testing.assert_allclose(gt.ego_speed_mps, 5.0, atol=1e-9)


def test_circular_arc_spacing_exact() -> None:
    t, xy, yaw = circle(7.0, 1000.0, 8.0)
    _, gt = gt_of(t, xy, yaw, 500)
    for name, d in (("spatial_2m", 2.0), ("spatial_5m", 5.0)):
        p = gt.points_m[name][0]
        assert gt.valid[name][0].all()
        # In the ego frame at the start the circle's centre is (0, R): every point is on it, d / R apart in angle.
        r = np.hypot(p[:, 0], p[:, 1] - 15.0)
        np.testing.assert_allclose(r, 15.0, atol=1e-6)
        ang = np.arctan2(p[:, 0], 15.0 - p[:, 1])
        np.testing.assert_allclose(np.diff(np.concatenate([[0.0], ang])), d / 15.0, atol=1e-6)
    assert gt.command[0] == "left"
    _, right = gt_of(*circle(7.0, 100.0, 8.0, left=False), 50)
    assert right.command[0] == "right"


def test_nearest_mode_reproduces_the_reference_example() -> None:
    # hipad-gt.md: a 15 m radius turn at 7 m/s, 10 Hz poses -> radial distances 2.10 .. 12.23; at 0.3 m/s only
    # one 2 m point is valid. The future is 10 s long.
    _, gt = gt_of(*circle(7.0, 10.0, 10.0), 1000, GTConfig(spatial_mode="nearest"))
    p, ok = gt.points_m["spatial_2m"][0], gt.valid["spatial_2m"][0]
    assert ok.all()
    assert np.round(np.hypot(p[:, 0], p[:, 1]), 2).tolist() == [2.10, 4.19, 6.25, 8.29, 10.29, 12.23]
    _, slow = gt_of(*circle(0.3, 10.0, 10.0), 1000, GTConfig(spatial_mode="nearest"))
    assert slow.valid["spatial_2m"][0].sum() == 1


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 1000), v=st.floats(0.0, 12.0), radius=st.floats(8.0, 200.0))
def test_nearest_mode_equals_the_loop_reference(seed: int, v: float, radius: float) -> None:
    t, xy, yaw = circle(v, 10.0, 6.0, radius=radius, left=seed % 2 == 0)
    xy = xy + np.random.default_rng(seed).normal(0, 0.02, xy.shape)
    cfg = GTConfig(spatial_mode="nearest", as_offsets=True)
    _, gt = gt_of(t, xy, yaw, 5, cfg)
    for k in range(0, len(t), 5)[:4]:
        kf = k // 5
        c, s = np.cos(yaw[k]), np.sin(yaw[k])
        local = (xy[k + 1:] - xy[k]) @ np.array([[c, -s], [s, c]])
        for name, d in (("spatial_2m", 2.0), ("spatial_5m", 5.0)):
            offsets, mask = official_spatial([tuple(p) for p in local], d, 6)
            assert gt.valid[name][kf].astype(int).tolist() == mask
            np.testing.assert_allclose(gt.points_m[name][kf], offsets, atol=1e-9)


def test_stop_and_go_labels() -> None:
    # 10 s stopped, 10 s at 1.5 m/s, 10 s at 8 m/s, on a straight line, 20 Hz.
    t = np.arange(0, 30 * 20 + 1) * (NS // 20)
    v = np.where(t < 10 * NS, 0.0, np.where(t < 20 * NS, 1.5, 8.0))
    s = np.concatenate([[0.0], np.cumsum(v[:-1] * 0.05)])
    clip = make_ego_clip(t, np.stack([s, np.zeros_like(s)], 1), np.zeros(len(t)), np.array([40, 260, 460]))
    gt = clip_ground_truth(clip, GTConfig())
    assert gt.style_label.tolist() == [0, 1, 2]
    assert gt.style_active[0].tolist() == [True, True, False, False, False, False]
    np.testing.assert_allclose(gt.style_speed_mps[1:], [1.5 * 1.2 / 1.2001, 8.0 * 1.2 / 1.2001], rtol=1e-9)
    assert gt.style_speed_mps[0] == 0.0
    # While stopped the temporal points stay at the origin; the spatial ones follow the path driven after the
    # stop (the paper's "all future locations of the ego car"), and nothing is NaN.
    np.testing.assert_allclose(gt.points_m["temporal_5hz"][0], 0.0, atol=1e-12)
    np.testing.assert_allclose(gt.points_m["spatial_2m"][0], [[2.0 * k, 0.0] for k in range(1, 7)], atol=1e-9)
    for arr in gt.points_m.values():
        assert np.isfinite(arr).all()


def test_style_speed_official_epsilon_quirk() -> None:
    # At exactly 0.4 m/s the official epsilon makes the speed 0.39997 m/s: parking, not low speed.
    pts = np.array([[[0.08 * (k + 1), 0.0] for k in range(6)]])
    speed = style_speed(pts, np.ones((1, 6), bool), 0.2, 1e-4)
    assert speed[0] == pytest.approx(0.48 / 1.2001, abs=1e-15)  # 6 x 0.08 m / (6 x 0.2 s + 1e-4 s) = 0.39997
    assert style_speed(pts, np.ones((1, 6), bool), 0.2, 0.0)[0] == pytest.approx(0.4)
    assert style_speed(pts, np.zeros((1, 6), bool), 0.2, 1e-4)[0] == 0.0  # the official fallback


@pytest.mark.parametrize("mode", ["arc", "nearest"])
def test_stationary_ego_masks_spatial_no_nan(mode: str) -> None:
    t = np.arange(0, 201) * (NS // 20)
    clip = make_ego_clip(t, np.tile([3.0, 4.0], (201, 1)), np.full(201, 0.3), np.arange(0, 201, 10))
    gt = clip_ground_truth(clip, GTConfig(spatial_mode=mode))
    for name in ("spatial_2m", "spatial_5m"):
        assert not gt.valid[name].any()
    for arr in (*gt.points_m.values(), gt.style_speed_mps, gt.ego_speed_mps):
        assert np.isfinite(arr).all()
    np.testing.assert_allclose(gt.points_m["temporal_2hz"][:5], 0.0, atol=1e-12)
    assert (gt.style_label == 0).all()


def test_end_of_clip_masks() -> None:
    t, xy, yaw = straight(4.0, 20.0, 10.0)
    _, gt = gt_of(t, xy, yaw, 10)
    ok = gt.valid["temporal_2hz"]
    # Keyframe k at k * 0.5 s: the point at +0.5 j s is valid while k * 0.5 + 0.5 j <= 10.
    for k in range(len(ok)):
        assert ok[k].tolist() == [k * 0.5 + 0.5 * (j + 1) <= 10.0 + 1e-9 for j in range(6)]
    assert gt.valid["spatial_5m"][-1].sum() == 0 and gt.valid["spatial_5m"][0].all()
    assert (gt.points_m["temporal_2hz"][~ok] == 0.0).all()


def test_jittered_timestamps_interpolate_exactly() -> None:
    t, xy, yaw = straight(6.0, 20.0, 12.0, yaw=-1.1, jitter_ns=8_000_000, seed=2)
    _, gt = gt_of(t, xy, yaw, 10)
    for k in range(len(gt.token)):
        want = 6.0 * ((gt.timestamp_ns[k] + np.arange(1, 7) * NS // 5) - gt.timestamp_ns[k]) * 1e-9
        ok = gt.valid["temporal_5hz"][k]
        np.testing.assert_allclose(gt.points_m["temporal_5hz"][k][ok, 0], want[ok], atol=1e-9)
        np.testing.assert_allclose(gt.points_m["temporal_5hz"][k][:, 1], 0.0, atol=1e-9)


def test_gap_in_the_track_invalidates_later_points() -> None:
    t, xy, _yaw = straight(4.0, 20.0, 10.0)
    keep = (t < 2 * NS) | (t > 3.5 * NS)  # a 1.5 s hole
    _pts, ok = temporal_waypoints(t[keep], xy[keep], np.array([int(1.2 * NS)]), np.arange(1, 7) * 0.5, 1.0)
    assert ok[0].tolist() == [True, False, False, False, False, False]
    assert temporal_waypoints(t[keep], xy[keep], np.array([int(1.2 * NS)]), np.arange(1, 7) * 0.5, 2.0)[1].all()


def _se2(xy: np.ndarray, yaw: np.ndarray, ang: float, shift: tuple[float, float]):  # type: ignore[no-untyped-def]
    r = np.array([[np.cos(ang), -np.sin(ang)], [np.sin(ang), np.cos(ang)]])
    return xy @ r.T + np.array(shift), yaw + ang


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 10_000), ang=st.floats(-np.pi, np.pi), dx=st.floats(-1e4, 1e4),
       dy=st.floats(-1e4, 1e4))
def test_rigid_transform_invariance(seed: int, ang: float, dx: float, dy: float) -> None:
    rng = np.random.default_rng(seed)
    n = 300
    t = np.cumsum(rng.integers(40_000_000, 60_000_000, n)).astype(np.int64)
    yaw = np.cumsum(rng.normal(0, 0.02, n))
    speed = np.clip(rng.normal(5, 3, n), 0, None)
    dt = np.diff(t, prepend=t[0]) * 1e-9
    xy = np.cumsum(np.stack([speed * np.cos(yaw) * dt, speed * np.sin(yaw) * dt], 1), axis=0)
    a = clip_ground_truth(make_ego_clip(t, xy, yaw, np.arange(0, n, 10)), GTConfig())
    xy2, yaw2 = _se2(xy, yaw, ang, (dx, dy))
    b = clip_ground_truth(make_ego_clip(t, xy2, yaw2, np.arange(0, n, 10)), GTConfig())
    for name in a.points_m:
        np.testing.assert_array_equal(a.valid[name], b.valid[name])
        np.testing.assert_allclose(a.points_m[name], b.points_m[name], atol=1e-6)
    np.testing.assert_array_equal(a.style_label, b.style_label)


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 10_000), spacing=st.floats(0.5, 6.0))
def test_arc_points_never_go_back(seed: int, spacing: float) -> None:
    """Random drives with stops and reversals: valid points form a prefix, are finite, distinct, advance."""
    rng = np.random.default_rng(seed)
    n = 400
    t = (np.arange(n) * 50_000_000).astype(np.int64)
    yaw = np.cumsum(rng.normal(0, 0.05, n))
    speed = rng.choice([0.0, 0.0, 2.0, 8.0, -1.5], n)  # stopped, moving, reversing
    speed = np.repeat(speed[::20], 20)[:n]
    xy = np.cumsum(np.stack([speed * np.cos(yaw), speed * np.sin(yaw)], 1) * 0.05, axis=0)
    pts, ok = spatial_waypoints_arc(t, xy, yaw, t[::25], spacing, 8, 1.0)
    assert np.isfinite(pts).all()
    assert (np.logical_and.accumulate(ok, axis=1) == ok).all()
    for k in range(len(ok)):
        p = pts[k][ok[k]]
        if len(p) > 1:
            steps = np.linalg.norm(np.diff(p, axis=0), axis=1)
            assert (steps > 1e-9).all() and (steps <= spacing + 1e-9).all()


def test_sparsedrive_preset_equals_the_converter_reference(nuscenes_cache) -> None:  # type: ignore[no-untyped-def]
    cfg = load_config(None, preset="vad", as_offsets=True)
    for clip_id in nuscenes_cache.clip_ids()[:3]:
        clip = nuscenes_cache.read(clip_id)
        gt = clip_ground_truth(clip, cfg)
        from hipad_data.geometry import matrix_from_pose

        world_lidar = [matrix_from_pose(clip.keyframes.ego_translation_m[k], clip.keyframes.ego_rotation_wxyz[k])
                       @ clip.ego_from_lidar for k in range(clip.n_frames)]
        for k in range(clip.n_frames):
            offsets, mask = vad_ego_future(world_lidar, k)
            np.testing.assert_allclose(gt.points_m["temporal_2hz"][k], offsets, atol=1e-9)
            assert gt.valid["temporal_2hz"][k].tolist() == mask.astype(bool).tolist()
            final = np.cumsum(offsets, axis=0)[-1]
            want = "right" if final[0] >= 2 else "left" if final[0] <= -2 else "straight"
            assert gt.command[k] == want


def test_lidar_frame_tracks_the_lidar_origin() -> None:
    """A 15 m radius left turn at 7 m/s, poses at 20 Hz, keyframes every 0.5 s (on poses, so no interpolation
    error). The LIDAR_TOP origin sits 0.94 m ahead of the ego origin (nuScenes' mounting, axes x right, y
    forward), so it runs on a circle of radius hypot(15, 0.94) and its displacements differ from the ego's.
    Analytic: heading phi(t) = 7 t / 15; ego p(t) = (15 sin phi, 15 (1 - cos phi)); lidar l(t) = p(t) + 0.94
    (cos phi, sin phi). In the frame of the keyframe at t0: e = R(-phi0) (x(t) - p(t0)) (forward, left); the ego
    GT is e of p(t), the lidar GT (-e_left, e_forward - 0.94) of l(t)."""
    t, xy, yaw = circle(7.0, 20.0, 8.0)
    clip = make_ego_clip(t, xy, yaw, np.arange(0, len(t), 10))
    ego = clip_ground_truth(clip, GTConfig())
    lidar = clip_ground_truth(clip, GTConfig(frame="lidar"))
    for k in range(6):
        t0 = 0.5 * k
        phi0 = 7.0 * t0 / 15.0
        ts = t0 + 0.5 * np.arange(1, 7)
        phi = 7.0 * ts / 15.0
        p = np.stack([15 * np.sin(phi), 15 * (1 - np.cos(phi))], 1)
        p0 = np.array([15 * np.sin(phi0), 15 * (1 - np.cos(phi0))])
        lid = p + 0.94 * np.stack([np.cos(phi), np.sin(phi)], 1)
        c, s = np.cos(phi0), np.sin(phi0)

        rot = np.array([[c, s], [-s, c]])  # R(-phi0)
        e = (lid - p0) @ rot.T
        np.testing.assert_allclose(ego.points_m["temporal_2hz"][k], (p - p0) @ rot.T, atol=1e-9)
        np.testing.assert_allclose(lidar.points_m["temporal_2hz"][k], np.stack([-e[:, 1], e[:, 0] - 0.94], 1),
                                   atol=1e-9)
        assert ego.valid["temporal_2hz"][k].all() and lidar.valid["temporal_2hz"][k].all()


def _scripted(**kw):  # type: ignore[no-untyped-def]
    from hipad_data.testing.clips import make_scripted_clip

    return make_scripted_clip(**kw)


def test_preset_takes_its_points_by_time_at_10hz() -> None:
    """6 m/s for 4 s, keyframes at 10 Hz: the preset's points are 0.5 s apart (every 5th frame, as HiP-AD's own
    Bench2Drive GT), so the 3 s point is 18 m ahead; by index (the next 6 keyframes) it was 3.6 m. In LIDAR_TOP
    axes (x right, y forward) on this straight line: (0, 3 (j + 1)). The keyframe at 3 s has 3.5 s and 4 s in the
    clip; after that the last point (0, 6) repeats with mask 0, as the converters do at the scene's end."""
    cfg = load_config(None, preset="sparsedrive")
    gt = clip_ground_truth(_scripted(keyframe_hz=10.0, speed_mps=6.0), cfg)
    want = np.array([[0.0, 3.0 * (j + 1)] for j in range(6)])
    np.testing.assert_allclose(gt.points_m["temporal_2hz"][0], want, atol=1e-9)
    assert gt.valid["temporal_2hz"][0].all()
    np.testing.assert_allclose(gt.points_m["temporal_2hz"][30], [[0, 3], [0, 6], [0, 6], [0, 6], [0, 6], [0, 6]],
                               atol=1e-9)
    assert gt.valid["temporal_2hz"][30].tolist() == [True, True, False, False, False, False]
    offsets = clip_ground_truth(_scripted(keyframe_hz=10.0, speed_mps=6.0), load_config(
        None, preset="vad", as_offsets=True)).points_m["temporal_2hz"]
    np.testing.assert_allclose(offsets[0], [[0.0, 3.0]] * 6, atol=1e-9)


def test_preset_interpolates_a_missing_keyframe() -> None:
    """2 Hz keyframes without the one at 1.5 s: step 2 of the first keyframe has no keyframe within the tolerance
    and takes the LIDAR_TOP origin interpolated on the 20 Hz ego track, (0, 4 x 1.5) = (0, 6); the others are
    keyframes. The last keyframe (4 s) has no valid point: the current origin (0, 0) repeats."""
    gt = clip_ground_truth(_scripted(drop_keyframes_s=(1.5,)), load_config(None, preset="sparsedrive"))
    np.testing.assert_allclose(gt.points_m["temporal_2hz"][0], [[0.0, 2.0 * (j + 1)] for j in range(6)], atol=1e-9)
    assert gt.valid["temporal_2hz"][0].all()
    assert not gt.valid["temporal_2hz"][-1].any()
    np.testing.assert_allclose(gt.points_m["temporal_2hz"][-1], 0.0, atol=1e-9)


@pytest.mark.parametrize(("v0", "accel"), [(0.0, 1.5), (10.0, -2.0)])
def test_ego_accel_is_the_signed_longitudinal_acceleration(v0: float, accel: float) -> None:
    """s(t) = v0 t + a t^2 / 2 along a line at 0.9 rad: centred differences of a quadratic are exact away from
    the track's ends, so at interior keyframes ego_accel_mps2 = a (sign included) and ego_speed_mps = v0 + a t."""
    t = np.arange(0, 81) * (NS // 20)
    ts = t * 1e-9
    s = v0 * ts + 0.5 * accel * ts**2
    xy = np.stack([s * np.cos(0.9), s * np.sin(0.9)], 1)
    kf = np.arange(10, 71, 10)
    gt = clip_ground_truth(make_ego_clip(t, xy, np.full(len(t), 0.9), kf), GTConfig())
    np.testing.assert_allclose(gt.ego_accel_mps2, accel, atol=1e-6)
    np.testing.assert_allclose(gt.ego_speed_mps, v0 + accel * ts[kf], atol=1e-6)


def test_agent_futures_follow_linear_tracks(nuscenes_cache, synth_nuscenes) -> None:  # type: ignore[no-untyped-def]
    """Boxes move linearly in time, so a future interpolated by timestamp equals the analytic position."""
    from hipad_data.geometry import invert_rigid, matrix_from_pose

    _, specs = synth_nuscenes
    spec = specs[0]
    clip = nuscenes_cache.read(f"nuscenes-{spec.name}")
    f = clip_ground_truth(clip, GTConfig()).agents
    a = clip.agents
    by_start = {tuple(np.round(tr.position(spec.t_s(spec.sample_us[tr.samples[0]])), 6)): tr for tr in spec.tracks}
    checked = invalid = 0
    for track_id in np.unique(a.track_id):
        rows = np.nonzero(a.track_id == track_id)[0]
        tr = by_start[tuple(np.round(a.center_m[rows[0]], 6))]
        obs_us = spec.sample_us[tr.samples]
        for r in rows:
            k = int(a.frame_index[r])
            inv = invert_rigid(matrix_from_pose(clip.keyframes.ego_translation_m[k],
                                                clip.keyframes.ego_rotation_wxyz[k]))
            for j in range(12):
                q_us = spec.sample_us[k] + 500_000 * (j + 1)
                before, after = obs_us[obs_us <= q_us], obs_us[obs_us >= q_us]
                # valid inside the observed span when the observations around q are at most 1 s apart
                expect = bool(len(before) and len(after) and after[0] - before[-1] <= 1_000_000)
                assert bool(f["valid"][r, j]) == expect, (tr.role, k, j)
                if expect:
                    want = inv[:3, :3] @ tr.position(spec.t_s(np.array([q_us])))[0] + inv[:3, 3]
                    np.testing.assert_allclose(f["future_m"][r, j], want[:2], atol=1e-6)
                    checked += 1
                else:
                    invalid += 1
    assert checked > 1000 and invalid > 100


def test_config_toml(tmp_path) -> None:  # type: ignore[no-untyped-def]
    p = tmp_path / "gt.toml"
    p.write_text('spatial_mode = "nearest"\nmax_gap_s = 0.3\nstyle_source = "temporal_10hz"\n'
                 '[[temporal]]\nname = "temporal_2hz"\nhz = 2.0\nn = 8\n'
                 '[[temporal]]\nname = "temporal_10hz"\nhz = 10.0\nn = 10\n[[spatial]]\nname = "spatial_1m"\n'
                 'spacing_m = 1.0\nn = 4\n')
    cfg = load_config(p)
    assert cfg.spatial_mode == "nearest" and cfg.temporal[1] == TemporalSpec("temporal_10hz", 10.0, 10)
    assert cfg.spatial == (SpatialSpec("spatial_1m", 1.0, 4),)
    # 5 m/s for 10 s, poses every 0.25 m (20 Hz), keyframes every 0.5 s (t_k = 0.5 k, k < 20).
    t, xy, yaw = straight(5.0, 20.0, 10.0)
    gt = clip_ground_truth(make_ego_clip(t, xy, yaw, np.arange(0, 200, 10)), cfg)
    for name, n, dt in (("temporal_10hz", 10, 0.1), ("temporal_2hz", 8, 0.5)):
        ok = gt.valid[name]
        for k in range(20):  # point j at 5 (j + 1) dt m, valid while 0.5 k + (j + 1) dt <= 10 s
            assert ok[k].tolist() == [0.5 * k + (j + 1) * dt <= 10.0 + 1e-9 for j in range(n)], (name, k)
            np.testing.assert_allclose(gt.points_m[name][k][ok[k]], [[5.0 * (j + 1) * dt, 0.0] for j in range(n)
                                                                  if ok[k][j]], atol=1e-9)
    # nearest mode, 1 m apart: poses lie on every 0.25 m, so each point is exact while the future reaches it; at
    # 9.5 s (2.5 m of future) 3 m and 4 m are 0.5 / 1.5 m from the last pose: over 0.25 x 1 m, rejected.
    np.testing.assert_allclose(gt.points_m["spatial_1m"][0], [[1.0, 0], [2.0, 0], [3.0, 0], [4.0, 0]], atol=1e-9)
    assert gt.valid["spatial_1m"][:19].all() and gt.valid["spatial_1m"][19].tolist() == [True, True, False, False]
    bad = tmp_path / "bad.toml"
    bad.write_text("spatial_modes = 'arc'\n")
    with pytest.raises(ValueError, match="unknown key"):
        load_config(bad)


def test_gen_gt_cli_writes_parquet_with_metadata(nuscenes_cache, tmp_path) -> None:  # type: ignore[no-untyped-def]
    from typer.testing import CliRunner

    from hipad_data.cli.data_app import app

    out = tmp_path / "GT.parquet"
    r = CliRunner().invoke(app, ["gen-gt", "--cache", str(nuscenes_cache.root), "--out", str(out), "--workers", "2"])
    assert r.exit_code == 0, r.output
    table = pq.read_table(out)
    assert table.column_names[:4] == ["clip_id", "frame_index", "token", "timestamp_ns"]
    for name in ("temporal_2hz", "temporal_5hz", "spatial_2m", "spatial_5m"):
        assert name in table.column_names and f"{name}_valid" in table.column_names
    assert {"style_label", "style_speed_mps", "command", "ego_speed_mps"} <= set(table.column_names)
    assert table.num_rows == sum(nuscenes_cache.read(c).n_frames for c in nuscenes_cache.clip_ids())
    meta = table.schema.metadata
    assert dataclasses.asdict(GTConfig()).keys() <= __import__("json").loads(meta[b"hipad.gt_config"]).keys()
    assert meta[b"hipad.gt_version"]
    agents = pq.read_table(tmp_path / "GT.agents.parquet")
    assert {"track_id", "future", "future_valid"} <= set(agents.column_names)
