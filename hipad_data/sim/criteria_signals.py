"""Red-light and stop-sign criteria of the leaderboard on simulated states (reference/simulation.md 2.6), as
scenario_runner's ``RunningRedLightTest`` and ``RunningStopTest`` (Bench2Drive v0.0.4) compute them, with the
Bench2Drive HD map's trigger volumes and :class:`LaneMap` for CARLA's waypoints.

Bench2Drive ``traffic_light_trigger`` polygons (``tools/gen_hdmap.py``): for each lane of the light, the lane
waypoint advanced to the junction entry shifted +-0.4 lane width (pairs L_i, R_i), then the same 0.5 m before
it in reverse order; so each pair gives the stop waypoint (the midpoint), its lane width (|R - L| / 0.8) and
direction (the right vector L -> R turned left). ``stop_sign_trigger`` polygons: the 5 points (-x, -y), (x, -y),
(x, 0), (x, y), (-x, y) of the trigger box with x = y = max(extent) around its world location.

Right-handed world frame, metres, radians.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from hipad_data.clip import MapElements
from hipad_data.sim.lane_map import LaneMap
from hipad_data.sim.records import fmt_location

F64 = NDArray[np.float64]

DISTANCE_LIGHT_M = 15.0
STOP_LINE_HALF_WIDTH = 0.6  # x lane width, each side of the stop waypoint
TRIGGER_HALF_WIDTH = 0.4  # x lane width, the HD map's trigger points
PROXIMITY_THRESHOLD_M = 4.0
STOP_SPEED_MPS = 0.1
WAYPOINT_STEP_M = 0.5
BOX_MULTIPLIER = 1.2
BACKWARDS_DOT = -0.17


@dataclass(frozen=True)
class StopWaypoint:
    """One lane's stop waypoint of a light: position (2,), lane direction yaw (rad), lane width (m)."""

    xy: F64
    yaw: float
    width_m: float


@dataclass(frozen=True)
class TrafficLightTrigger:
    """A light's trigger: id, centre (2,) for the 15 m test, its stop waypoints."""

    trigger_id: str
    centre: F64
    waypoints: list[StopWaypoint]


def light_triggers(m: MapElements) -> list[TrafficLightTrigger]:
    """The ``traffic_light_trigger`` polygons of a clip's map as :class:`TrafficLightTrigger` s. The centre for
    the 15 m test is the mean of the stop waypoints (CARLA uses the trigger volume's location, which the HD map
    does not store)."""
    out = []
    for k in range(len(m)):
        if str(m.kind[k]) != "traffic_light_trigger":
            continue
        p = m.points(k)[:, :2]
        n = len(p) // 4 if len(p) % 4 == 0 else len(p) // 2
        wps = []
        for i in range(max(n, 0)):
            left, right = p[2 * i], p[2 * i + 1]
            r = right - left
            w = float(np.linalg.norm(r))
            if w < 1e-6:
                continue
            wps.append(StopWaypoint(0.5 * (left + right), math.atan2(r[0], -r[1]), w / (2 * TRIGGER_HALF_WIDTH)))
        if wps:
            out.append(TrafficLightTrigger(str(m.element_id[k]), np.mean([w.xy for w in wps], axis=0), wps))
    return out


def _segments_intersect(p0: F64, p1: F64, q0: F64, q1: F64) -> bool:
    """Closed 2-D segments p0-p1 and q0-q1 share a point (shapely's ``intersection`` is not empty)."""
    def orient(a: F64, b: F64, c: F64) -> float:
        return float((b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0]))

    def on(a: F64, b: F64, c: F64) -> bool:
        return bool(min(a[0], b[0]) - 1e-12 <= c[0] <= max(a[0], b[0]) + 1e-12 and
                    min(a[1], b[1]) - 1e-12 <= c[1] <= max(a[1], b[1]) + 1e-12)

    d1, d2, d3, d4 = orient(q0, q1, p0), orient(q0, q1, p1), orient(p0, p1, q0), orient(p0, p1, q1)
    if ((d1 > 0 > d2) or (d1 < 0 < d2)) and ((d3 > 0 > d4) or (d3 < 0 < d4)):
        return True
    return ((d1 == 0 and on(q0, q1, p0)) or (d2 == 0 and on(q0, q1, p1)) or (d3 == 0 and on(p0, p1, q0))
            or (d4 == 0 and on(p0, p1, q1)))


@dataclass
class RedLights:
    """``red_light``: for each red light whose centre is within 15 m and that is not the last light run, and each
    of its stop waypoints: when the nearest lane of the ego's far tail point (-(extent_x + 1) m along the heading)
    is the waypoint's lane, the ego moves along it (forward . lane direction > 0) and the tail segment
    (-0.8 extent_x .. -(extent_x + 1) m) crosses the stop line (the waypoint +- 0.6 lane width across the lane),
    one infraction naming the light's id and location. Only the **last** light run is skipped (CARLA keeps one
    id), so a light can count again after another one."""

    triggers: list[TrafficLightTrigger]
    lanes: LaneMap
    last_id: str | None = None
    messages: list[str] = field(default_factory=list)

    def update(self, ego_xy: F64, yaw: float, extent_x: float, red: NDArray[np.bool_], light_ids: list[str],
               light_xy: F64) -> None:
        """One tick: ego location (2,), yaw, half length (m); per trigger: red (T,), the light id (T,) and
        location (T, 2) the message names."""
        if not self.triggers:
            return
        h = np.array([math.cos(yaw), math.sin(yaw)])
        close, far = ego_xy - 0.8 * extent_x * h, ego_xy - (extent_x + 1.0) * h
        tail_wp = None
        for j, trig in enumerate(self.triggers):
            if self.last_id is not None and self.last_id == light_ids[j]:
                continue
            if float(np.linalg.norm(trig.centre - ego_xy)) > DISTANCE_LIGHT_M or not red[j]:
                continue
            for wp in trig.waypoints:
                if tail_wp is None:
                    tail_wp = self.lanes.nearest(far)
                wp_lane = self.lanes.nearest(wp.xy)
                same = tail_wp is not None and wp_lane is not None and tail_wp.key == wp_lane.key
                if not same or float(np.dot(h, [math.cos(wp.yaw), math.sin(wp.yaw)])) <= 0:
                    continue
                across = STOP_LINE_HALF_WIDTH * wp.width_m * np.array([-math.sin(wp.yaw), math.cos(wp.yaw)])
                if _segments_intersect(close, far, wp.xy + across, wp.xy - across):
                    at = fmt_location(float(light_xy[j][0]), float(light_xy[j][1]))
                    self.messages.append(f"Agent ran a red light {light_ids[j]} at {at}")
                    self.last_id = light_ids[j]
                    break


@dataclass(frozen=True)
class StopSignTrigger:
    """A stop sign: id, trigger location (2,), half extent (m, the HD map's max(extent_x, extent_y))."""

    sign_id: str
    centre: F64
    half_m: float


def stop_triggers(m: MapElements) -> list[StopSignTrigger]:
    """The ``stop_sign_trigger`` polygons of a clip's map (5 points as gen_hdmap writes them; 4-point boxes are
    read as their corners)."""
    out = []
    for k in range(len(m)):
        if str(m.kind[k]) != "stop_sign_trigger":
            continue
        p = m.points(k)[:, :2]
        if len(p) < 4:
            continue
        corners = p[[0, 1, 3, 4]] if len(p) == 5 else p[:4]
        out.append(StopSignTrigger(str(m.element_id[k]), corners.mean(0), float(np.linalg.norm(p[1] - p[0])) / 2))
    return out


@dataclass
class StopSigns:
    """``stop_infraction`` (``RunningStopTest``): the ego's lane waypoints 0, 0.5, .., 4 m ahead; without a target,
    scan (skipped when the velocity . forward < -0.17 or forward . lane direction < -0.17) for the first sign whose
    trigger location is within 4 m of the first waypoint and whose world-axis-aligned box (extent x 1.2, strict)
    contains a waypoint, and return (no speed check on that tick). With a target: below 0.1 m/s completes the
    stop; once no waypoint is affected, an infraction if the stop was not completed and the sign is not the last
    one failed, then the target is cleared."""

    signs: list[StopSignTrigger]
    lanes: LaneMap
    target: int | None = None
    completed: bool = False
    last_failed: str | None = None
    messages: list[str] = field(default_factory=list)

    def _affected(self, wps: F64, s: StopSignTrigger) -> bool:
        if float(np.linalg.norm(s.centre - wps[0])) > PROXIMITY_THRESHOLD_M:
            return False
        e = BOX_MULTIPLIER * s.half_m
        rel = wps - s.centre
        return bool(((rel[:, 0] > -e) & (rel[:, 0] < e) & (rel[:, 1] > -e) & (rel[:, 1] < e)).any())

    def update(self, ego_xy: F64, yaw: float, velocity_xy: F64, speed: float) -> None:
        """One tick: ego location (2,), yaw (rad), velocity (2,) m/s and speed (m/s)."""
        if not self.signs:
            return
        wp = self.lanes.nearest(ego_xy)
        if wp is None:
            return
        wps = self.lanes.ahead(wp, WAYPOINT_STEP_M, int(PROXIMITY_THRESHOLD_M / WAYPOINT_STEP_M))
        if self.target is None:
            f = np.array([math.cos(yaw), math.sin(yaw)])
            if float(np.dot(velocity_xy, f)) < BACKWARDS_DOT:
                return
            if float(np.dot(f, [math.cos(wp.yaw), math.sin(wp.yaw)])) < BACKWARDS_DOT:
                return
            for i, s in enumerate(self.signs):
                if self._affected(wps, s):
                    self.target = i
                    break
            return
        if not self.completed and speed < STOP_SPEED_MPS:
            self.completed = True
        sign = self.signs[self.target]
        if not self._affected(wps, sign):
            if not self.completed and self.last_failed != sign.sign_id:
                at = fmt_location(float(sign.centre[0]), float(sign.centre[1]))
                self.messages.append(f"Agent ran a stop with id={sign.sign_id} at {at}")
                self.last_failed = sign.sign_id
            self.target = None
            self.completed = False
