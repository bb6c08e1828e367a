"""HiP-AD's speed-bin collision rescoring (numpy): ego boxes along candidate plans against each det's top-1
motion forecast, a corner-in-box test both ways.

Official rules (``shared/reference/hipad-model.md`` §10): ego box = ego size x 1.1 at each compared waypoint, yaw
from finite differences (start yaw forward, held if the plan moves < 0.5 m); agents = the top-1 motion mode,
yaw likewise from their box yaw; dets with confidence < 0.15 moved to 1e6; 5 Hz plan points 3 and 6 (0.6 s,
1.2 s) against motion steps 1 and 2 (0.5 s, 1.0 s). The official 0.5 m forward shift of the ego box lands on the
first row of a flattened tensor (a no-op bug) and is not reproduced. Ego frame, metres, radians.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

F64 = NDArray[np.float64]

#: 1-based 5 Hz plan points and 1-based 2 Hz motion steps that are compared (0.6 / 0.5 s and 1.2 / 1.0 s).
PLAN_POINTS_5HZ = (3, 6)
MOTION_STEPS = (1, 2)
DIM_SCALE = 1.1
STATIC_DIST_M = 0.5


def trajectory_yaw(traj: F64, start_yaw: F64 | float) -> F64:
    """(..., T + 1, 2) positions with the start first -> (..., T + 1) yaw: central differences inside, a
    backward difference at the end, ``start_yaw`` at the start, and ``start_yaw`` throughout where the end is
    within 0.5 m of the start (SparseDrive's ``get_yaw``)."""
    yaw = np.zeros(traj.shape[:-1])
    d = traj[..., 2:, :] - traj[..., :-2, :]
    yaw[..., 1:-1] = np.arctan2(d[..., 1], d[..., 0])
    last = traj[..., -1, :] - traj[..., -2, :]
    yaw[..., -1] = np.arctan2(last[..., 1], last[..., 0])
    start = np.broadcast_to(np.asarray(start_yaw, np.float64), yaw.shape[:-1])
    yaw[..., 0] = start
    static = np.linalg.norm(traj[..., -1, :] - traj[..., 0, :], axis=-1) < STATIC_DIST_M
    return np.where(static[..., None], start[..., None], yaw)


def box_corners(xy: F64, length: F64, width: F64, yaw: F64) -> F64:
    """Centres (..., 2), sizes (...,), yaw (...,) -> (..., 4, 2) corners."""
    dx = np.array([0.5, 0.5, -0.5, -0.5])
    dy = np.array([0.5, -0.5, -0.5, 0.5])
    lx, ly = length[..., None] * dx, width[..., None] * dy
    c, s = np.cos(yaw)[..., None], np.sin(yaw)[..., None]
    return np.stack((xy[..., None, 0] + c * lx - s * ly, xy[..., None, 1] + s * lx + c * ly), axis=-1)


def corners_inside(corners: F64, xy: F64, length: F64, width: F64, yaw: F64) -> NDArray[np.bool_]:
    """Any of ``corners`` (..., 4, 2) inside the box (..., centre, size, yaw) -> (...,) bool."""
    rel = corners - xy[..., None, :]
    c, s = np.cos(yaw)[..., None], np.sin(yaw)[..., None]
    lon = c * rel[..., 0] + s * rel[..., 1]
    lat = -s * rel[..., 0] + c * rel[..., 1]
    inside = (np.abs(lon) <= length[..., None] / 2) & (np.abs(lat) <= width[..., None] / 2)
    return np.asarray(inside.any(axis=-1))


def plan_collides(plans_5hz: F64, ego_lw_m: tuple[float, float], agent_xy: F64, agent_lw: F64, agent_yaw: F64,
                  agent_score: F64, motion_offsets: F64, motion_scores: F64, score_thresh: float) -> NDArray[np.bool_]:
    """Which candidate plans collide. ``plans_5hz`` (K, T, 2) cumulative 5 Hz positions; agents: centres
    (A, 2), (A, 2) length/width, yaw (A,), score (A,), ``motion_offsets`` (A, M, T', 2) per-step offsets,
    ``motion_scores`` (A, M). Returns (K,) bool."""
    k = plans_5hz.shape[0]
    if agent_xy.shape[0] == 0:
        return np.zeros(k, bool)
    plan = np.concatenate((np.zeros((k, 1, 2)), plans_5hz), axis=1)
    ego_yaw = trajectory_yaw(plan, 0.0)
    pi = list(PLAN_POINTS_5HZ)
    ego_xy, ego_yaw = plan[:, pi], ego_yaw[:, pi]  # (K, 2, 2), (K, 2)
    best = motion_scores.argmax(axis=1)
    traj = np.cumsum(motion_offsets[np.arange(len(best)), best], axis=1) + agent_xy[:, None]
    traj = np.concatenate((agent_xy[:, None], traj), axis=1)
    a_yaw = trajectory_yaw(traj, agent_yaw)
    mi = list(MOTION_STEPS)
    a_xy, a_yaw = traj[:, mi].copy(), a_yaw[:, mi]  # (A, 2, 2), (A, 2)
    a_xy[agent_score < score_thresh] = 1e6
    el = np.full((k, 1, 2), ego_lw_m[0] * DIM_SCALE)
    ew = np.full((k, 1, 2), ego_lw_m[1] * DIM_SCALE)
    al, aw = agent_lw[None, :, 0, None].repeat(2, -1), agent_lw[None, :, 1, None].repeat(2, -1)
    e_xy, e_yaw = ego_xy[:, None], ego_yaw[:, None]  # (K, 1, 2, ...)
    ego_c = box_corners(e_xy, el, ew, e_yaw)  # (K, 1, 2, 4, 2)
    ag_c = box_corners(a_xy[None], al, aw, a_yaw[None])  # (1, A, 2, 4, 2)
    hit = corners_inside(np.broadcast_to(ego_c, (k, len(best), 2, 4, 2)), a_xy[None], al, aw, a_yaw[None])
    hit |= corners_inside(np.broadcast_to(ag_c, (k, len(best), 2, 4, 2)), e_xy, el, ew, e_yaw)
    return np.asarray(hit.any(axis=(1, 2)))
