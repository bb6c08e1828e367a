"""One Bench2Drive-style log-replay route on a clip (reference/simulation.md 2.1-2.7): 20 Hz ticks of planner ->
PID controller -> ``carla_mkz_fit`` vehicle -> agents (log or IDM) -> criteria -> termination.

The route is the logged ego path resampled every 1 m; the ego starts at the first logged pose and speed.
A camera-based planner (``uses_cameras = True``) either reads the log's images (the pose gate stops the run once
the simulated pose leaves the logged one) or, given a :class:`~hipad_data.sim.cameras.CameraRenderer`, gets the
cameras re-drawn at the simulated pose (``Observation.cameras``; no gate).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from hipad_data.clip import Clip
from hipad_data.errors import HipadInputError
from hipad_data.geometry import yaw_from_quat
from hipad_data.sim.cameras import CameraFeed, CameraRenderer, TickActors, pose_matrix
from hipad_data.sim.criteria import Blocked, Collisions
from hipad_data.sim.criteria_lanes import InRoute, OutsideRouteLanes
from hipad_data.sim.criteria_route import (
    DEFAULT_SPEED_LIMIT_KMH,
    MinSpeed,
    RouteTimeout,
    YieldToEmergencyVehicle,
    is_emergency,
)
from hipad_data.sim.criteria_signals import RedLights, StopSigns, light_triggers, stop_triggers
from hipad_data.sim.lane_map import lane_map
from hipad_data.sim.log_agents import VEHICLE_CLASSES, IDMAgents, LoggedTracks, logged_tracks
from hipad_data.sim.metric_info import MetricLog
from hipad_data.sim.pid_controller import HIPAD, ControllerConfig, PIDController
from hipad_data.sim.planners import Observation, Planner, PlannerOutput, world_to_ego
from hipad_data.sim.records import INFRACTION_KEYS, RouteOutcome
from hipad_data.sim.route import Route, RouteCompletion, resample_route
from hipad_data.sim.vehicle_model import CARLA_MKZ_FIT, VehicleModelParams, VehicleState, step
from hipad_data.sim.vehicle_params import MKZ_2020, NUSCENES_EGO, VehicleParameters

F64 = NDArray[np.float64]

TICK_S = 0.05
MAX_TICKS = 4000  # leaderboard TickRuntimeError when tick_count > 4000 (200 s)
ROUTE_AHEAD_M = 60.0
LANE_MARGIN_M = 60.0  # lanes farther than this from the route are dropped (speed only)


@dataclass(frozen=True)
class SimConfig:
    """A log-replay run: agents 'log' or 'idm'; controller and vehicle model; max_ticks (the leaderboard's 4000);
    ego: footprint (None: MKZ 2020 on Bench2Drive, the nuScenes ego elsewhere). pose_gate: see below.
    """

    agents: str = "log"
    controller: ControllerConfig = HIPAD
    vehicle: VehicleModelParams = CARLA_MKZ_FIT
    max_ticks: int = MAX_TICKS
    ego: VehicleParameters | None = None
    #: Camera-based planners (``uses_cameras = True``) see the log's images: the run stops once the simulated pose
    #: leaves the logged one by more than these metres / degrees (proposed, not upstream). None: never. Not
    #: applied when ``run_route`` gets a renderer (the cameras are then re-drawn at the simulated pose).
    pose_gate: tuple[float, float] | None = (2.0, 15.0)
    #: With a renderer: re-draw the cameras at this rate (Hz; the images are held in between, their
    #: ``image_from_ego`` following the ego). None: every 20 Hz tick.
    camera_hz: float | None = None
    #: The road speed limit of ``route_timeout`` (km/h; the cache has none: CARLA's default).
    speed_limit_kmh: float = DEFAULT_SPEED_LIMIT_KMH


@dataclass
class RouteRun:
    """The result of one route: its :class:`RouteOutcome` and the per-tick comfort log (``metric_info.json``)."""

    outcome: RouteOutcome
    metric_info: dict[str, Any] = field(default_factory=dict)
    #: how many times the cameras were re-drawn (0 without a renderer or for a BEV planner)
    camera_renders: int = 0


def _ego_box(x: float, y: float, yaw: float, v: VehicleParameters) -> F64:
    """(4, 2) corners FL, FR, RR, RL of the ego at a pose (scalar maths: this runs every tick)."""
    c, s = math.cos(yaw), math.sin(yaw)
    f, r, w = v.front_m, -v.rear_m, v.half_width_m
    return np.array([[x + f * c - w * s, y + f * s + w * c], [x + f * c + w * s, y + f * s - w * c],
                     [x + r * c + w * s, y + r * s - w * c], [x + r * c - w * s, y + r * s + w * c]])


def _dynamic_vehicle_speed(tracks: LoggedTracks) -> F64:
    """(K,) mean speed of the logged dynamic vehicles at each keyframe (NaN where there is none)."""
    dyn = np.isin(tracks.category, list(VEHICLE_CLASSES)) & ~tracks.static
    k = len(tracks.t_s)
    out = np.full(k, np.nan)
    if k < 2 or not dyn.any():
        return out
    step = np.linalg.norm(np.diff(tracks.boxes[:, dyn, :2], axis=0), axis=-1) / np.diff(tracks.t_s)[:, None]
    ok = tracks.present[1:, dyn] & tracks.present[:-1, dyn]
    n = ok.sum(1)
    mean = np.where(n > 0, (step * ok).sum(1) / np.maximum(n, 1), np.nan)
    out[:-1] = mean
    out[-1] = mean[-1]
    return out


def _ego_light_red(clip: Clip) -> tuple[NDArray[np.bool_], list[str], F64]:
    """Per keyframe (K,): whether a traffic light that affects the ego is red (B2D ``light_state`` /
    ``affects_ego``), that light's id and location (K, 2); all False where the source has no light states. The
    triggers of the map all take that state (the cache does not tie a trigger to its light)."""
    k = max(clip.n_frames, 1)
    out, ids, xy = np.zeros(k, bool), [""] * k, np.zeros((k, 2))
    ag = clip.agents
    st, aff = ag.extra.get("light_state"), ag.extra.get("affects_ego")
    if st is None:
        return out, ids, xy
    red = (ag.category == "traffic_light") & (np.char.lower(np.asarray(st, str)) == "red")
    if aff is not None:
        red &= np.asarray(aff, bool)
    for i in np.flatnonzero(red):
        f = int(ag.frame_index[i])
        out[f], ids[f], xy[f] = True, str(ag.track_id[i]), ag.center_m[i, :2]
    return out, ids, xy


def _emergency_track(clip: Clip, tracks: LoggedTracks) -> int | None:
    """The emergency vehicle of a YieldToEmergencyVehicle clip (the first EV track), else None."""
    attrs = clip.provenance.attributes
    scen = str(attrs.get("scenario_type", attrs.get("scenario", "")))
    if not scen.startswith("YieldToEmergencyVehicle"):
        return None
    ev = [i for i, t in enumerate(tracks.type_id) if is_emergency(str(t))]
    return ev[0] if ev else None


def _check_plan(out: object, clip_id: str, tick: int) -> PlannerOutput:
    if not isinstance(out, PlannerOutput):
        raise HipadInputError(f"the planner returned {type(out).__name__}, expected PlannerOutput",
                              file=clip_id, record=f"tick {tick}", field="plan")
    for name in ("speed_points", "path_points"):
        a = np.asarray(getattr(out, name), float)
        if a.ndim != 2 or a.shape[0] < 2 or a.shape[1] != 2:
            raise HipadInputError(f"expected (K >= 2, 2) ego-frame points, got shape {a.shape}", file=clip_id,
                                  record=f"tick {tick}", field=name)
        if not np.isfinite(a).all():
            raise HipadInputError("non-finite values", file=clip_id, record=f"tick {tick}", field=name)
    return out


def run_route(clip: Clip, planner: Planner, cfg: SimConfig = SimConfig(),
              renderer: CameraRenderer | None = None) -> RouteRun:
    """Drive ``planner`` along the logged route of ``clip``. With ``renderer`` and a camera-based planner, each
    observation carries the cameras drawn at the simulated pose (at ``cfg.camera_hz``) and the pose gate is off.
    Raises :class:`HipadInputError` naming the clip and the tick when the planner raises or returns a wrong
    shape."""
    wall = time.perf_counter()
    ego_track = clip.ego
    t0 = int(ego_track.timestamp_ns[0])
    log_t = np.asarray((ego_track.timestamp_ns - t0) * 1e-9, float)
    log_xy = ego_track.translation_m[:, :2]
    log_yaw = np.unwrap(yaw_from_quat(ego_track.rotation_wxyz))
    vel = ego_track.velocity_mps[:, :2]
    log_v = np.linalg.norm(vel, axis=1)
    if not np.isfinite(log_v).all():
        d = np.gradient(log_xy, log_t, axis=0) if len(log_t) > 1 else np.zeros_like(log_xy)
        log_v = np.where(np.isfinite(log_v), log_v, np.linalg.norm(d, axis=1))
    route = Route(resample_route(log_xy))
    vehicle = cfg.ego or (MKZ_2020 if clip.provenance.source == "bench2drive" else NUSCENES_EGO)
    tracks = logged_tracks(clip, t0)
    idm = IDMAgents(tracks) if cfg.agents == "idm" else None
    if cfg.agents not in ("log", "idm"):
        raise HipadInputError(f"unknown agents mode {cfg.agents!r} (log or idm)", field="--agents")
    lanes = lane_map(clip.map).near(route.points, LANE_MARGIN_M)
    start = _ego_box(float(log_xy[0, 0]), float(log_xy[0, 1]), float(log_yaw[0]), vehicle).mean(0)
    outside = OutsideRouteLanes(route, lanes, start)
    red_lights = RedLights(light_triggers(clip.map), lanes)
    stop_signs = StopSigns(stop_triggers(clip.map), lanes)
    collisions, blocked, min_speed, in_route = Collisions(), Blocked(), MinSpeed(route), InRoute(route)
    timeout = RouteTimeout(route, cfg.speed_limit_kmh)
    ev_track, yield_ev = _emergency_track(clip, tracks), YieldToEmergencyVehicle()
    completion = RouteCompletion(route)
    controller = PIDController(cfg.controller)
    planner.reset()
    prepare = getattr(planner, "prepare", None)
    if callable(prepare):
        try:
            prepare(clip)
        except HipadInputError:
            raise
        except Exception as e:  # a user planner: name the clip
            raise HipadInputError(f"the planner's prepare raised {type(e).__name__}: {e}", file=clip.clip_id,
                                  field="prepare") from e
    uses_cameras = bool(getattr(planner, "uses_cameras", False))
    feed = CameraFeed(renderer, cfg.camera_hz) if uses_cameras and renderer is not None else None
    log_z = ego_track.translation_m[:, 2]
    gated = uses_cameras and cfg.pose_gate is not None and feed is None
    gate_m, gate_deg = cfg.pose_gate if cfg.pose_gate is not None else (np.inf, np.inf)
    state = VehicleState(float(log_xy[0, 0]), float(log_xy[0, 1]), float(log_yaw[0]), float(log_v[0]))
    log_end = float(min(log_t[-1], tracks.t_s[-1])) if len(tracks.t_s) else float(log_t[-1])
    mlog = MetricLog(TICK_S)
    red_at, red_ids, red_xy = _ego_light_red(clip)
    other_speed = _dynamic_vehicle_speed(tracks)
    failure: str | None = None
    extra: dict[str, list[str]] = {"route_dev": [], "vehicle_blocked": [], "route_timeout": []}
    tick = 0
    t = 0.0
    while True:
        ego_xy = np.array([state.x, state.y])
        ego_box = _ego_box(state.x, state.y, state.yaw, vehicle)
        if idm is not None:
            boxes, present = idm.step(t, TICK_S, ego_box)
        else:
            boxes, present = tracks.at(t)
        objs = tracks.tick_objects(boxes, present)
        route_ahead = route.points[completion.index:completion.index + int(ROUTE_AHEAD_M)]
        agents_ego = boxes[present].copy()
        agents_ego[:, :2] = world_to_ego(agents_ego[:, :2], ego_xy, state.yaw)
        agents_ego[:, 2] -= state.yaw
        kf = max(int(np.searchsorted(tracks.t_s, t + 1e-9, side="right")) - 1, 0) if len(tracks.t_s) else 0
        cams = None
        if feed is not None:
            pose = pose_matrix(state.x, state.y, float(np.interp(t, log_t, log_z)), state.yaw)
            try:
                cams = feed.frame(t, pose, TickActors(tracks.id, boxes, present))
            except HipadInputError:
                raise
            except Exception as e:  # a user renderer (--cameras module:Class): name the clip and tick
                raise HipadInputError(f"the camera renderer raised {type(e).__name__}: {e}", file=clip.clip_id,
                                      record=f"tick {tick}", field="cameras") from e
        obs = Observation(t, ego_xy, state.yaw, state.speed, world_to_ego(route_ahead, ego_xy, state.yaw),
                          agents_ego, log_t, log_xy, log_v, kf, cams)
        try:
            out = planner.plan(obs)
        except Exception as e:  # a user planner: name the clip and tick
            raise HipadInputError(f"the planner raised {type(e).__name__}: {e}", file=clip.clip_id,
                                  record=f"tick {tick}", field="plan") from e
        out = _check_plan(out, clip.clip_id, tick)
        # ego (x forward, y left) -> lidar (x right, y forward)
        sp = np.stack([-out.speed_points[:, 1], out.speed_points[:, 0]], -1)
        pp = np.stack([-out.path_points[:, 1], out.path_points[:, 0]], -1)
        ctl = controller.control(sp, pp, state.speed)
        state = step(state, ctl.steer, ctl.throttle, ctl.brake, cfg.vehicle, TICK_S)
        tick += 1
        t = tick * TICK_S
        ego_xy = np.array([state.x, state.y])
        ego_box = _ego_box(state.x, state.y, state.yaw, vehicle)
        centre = ego_box.mean(0)
        mlog.add(state)
        collisions.update(t, ego_box, centre, state.speed, objs)
        completion.update(centre)
        outside.update(centre, state.yaw)
        if red_lights.triggers:
            kfi = min(int(np.searchsorted(tracks.t_s, t)), len(red_at) - 1) if len(tracks.t_s) else 0
            trig = red_lights.triggers
            red_lights.update(centre, state.yaw, vehicle.length_m / 2, np.full(len(trig), bool(red_at[kfi])),
                              [red_ids[kfi] or g.trigger_id for g in trig],
                              np.array([red_xy[kfi] if red_ids[kfi] else g.centre for g in trig]))
        heading = np.array([math.cos(state.yaw), math.sin(state.yaw)])
        stop_signs.update(centre, state.yaw, state.speed * heading, state.speed)
        kf = min(int(np.searchsorted(tracks.t_s, t, side="right")) - 1, len(other_speed) - 1)
        other_v = None if kf < 0 or math.isnan(other_speed[kf]) else float(other_speed[kf])
        min_speed.update(centre, state.speed, other_v)
        if ev_track is not None and present[ev_track]:
            yield_ev.update(centre, boxes[ev_track, :2], float(boxes[ev_track, 2]))
        if completion.complete:
            break
        if in_route.update(centre):
            failure = "Agent deviated from the route"
            extra["route_dev"].append(str(in_route.message))
            break
        if blocked.update(t, state.speed, centre):
            failure = "Agent got blocked"
            extra["vehicle_blocked"].append(str(blocked.message))
            break
        if timeout.update(centre, t):
            failure = "Agent timed out"
            extra["route_timeout"].append("Route timeout.")
            break
        if gated:
            dev_m = float(np.hypot(np.interp(t, log_t, log_xy[:, 0]) - state.x,
                                   np.interp(t, log_t, log_xy[:, 1]) - state.y))
            dev_deg = abs(math.degrees((np.interp(t, log_t, log_yaw) - state.yaw + math.pi) % (2 * math.pi)
                                       - math.pi))
            if dev_m > gate_m or dev_deg > gate_deg:
                failure = (f"Pose gate: the simulated pose left the logged one by {dev_m:.2f} m / {dev_deg:.1f} deg "
                           f"(gate {gate_m:g} m / {gate_deg:g} deg; the cameras show the logged pose)")
                break
        if tick > cfg.max_ticks - 1:
            failure = "TickRuntime"
            break
        if t > log_end + 1e-9:
            failure = "Log ended"
            break
    min_speed.terminate()
    pct, outside_msgs = outside.result()
    infractions: dict[str, list[str]] = {k: [] for k in INFRACTION_KEYS}
    infractions.update(collisions.messages)
    infractions["red_light"] = red_lights.messages
    infractions["stop_infraction"] = stop_signs.messages
    infractions["outside_route_lanes"] = outside_msgs
    infractions["min_speed_infractions"] = min_speed.messages
    infractions["yield_emergency_vehicle_infractions"] = yield_ev.messages()
    infractions.update(extra)
    outcome = RouteOutcome(completion.completion, infractions, pct, failure, route.length_m, t,
                           time.perf_counter() - wall)
    return RouteRun(outcome, mlog.to_json(), feed.renders if feed is not None else 0)
