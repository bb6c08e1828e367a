"""The PDM sub-metrics on simulated ego states (NAVSIM ``PDMScorer``; reference/simulation.md 1.4), vectorised
over N samples: NC, DAC, DDC, TLC, TTC, LK and the raw ego progress.

Inputs: ``states`` (N, T, 11) bicycle states (rear axle) at 0.1 s; ``objects`` (N, S, M, 5) padded per sample
with ``valid`` (N, S, M), ``speed`` (N, S, M), ``is_agent`` (N, M); ego corners (N, T, 4, 2) FL, FR, RR, RL.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum

import numpy as np
from numpy.typing import NDArray

from hipad_data.geometry import wrap_angle
from hipad_data.sim.bicycle import StateIndex
from hipad_data.sim.box_overlap import boxes_overlap, segment_hits_box
from hipad_data.sim.pdm_map import EgoAreas
from hipad_data.sim.vehicle_params import center_boxes_corners

F64 = NDArray[np.float64]
BOOL = NDArray[np.bool_]

STOPPED_SPEED_MPS = 0.05
TTC_MIN_SPEED_MPS = 0.005
AHEAD_DEG = 30.0
BEHIND_DEG = 150.0
TTC_STEPS = (0, 3, 6, 9)
DDC_HORIZON_STEPS = 11  # 1.0 s at 0.1 s, window includes the current step
DDC_THRESHOLDS_M = (2.0, 6.0)
LK_DISTANCE_M = 0.5
LK_STEPS = 20
#: Score of an at-fault collision with an agent (vehicle, pedestrian, bicycle) / with a static object.
AGENT_COLLISION_SCORE = 0.0
OBJECT_COLLISION_SCORE = 0.5


class CollisionType(IntEnum):
    """nuPlan / NAVSIM collision types."""

    STOPPED_EGO = 0
    STOPPED_TRACK = 1
    ACTIVE_FRONT = 2
    ACTIVE_REAR = 3
    ACTIVE_LATERAL = 4
    NONE = 5


@dataclass(frozen=True, slots=True)
class BatchObjects:
    """Objects padded over N samples: boxes (N, S, M, 5) centre x, y, yaw, length, width; valid (N, S, M); speed
    (N, S, M); is_agent (N, M); radius (N, S, M) half diagonals. Corners are built only for the pairs that may
    touch (:meth:`corners_at`)."""

    boxes: F64
    valid: BOOL
    speed: F64
    is_agent: BOOL
    radius: F64
    bounds: F64  # (N, M, 4) xmin, ymin, xmax, ymax of each track's circles over all steps (inf where never valid)

    def corners_at(self, n: NDArray[np.int64], s: NDArray[np.int64], m: NDArray[np.int64]) -> F64:
        """(P, 4, 2) corners of the boxes at index triples (n, s, m)."""
        b = self.boxes[n, s, m]
        return center_boxes_corners(b[:, :3], b[:, 3], b[:, 4])


def _angle_to(rear: F64, heading: F64, target: F64) -> F64:
    """|angle| (rad) between the heading and the direction rear -> target (broadcast (..., 2))."""
    d = target - rear
    return np.abs(wrap_angle(np.arctan2(d[..., 1], d[..., 0]) - heading))


def first_true(mask: BOOL, axis: int) -> NDArray[np.int64]:
    """Index of the first True along ``axis`` (the axis length where there is none)."""
    n = mask.shape[axis]
    return np.asarray(np.where(mask.any(axis), mask.argmax(axis), n), np.int64)


def candidate_pairs(ego_xy: F64, ego_r: float, objs: BatchObjects) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """(sample, object) pairs whose boxes' bounding rectangle over all steps meets the bounding rectangle of the
    ego centres ego_xy (N, ..., 2) grown by the ego radius; every other pair can never touch."""
    n = ego_xy.shape[0]
    flat = ego_xy.reshape(n, -1, 2)
    x, y = flat[..., 0], flat[..., 1]  # per coordinate: numpy's reductions over a middle axis of 2 are slow
    lox, loy, hix, hiy = x.min(1) - ego_r, y.min(1) - ego_r, x.max(1) + ego_r, y.max(1) + ego_r  # (N,)
    b = objs.bounds
    cand = ((b[..., 0] <= hix[:, None]) & (b[..., 1] <= hiy[:, None]) & (b[..., 2] >= lox[:, None])
            & (b[..., 3] >= loy[:, None]))
    pn, pm = np.nonzero(cand)
    return pn.astype(np.int64), pm.astype(np.int64)


def _near_ego_box(rel: F64, heading: F64, half_len: float, half_width: float, obj_r: F64) -> BOOL:
    """Conservative pre-test: the object's circle (centre offset rel (..., 2) from the ego box centre, radius obj_r)
    meets the ego box's bounding rectangle along the ego axes (a pair failing it cannot touch)."""
    c, s = np.cos(heading), np.sin(heading)
    lon = np.abs(rel[..., 0] * c + rel[..., 1] * s)
    lat = np.abs(-rel[..., 0] * s + rel[..., 1] * c)
    return np.asarray((lon <= half_len + obj_r) & (lat <= half_width + obj_r), bool)


def _ego_half_sizes(ego_corners: F64) -> tuple[float, float]:
    c = ego_corners[0, 0]
    return float(np.linalg.norm(c[0] - c[3])) / 2, float(np.linalg.norm(c[0] - c[1])) / 2


def _ego_radius(ego_corners: F64) -> float:
    c = ego_corners[0, 0]
    return float(np.linalg.norm(c[0] - c.mean(0)))


def no_at_fault_collision(states: F64, ego_corners: F64, objs: BatchObjects, areas: EgoAreas,
                          pairs: tuple[NDArray[np.int64], NDArray[np.int64]] | None = None) -> F64:
    """NC (N,) in {0, 0.5, 1}. Each object is judged at its first contact (later contacts with the same object are
    skipped, as NAVSIM's collided-token list does). ego_corners: (N, T, 4, 2). pairs: candidate (sample, object)
    pairs (a superset of those that touch; computed when None)."""
    n, t = states.shape[:2]
    m = objs.boxes.shape[2]
    ec_all = ego_corners.mean(-2)  # (N, T, 2) box centres
    r_e = _ego_radius(ego_corners)
    pn, pm = candidate_pairs(ec_all, r_e, objs) if pairs is None else pairs
    hl, hw = _ego_half_sizes(ego_corners)
    rel = objs.boxes[pn, :t, pm, :2] - ec_all[pn]  # (P, T, 2)
    near = _near_ego_box(rel, states[pn, :, StateIndex.HEADING], hl, hw, objs.radius[pn, :t, pm])
    near &= objs.valid[pn, :t, pm]
    pi, ti = np.nonzero(near)
    ni, mi = pn[pi], pm[pi]
    hit = np.zeros((n, t, m), bool)
    if len(ni):
        hit[ni, ti, mi] = boxes_overlap(ego_corners[ni, ti], objs.corners_at(ni, ti, mi))
    first = first_true(hit, axis=1)  # (N, M)
    nn, mm = np.nonzero(first < t)
    if not len(nn):
        return np.ones(n)
    ft = first[nn, mm]
    ego_v = states[nn, ft, StateIndex.VX]
    obj_v = objs.speed[nn, ft, mm]
    rear = states[nn, ft, :2]
    heading = states[nn, ft, StateIndex.HEADING]
    centre = objs.boxes[nn, ft, mm, :2]
    ec = ego_corners[nn, ft]
    front = segment_hits_box(ec[:, 0, :], ec[:, 1, :], objs.corners_at(nn, ft, mm))
    lateral_fault = areas.multiple_lanes[nn, ft] | areas.non_drivable[nn, ft]
    agent = objs.is_agent[nn, mm]
    stopped_ego = ego_v <= STOPPED_SPEED_MPS
    stopped_track = ~agent | (obj_v <= STOPPED_SPEED_MPS)
    rear_hit = _angle_to(rear, heading, centre) > np.deg2rad(BEHIND_DEG)
    fault = ~stopped_ego & (stopped_track | (~rear_hit & (front | lateral_fault)))
    score = np.where(agent, AGENT_COLLISION_SCORE, OBJECT_COLLISION_SCORE)
    nc = np.ones(n)
    np.minimum.at(nc, nn[fault], score[fault])
    return nc


def drivable_area_compliance(areas: EgoAreas) -> F64:
    """DAC (N,): 0 if any corner leaves the drivable area at any step."""
    return np.where(areas.non_drivable.any(axis=1), 0.0, 1.0)


def driving_direction_compliance(center: F64, areas: EgoAreas) -> F64:
    """DDC (N,) in {0, 0.5, 1}: worst 1-s sum of the centre's travel while oncoming (outside intersections)."""
    n, t = center.shape[0], center.shape[1]
    step = np.zeros((n, t))
    step[:, 1:] = np.linalg.norm(np.diff(center, axis=1), axis=-1)
    step = np.where(areas.oncoming & ~areas.center_in_intersection, step, 0.0)
    c = np.concatenate([np.zeros((n, 1)), np.cumsum(step, axis=1)], axis=1)
    h = DDC_HORIZON_STEPS
    idx = np.arange(t)
    window = c[:, idx + 1] - c[:, np.maximum(idx + 1 - h, 0)]
    worst = window.max(axis=1)
    return np.where(worst < DDC_THRESHOLDS_M[0], 1.0, np.where(worst < DDC_THRESHOLDS_M[1], 0.5, 0.0))


def time_to_collision(states: F64, ego_corners: F64, objs: BatchObjects, areas: EgoAreas,
                      last_steps: tuple[int, ...]) -> tuple[list[F64], tuple[NDArray[np.int64], NDArray[np.int64]]]:
    """TTC (N,) in {0, 1} for each of ``last_steps``: ego polygons of steps 0..last_step projected 0 / 0.3 / 0.6 /
    0.9 s at constant speed and heading against the objects of step t + k. An intersecting object violates when
    ahead (30 deg), or when the ego is in multiple lanes / off the drivable area / with the rear axle in an
    intersection and the object is not behind (150 deg); otherwise it is ignored from then on. Also returns the
    candidate (sample, object) pairs (every step's ego, projected or not), which :func:`no_at_fault_collision`
    can reuse."""
    n, t_sim = states.shape[:2]
    s_obj, m = objs.boxes.shape[1], objs.boxes.shape[2]
    ts = np.arange(min(max(last_steps), t_sim - 1) + 1)
    ks = np.array(TTC_STEPS)
    v = states[:, ts, StateIndex.VX]
    psi = states[:, ts, StateIndex.HEADING]
    dir_ = np.stack([np.cos(psi), np.sin(psi)], -1)  # (N, Tt, 2)
    shift = (v[:, :, None] * ks[None, None, :] * 0.1)[..., None] * dir_[:, :, None]  # (N, Tt, K, 2)
    centre = ego_corners[:, ts].mean(-2)[:, :, None] + shift  # (N, Tt, K, 2)
    tk = ts[:, None] + ks[None, :]
    ok_step = tk < s_obj
    tk_c = np.minimum(tk, s_obj - 1)
    moving = v >= TTC_MIN_SPEED_MPS
    out = [np.ones(n) for _ in last_steps]
    # candidates: bounding rectangles over the horizon meet, then circles meet (the object at t + k, the ego)
    r_e = _ego_radius(ego_corners)
    pn, pm = candidate_pairs(centre, r_e, objs)
    if not len(pn):
        return out, (pn, pm)
    ix = (pn[:, None, None], tk_c[None], pm[:, None, None])
    hl, hw = _ego_half_sizes(ego_corners)
    rel = objs.boxes[ix][..., :2] - centre[pn]  # (P, Tt, K, 2)
    near_box = _near_ego_box(rel, psi[pn][:, :, None], hl, hw, objs.radius[ix])
    valid = objs.valid[pn[:, None, None], tk_c[None], pm[:, None, None]]
    near = near_box & valid & ok_step[None] & moving[pn][:, :, None]
    pi, ti, ki = np.nonzero(near)
    ni, mi = pn[pi], pm[pi]
    if not len(ni):
        return out, (pn, pm)
    ego = ego_corners[ni, ti] + shift[ni, ti, ki][:, None, :]
    si = tk_c[ti, ki]
    hit = boxes_overlap(ego, objs.corners_at(ni, si, mi))
    ni, ti, ki, mi, si = ni[hit], ti[hit], ki[hit], mi[hit], si[hit]
    ang = _angle_to(states[ni, ti, :2], psi[ni, ti], objs.boxes[ni, si, mi, :2])
    risky = (areas.multiple_lanes | areas.non_drivable | areas.rear_in_intersection)[ni, ti]
    viol = (ang < np.deg2rad(AHEAD_DEG)) | (risky & (ang <= np.deg2rad(BEHIND_DEG)))
    order = ti * len(ks) + ki
    for j, last in enumerate(last_steps):
        keep = ti <= last
        big = len(ts) * len(ks) + 1
        first_ignore = np.full((n, m), big)
        first_viol = np.full((n, m), big)
        a = keep & ~viol
        np.minimum.at(first_ignore, (ni[a], mi[a]), order[a])
        b = keep & viol
        np.minimum.at(first_viol, (ni[b], mi[b]), order[b])
        out[j] = np.where((first_viol < first_ignore).any(axis=1), 0.0, 1.0)
    return out, (pn, pm)


def lane_keeping(distance: F64, in_intersection: BOOL) -> F64:
    """LK (N,): 0 if the centre stays more than 0.5 m from the centreline for 20 consecutive steps; steps in an
    intersection neither count nor reset. distance, in_intersection: (N, T)."""
    n, t = distance.shape
    count = np.zeros(n, np.int64)
    fail = np.zeros(n, bool)
    for i in range(t):
        off = distance[:, i] > LK_DISTANCE_M
        skip = in_intersection[:, i]
        count = np.where(skip, count, np.where(off, count + 1, 0))
        fail |= count >= LK_STEPS
    return np.where(fail, 0.0, 1.0)
