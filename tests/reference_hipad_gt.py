"""Independent, loop-based references written from the reference documents (not from hipad_data's code).

- ``official_spatial``: HiP-AD's ``get_ego_spatial_trajs`` rule as reference/hipad-gt.md states it.
- ``vad_ego_future``: the SparseDrive / VAD info converter's ``gt_ego_fut_trajs`` (reference/nuscenes.md).
"""

from __future__ import annotations

import math

import numpy as np


def official_spatial(future_xy: list[tuple[float, float]], spacing: float, n: int, tol: float = 0.25,
                     min_offset: float = 0.1) -> tuple[list[tuple[float, float]], list[int]]:
    """future_xy: the future poses (in the current frame), in order. Returns offsets and mask like the code."""
    targets = [spacing * (i + 1) for i in range(n)]
    trajs = [(-1.0, -1.0)] * n
    mask = [0] * n
    last = -1
    if future_xy:
        for i, d in enumerate(targets):
            step = d if i == 0 else d - targets[i - 1]
            errs = [abs(d - math.hypot(x, y)) for x, y in future_xy]
            best = min(range(len(errs)), key=lambda j: (errs[j], j))
            if best > last and errs[best] < step * tol:
                trajs[i] = future_xy[best]
                mask[i] = 1
                last = best
    offsets = [(-1.0, -1.0)] * n
    for i in range(n):
        if mask[i]:
            px, py = (0.0, 0.0) if i == 0 else trajs[i - 1]
            off = (trajs[i][0] - px, trajs[i][1] - py) if i else trajs[i]
            if math.hypot(*off) < min_offset:
                off, mask[i] = (-1.0, -1.0), 0
            offsets[i] = off
    return offsets, mask


def vad_ego_future(lidar_world: list[np.ndarray], k: int, n: int = 6) -> tuple[np.ndarray, np.ndarray]:
    """lidar_world: (4, 4) world_from_lidar of every keyframe of a scene. Per-step offsets (n, 2) and mask (n,)."""
    trajs = np.zeros((n + 1, 3))
    masks = np.zeros(n + 1)
    cur = k
    for i in range(n + 1):
        trajs[i] = lidar_world[cur][:3, 3]
        masks[i] = 1
        if cur + 1 >= len(lidar_world):
            trajs[i + 1:] = trajs[i]
            break
        cur += 1
    inv = np.linalg.inv(lidar_world[k])
    local = (inv[:3, :3] @ trajs.T).T + inv[:3, 3]
    offsets = local[1:, :2] - local[:-1, :2]
    return offsets, masks[1:]
