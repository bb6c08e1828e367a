"""Synthetic LIDAR_TOP keyframe sweeps: the rays of a 32-beam spinning lidar cast against the ground and the boxes.

nuScenes' LIDAR_TOP is a Velodyne HDL-32E: 32 beams from -30.67 to +10.67 degrees elevation (1.33 degree
spacing). Each ray from the sensor's origin is cast against the world's ground plane (z = 0, where the synthetic
ego drives) and every box annotated at the keyframe (oriented boxes with a yaw, at the keyframe time); the nearest
hit within ``MAX_RANGE_M`` gives a point, rays that hit nothing (the sky) give none. The whole sweep is taken at
the keyframe instant (no rolling-shutter motion distortion, unlike the real spinning sensor).

Points are written as nuScenes ``.pcd.bin`` files: little-endian float32, 5 per point (x, y, z in the LIDAR_TOP
sensor frame in metres, intensity, ring index), which nuscenes-devkit's ``LidarPointCloud.from_file`` reads with
``np.fromfile(..., dtype=np.float32).reshape(-1, 5)[:, :4]``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from numpy.typing import NDArray

F64 = NDArray[np.float64]
F32 = NDArray[np.float32]

#: HDL-32E beam elevations (degrees), lowest first; the ring index is the position in this array.
HDL32E_ELEVATIONS_DEG: F64 = np.linspace(-30.67, 10.67, 32)
#: Azimuth step of the synthetic sweep (degrees): coarser than the real 0.16 degrees so files stay small
#: (about 8k points, 160 kB, per sweep).
AZIMUTH_STEP_DEG = 1.0
MAX_RANGE_M = 70.0
#: float32 values per point in a ``.pcd.bin`` file.
POINT_DIMS = 5
#: Intensity (0..255 as in nuScenes) of points on the ground and on boxes.
GROUND_INTENSITY = 12.0
BOX_INTENSITY = 80.0
_EPS = 1e-12


def beam_directions(azimuth_step_deg: float = AZIMUTH_STEP_DEG,
                    elevations_deg: F64 = HDL32E_ELEVATIONS_DEG) -> tuple[F64, NDArray[np.int64]]:
    """(R, 3) unit ray directions in the sensor frame and (R,) ring index of each, for every elevation and every
    azimuth ``0, step, 2 step, ...`` (degrees, counter-clockwise from the sensor's x axis); R = 32 * 360 / step."""
    az = np.deg2rad(np.arange(0.0, 360.0, azimuth_step_deg))
    el = np.deg2rad(np.asarray(elevations_deg, np.float64))
    a, e = np.meshgrid(az, el)  # (32, A): ring-major, azimuth-minor
    dirs = np.stack([np.cos(e) * np.cos(a), np.cos(e) * np.sin(a), np.sin(e)], axis=-1).reshape(-1, 3)
    ring = np.repeat(np.arange(len(el), dtype=np.int64), len(az))
    return dirs, ring


def ray_box_distances(origin: F64, dirs: F64, centers: F64, sizes_lwh: F64, yaws: F64) -> F64:
    """(R, B) distance along each ray to its first hit on each box (slab test), ``inf`` where it misses or where the
    box lies behind the origin or contains it.

    origin: (3,) ray origin; dirs: (R, 3) unit directions; centers: (B, 3) box centres; sizes_lwh: (B, 3)
    length (along the yaw), width, height; yaws: (B,) heading about z (radians). All in one frame (metres).
    """
    dirs = np.asarray(dirs, np.float64)
    centers = np.asarray(centers, np.float64).reshape(-1, 3)
    out = np.full((len(dirs), len(centers)), np.inf)
    if len(centers) == 0:
        return out
    half = np.asarray(sizes_lwh, np.float64).reshape(-1, 3) / 2.0
    rel = centers - np.asarray(origin, np.float64)[None, :]  # (B, 3) centre from the origin
    # Candidates first: a ray can hit a box only if it passes within the box's bounding sphere (3-D distance of
    # the centre from the ray's line); the slab test then runs on those pairs only (a few % of R x B).
    along = dirs[:, :1] * rel[:, 0] + dirs[:, 1:2] * rel[:, 1] + dirs[:, 2:] * rel[:, 2]  # (R, B); 2x matmul
    dist2 = np.sum(rel**2, axis=1)[None, :] - along**2
    radius2 = np.sum(half**2, axis=1)[None, :]
    r_idx, b_idx = np.nonzero((dist2 <= radius2) & (along > -np.sqrt(radius2)))
    if len(r_idx) == 0:
        return out
    c, s = np.cos(np.asarray(yaws, np.float64))[b_idx], np.sin(np.asarray(yaws, np.float64))[b_idx]
    o = -rel[b_idx]  # the origin from the centre, in the common frame
    d = dirs[r_idx]
    # box frame <- common frame: x along the heading, y to its left, z up
    o_box = np.stack([c * o[:, 0] + s * o[:, 1], -s * o[:, 0] + c * o[:, 1], o[:, 2]], axis=-1)
    d_box = np.stack([c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1], d[:, 2]], axis=-1)
    d_box = np.where(np.abs(d_box) < _EPS, _EPS, d_box)  # parallel to a slab: +-huge, never NaN
    hb = half[b_idx]
    t1 = (-hb - o_box) / d_box
    t2 = (hb - o_box) / d_box
    t_near = np.minimum(t1, t2).max(axis=-1)
    t_far = np.maximum(t1, t2).min(axis=-1)
    hit = (t_near <= t_far) & (t_near > 0.0)
    out[r_idx[hit], b_idx[hit]] = t_near[hit]
    return out


def cast_sweep(world_from_lidar: F64, centers: F64, sizes_lwh: F64, yaws: F64,
               azimuth_step_deg: float = AZIMUTH_STEP_DEG, max_range_m: float = MAX_RANGE_M) -> F32:
    """(P, 5) float32 points of one sweep in the sensor frame: x, y, z (metres), intensity, ring index.

    world_from_lidar: (4, 4) the sensor pose (metres); centers (B, 3), sizes_lwh (B, 3), yaws (B,): the boxes in
    the world frame. Each ray keeps its nearest hit on the ground z = 0 or a box, if within ``max_range_m``."""
    dirs, ring = beam_directions(azimuth_step_deg)
    rot, origin = world_from_lidar[:3, :3], world_from_lidar[:3, 3]
    world_dirs = dirs @ rot.T
    with np.errstate(divide="ignore"):
        t_ground = np.where(world_dirs[:, 2] < -_EPS, -origin[2] / world_dirs[:, 2], np.inf)
    centers = np.asarray(centers, np.float64).reshape(-1, 3)
    near = np.linalg.norm(centers[:, :2] - origin[:2], axis=1) < max_range_m + np.linalg.norm(sizes_lwh, axis=1)
    t_box = ray_box_distances(origin, world_dirs, centers[near], np.asarray(sizes_lwh)[near],
                              np.asarray(yaws)[near]).min(axis=1, initial=np.inf)
    t = np.minimum(t_ground, t_box)
    keep = t <= max_range_m
    pts = dirs[keep] * t[keep, None]
    intensity = np.where(t_box[keep] < t_ground[keep], BOX_INTENSITY, GROUND_INTENSITY)
    return np.concatenate([pts, intensity[:, None], ring[keep, None]], axis=1).astype(np.float32)


def write_pcd_bin(path: Path, points: F32) -> None:
    """Write (P, 5) points as a nuScenes ``.pcd.bin`` file (raw little-endian float32, row-major)."""
    arr = np.ascontiguousarray(points, dtype="<f4")
    if arr.ndim != 2 or arr.shape[1] != POINT_DIMS:
        raise ValueError(f"expected (P, {POINT_DIMS}) points, got {arr.shape}")
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(arr.tobytes())
