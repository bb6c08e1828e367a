"""Shared by the log profiles: poses at query times, the ego track, per-track velocities."""

from __future__ import annotations

import numpy as np

from hipad_data._arrays import strings
from hipad_data.clip import CameraRig, EgoTrack
from hipad_data.converters.nuscenes.convert import centred_difference
from hipad_data.geometry import quat_slerp, yaw_from_quat
from hipad_data.gt.waypoints import interpolate


def poses_at(t_ns: np.ndarray, pos: np.ndarray, quat: np.ndarray, query: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Position (linear) and rotation (slerp) at ``query`` ns, held constant outside the track."""
    q = np.asarray(query, np.int64).reshape(-1)
    p = interpolate(t_ns, pos, q)
    last = len(t_ns) - 1
    j = np.clip(np.searchsorted(t_ns, q, side="right") - 1, 0, max(last - 1, 0))
    k = np.minimum(j + 1, last)
    frac = np.clip((q - t_ns[j]) / np.maximum(t_ns[k] - t_ns[j], 1), 0, 1)
    return p, quat_slerp(quat[j], quat[k], frac)


def ego_track(t_ns: np.ndarray, pos: np.ndarray, quat: np.ndarray, token_prefix: str) -> EgoTrack:
    ts = (t_ns - t_ns[0]) * 1e-9
    vel = centred_difference(pos, ts)
    return EgoTrack(t_ns, strings([f"{token_prefix}@{t}" for t in t_ns.tolist()]), pos, quat, vel,
                    centred_difference(vel, ts), centred_difference(np.unwrap(yaw_from_quat(quat)), ts))


def track_velocities(track: np.ndarray, frame: np.ndarray, center: np.ndarray, t_s: np.ndarray) -> np.ndarray:
    """World (vx, vy) by centred differences along each track over its keyframes; NaN for single boxes.

    ``track`` (names or integer codes) groups the rows, taken in row order within a track: the same values as
    ``centred_difference`` per track (one-sided at a track's ends), for all tracks at once."""
    m = len(track)
    vel = np.full((m, 2), np.nan)
    if m < 2:
        return vel
    _, inv = np.unique(track, return_inverse=True)
    order = np.argsort(inv.reshape(-1), kind="stable")  # rows grouped by track, in row order within a track
    g = inv.reshape(-1)[order]
    first = np.r_[True, g[1:] != g[:-1]]
    last = np.r_[first[1:], True]
    j = np.arange(m)
    lo, hi = order[np.where(first, j, j - 1)], order[np.where(last, j, j + 1)]
    multi = ~(first & last)
    lo, hi, rows = lo[multi], hi[multi], order[multi]
    dt = t_s[frame[hi]] - t_s[frame[lo]]
    vel[rows] = (center[hi, :2] - center[lo, :2]) / dt[:, None]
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
