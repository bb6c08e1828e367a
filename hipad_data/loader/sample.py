"""One keyframe -> the training arrays of the reference model (pure numpy; torch is not needed).

Every key, its shape, dtype and frame is listed in :data:`SAMPLE_KEYS` (and in the README). All geometry is in
the keyframe's ego frame (x forward, y left, z up; metres, radians, seconds) after the BEV augmentation when one
is configured.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from hipad_data.clip import Clip
from hipad_data.errors import HipadInputError
from hipad_data.geometry import invert_rigid, matrix_from_pose
from hipad_data.loader.augment import (
    BevAug,
    ImageAug,
    draw_bev_aug,
    draw_image_aug,
    image_aug_matrix,
    sample_rng,
)
from hipad_data.loader.config import LoaderConfig, map_classes_for
from hipad_data.loader.depth_targets import depth_targets, read_lidar_points
from hipad_data.loader.gt_source import ClipGT, GTFile, compute_clip_gt
from hipad_data.loader.images import ImageReader, decode, load_images
from hipad_data.loader.projection import camera_from_keyframe_ego, image_from_ego
from hipad_data.loader.targets import box_targets, ego_from_world_at, planning_targets
from hipad_data.loader.vector_map import map_vectors

F64 = NDArray[np.float64]

#: key -> (shape, dtype, meaning). C cameras, N boxes, K map vectors, S future steps, n points per granularity.
SAMPLE_KEYS: dict[str, tuple[str, str, str]] = {
    "clip_id": ("()", "str", "the clip"),
    "frame_index": ("()", "int64", "keyframe index within the clip"),
    "token": ("()", "str", "the source's keyframe token"),
    "timestamp_ns": ("()", "int64", "keyframe time, ns"),
    "images": ("(C, 3, H, W)", "uint8 | float32", "camera images in the cache's camera order; uint8 in "
               "channel_order, or float32 (x - mean) / std"),
    "image_from_ego": ("(C, 4, 4)", "float64", "keyframe ego [x, y, z, 1] -> [u d, v d, d, 1] in the augmented "
                       "image, through the ego pose at each image's timestamp"),
    "camera_from_ego": ("(C, 4, 4)", "float64", "keyframe ego -> camera (x right, y down, z forward), same chain"),
    "intrinsics": ("(C, 3, 3)", "float64", "image_aug @ K: pixels of the augmented image"),
    "image_aug": ("(C, 3, 3)", "float64", "full-resolution pixel -> augmented pixel (resize, crop, flip, rotate)"),
    "image_wh": ("(C, 2)", "int64", "network input width, height (pixels)"),
    "gt_boxes": ("(N, 9)", "float32", "x, y, z, length, width, height, yaw, vx, vy (m, rad, m/s)"),
    "gt_labels": ("(N,)", "int64", "index into LoaderConfig.classes"),
    "gt_track_ids": ("(N,)", "int64", "track id, stable within a clip"),
    "gt_agent_future": ("(N, S, 2)", "float32", "future centre minus current centre (m), 0 where invalid"),
    "gt_agent_future_valid": ("(N, S)", "bool", "future step known"),
    "gt_map_points": ("(K, P, 2)", "float32", "map vectors clipped to map_range_m, P points by arc length (m)"),
    "gt_map_labels": ("(K,)", "int64", "index into the map classes"),
    "plan_<name>": ("(n, 2)", "float32", "ego positions of each GT granularity (m), 0 where invalid"),
    "plan_<name>_valid": ("(n,)", "bool", "waypoint valid"),
    "style_label": ("()", "int64", "driving-style bin (GT style_names)"),
    "command": ("(3,) | (6,)", "float32", "one-hot: left, right, straight; or Bench2Drive's 6 RoadOptions"),
    "target_point": ("(2,)", "float32", "Bench2Drive near route target (m); only where the clip has one"),
    "target_valid": ("()", "bool", "target_point known; only where the clip has one"),
    "ego_status": ("(4,)", "float32", "speed (m/s), longitudinal accel (m/s^2), yaw rate (rad/s), steering"),
    "ego_status_valid": ("(4,)", "bool", "each ego_status entry known (0 where not)"),
    "is_first": ("()", "bool", "the previous sample of this sequence is missing"),
    "ego_from_prev_ego": ("(4, 4)", "float64", "previous sample's ego -> this ego (identity when is_first)"),
    "dt_s": ("()", "float64", "seconds since the previous sample of the sequence (0 when is_first)"),
    "gt_depth_s4": ("(C, H/4, W/4)", "float32", "lidar depth along each optical axis (m), 0 = no target; only "
                    "where the keyframe has a lidar file and depth_targets"),
    "gt_depth_s8": ("(C, H/8, W/8)", "float32", "the same at stride 8"),
    "gt_depth_s16": ("(C, H/16, W/16)", "float32", "the same at stride 16"),
    "focal_px": ("(C,)", "float32", "fx after the resize (pixels; resize * K[0, 0], as SparseDrive's focal); "
                 "with the depth maps"),
}
#: The keyframe extra column that names each keyframe's lidar file (the nuScenes converter writes it).
LIDAR_PATH_COLUMN = "lidar_path"


def _clip_gt(clip: Clip, gt: ClipGT | GTFile | str | Path | None) -> ClipGT:
    if gt is None:
        return compute_clip_gt(clip)
    if isinstance(gt, ClipGT):
        return gt
    return (gt if isinstance(gt, GTFile) else GTFile(gt)).clip_gt(clip)


def _image_sizes(clip: Clip, frame_index: int, reader: ImageReader) -> NDArray[np.int32]:
    """(C, 2) full image sizes; cameras whose size the cache lacks are probed by decoding this frame's image."""
    sizes = np.array(clip.cameras.image_size, np.int32)
    for c in np.flatnonzero((sizes == 0).any(axis=1)):
        ref = str(clip.cameras.image_path[frame_index, c])
        try:
            img = decode(reader.read_bytes(ref), 1) if ref else None
        except (OSError, KeyError, ValueError):
            img = None
        if img is not None:
            sizes[c] = (img.shape[1], img.shape[0])
    return sizes


def temporal_keys(clip: Clip, frame_index: int, prev_frame_index: int | None, bev: BevAug) -> dict[str, Any]:
    """``is_first``, ``ego_from_prev_ego`` (4, 4; both frames BEV-augmented alike) and ``dt_s``."""
    if prev_frame_index is None:
        return {"is_first": np.asarray(True), "ego_from_prev_ego": np.eye(4), "dt_s": np.asarray(0.0)}
    kf = clip.keyframes
    if not 0 <= prev_frame_index < clip.n_frames:
        raise HipadInputError(f"previous keyframe {prev_frame_index} outside [0, {clip.n_frames})",
                              record=clip.clip_id, field="prev_frame_index")
    cur = matrix_from_pose(kf.ego_translation_m[frame_index], kf.ego_rotation_wxyz[frame_index])
    prev = matrix_from_pose(kf.ego_translation_m[prev_frame_index], kf.ego_rotation_wxyz[prev_frame_index])
    m = invert_rigid(cur) @ prev
    if not bev.identity:
        a = bev.matrix()
        m = a @ m @ np.linalg.inv(a)
    dt = (int(kf.timestamp_ns[frame_index]) - int(kf.timestamp_ns[prev_frame_index])) * 1e-9
    return {"is_first": np.asarray(False), "ego_from_prev_ego": m, "dt_s": np.asarray(dt)}


def build_sample(clip: Clip, frame_index: int, gt: ClipGT | GTFile | str | Path | None = None,
                 config: LoaderConfig | None = None, *, prev_frame_index: int | None = None, epoch: int = 0,
                 sample_key: int | None = None, sequence_key: int | None = None,
                 reader: ImageReader | None = None, images_out: NDArray[Any] | None = None) -> dict[str, Any]:
    """The training arrays of keyframe ``frame_index`` of ``clip`` (keys: :data:`SAMPLE_KEYS`).

    gt: the clip's ground truth (a :class:`ClipGT`, a ``GT.parquet`` path or :class:`GTFile`, or None: computed
    with the gen-gt array API, default :class:`~hipad_data.gt.GTConfig`). prev_frame_index: the previous sample
    of this sample's sequence (None: ``is_first``). Augmentation draws come from ``config.seed``, ``epoch`` and
    ``sample_key`` (image) / ``sequence_key`` (BEV), both defaulting to the frame index, so a sample is the same
    whichever worker builds it. reader: where images are read from (default: files under
    ``config.image_root``). images_out: a (C, 3, H, W) array of the configured dtype the images are written into
    (``ClipDataset`` passes a slice of its batch block), or None.
    """
    cfg = config if config is not None else LoaderConfig()
    if not 0 <= frame_index < clip.n_frames:
        raise HipadInputError(f"frame index {frame_index} outside [0, {clip.n_frames})", record=clip.clip_id,
                              field="frame_index")
    cgt = _clip_gt(clip, gt)
    key = frame_index if sample_key is None else sample_key
    rng = sample_rng(cfg.seed, epoch, 0, key) if cfg.train else None
    photo_rng = sample_rng(cfg.seed, epoch, 2, key) if cfg.train and cfg.photometric else None
    bev_rng = sample_rng(cfg.seed, epoch, 1, frame_index if sequence_key is None else sequence_key) \
        if cfg.train else None
    bev = draw_bev_aug(cfg, bev_rng)
    reader = reader if reader is not None else ImageReader(cfg.image_root)
    rig = clip.cameras
    n_cam = rig.n_cameras
    sizes = np.array(rig.image_size, np.int32)
    if cfg.load_images and (sizes == 0).any():
        sizes = _image_sizes(clip, frame_index, reader)
    augs: list[ImageAug] = [draw_image_aug(cfg, int(sizes[c, 0]), int(sizes[c, 1]), rng, photo_rng)
                            for c in range(n_cam)]
    aug_m = np.stack([image_aug_matrix(a, int(sizes[c, 0]), int(sizes[c, 1]), cfg.aug_matrix)
                      for c, a in enumerate(augs)]) if n_cam else np.zeros((0, 3, 3))
    cam_from_ego = camera_from_keyframe_ego(clip, frame_index)
    if not bev.identity:
        cam_from_ego = cam_from_ego @ np.linalg.inv(bev.matrix())
    k_aug = aug_m @ rig.intrinsics
    ego_from_world = ego_from_world_at(clip, frame_index)
    out: dict[str, Any] = {
        "clip_id": clip.clip_id, "frame_index": np.asarray(frame_index, np.int64),
        "token": str(clip.keyframes.token[frame_index]),
        "timestamp_ns": np.asarray(clip.keyframes.timestamp_ns[frame_index], np.int64),
    }
    if cfg.load_images:
        out["images"] = load_images([str(p) for p in rig.image_path[frame_index]], rig.image_valid[frame_index],
                                    sizes, augs, cfg, reader, (clip.clip_id, frame_index, [str(n) for n in rig.name]),
                                    out=images_out)
    out["image_from_ego"] = image_from_ego(k_aug, cam_from_ego)
    out["camera_from_ego"] = cam_from_ego
    out["intrinsics"] = k_aug
    out["image_aug"] = aug_m
    out["image_wh"] = np.tile(np.asarray(cfg.final_wh, np.int64), (n_cam, 1))
    out.update(box_targets(clip, frame_index, cgt, cfg, ego_from_world, bev))
    vectors, labels = map_vectors(clip.map, ego_from_world, map_classes_for(cfg, clip.provenance.source),
                                  cfg.map_range_m, cfg.map_points)
    if not bev.identity and len(vectors):
        vectors = bev.apply_xy(vectors)  # clipped in the unaugmented frame, so the map rotates with the rest
    out["gt_map_points"] = vectors.astype(np.float32)
    out["gt_map_labels"] = labels
    out.update(planning_targets(clip, frame_index, cgt, cfg, ego_from_world, bev))
    out.update(temporal_keys(clip, frame_index, prev_frame_index, bev))
    if cfg.depth_targets:
        out.update(_depth_keys(clip, frame_index, cfg, bev, out["image_from_ego"], augs, reader))
    return out


def _depth_keys(clip: Clip, frame_index: int, cfg: LoaderConfig, bev: BevAug, img_from_ego: F64,
                augs: list[ImageAug], reader: ImageReader) -> dict[str, Any]:
    """The depth maps and ``focal_px`` of a keyframe with a lidar file (and a lidar calibration); {} otherwise."""
    paths = clip.keyframes.extra.get(LIDAR_PATH_COLUMN)
    ref = str(paths[frame_index]) if paths is not None else ""
    if not ref or clip.ego_from_lidar is None:
        return {}
    points = read_lidar_points(reader.path_of(ref), record=f"{clip.clip_id} keyframe {frame_index}")
    ego_aug = bev.matrix() if not bev.identity else np.eye(4)
    out: dict[str, Any] = depth_targets(points, clip.ego_from_lidar, ego_aug, img_from_ego, cfg.final_wh,
                                        clip.cameras.image_valid[frame_index], cfg.depth_max_m, cfg.depth_mode)
    resize = np.array([a.resize for a in augs], np.float64)
    out["focal_px"] = (resize * clip.cameras.intrinsics[:, 0, 0]).astype(np.float32)
    return out
