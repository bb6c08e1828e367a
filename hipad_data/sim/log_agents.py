"""Other actors of a log-replay run (reference/simulation.md 2.4): log replay (non-reactive, each track
interpolated to the tick: centre linear, yaw along the shortest arc) and IDM along each vehicle's logged path.

Frames: the clip's right-handed world frame, metres, seconds, radians.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from hipad_data.clip import Clip
from hipad_data.geometry import wrap_angle
from hipad_data.sim.criteria import TickObjects
from hipad_data.sim.vehicle_params import center_boxes_corners

F64 = NDArray[np.float64]
BOOL = NDArray[np.bool_]
STR = NDArray[np.str_]

VEHICLE_CLASSES = frozenset({"car", "truck", "bus", "trailer", "construction_vehicle", "motorcycle", "bicycle"})
STATIC_CLASSES = frozenset({"traffic_cone", "barrier"})
SKIPPED_CLASSES = frozenset({"traffic_light", "traffic_sign", "ignore"})
IDM_S0_M, IDM_T_S, IDM_A_MAX, IDM_B, IDM_DELTA = 1.0, 1.5, 1.0, 2.0, 4


@dataclass(frozen=True)
class LoggedTracks:
    """Tracks of a clip on the keyframe clock: t_s (K,), per track (N): boxes (K, N, 5) centre x, y, yaw, length,
    width, present (K, N), id (N,), category (N,), key (N,) collision list, type_id (N,), static (N,)."""

    t_s: F64
    boxes: F64
    present: BOOL
    id: STR
    category: STR
    key: STR
    type_id: STR
    static: BOOL

    def at(self, t: float) -> tuple[F64, BOOL]:
        """Boxes (N, 5) and presence (N,) at time t (between two keyframes only where present at both)."""
        k = int(np.clip(np.searchsorted(self.t_s, t, side="right") - 1, 0, len(self.t_s) - 1))
        if k == len(self.t_s) - 1 or t <= self.t_s[0]:
            return self.boxes[k].copy(), self.present[k].copy()
        w = (t - self.t_s[k]) / (self.t_s[k + 1] - self.t_s[k])
        a, b = self.boxes[k], self.boxes[k + 1]
        out = a + w * (b - a)
        out[:, 2] = a[:, 2] + w * wrap_angle(b[:, 2] - a[:, 2])
        both = self.present[k] & self.present[k + 1]
        if w < 1e-9:
            return a.copy(), self.present[k].copy()
        return np.where(both[:, None], out, a), both

    def tick_objects(self, boxes: F64, present: BOOL) -> TickObjects:
        """The :class:`TickObjects` of the present tracks."""
        idx = np.flatnonzero(present)
        b = boxes[idx]
        return TickObjects(center_boxes_corners(b[:, :3], b[:, 3], b[:, 4]), self.id[idx], self.type_id[idx],
                           self.key[idx])


def logged_tracks(clip: Clip, t0_ns: int) -> LoggedTracks:
    """Every tracked object of ``clip`` (traffic lights and signs excluded) on the keyframe clock (s from t0)."""
    ag = clip.agents
    keep = ~np.isin(ag.category, list(SKIPPED_CLASSES))
    ids = np.unique(ag.track_id[keep])
    k = clip.n_frames
    n = len(ids)
    boxes = np.zeros((k, n, 5))
    present = np.zeros((k, n), bool)
    col = np.searchsorted(ids, ag.track_id[keep])
    fi = ag.frame_index[keep]
    boxes[fi, col, 0:2] = ag.center_m[keep, :2]
    boxes[fi, col, 2] = ag.yaw_rad[keep]
    boxes[fi, col, 3:5] = ag.size_m[keep, :2]
    present[fi, col] = True
    cat = np.empty(n, dtype=ag.category.dtype)
    cat[col] = ag.category[keep]
    state = ag.extra.get("state")
    static = np.zeros(n, bool)
    if state is not None:
        static[col] = np.asarray(state)[keep] == "static"
    is_static = np.isin(cat, list(STATIC_CLASSES)) | static
    key = np.where(cat == "pedestrian", "collisions_pedestrian",
                   np.where(is_static, "collisions_layout",
                            np.where(np.isin(cat, list(VEHICLE_CLASSES)), "collisions_vehicle", "collisions_layout")))
    type_id = np.where(cat == "pedestrian", "walker.pedestrian", np.where(is_static, "static.prop." + cat,
                                                                          "vehicle." + cat))
    # A CARLA type_id in the source (Bench2Drive) is the message's type and decides the list as CollisionTest
    # does: 'static' / 'traffic' (not 'sidewalk') -> layout, else 'vehicle' -> vehicle, else 'walker' -> pedestrian.
    src = np.empty(n, dtype=ag.source_category.dtype)
    src[col] = ag.source_category[keep]
    src = src.astype(str)
    carla = np.zeros(n, bool)
    for prefix in ("vehicle.", "walker.", "static.", "traffic."):
        carla |= np.char.startswith(src, prefix)
    layout = (np.char.find(src, "static") >= 0) | (np.char.find(src, "traffic") >= 0)
    layout &= np.char.find(src, "sidewalk") < 0
    carla_key = np.where(layout, "collisions_layout", np.where(np.char.find(src, "vehicle") >= 0,
                                                               "collisions_vehicle", "collisions_pedestrian"))
    key = np.where(carla, carla_key, key)
    type_id = np.where(carla, src, type_id)
    t_s = np.asarray((clip.keyframes.timestamp_ns - t0_ns) * 1e-9, float)
    return LoggedTracks(t_s, boxes, present, ids.astype(str), cat.astype(str), key.astype(str),
                        type_id.astype(str), is_static)


class IDMAgents:
    """IDM along each dynamic vehicle's logged path (the proposed fallback without lane topology): the path
    geometry is kept, IDM sets the speed (target = the maximum logged speed, at least 1 m/s); the leader is the
    nearest other box (or the ego) within half a lane of the path ahead. Other tracks replay the log."""

    def __init__(self, tracks: LoggedTracks) -> None:
        """tracks: the clip's :class:`LoggedTracks`."""
        self.tracks = tracks
        pres = tracks.present
        self.vehicle = np.isin(tracks.category, list(VEHICLE_CLASSES)) & ~tracks.static & pres[0]
        self.paths: dict[int, tuple[F64, F64, F64]] = {}
        self.s = np.zeros(len(tracks.id))
        self.v = np.zeros(len(tracks.id))
        self.v0 = np.ones(len(tracks.id))
        for i in np.flatnonzero(self.vehicle):
            k = np.flatnonzero(pres[:, i])
            xy = tracks.boxes[k, i, :2]
            seg = np.linalg.norm(np.diff(xy, axis=0), axis=1)
            s = np.concatenate([[0.0], np.cumsum(seg)])
            if s[-1] < 1.0:
                self.vehicle[i] = False
                continue
            self.paths[int(i)] = (s, xy, tracks.boxes[k, i, 2])
            dt = np.diff(tracks.t_s[k])
            speeds = seg / np.maximum(dt, 1e-9)
            self.v[i] = speeds[0]
            self.v0[i] = max(float(speeds.max()), 1.0)

    def step(self, t: float, dt_s: float, ego_corners: F64) -> tuple[F64, BOOL]:
        """Advance the IDM vehicles by dt_s and return every track's boxes (N, 5) and presence (N,) at t."""
        boxes, present = self.tracks.at(t)
        for i, (s, xy, yaw) in self.paths.items():
            boxes[i, 0] = np.interp(self.s[i], s, xy[:, 0])
            boxes[i, 1] = np.interp(self.s[i], s, xy[:, 1])
            boxes[i, 2] = np.interp(self.s[i], s, np.unwrap(yaw))
            present[i] = self.s[i] < s[-1]
        centres = np.concatenate([boxes[present, :2], ego_corners.mean(0)[None]], axis=0)
        for i in self.paths:
            if not present[i]:
                continue
            h = np.array([np.cos(boxes[i, 2]), np.sin(boxes[i, 2])])
            rel = centres - boxes[i, :2]
            along = rel @ h
            lat = np.abs(rel @ np.array([-h[1], h[0]]))
            ahead = (along > 0.5) & (lat < 1.75)
            gap = float(along[ahead].min() - boxes[i, 3]) if ahead.any() else 1e3
            v = self.v[i]
            s_star = IDM_S0_M + v * IDM_T_S + v * v / (2 * np.sqrt(IDM_A_MAX * IDM_B))
            acc = IDM_A_MAX * (1 - (v / self.v0[i]) ** IDM_DELTA - (s_star / max(gap, IDM_S0_M)) ** 2)
            self.v[i] = max(0.0, v + float(np.clip(acc, -IDM_B, IDM_A_MAX)) * dt_s)
            self.s[i] += self.v[i] * dt_s
        return boxes, present
