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
from hipad_data.sim.box_overlap import boxes_overlap_sparse, segment_hits_box
from hipad_data.sim.pdm_map import EgoAreas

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
    """Objects padded over N samples: boxes (N, S, M, 5) centre x, y, yaw, length, width; corners (N, S, M, 4, 2);
    valid (N, S, M); speed (N, S, M); is_agent (N, M)."""

    boxes: F64
    corners: F64
    valid: BOOL
    speed: F64
    is_agent: BOOL


def _angle_to(rear: F64, heading: F64, target: F64) -> F64:
    """|angle| (rad) between the heading and the direction rear -> target (broadcast (..., 2))."""
    d = target - rear
    return np.abs(wrap_angle(np.arctan2(d[..., 1], d[..., 0]) - heading))


def first_true(mask: BOOL, axis: int) -> NDArray[np.int64]:
    """Index of the first True along ``axis`` (the axis length where there is none)."""
    n = mask.shape[axis]
    return np.asarray(np.where(mask.any(axis), mask.argmax(axis), n), np.int64)


def no_at_fault_collision(states: F64, ego_corners: F64, objs: BatchObjects, areas: EgoAreas) -> tuple[F64, BOOL]:
    """NC (N,) in {0, 0.5, 1} and the (N, T, M) overlap mask. Each object is judged at its first contact (later
    contacts with the same object are skipped, as NAVSIM's collided-token list does)."""
    n, t = states.shape[:2]
    oc = objs.corners[:, :t]
    hit = boxes_overlap_sparse(ego_corners[:, :, None], oc) & objs.valid[:, :t]
    first = first_true(hit, axis=1)  # (N, M)
    has = first < t
    ft = np.minimum(first, t - 1)
    ni = np.arange(n)[:, None]
    mi = np.arange(hit.shape[2])[None, :]
    ego_v = states[ni, ft, StateIndex.VX]
    obj_v = objs.speed[ni, ft, mi]
    rear = states[ni, ft, :2]
    heading = states[ni, ft, StateIndex.HEADING]
    centre = objs.boxes[ni, ft, mi, :2]
    ec = ego_corners[ni, ft]  # (N, M, 4, 2)
    front = segment_hits_box(ec[..., 0, :], ec[..., 1, :], oc[ni, ft, mi])
    lateral_fault = areas.multiple_lanes[ni, ft] | areas.non_drivable[ni, ft]
    stopped_ego = ego_v <= STOPPED_SPEED_MPS
    stopped_track = ~objs.is_agent | (obj_v <= STOPPED_SPEED_MPS)
    rear_hit = _angle_to(rear, heading, centre) > np.deg2rad(BEHIND_DEG)
    fault = ~stopped_ego & (stopped_track | (~rear_hit & (front | lateral_fault)))
    fault &= has
    score = np.where(objs.is_agent, AGENT_COLLISION_SCORE, OBJECT_COLLISION_SCORE)
    nc = np.where(fault, score, 1.0).min(axis=1, initial=1.0)
    return nc, hit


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


def time_to_collision(states: F64, ego_corners: F64, objs: BatchObjects, areas: EgoAreas, last_step: int) -> F64:
    """TTC (N,) in {0, 1}: ego polygons of steps 0..last_step projected 0 / 0.3 / 0.6 / 0.9 s at constant speed
    and heading against the objects of step t + k. An intersecting object violates when ahead (30 deg), or when
    the ego is in multiple lanes / off the drivable area / with the rear axle in an intersection and the object
    is not behind (150 deg); otherwise it is ignored from then on."""
    n, t_sim = states.shape[:2]
    s_obj = objs.boxes.shape[1]
    ts = np.arange(min(last_step, t_sim - 1) + 1)
    ks = np.array(TTC_STEPS)
    v = states[:, ts, StateIndex.VX]
    psi = states[:, ts, StateIndex.HEADING]
    dt = 0.1
    shift = (v[:, :, None] * ks[None, None, :] * dt)[..., None] * np.stack([np.cos(psi), np.sin(psi)], -1)[:, :, None]
    ego = ego_corners[:, ts][:, :, None] + shift[..., None, :]  # (N, Tt, K, 4, 2)
    tk = ts[:, None] + ks[None, :]  # (Tt, K)
    ok_step = tk < s_obj
    tk_c = np.minimum(tk, s_obj - 1)
    oc = objs.corners[:, tk_c]  # (N, Tt, K, M, 4, 2)
    valid = objs.valid[:, tk_c] & ok_step[None, :, :, None]
    moving = v >= TTC_MIN_SPEED_MPS
    hit = boxes_overlap_sparse(ego[:, :, :, None], oc) & valid & moving[:, :, None, None]
    rear = states[:, ts, None, None, :2]
    heading = psi[:, :, None, None]
    centre = objs.boxes[:, tk_c, :, :2]
    ang = _angle_to(rear, heading, centre)
    risky = (areas.multiple_lanes | areas.non_drivable | areas.rear_in_intersection)[:, ts, None, None]
    viol = (ang < np.deg2rad(AHEAD_DEG)) | (risky & (ang <= np.deg2rad(BEHIND_DEG)))
    m = hit.shape[-1]
    flat_hit = hit.reshape(n, -1, m)
    flat_viol = viol.reshape(n, -1, m)
    first_ignore = first_true(flat_hit & ~flat_viol, axis=1)
    first_viol = first_true(flat_hit & flat_viol, axis=1)
    return np.where((first_viol < first_ignore).any(axis=1), 0.0, 1.0)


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
