"""Shared by the log profiles (nuscenes2mcap and ROS): the ego track, per-track velocities, the camera rig."""

from __future__ import annotations

import numpy as np

from hipad_data._arrays import strings
from hipad_data.clip import CameraRig, EgoTrack
from hipad_data.geometry import yaw_from_quat
from hipad_data.kinematics import centred_difference, poses_at


def ego_track(t_ns: np.ndarray, pos: np.ndarray, quat: np.ndarray, token_prefix: str) -> EgoTrack:
    """The ego track from (T,) int64 ns times, (T, 3) world positions (m) and (T, 4) quaternions (w, x, y, z):
    velocity (m/s), acceleration (m/s^2) and yaw rate (rad/s) by centred differences; tokens
    ``<token_prefix>@<ns>``."""
    ts = (t_ns - t_ns[0]) * 1e-9
    vel = centred_difference(pos, ts)
    return EgoTrack(t_ns, strings([f"{token_prefix}@{t}" for t in t_ns.tolist()]), pos, quat, vel,
                    centred_difference(vel, ts), centred_difference(np.unwrap(yaw_from_quat(quat)), ts))


def group_order(code: np.ndarray, n_groups: int) -> np.ndarray:
    """Rows grouped by ``code`` (integers in [0, n_groups)), in row order within a group: a stable argsort, by
    radix sort where the codes fit 16 bits."""
    return np.argsort(code.astype(np.uint16) if n_groups <= 1 << 16 else code, kind="stable")


def track_velocities(track: np.ndarray, frame: np.ndarray, center: np.ndarray, t_s: np.ndarray) -> np.ndarray:
    """World (vx, vy) by centred differences along each track over its keyframes; NaN for single boxes.

    ``track`` (names or integer codes) groups the rows, taken in row order within a track: the same values as
    ``centred_difference`` per track (one-sided at a track's ends), for all tracks at once."""
    m = len(track)
    vel = np.full((m, 2), np.nan)
    if m < 2:
        return vel
    uniq, inv = np.unique(track, return_inverse=True)
    inv = inv.reshape(-1)
    order = group_order(inv, len(uniq))
    g = inv[order]
    first = np.r_[True, g[1:] != g[:-1]]
    last = np.r_[first[1:], True]
    j = np.arange(m)
    multi = ~(first & last)
    lo, hi = np.where(first, j, j - 1)[multi], np.where(last, j, j + 1)[multi]
    ts = t_s[frame[order]]  # in grouped order
    dt = ts[hi] - ts[lo]
    rows = order[multi]
    for axis in (0, 1):  # one coordinate at a time: 1-d gathers are the fast ones
        x = center[:, axis][order]
        vel[rows, axis] = (x[hi] - x[lo]) / dt
    return vel


def camera_rig(names: list[str], intrinsics: np.ndarray, ego_from_camera: np.ndarray, image_size: np.ndarray,
               images: dict[str, list[tuple[int, str]]], kf_t: np.ndarray, t_ns: np.ndarray, pos: np.ndarray,
               quat: np.ndarray) -> CameraRig:
    """The rig with, per keyframe and camera, the image message nearest in time (``images[name]``: (log time,
    reference) pairs) and the ego pose at that image's time."""
    n, c = len(kf_t), len(names)
    paths = np.full((n, c), "", dtype=object)
    stamps = np.zeros((n, c), np.int64)
    valid = np.zeros((n, c), bool)
    for j, name in enumerate(names):
        found = sorted(images.get(name, []))
        if not found:
            continue
        times = np.array([t for t, _ in found], np.int64)
        hi = np.clip(np.searchsorted(times, kf_t), 0, len(times) - 1)
        lo = np.maximum(hi - 1, 0)
        nearest = np.where(np.abs(times[lo] - kf_t) <= np.abs(times[hi] - kf_t), lo, hi)
        stamps[:, j] = times[nearest]
        paths[:, j] = [found[i][1] for i in nearest.tolist()]
        valid[:, j] = True
    img_pos, img_q = poses_at(t_ns, pos, quat, stamps.reshape(-1))
    return CameraRig(strings(names), intrinsics.reshape(c, 3, 3), ego_from_camera.reshape(c, 4, 4),
                     image_size.reshape(c, 2).astype(np.int32), paths.astype(str).reshape(n, c), stamps, valid,
                     img_pos.reshape(n, c, 3), img_q.reshape(n, c, 4))
