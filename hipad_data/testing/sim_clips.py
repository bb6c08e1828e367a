"""Synthetic Bench2Drive-like clips for the log-replay simulator (built as :class:`Clip` objects directly): an ego
driving a straight road, a left curve or a stop-and-go profile at 10 Hz, a lead car keeping its distance, a
parked car at the roadside and a pedestrian on the pavement, and the lane centre line and dividers in the map.

Right-handed world frame, metres, seconds. Every clip is "clean": the logged ego has no infraction.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from hipad_data._arrays import strings
from hipad_data.clip import Agents, CameraRig, Clip, EgoTrack, Keyframes, MapElements, Provenance
from hipad_data.geometry import quat_from_yaw

F64 = NDArray[np.float64]
KINDS = ("straight", "curve", "stop_and_go")
DT_S = 0.1


def _path(kind: str, s: F64) -> tuple[F64, F64]:
    """Positions (n, 2) and headings (n,) at arc lengths s along the clip's road (x0 = (100, 50))."""
    if kind != "curve":
        return np.stack([100.0 + s, np.full_like(s, 50.0)], -1), np.zeros_like(s)
    r, s1 = 30.0, 40.0
    s2 = s1 + r * np.pi / 2
    xy = np.zeros((len(s), 2))
    h = np.zeros(len(s))
    a = s <= s1
    xy[a] = np.stack([s[a], np.zeros(a.sum())], -1)
    b = (s > s1) & (s <= s2)
    th = (s[b] - s1) / r
    xy[b] = np.stack([s1 + r * np.sin(th), r * (1 - np.cos(th))], -1)
    h[b] = th
    c = s > s2
    xy[c] = np.stack([np.full(c.sum(), s1 + r), r + (s[c] - s2)], -1)
    h[c] = np.pi / 2
    return xy + np.array([100.0, 50.0]), h


def _speed(kind: str, t: F64) -> F64:
    """8 m/s; stop_and_go: 8 m/s until 4 s, brake at 2 m/s^2 to a stop at 8 s, wait 2 s, accelerate at 2 m/s^2."""
    if kind != "stop_and_go":
        return np.full_like(t, 8.0)
    return np.where(t <= 4.0, 8.0, np.where(t <= 8.0, 8.0 - 2.0 * (t - 4.0),
                                            np.where(t <= 10.0, 0.0, np.minimum(2.0 * (t - 10.0), 8.0))))


def make_sim_clip(kind: str = "straight", duration_s: float = 20.0, index: int = 0) -> Clip:
    """A clean synthetic route clip of ``kind`` (straight, curve, stop_and_go), 10 Hz, ``duration_s`` long."""
    if kind not in KINDS:
        raise ValueError(f"kind must be one of {KINDS}")
    n = round(duration_s / DT_S) + 1
    t = np.arange(n, dtype=np.float64) * DT_S
    v = _speed(kind, t)
    s = np.concatenate([[0.0], np.cumsum(0.5 * (v[1:] + v[:-1]) * DT_S)])
    xy, h = _path(kind, s)
    t_ns = (1_700_000_000_000_000_000 + np.round(t * 1e9)).astype(np.int64)
    xyz = np.concatenate([xy, np.zeros((n, 1))], 1)
    q = quat_from_yaw(h)
    vel = np.stack([v * np.cos(h), v * np.sin(h), np.zeros(n)], -1)
    acc = np.gradient(vel, t, axis=0)
    yaw_rate = np.gradient(np.unwrap(h), t)
    tokens = strings([f"{i:05d}" for i in range(n)])
    ego = EgoTrack(t_ns, tokens, xyz, q, vel, acc, yaw_rate)
    keyframes = Keyframes(t_ns, tokens, xyz, q)
    # actors: a lead car 20 m ahead on the path with the ego's speed profile, a parked car 4.5 m to the right
    # 30 m ahead, a pedestrian on the pavement 7 m to the left.
    lead_xy, lead_h = _path(kind, s + 20.0)
    nrm0 = np.stack([-np.sin(h[0]), np.cos(h[0])])
    p_xy, p_h = _path(kind, np.array([30.0]))
    p_n = np.stack([-np.sin(p_h), np.cos(p_h)], -1)[0]
    rows = []
    for i in range(n):
        rows.append(("lead", "car", *lead_xy[i], lead_h[i], 4.6, 1.9))
        rows.append(("parked", "car", *(p_xy[0] - 4.5 * p_n), p_h[0], 4.6, 1.9))
        rows.append(("walker", "pedestrian", *(xy[0] + 7.0 * nrm0 + np.array([0.3 * DT_S * i, 0.0])), 0.0,
                     0.6, 0.6))
    m = len(rows)
    yaw = np.array([r[4] for r in rows], float)
    agents = Agents(
        frame_index=np.repeat(np.arange(n, dtype=np.int32), 3), track_id=strings([r[0] for r in rows]),
        token=strings([""] * m), category=strings([r[1] for r in rows]), source_category=strings([r[1] for r in rows]),
        center_m=np.array([[r[2], r[3], 0.8] for r in rows]), size_m=np.array([[r[5], r[6], 1.6] for r in rows]),
        yaw_rad=yaw, rotation_wxyz=quat_from_yaw(yaw), velocity_mps=np.full((m, 2), np.nan),
        num_lidar_pts=np.full(m, -1, np.int32), num_radar_pts=np.full(m, -1, np.int32),
        attribute=strings([""] * m), visibility=strings([""] * m),
        extra={"state": strings(["static" if r[0] == "parked" else "dynamic" for r in rows])})
    road_s = np.arange(-20.0, s[-1] + 60.0, 1.0)
    rxy, rh = _path(kind, np.maximum(road_s, 0.0))
    rxy[road_s < 0] = rxy[0] + road_s[road_s < 0, None] * np.stack([np.cos(rh[0]), np.sin(rh[0])])
    nrm = np.stack([-np.sin(rh), np.cos(rh)], -1)
    # lane lines, then the schema-2 polygon layers: the lane (centre line +- 1.75 m), an opposite lane beside it,
    # the drivable area (both lanes) and, on the curve, the curved stretch as an intersection
    left, right, far = rxy + 1.75 * nrm, rxy - 1.75 * nrm, rxy + 5.25 * nrm
    lane = np.concatenate([right, left[::-1]])
    opposite = np.concatenate([left, far[::-1]])
    drivable = np.concatenate([right, far[::-1]])
    elems: list[tuple[str, str, str, bool, F64]] = [
        ("lane0", "lane_line", "Center", False, rxy), ("lane1", "lane_line", "Broken", False, left),
        ("lane2", "lane_line", "Solid", False, right), ("lane:lane0", "lane", "", True, lane),
        ("lane:opposite", "lane", "", True, opposite), ("drivable_area-0", "drivable_area", "", True, drivable)]
    if kind == "curve":
        bend = (road_s > 40.0) & (road_s < 40.0 + 15.0 * np.pi)
        elems.append(("intersection:bend", "intersection", "", True,
                      np.concatenate([right[bend], far[bend][::-1]])))
    pts = np.concatenate([np.concatenate([e[4], np.zeros((len(e[4]), 1))], 1) for e in elems])
    offs = np.cumsum([0] + [len(e[4]) for e in elems]).astype(np.int64)
    mp = MapElements(strings([e[0] for e in elems]), strings([e[1] for e in elems]), strings([e[2] for e in elems]),
                     np.array([e[3] for e in elems]), offs, pts)
    cid = f"SimClip{index}_{kind}"
    scenario = {"straight": "Straight", "curve": "Curve", "stop_and_go": "StopAndGo"}[kind]
    folder = f"{scenario}_Town05_Route{900 + index}_Weather1"
    prov = Provenance("bench2drive", "synthetic", folder, "Town05", "0.1.0",
                      attributes={"scenario": folder.split("_")[0]})
    return Clip(cid, prov, keyframes, ego, agents, mp, CameraRig.empty(n))
