"""Sparse depth targets from the keyframe's lidar points, as SparseDrive's ``MultiScaleDepthMapGenerator`` makes
them (``projects/mmdet3d_plugin/datasets/pipelines/transform.py``), for HiP-AD's auxiliary depth head.

The points of the keyframe's LIDAR_TOP file (nuScenes ``.pcd.bin``: float32, 5 per point) go lidar -> keyframe
ego (``ego_from_lidar``: the nuScenes keyframe ego is the lidar keyframe's ego pose) -> the sample's final
``image_from_ego`` (BEV and image augmentation included; it carries each image's own ego pose). Per camera and
stride s the map is (H // s, W // s) float32 metres of depth along the optical axis, 0 where no point falls.

The reference's rules, reproduced in :attr:`DepthMode.SPARSEDRIVE` (default):

- a point's pixel is rounded first (``np.round``: half to even) and must fall in ``0 <= U < W``, ``0 <= V < H``;
  its cell is ``floor(U / s), floor(V / s)`` of the *rounded* pixel (a point at u = 3.6 lands in cell 1 at s = 4);
- depth ``>= 0.1`` m is kept, then clipped to ``max_depth`` (60 m): farther points become 60 m targets instead of
  being dropped (quirk);
- where several points share a cell the nearest wins (the reference sorts by depth, far to near, and assigns, so
  the last, nearest write wins; here the choice is made explicitly);
- empty cells hold -1 there; here they hold 0 (the shared interface's "no target"; the loss masks ``gt > 0``
  either way).

Where H is not a multiple of s the reference would index past the map (an IndexError); such points are dropped.
:attr:`DepthMode.EXACT` takes the cell of the unrounded pixel (``floor(u / s)`` with ``0 <= u < W``) and drops
points farther than ``max_depth`` instead of clipping them.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from hipad_data.errors import HipadInputError
from hipad_data.loader.config import DepthMode

F32 = NDArray[np.float32]
F64 = NDArray[np.float64]

#: float32 values per point in a nuScenes ``.pcd.bin`` file: x, y, z (lidar frame, m), intensity, ring index.
POINT_DIMS = 5
#: The feature strides of the depth head (FPN levels 0, 1, 2) and the sample keys of their maps.
DEPTH_STRIDES = (4, 8, 16)
DEPTH_KEYS = tuple(f"gt_depth_s{s}" for s in DEPTH_STRIDES)
MIN_DEPTH_M = 0.1


def read_lidar_points(path: str | Path, record: str = "") -> F32:
    """(P, 5) float32 points of a nuScenes ``.pcd.bin`` file (x, y, z in the lidar frame, metres; intensity; ring).

    Raises a one-line :class:`HipadInputError` naming the file (and ``record``, e.g. the clip and keyframe) when
    it is missing, unreadable, or its size is not a multiple of 20 bytes (5 float32)."""
    path = Path(path)
    try:
        raw = path.read_bytes()
    except OSError as e:
        raise HipadInputError(f"unreadable lidar file ({e.strerror or e})", file=str(path), record=record) from e
    if len(raw) % (4 * POINT_DIMS):
        raise HipadInputError(f"size {len(raw)} bytes is not a multiple of {4 * POINT_DIMS} "
                              f"({POINT_DIMS} float32 per point)", file=str(path), record=record)
    return np.frombuffer(raw, dtype="<f4").reshape(-1, POINT_DIMS)


def project_points(points_ego: F64, image_from_ego: F64) -> tuple[F64, F64, F64]:
    """(C, P) pixel u, v and (C, P) depth d (metres, along each camera's optical axis) of (P, 3) ego-frame points
    through (C, 4, 4) ``image_from_ego`` (``[u d, v d, d, 1] <- [x, y, z, 1]``). Points with d = 0 get inf pixels."""
    p = np.asarray(points_ego, np.float64)
    m = np.asarray(image_from_ego, np.float64)
    h = np.matmul(p, m[:, :3, :3].transpose(0, 2, 1)) + m[:, None, :3, 3]  # (C, P, 3); einsum is 40x slower
    d = h[..., 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        return h[..., 0] / d, h[..., 1] / d, d


def depth_maps(points_ego: F64, image_from_ego: F64, image_wh: tuple[int, int],
               strides: tuple[int, ...] = DEPTH_STRIDES, max_depth_m: float = 60.0,
               mode: DepthMode = DepthMode.SPARSEDRIVE) -> list[F32]:
    """One (C, H // s, W // s) float32 depth map (metres, 0 = no target) per stride s (see the module docstring).

    points_ego: (P, 3) points in the sample's (augmented) ego frame; image_from_ego: (C, 4, 4); image_wh: the
    network input (W, H) in pixels."""
    width, height = int(image_wh[0]), int(image_wh[1])
    u, v, d = project_points(points_ego, image_from_ego)
    n_cam = u.shape[0]
    if mode == DepthMode.SPARSEDRIVE:
        with np.errstate(invalid="ignore"):
            u, v = np.round(u), np.round(v)
    with np.errstate(invalid="ignore"):
        ok = (v >= 0) & (v < height) & (u >= 0) & (u < width) & (d >= MIN_DEPTH_M)
        if mode == DepthMode.EXACT:
            ok &= d <= max_depth_m
    cam = np.broadcast_to(np.arange(n_cam)[:, None], u.shape)[ok]
    u, v, d = u[ok], v[ok], np.minimum(d[ok], max_depth_m)
    out = []
    for s in strides:
        h, w = height // s, width // s
        cu, cv = np.floor(u / s).astype(np.int64), np.floor(v / s).astype(np.int64)
        inside = (cu < w) & (cv < h)  # H or W not a multiple of s: the reference indexes out of bounds
        cell = (cam[inside] * h + cv[inside]) * w + cu[inside]
        flat = np.full(n_cam * h * w, np.inf)
        np.minimum.at(flat, cell, d[inside])  # the nearest point of each cell (8x faster than a lexsort)
        flat[np.isinf(flat)] = 0.0
        out.append(flat.astype(np.float32).reshape(n_cam, h, w))
    return out


def depth_targets(points_lidar: F32, ego_from_lidar: F64, ego_aug: F64, image_from_ego: F64,
                  image_wh: tuple[int, int], camera_valid: NDArray[np.bool_], max_depth_m: float = 60.0,
                  mode: DepthMode = DepthMode.SPARSEDRIVE) -> dict[str, F32]:
    """``gt_depth_s4``, ``gt_depth_s8``, ``gt_depth_s16``: (C, H // s, W // s) float32 metres, 0 = no target.

    points_lidar: (P, >= 3) points in the lidar frame (metres); ego_from_lidar: (4, 4); ego_aug: (4, 4) the BEV
    augmentation (augmented ego <- keyframe ego; identity when none); image_from_ego: (C, 4, 4) the sample's final
    projection (of the augmented ego frame); image_wh: (W, H) pixels; camera_valid: (C,) cameras with an image
    (the others get empty maps)."""
    xyz = np.asarray(points_lidar[:, :3], np.float64)
    m = np.asarray(ego_aug, np.float64) @ np.asarray(ego_from_lidar, np.float64)
    ego = xyz @ m[:3, :3].T + m[:3, 3]
    maps = depth_maps(ego, image_from_ego, image_wh, DEPTH_STRIDES, max_depth_m, mode)
    invalid = ~np.asarray(camera_valid, bool)
    for dm in maps:
        dm[invalid] = 0.0
    return dict(zip(DEPTH_KEYS, maps, strict=True))
