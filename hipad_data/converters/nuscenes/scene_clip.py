"""``convert_scene(unit) -> Clip``: pure array work on one scene, run in a worker."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from hipad_data._arrays import strings
from hipad_data.categories import IGNORE, NUSCENES_TO_UNIFIED
from hipad_data.clip import Agents, CameraRig, Clip, EgoTrack, Keyframes, MapElements, Provenance
from hipad_data.converters.nuscenes.can_bus import can_bus_columns
from hipad_data.converters.nuscenes.scene_arrays import SceneArrays, assemble
from hipad_data.converters.nuscenes.units import SceneUnit
from hipad_data.geometry import matrix_from_pose, quat_normalize, yaw_from_quat
from hipad_data.kinematics import centred_difference
from hipad_data.version import __version__

#: nuscenes-devkit ``NuScenes.box_velocity`` default: one-sided gaps over 1.5 s give NaN, centred ones over 3 s.
MAX_TIME_DIFF_S = 1.5


def box_velocity(translation: NDArray[np.float64], sample_us: NDArray[np.int64], prev: NDArray[np.int64],
                 nxt: NDArray[np.int64], max_time_diff_s: float = MAX_TIME_DIFF_S) -> NDArray[np.float64]:
    """(M, 3) velocities exactly as nuscenes-devkit 1.2.0 ``NuScenes.box_velocity``.

    translation: (M, 3) box centres; sample_us: (M,) timestamp of each box's *sample* (microseconds);
    prev / nxt: (M,) row of the previous / next annotation of the instance, -1 for none. Times are
    ``1e-6 * timestamp`` before differencing (float64), as the devkit computes them, so borderline gaps
    resolve identically; the comparison with the limit is strict ``>``.
    """
    has_prev, has_next = prev >= 0, nxt >= 0
    first = np.where(has_prev, prev, np.arange(len(prev)))
    last = np.where(has_next, nxt, np.arange(len(nxt)))
    pos_diff = translation[last] - translation[first]
    t = 1e-6 * sample_us.astype(np.float64)
    time_diff = t[last] - t[first]
    limit = np.where(has_prev & has_next, max_time_diff_s * 2, max_time_diff_s)
    with np.errstate(divide="ignore", invalid="ignore"):
        vel = pos_diff / time_diff[:, None]
    bad = (~has_prev & ~has_next) | (time_diff > limit)
    vel[bad] = np.nan
    return np.asarray(vel)


#: The keyframe extra column naming each keyframe's LIDAR_TOP ``.pcd.bin`` file (relative to the dataroot; "" where
#: the file is absent). Written only when at least one of the clip's keyframe files exists.
LIDAR_PATH_COLUMN = "lidar_path"


def lidar_files(dataroot: Path, names: NDArray[np.str_]) -> NDArray[np.str_] | None:
    """(S,) the keyframes' LIDAR_TOP file names where the file exists under ``dataroot``, "" elsewhere; None when
    none exists (the column is then left out, so caches of datasets without the point clouds are unchanged)."""
    present = [bool(n) and (dataroot / str(n)).is_file() for n in names]
    if not any(present):
        return None
    return strings([str(n) if p else "" for n, p in zip(names, present, strict=True)])


def _ego_track(u: SceneArrays) -> EgoTrack:
    t_s = (u.lidar_us - (u.lidar_us[0] if len(u.lidar_us) else 0)) * 1e-6
    q = quat_normalize(u.lidar_q) if len(u.lidar_q) else u.lidar_q
    vel = centred_difference(u.lidar_t, t_s)
    acc = centred_difference(vel, t_s)
    yaw = np.unwrap(yaw_from_quat(q)) if len(q) else np.zeros(0)
    return EgoTrack(u.lidar_us * 1000, u.lidar_ego_token, u.lidar_t, q, vel, acc, centred_difference(yaw, t_s))


def _agents(u: SceneArrays) -> Agents:
    a = u.ann
    m = len(a["token"])
    if m == 0:
        return Agents.empty()
    q = quat_normalize(a["rotation"])
    box_us = u.sample_us[a["sample_index"]]
    vel = box_velocity(a["translation"], box_us, a["prev"], a["next"])
    w, length, h = a["size_wlh"][:, 0], a["size_wlh"][:, 1], a["size_wlh"][:, 2]
    cat = strings([NUSCENES_TO_UNIFIED.get(c, IGNORE) for c in a["category"]])
    return Agents(
        frame_index=a["sample_index"].astype(np.int32), track_id=a["instance"], token=a["token"], category=cat,
        source_category=a["category"], center_m=a["translation"], size_m=np.stack([length, w, h], axis=1),
        yaw_rad=yaw_from_quat(q), rotation_wxyz=q, velocity_mps=np.ascontiguousarray(vel[:, :2]),
        num_lidar_pts=a["num_lidar_pts"].astype(np.int32), num_radar_pts=a["num_radar_pts"].astype(np.int32),
        attribute=a["attribute"], visibility=a["visibility"])


def convert(unit: SceneUnit) -> Clip:
    """One nuScenes scene (a unit of :func:`~hipad_data.converters.nuscenes.units.list_units`) -> its clip; pure.

    Keyframes: one per sample (2 Hz), at the sample's LIDAR_TOP timestamp (ns), with that sweep's ego pose
    (world_from_ego: metres, quaternion w, x, y, z; nuScenes' global frame is right-handed, z up) and the CAN bus
    columns. Ego track: every LIDAR_TOP sweep's ego pose (about 20 Hz), velocities by centred differences (m/s).
    Boxes: world-frame centres (m), sizes converted from nuScenes' (w, l, h) to (length, width, height),
    velocities as nuscenes-devkit's ``box_velocity`` (m/s). Cameras: intrinsics (pixels), ego_from_camera, the
    sample's keyframe image per camera and the ego pose at its timestamp. Map: the elements near the driven area
    (world, metres). ``ego_from_lidar``: the LIDAR_TOP calibration (4 x 4, metres). ``keyframes.extra
    ["lidar_path"]``: each keyframe's LIDAR_TOP ``.pcd.bin`` (relative to the dataroot) where the file exists.
    """
    u = assemble(unit)
    key = u.key_lidar
    can, can_status = can_bus_columns(Path(unit.dataroot), unit.scene_name, u.sample_us)
    extra: dict[str, NDArray[Any]] = dict(can)
    lidar_path = lidar_files(Path(unit.dataroot), u.lidar_path[key])
    if lidar_path is not None:
        extra[LIDAR_PATH_COLUMN] = lidar_path
    keyframes = Keyframes(u.sample_us * 1000, u.sample_token, u.lidar_t[key], quat_normalize(u.lidar_q[key]),
                          extra=extra)
    rig = CameraRig(
        name=strings(u.cam_names), intrinsics=u.cam_k,
        ego_from_camera=matrix_from_pose(u.cam_calib_t, u.cam_calib_q), image_size=u.cam_size,
        image_path=u.img_path, image_timestamp_ns=u.img_us * 1000, image_valid=u.img_valid,
        image_ego_translation_m=u.img_t, image_ego_rotation_wxyz=np.where(
            u.img_valid[..., None], quat_normalize(u.img_q), np.array([1.0, 0.0, 0.0, 0.0])))
    if unit.map is not None:
        mp = unit.map
        map_elements = MapElements(mp.element_id, mp.kind, strings([""] * len(mp.kind)), mp.is_polygon,
                                   mp.point_offsets, mp.points_m)
    else:
        map_elements = MapElements.empty()
    lidar = None
    if u.lidar_calib is not None:
        lidar = matrix_from_pose(u.lidar_calib[0], u.lidar_calib[1])
    provenance = Provenance("nuscenes", unit.version, unit.scene_name, unit.location, __version__,
                            split=unit.split, attributes={**unit.attributes, "can_bus": can_status})
    return Clip(unit.clip_id, provenance, keyframes, _ego_track(u), _agents(u), map_elements, rig, lidar)
