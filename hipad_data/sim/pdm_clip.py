"""A :class:`PDMScene` for one keyframe of a converted clip (reference/simulation.md 1.7: what the cache supports
and the toolkit's documented choices where NAVSIM's metric cache has more).

Choices (named in every report): the ego is the Pacifica of NAVSIM with its rear axle at the logged ego origin
(nuScenes: the rear axle; Bench2Drive: the vehicle centre, so the rear axle is placed 1.461 m behind it); lanes
on route = the lane polygons the logged ego centre crosses from 2 s before to 8 s after the keyframe; the
centreline = the logged ego path (box centre), extended straight by 50 m; the reference progress = the logged
human's 4-s progress along it (instead of PDM-Closed); objects interpolated per track between keyframes, present
between a track's first and last sample; red lights (B2D only) = the trigger polygons while an ego-affecting light
is red; nuScenes has no light states (TLC = 1, flagged).
"""

from __future__ import annotations

import numpy as np
import shapely
from numpy.typing import NDArray
from shapely.geometry import Polygon

from hipad_data.clip import Clip
from hipad_data.errors import HipadInputError
from hipad_data.geometry import yaw_from_quat
from hipad_data.kinematics import interpolate
from hipad_data.sim.bicycle import N_STATE, StateIndex
from hipad_data.sim.log_agents import logged_tracks
from hipad_data.sim.pdm_map import PDMMap
from hipad_data.sim.pdm_scene import PDMScene
from hipad_data.sim.vehicle_params import PACIFICA

F64 = NDArray[np.float64]
MAP_LAYERS = ("drivable_area", "lane")
N_OBJECT_STEPS = 51  # 5 s at 10 Hz (v1 reads 0..5 s)
HORIZON_S = 4.0
HISTORY_STEPS = 15
AGENT_CLASSES = frozenset({"car", "truck", "bus", "trailer", "construction_vehicle", "motorcycle", "bicycle",
                           "pedestrian"})


def clip_map_polygons(clip: Clip) -> dict[str, list[Polygon]]:
    """The schema-2 polygon layers of a clip by kind; raises when a clip has none of them (an old cache)."""
    m = clip.map
    out: dict[str, list[Polygon]] = {"drivable_area": [], "lane": [], "intersection": []}
    for k in range(len(m)):
        kind = str(m.kind[k])
        if kind in out and m.is_polygon[k]:
            p = m.points(k)[:, :2]
            if len(p) >= 3:
                out[kind].append(shapely.make_valid(Polygon(p)) if not Polygon(p).is_valid else Polygon(p))
    if not any(out[k] for k in MAP_LAYERS):
        raise HipadInputError("the clip has no drivable_area / lane map layers (a cache before schema 2, or a "
                              "source without a map): re-convert it", file=clip.clip_id, field="map.kind")
    return out


def _ego_series(clip: Clip) -> tuple[F64, F64, F64, F64, F64, F64]:
    e = clip.ego
    t = e.timestamp_ns
    yaw = np.unwrap(yaw_from_quat(e.rotation_wxyz))
    xy = e.translation_m[:, :2].copy()
    if clip.provenance.source == "bench2drive":
        xy -= PACIFICA.center_offset_m * np.stack([np.cos(yaw), np.sin(yaw)], -1)
    v = np.nan_to_num(e.velocity_mps[:, 0] * np.cos(yaw) + e.velocity_mps[:, 1] * np.sin(yaw))
    a = np.nan_to_num(e.acceleration_mps2[:, 0] * np.cos(yaw) + e.acceleration_mps2[:, 1] * np.sin(yaw))
    w = np.nan_to_num(e.yaw_rate_radps)
    return t.astype(np.float64), xy, yaw, v, a, w


def _state(xy: F64, yaw: float, v: float, a: float, w: float) -> F64:
    s = np.zeros(N_STATE)
    s[StateIndex.X], s[StateIndex.Y], s[StateIndex.HEADING] = xy[0], xy[1], yaw
    s[StateIndex.VX], s[StateIndex.AX], s[StateIndex.YAW_RATE] = v, a, w
    # no road-wheel angle in the logs: delta_0 = atan(L x yaw_rate / v) above 0.5 m/s (proposed)
    s[StateIndex.STEERING_ANGLE] = np.arctan(PACIFICA.wheelbase_m * w / v) if v > 0.5 else 0.0
    return s


def keyframe_scene(clip: Clip, k: int, pdm_map: PDMMap | None = None) -> PDMScene | None:
    """The PDM scene at keyframe ``k`` (None when the log has less than 4 s after it)."""
    polys = clip_map_polygons(clip)
    t_ns, xy, yaw, v, a, w = _ego_series(clip)
    t0 = float(clip.keyframes.timestamp_ns[k])
    if t_ns[-1] < t0 + HORIZON_S * 1e9 - 1e6:
        return None
    series = np.column_stack([xy, yaw, v, a, w])

    def q(ts: list[float] | F64) -> F64:
        return interpolate(t_ns.astype(np.int64), series, np.asarray(ts, np.int64))

    now = q([t0])[0]
    init = _state(now[:2], float(now[2]), float(now[3]), float(now[4]), float(now[5]))
    hist_t = t0 - 1e8 * np.arange(HISTORY_STEPS, 0, -1)
    hist_t = hist_t[hist_t >= t_ns[0]]
    h = q(hist_t) if len(hist_t) else np.zeros((0, 6))
    history = np.stack([_state(r[:2], float(r[2]), float(r[3]), float(r[4]), float(r[5])) for r in h]) if len(
        h) else np.zeros((0, N_STATE))
    if pdm_map is None:
        pdm_map = clip_pdm_map(clip, polys, k)
    def centre(r: F64) -> F64:
        return np.asarray(r[:2] + PACIFICA.center_offset_m * np.array([np.cos(r[2]), np.sin(r[2])]), float)

    fut = q([t0 + HORIZON_S * 1e9])[0]
    s0, _ = pdm_map.project(centre(now)[None])
    s1, _ = pdm_map.project(centre(fut)[None])
    tracks = logged_tracks(clip, int(t0))
    boxes = np.zeros((N_OBJECT_STEPS, len(tracks.id), 5))
    present = np.zeros((N_OBJECT_STEPS, len(tracks.id)), bool)
    for i in range(N_OBJECT_STEPS):
        boxes[i], present[i] = tracks.at(0.1 * i)
    speed = np.zeros(present.shape)
    speed[:-1] = np.linalg.norm(np.diff(boxes[:, :, :2], axis=0), axis=-1) / 0.1
    speed[-1] = speed[-2]
    is_agent = np.isin(tracks.category, list(AGENT_CLASSES))
    red_polys, red_active = _red_lights(clip, tracks.t_s, t0)
    return PDMScene(initial_state=init, objects=boxes, object_valid=present, object_speed=speed,
                    object_is_agent=is_agent, object_id=tracks.id, red_lights=red_polys, red_light_active=red_active,
                    pdm_map=pdm_map, reference_progress_m=float(max(s1[0] - s0[0], 0.0)), history=history,
                    has_light_states="light_state" in clip.agents.extra)


def clip_pdm_map(clip: Clip, polys: dict[str, list[Polygon]], k: int) -> PDMMap:
    """The PDM map of keyframe k: every polygon of the clip, on-route lanes from the logged path near k, and the
    logged path (box centre) as centreline, extended straight by 50 m at both ends."""
    t_ns, xy, yaw, _, _, _ = _ego_series(clip)
    c = xy + PACIFICA.center_offset_m * np.stack([np.cos(yaw), np.sin(yaw)], -1)
    keep = np.concatenate([[True], np.linalg.norm(np.diff(c, axis=0), axis=1) > 0.05])
    line = c[keep]
    if len(line) < 2:
        h = np.array([np.cos(yaw[0]), np.sin(yaw[0])])
        line = np.stack([c[0], c[0] + 0.1 * h])
    d0 = (line[1] - line[0]) / max(float(np.linalg.norm(line[1] - line[0])), 1e-9)
    d1 = (line[-1] - line[-2]) / max(float(np.linalg.norm(line[-1] - line[-2])), 1e-9)
    line = np.concatenate([[line[0] - 50.0 * d0], line, [line[-1] + 50.0 * d1]])
    t0 = float(clip.keyframes.timestamp_ns[k])
    near = (t_ns >= t0 - 2e9) & (t_ns <= t0 + 8e9)
    pts = c[near]
    on_route = np.array([bool(shapely.contains_xy(p, pts[:, 0], pts[:, 1]).any()) for p in polys["lane"]], bool)
    return PDMMap(drivable=polys["drivable_area"], lanes=polys["lane"], lane_on_route=on_route,
                  intersections=polys["intersection"], centerline=line)


def _red_lights(clip: Clip, kf_t_s: F64, t0_ns: float) -> tuple[list[Polygon], NDArray[np.bool_]]:
    m = clip.map
    polys = [Polygon(m.points(k)[:, :2]) for k in range(len(m))
             if m.kind[k] == "traffic_light_trigger" and len(m.points(k)) >= 3]
    active = np.zeros((N_OBJECT_STEPS, len(polys)), bool)
    ag = clip.agents
    st = ag.extra.get("light_state")
    if st is None or not polys:
        return polys, active
    red = (ag.category == "traffic_light") & (np.char.lower(np.asarray(st, str)) == "red")
    aff = ag.extra.get("affects_ego")
    if aff is not None:
        red &= np.asarray(aff, bool)
    red_kf = np.zeros(clip.n_frames, bool)
    red_kf[ag.frame_index[red]] = True
    for i in range(N_OBJECT_STEPS):
        kk = min(max(int(np.searchsorted(kf_t_s, 0.1 * i, side="right")) - 1, 0), clip.n_frames - 1)
        active[i] = red_kf[kk]
    return polys, active
