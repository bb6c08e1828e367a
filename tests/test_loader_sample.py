"""build_sample: exact projection (independent loop reference, staggered camera timestamps), the rendered boxes
under random resize / crop / flip, BEV augmentation consistency, filters, map vectors, GT from a file."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from loader_fixtures import box_corners_ego, nuscenes_with_images, pose_loop

from hipad_data.cache import ClipStore
from hipad_data.categories import UNIFIED_CATEGORIES
from hipad_data.clip import Clip
from hipad_data.gt import GTConfig, generate_gt
from hipad_data.loader import GTFile, LoaderConfig, build_sample, compute_clip_gt
from hipad_data.loader.augment import draw_image_aug, sample_rng
from hipad_data.loader.vector_map import clip_polyline, resample_polyline

pytest.importorskip("cv2")
ALL_CLASSES = tuple(sorted(UNIFIED_CATEGORIES))


@pytest.fixture(scope="module")
def data(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, ClipStore, list[Clip]]:
    root, store = nuscenes_with_images(tmp_path_factory.mktemp("loader-nus"))
    return root, store, [store.read(c) for c in store.clip_ids()]


def _no_aug(root: Path, **kw: object) -> LoaderConfig:
    return LoaderConfig(image_root=str(root), final_wh=(1600, 900), test_resize=1.0, test_crop=(0, 0, 1600, 900),
                        **kw)  # type: ignore[arg-type]


def test_camera_timestamps_are_staggered(data: tuple[Path, ClipStore, list[Clip]]) -> None:
    _, _, clips = data
    rig, kf = clips[0].cameras, clips[0].keyframes
    offsets = rig.image_timestamp_ns - kf.timestamp_ns[:, None]
    assert (np.abs(offsets) > 5_000_000).all()  # every image at least 5 ms from its keyframe
    assert len(np.unique(offsets[0])) == rig.n_cameras
    # ... and the ego moved in between: the pose at the image time differs from the keyframe's.
    assert np.abs(rig.image_ego_translation_m - kf.ego_translation_m[:, None]).max() > 0.05


def test_image_from_ego_equals_loop_reference(data: tuple[Path, ClipStore, list[Clip]]) -> None:
    root, _, clips = data
    for clip in clips:
        for k in (0, 3, clip.n_frames - 1):
            s = build_sample(clip, k, None, _no_aug(root, load_images=False))
            kf, rig = clip.keyframes, clip.cameras
            world_from_kf = pose_loop(kf.ego_translation_m[k], kf.ego_rotation_wxyz[k])
            for c in range(rig.n_cameras):
                world_from_img_ego = pose_loop(rig.image_ego_translation_m[k, c], rig.image_ego_rotation_wxyz[k, c])
                cam = rig.ego_from_camera[c]
                # mmdet3d lidar2img: viewpad(K) @ cam_from_ego(image time) @ ego(image)_from_world @ world_from_kf
                r, t = cam[:3, :3], cam[:3, 3]
                cam_from_ego = np.eye(4)
                cam_from_ego[:3, :3] = r.T
                cam_from_ego[:3, 3] = -r.T @ t
                rw, tw = world_from_img_ego[:3, :3], world_from_img_ego[:3, 3]
                ego_from_world = np.eye(4)
                ego_from_world[:3, :3] = rw.T
                ego_from_world[:3, 3] = -rw.T @ tw
                viewpad = np.eye(4)
                viewpad[:3, :3] = rig.intrinsics[c]
                ref = viewpad @ cam_from_ego @ ego_from_world @ world_from_kf
                np.testing.assert_allclose(s["image_from_ego"][c], ref, rtol=0, atol=1e-9)
                np.testing.assert_allclose(s["camera_from_ego"][c], cam_from_ego @ ego_from_world @ world_from_kf,
                                           rtol=0, atol=1e-12)
            np.testing.assert_array_equal(s["image_aug"], np.tile(np.eye(3), (rig.n_cameras, 1, 1)))


def test_test_time_augmentation_matrix(data: tuple[Path, ClipStore, list[Clip]]) -> None:
    """HiP-AD test: resize 0.40, crop (0, 8, 640, 360): image_aug = [[0.4, 0, 0], [0, 0.4, -8]]; the exact mode
    adds the pixel-centre terms 0.5 r - 0.5."""
    root, _, clips = data
    s = build_sample(clips[0], 2, None, LoaderConfig(image_root=str(root)))
    np.testing.assert_allclose(s["image_aug"][0], [[0.4, 0, 0], [0, 0.4, -8], [0, 0, 1]], atol=1e-15)
    assert s["images"].shape == (6, 3, 352, 640) and s["images"].dtype == np.uint8
    e = build_sample(clips[0], 2, None, LoaderConfig(image_root=str(root), aug_matrix="exact", load_images=False))
    np.testing.assert_allclose(e["image_aug"][0], [[0.4, 0, -0.3], [0, 0.4, -8.3], [0, 0, 1]], atol=1e-12)
    np.testing.assert_allclose(e["intrinsics"], e["image_aug"] @ clips[0].cameras.intrinsics, atol=1e-9)


def _expected_pixels(uv: np.ndarray, r: float, crop: tuple[int, int, int, int], flip: bool,
                     rotate_deg: float = 0.0) -> np.ndarray:
    """Where a full-resolution pixel lands after OpenCV-style resize to int(1600 r) x int(900 r), crop, flip and
    a counter-clockwise (on screen) rotation about the crop's centre pixel, computed independently of the loader."""
    sx, sy = int(1600 * r) / 1600, int(900 * r) / 900
    u = (uv[..., 0] + 0.5) * sx - 0.5 - crop[0]
    v = (uv[..., 1] + 0.5) * sy - 0.5 - crop[1]
    cw, ch = crop[2] - crop[0], crop[3] - crop[1]
    if flip:
        u = cw - 1 - u
    if rotate_deg:
        a = math.radians(rotate_deg)
        du, dv = u - (cw - 1) / 2, v - (ch - 1) / 2
        # v points down: counter-clockwise on screen moves a point right of centre up
        u = (cw - 1) / 2 + math.cos(a) * du + math.sin(a) * dv
        v = (ch - 1) / 2 - math.sin(a) * du + math.cos(a) * dv
    return np.stack([u, v], axis=-1)


@pytest.mark.parametrize("mode, tol_px, rot", [("exact", 0.2, 0.0), ("sparsedrive", 1.5, 0.0), ("exact", 0.2, 5.4)],
                         ids=["exact", "sparsedrive", "exact-rotated"])
def test_rendered_box_corners_within_1px_under_random_augmentation(data: tuple[Path, ClipStore, list[Clip]],
                                                                   mode: str, tol_px: float, rot: float) -> None:
    """Every box the renderer drew whole: its corners, projected with image_from_ego from the loader's gt_boxes,
    land where the renderer drew them (mapped through the drawn resize / crop / flip) -- within 0.2 px in the
    exact mode; SparseDrive's own matrix is off by up to ~1.3 px (its quirk), bounded here."""
    root, _, clips = data
    truth = json.loads((root / "synth_render_truth.json").read_text())
    cfg = LoaderConfig(image_root=str(root), train=True, flip=True, aug_matrix=mode, class_names=ALL_CLASSES,
                       min_points=0, box_range_m=1000.0, load_images=False, seed=11, rotate_deg_range=(-rot, rot))
    checked, flips = 0, 0
    for clip in clips:
        for k in range(0, clip.n_frames, 2):
            key = k + 100 * clips.index(clip)
            s = build_sample(clip, k, None, cfg, sample_key=key)
            # the draws the loader made (the same generator, in camera order); the pixels they imply are computed
            # independently below
            rng = sample_rng(cfg.seed, 0, 0, key)
            augs = [draw_image_aug(cfg, 1600, 900, rng) for _ in range(clip.cameras.n_cameras)]
            corners = box_corners_ego(s["gt_boxes"])
            hom = np.concatenate([corners, np.ones((*corners.shape[:2], 1))], axis=-1)
            for c in range(clip.cameras.n_cameras):
                drawn = [np.array(b) for b in truth[str(clip.cameras.image_path[k, c])]]
                if not drawn:
                    continue
                p = hom @ s["image_from_ego"][c].T
                uv = p[..., :2] / p[..., 2:3]
                aug = augs[c]
                flips += aug.flip
                r, crop, flip = aug.resize, aug.crop, aug.flip
                for box in drawn:
                    want = _expected_pixels(box, r, crop, flip, aug.rotate_deg)
                    err = np.abs(uv - want[None]).max(axis=(1, 2))
                    assert err.min() < tol_px, (clip.clip_id, k, c, err.min())
                    checked += 1
    assert checked >= 20 and flips > 0


def test_augmented_image_matches_naive_pipeline(data: tuple[Path, ClipStore, list[Clip]]) -> None:
    """The reduced decode + one warp gives the image a full decode + cv2.resize + crop + flip gives, aligned to
    the pixel: shifting the naive image by one pixel makes the difference larger."""
    import cv2

    root, _, clips = data
    clip = clips[0]
    cfg = LoaderConfig(image_root=str(root), train=True, flip=True, channel_order="bgr", seed=3)
    s = build_sample(clip, 1, None, cfg)
    rng = sample_rng(cfg.seed, 0, 0, 1)
    augs = [draw_image_aug(cfg, 1600, 900, rng) for _ in range(clip.cameras.n_cameras)]
    for c in range(3):
        r, (x0, y0, _, _), flip = augs[c].resize, augs[c].crop, augs[c].flip
        full = cv2.imread(str(root / str(clip.cameras.image_path[1, c])))
        naive = cv2.resize(full, (int(1600 * r), int(900 * r)), interpolation=cv2.INTER_AREA)
        naive = naive[y0:y0 + 352, x0:x0 + 640]
        if flip:
            naive = naive[:, ::-1]
        ours = s["images"][c].transpose(1, 2, 0).astype(np.float64)
        diff = np.abs(ours - naive).mean()
        shifted = np.abs(ours[:, 1:] - naive[:, :-1]).mean()
        assert diff < 4.0 and diff < shifted, (diff, shifted)


def test_bev_augmentation_is_consistent(data: tuple[Path, ClipStore, list[Clip]]) -> None:
    root, _, clips = data
    clip = clips[1]
    base = dict(image_root=str(root), load_images=False, train=True, class_names=ALL_CLASSES, min_points=0,
                box_range_m=1000.0, map_range_m=(-30.0, -15.0, 30.0, 15.0))
    plain = build_sample(clip, 4, None, LoaderConfig(**base), prev_frame_index=3)  # type: ignore[arg-type]
    rot = build_sample(clip, 4, None, LoaderConfig(**base, bev_rot_deg_range=(20.0, 40.0),  # type: ignore[arg-type]
                                                   bev_scale_range=(0.9, 1.1)), prev_frame_index=3)
    # the angle and scale the loader drew, read off ego_from_prev_ego's change would be circular: recover from a box
    assert len(plain["gt_boxes"]) >= 3
    d_yaw = float(rot["gt_boxes"][0, 6] - plain["gt_boxes"][0, 6])
    scale = float(rot["gt_boxes"][0, 3] / plain["gt_boxes"][0, 3])
    c, s_ = math.cos(d_yaw), math.sin(d_yaw)
    rmat = scale * np.array([[c, -s_], [s_, c]])

    def rotated(xy: np.ndarray) -> np.ndarray:
        return np.asarray(xy @ rmat.T)

    assert 20 <= math.degrees(d_yaw) % 360 <= 40 and 0.9 <= scale <= 1.1
    b0, b1 = plain["gt_boxes"].astype(np.float64), rot["gt_boxes"].astype(np.float64)
    np.testing.assert_allclose(b1[:, :2], rotated(b0[:, :2]), atol=1e-4)
    np.testing.assert_allclose(b1[:, 2], b0[:, 2] * scale, atol=1e-4)
    np.testing.assert_allclose(b1[:, 3:6], b0[:, 3:6] * scale, atol=1e-4)
    np.testing.assert_allclose(np.cos(b1[:, 6] - b0[:, 6]), np.cos(d_yaw), atol=1e-5)
    np.testing.assert_allclose(b1[:, 7:9], rotated(b0[:, 7:9]), atol=1e-4)
    np.testing.assert_allclose(rot["gt_agent_future"], rotated(plain["gt_agent_future"]), atol=1e-4)
    np.testing.assert_allclose(rot["gt_map_points"], rotated(plain["gt_map_points"]), atol=1e-4)
    for name in ("temporal_2hz", "spatial_5m"):
        np.testing.assert_allclose(rot[f"plan_{name}"], rotated(plain[f"plan_{name}"]), atol=1e-4)
    # image_from_ego projects the augmented boxes to the same pixels as the plain ones
    for a, b in ((plain, b0), (rot, b1)):
        a["_px"] = _project(a["image_from_ego"], box_corners_ego(b))
    np.testing.assert_allclose(rot["_px"], plain["_px"], rtol=1e-5, atol=1e-3)  # float32 boxes
    # ego_from_prev_ego is conjugated: a point fixed in the world maps consistently
    p_prev = np.array([5.0, 2.0, 0.0, 1.0])
    aug = np.eye(4)
    aug[:2, :2] = rmat
    aug[2, 2] = scale
    np.testing.assert_allclose(rot["ego_from_prev_ego"] @ (aug @ p_prev), aug @ (plain["ego_from_prev_ego"] @ p_prev),
                               atol=1e-5)  # the angle and scale were read off float32 boxes


def _project(image_from_ego: np.ndarray, corners: np.ndarray) -> np.ndarray:
    hom = np.concatenate([corners, np.ones((*corners.shape[:2], 1))], axis=-1)
    p = np.einsum("cij,nkj->cnki", image_from_ego, hom)
    return p[..., :2] / p[..., 2:3]


def test_box_filters_and_labels(data: tuple[Path, ClipStore, list[Clip]]) -> None:
    _root, _, clips = data
    clip = clips[0]
    k = 2
    sl = clip.agents_at(k)
    everything = build_sample(clip, k, None, LoaderConfig(class_names=ALL_CLASSES, min_points=0, box_range_m=1e4,
                                                          load_images=False))
    assert len(everything["gt_boxes"]) == sl.stop - sl.start
    cfg = LoaderConfig(load_images=False, box_range_m=20.0)
    s = build_sample(clip, k, None, cfg)
    cats = clip.agents.category[sl]
    pts = clip.agents.num_lidar_pts[sl] + clip.agents.num_radar_pts[sl]
    centre = everything["gt_boxes"][:, :2]
    want = np.isin(cats, cfg.classes) & (pts > 0) & (np.hypot(centre[:, 0], centre[:, 1]) <= 20.0)
    assert len(s["gt_boxes"]) == int(want.sum())
    np.testing.assert_array_equal(s["gt_labels"], [cfg.classes.index(str(c)) for c in cats[want]])
    np.testing.assert_array_equal(s["gt_track_ids"], everything["gt_track_ids"][want])
    # track ids are stable: the same track gets the same id in another keyframe
    later = build_sample(clip, k + 1, None, LoaderConfig(class_names=ALL_CLASSES, min_points=0, box_range_m=1e4,
                                                         load_images=False))
    sl2 = clip.agents_at(k + 1)
    by_track = dict(zip(clip.agents.track_id[sl2], later["gt_track_ids"], strict=True))
    for tid, code in zip(clip.agents.track_id[sl], everything["gt_track_ids"], strict=True):
        if tid in by_track:
            assert by_track[tid] == code
    # a rectangle range
    rect = build_sample(clip, k, None, LoaderConfig(class_names=ALL_CLASSES, min_points=0,
                                                    box_range_m=(0.0, -5.0, 40.0, 5.0), load_images=False))
    inside = (centre[:, 0] >= 0) & (centre[:, 0] <= 40) & (np.abs(centre[:, 1]) <= 5)
    assert len(rect["gt_boxes"]) == int(inside.sum())


def test_agent_future_is_relative_to_current_centre(data: tuple[Path, ClipStore, list[Clip]]) -> None:
    _, _, clips = data
    clip = clips[0]
    cfg = LoaderConfig(class_names=ALL_CLASSES, min_points=0, box_range_m=1e4, load_images=False)
    a, b = build_sample(clip, 2, None, cfg), build_sample(clip, 3, None, cfg)
    ids_b = {int(t): i for i, t in enumerate(b["gt_track_ids"])}
    n = 0
    for i, t in enumerate(a["gt_track_ids"]):
        if int(t) in ids_b and a["gt_agent_future_valid"][i, 0]:
            # box at k+1 (0.5 s later), moved into frame k's ego frame, minus the box at k
            j = ids_b[int(t)]
            p = np.append(b["gt_boxes"][j, :3].astype(np.float64), 1.0)
            kf = clip.keyframes
            wk = pose_loop(kf.ego_translation_m[2], kf.ego_rotation_wxyz[2])
            wk1 = pose_loop(kf.ego_translation_m[3], kf.ego_rotation_wxyz[3])
            in_k = np.linalg.inv(wk) @ wk1 @ p
            # the future is at exactly +0.5 s, the next keyframe about then (nuScenes keyframe times jitter)
            np.testing.assert_allclose(a["gt_agent_future"][i, 0], in_k[:2] - a["gt_boxes"][i, :2], atol=1e-2)
            n += 1
    assert n >= 3
    assert (a["gt_agent_future"][~a["gt_agent_future_valid"]] == 0).all()


def test_map_vectors_clip_and_resample() -> None:
    line = np.array([[-50.0, 0.0], [0.0, 0.0], [0.0, 50.0]])
    (piece,) = clip_polyline(line, (-30.0, -15.0, 30.0, 15.0))
    np.testing.assert_allclose(piece, [[-30, 0], [0, 0], [0, 15]])
    r = resample_polyline(piece, 5)
    np.testing.assert_allclose(r, [[-30, 0], [-18.75, 0], [-7.5, 0], [0, 3.75], [0, 15]])
    # leaving and re-entering gives two pieces
    zig = np.array([[-20.0, 0.0], [0.0, 20.0], [20.0, 0.0]])
    pieces = clip_polyline(zig, (-30.0, -15.0, 30.0, 15.0))
    assert len(pieces) == 2
    np.testing.assert_allclose(pieces[0][-1], [-5, 15])
    np.testing.assert_allclose(pieces[1][0], [5, 15])


def test_sample_map_keys(data: tuple[Path, ClipStore, list[Clip]]) -> None:
    _, _, clips = data
    s = build_sample(clips[0], 0, None, LoaderConfig(load_images=False))
    pts, labels = s["gt_map_points"], s["gt_map_labels"]
    assert pts.shape[1:] == (20, 2) and len(labels) == len(pts) > 0
    assert (np.abs(pts[..., 0]) <= 30 + 1e-4).all() and (np.abs(pts[..., 1]) <= 15 + 1e-4).all()
    assert set(labels.tolist()) <= {0, 1, 2} and 0 in labels
    closed = pts[labels == 1]
    if len(closed):
        np.testing.assert_allclose(closed[:, 0], closed[:, -1], atol=1e-4)


def test_planning_command_and_temporal_keys(data: tuple[Path, ClipStore, list[Clip]]) -> None:
    _, _, clips = data
    clip = clips[0]
    gt = compute_clip_gt(clip)
    s = build_sample(clip, 3, gt, LoaderConfig(load_images=False), prev_frame_index=2)
    for name in ("temporal_2hz", "temporal_5hz", "spatial_2m", "spatial_5m"):
        np.testing.assert_allclose(s[f"plan_{name}"], np.where(gt.valid[name][3][:, None], gt.points[name][3], 0),
                                   atol=1e-5)
    assert s["command"].sum() == 1 and s["command"].shape == (3,)
    assert ("left", "right", "straight")[int(np.argmax(s["command"]))] == gt.command[3]
    assert "target_point" not in s
    assert not s["is_first"] and s["dt_s"] == pytest.approx(0.5, abs=0.01)
    kf = clip.keyframes
    want = np.linalg.inv(pose_loop(kf.ego_translation_m[3], kf.ego_rotation_wxyz[3])) @ pose_loop(
        kf.ego_translation_m[2], kf.ego_rotation_wxyz[2])
    np.testing.assert_allclose(s["ego_from_prev_ego"], want, atol=1e-9)
    np.testing.assert_allclose(s["ego_status"][0], gt.ego_speed_mps[3], rtol=1e-6)
    assert s["ego_status_valid"][:3].all()
    first = build_sample(clip, 0, gt, LoaderConfig(load_images=False))
    assert first["is_first"] and first["dt_s"] == 0 and (first["ego_from_prev_ego"] == np.eye(4)).all()


def test_gt_file_equals_computed(data: tuple[Path, ClipStore, list[Clip]], tmp_path: Path) -> None:
    _, store, clips = data
    out = tmp_path / "GT.parquet"
    generate_gt(store.root, out, GTConfig(), workers=1, executor="serial")
    f = GTFile(out)
    cfg = LoaderConfig(load_images=False)
    for clip in clips:
        a = build_sample(clip, 2, f, cfg)
        b = build_sample(clip, 2, None, cfg)
        for key, v in b.items():
            if isinstance(v, np.ndarray):
                np.testing.assert_allclose(a[key], v, atol=1e-6, err_msg=key)
            else:
                assert a[key] == v


def test_batched_map_vectors_equal_per_element_loop(data: tuple[Path, ClipStore, list[Clip]]) -> None:
    """map_vectors (all elements at once) against a plain loop over elements with clip_polyline / clip_polygon."""
    from hipad_data.loader.config import NUSCENES_MAP_CLASSES
    from hipad_data.loader.targets import ego_from_world_at
    from hipad_data.loader.vector_map import clip_polygon, map_vectors

    _, _, clips = data
    box = (-30.0, -15.0, 30.0, 15.0)
    for clip in clips:
        for k in (0, clip.n_frames // 2):
            m = ego_from_world_at(clip, k)
            got, labels = map_vectors(clip.map, m, NUSCENES_MAP_CLASSES, box, 20)
            want, want_labels = [], []
            for label, (_, kinds, closed) in enumerate(NUSCENES_MAP_CLASSES):
                for e in range(len(clip.map)):
                    if str(clip.map.kind[e]) not in kinds:
                        continue
                    p = clip.map.points(e)
                    xy = (p @ m[:3, :3].T + m[:3, 3])[:, :2]
                    if closed:
                        ring = clip_polygon(xy, box)
                        pieces = [np.concatenate([ring, ring[:1]])] if len(ring) >= 3 else []
                    else:
                        pieces = clip_polyline(np.concatenate([xy, xy[:1]]) if clip.map.is_polygon[e] else xy, box)
                    for piece in pieces:
                        want.append(resample_polyline(piece, 20))
                        want_labels.append(label)
            assert len(got) == len(want) > 0
            np.testing.assert_array_equal(labels, want_labels)
            np.testing.assert_allclose(got, np.stack(want), atol=1e-9)


def test_photometric_distortion_is_seeded(data: tuple[Path, ClipStore, list[Clip]]) -> None:
    root, _, clips = data
    base = dict(image_root=str(root), train=True, seed=4)
    plain = build_sample(clips[0], 1, None, LoaderConfig(**base))  # type: ignore[arg-type]
    photo = build_sample(clips[0], 1, None, LoaderConfig(**base, photometric=True))  # type: ignore[arg-type]
    again = build_sample(clips[0], 1, None, LoaderConfig(**base, photometric=True))  # type: ignore[arg-type]
    np.testing.assert_array_equal(photo["images"], again["images"])
    assert (photo["images"] != plain["images"]).any()
    np.testing.assert_array_equal(photo["image_from_ego"], plain["image_from_ego"])  # geometry unchanged
    norm = build_sample(clips[0], 1, None, LoaderConfig(**base, image_dtype="float32"))  # type: ignore[arg-type]
    rgb = plain["images"].astype(np.float32)
    mean = np.array((123.675, 116.28, 103.53), np.float32)[:, None, None]  # mmdet's ImageNet RGB img_norm_cfg
    std = np.array((58.395, 57.12, 57.375), np.float32)[:, None, None]
    want = (rgb - mean) / std
    np.testing.assert_allclose(norm["images"], want, atol=1e-5)
