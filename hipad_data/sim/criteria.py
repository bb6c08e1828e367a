"""Infraction criteria of the leaderboard evaluated on simulated states (reference/simulation.md 2.6): collisions,
red light, stop sign, outside route lanes, minimum speed, route deviation, blocked. One :meth:`update` per tick.

World frame right-handed (metres, radians); messages keep the leaderboard's wording (the scorer parses them).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from hipad_data.sim.box_overlap import boxes_overlap_sparse, segment_hits_box
from hipad_data.sim.records import fmt_location
from hipad_data.sim.route import Route

F64 = NDArray[np.float64]
BOOL = NDArray[np.bool_]
STR = NDArray[np.str_]

EPSILON_MPS = 0.1
MAX_ID_TIME_S = 5.0
COLLISION_RADIUS_M = 5.0
BLOCKED_SPEED_MPS = 0.1
BLOCKED_TIME_S = 60.0
OFFROAD_MAX_M = 30.0
OFFROUTE_WINDOW = 5
OUTSIDE_LANE_MARGIN_M = 0.5
DEFAULT_LANE_WIDTH_M = 3.5
MIN_SPEED_CHECKPOINTS = 20
STOP_SPEED_MPS = 0.1


@dataclass(frozen=True, slots=True)
class TickObjects:
    """The other actors at one tick: corners (M, 4, 2), ids (M,), type ids (M,) ('walker.*', 'vehicle.*',
    'static.*'), collision key (M,) one of collisions_pedestrian / collisions_vehicle / collisions_layout."""

    corners: F64
    ids: STR
    type_ids: STR
    key: STR


@dataclass
class Collisions:
    """Collision criterion: not counted below 0.1 m/s; the same actor again ignored for 5 s; any collision within
    5 m of the last counted one ignored until the ego is more than 5 m away."""

    messages: dict[str, list[str]] = field(default_factory=lambda: {
        "collisions_pedestrian": [], "collisions_vehicle": [], "collisions_layout": []})
    last_time: dict[str, float] = field(default_factory=dict)
    last_location: F64 | None = None

    def update(self, t_s: float, ego_corners: F64, ego_xy: F64, speed: float, objs: TickObjects) -> None:
        """Check the ego box (4, 2) at centre ego_xy (2,) and speed (m/s) against ``objs`` at time t_s."""
        if self.last_location is not None and float(np.linalg.norm(ego_xy - self.last_location)) > COLLISION_RADIUS_M:
            self.last_location = None
        if not len(objs.ids):
            return
        c = objs.corners.mean(1)
        reach = np.abs(objs.corners[:, 0] - c).sum(1) + np.abs(ego_corners[0] - ego_xy).sum()  # >= the radii sum
        near = np.flatnonzero(np.abs(c - ego_xy).sum(1) <= reach)
        if not len(near):
            return
        hit = near[boxes_overlap_sparse(ego_corners[None], objs.corners[near])]
        for i in hit:
            aid = str(objs.ids[i])
            if speed < EPSILON_MPS or self.last_location is not None:
                continue
            if aid in self.last_time and t_s - self.last_time[aid] < MAX_ID_TIME_S:
                continue
            self.last_time[aid] = t_s
            self.last_location = np.array(ego_xy, float)
            self.messages[str(objs.key[i])].append(
                f"Agent collided against object with type={objs.type_ids[i]} and id={aid} at "
                f"{fmt_location(float(ego_xy[0]), float(ego_xy[1]))}")


@dataclass
class Blocked:
    """``vehicle_blocked``: speed below 0.1 m/s for more than 60 s terminates the run."""

    since_s: float | None = None
    message: str | None = None

    def update(self, t_s: float, speed: float, ego_xy: F64) -> bool:
        """True when the run is blocked (message set)."""
        if speed >= BLOCKED_SPEED_MPS:
            self.since_s = None
            return False
        if self.since_s is None:
            self.since_s = t_s
        if t_s - self.since_s > BLOCKED_TIME_S + 1e-9:
            self.message = f"Agent got blocked at {fmt_location(float(ego_xy[0]), float(ego_xy[1]))}"
            return True
        return False


def route_deviated(route: Route, index: int, ego_xy: F64) -> bool:
    """Whether the ego is 30 m or more from every route point index .. index + 5."""
    pts = route.points[index:index + OFFROUTE_WINDOW + 1]
    return bool((np.linalg.norm(pts - ego_xy, axis=1) >= OFFROAD_MAX_M).all()) if len(pts) else False


@dataclass
class OutsideRouteLanes:
    """``outside_route_lanes``: route metres passed while the centre is farther than width / 2 + 0.5 m from every
    lane centreline (or drives against its direction, > 120 deg); pct = wrong / travelled x 100.

    centerlines: polylines (P_i, 2); widths_m: one lane width per polyline.
    """

    centerlines: list[F64]
    widths_m: list[float]
    wrong_m: float = 0.0
    travelled_m: float = 0.0
    _seg: F64 = field(init=False, repr=False)

    def __post_init__(self) -> None:
        rows = []
        for line, w in zip(self.centerlines, self.widths_m, strict=True):
            a, b = line[:-1], line[1:]
            d = b - a
            ll = np.maximum((d * d).sum(-1), 1e-12)
            rows.append(np.concatenate([a, d, ll[:, None], np.full((len(a), 1), w / 2 + OUTSIDE_LANE_MARGIN_M)], 1))
        self._seg = np.concatenate(rows) if rows else np.zeros((0, 6))

    def update(self, ego_xy: F64, yaw: float, progress_m: float) -> None:
        """Add ``progress_m`` route metres passed this tick, outside or inside the lanes."""
        if progress_m <= 0:
            return
        self.travelled_m += progress_m
        seg = self._seg
        if not len(seg):
            return
        a, d, ll, tol = seg[:, 0:2], seg[:, 2:4], seg[:, 4], seg[:, 5]
        t = np.clip(((ego_xy - a) * d).sum(-1) / ll, 0, 1)
        dist = np.hypot(*(ego_xy - (a + t[:, None] * d)).T)
        cos = (d @ np.array([np.cos(yaw), np.sin(yaw)])) / np.sqrt(ll)
        if not ((dist <= tol) & (cos > np.cos(np.deg2rad(120)))).any():
            self.wrong_m += progress_m

    def result(self) -> tuple[float, list[str]]:
        """(pct, messages) at the end of the run."""
        if self.travelled_m <= 0 or self.wrong_m <= 0:
            return 0.0, []
        pct = 100.0 * self.wrong_m / self.travelled_m
        return pct, [f"Agent went outside its route lanes for about {round(self.wrong_m, 3)} meters "
                     f"({round(pct, 2)}% of the completed route)"]


@dataclass
class StopLines:
    """Red-light criterion on stop lines: segments (L, 2, 2), ids (L,), the ego's tail segment crossing a line
    whose light is red while moving along its normal; once per light."""

    lines: F64
    ids: list[str]
    normals: F64
    fired: set[str] = field(default_factory=set)
    messages: list[str] = field(default_factory=list)

    def update(self, ego_xy: F64, yaw: float, extent_x: float, red: BOOL) -> None:
        """Check the tail segment (-0.8 extent_x ... -(extent_x + 1) m along the heading) against red lines."""
        if not len(self.ids):
            return
        h = np.array([np.cos(yaw), np.sin(yaw)])
        p0, p1 = ego_xy - 0.8 * extent_x * h, ego_xy - (extent_x + 1.0) * h
        for i in np.flatnonzero(red):
            lid = self.ids[i]
            if lid in self.fired or float(np.dot(h, self.normals[i])) <= 0:
                continue
            seg = self.lines[i]
            thin = np.stack([seg[0], seg[1], seg[1], seg[0]])  # a degenerate box = the line
            if bool(segment_hits_box(p0, p1, thin)):
                self.fired.add(lid)
                at = fmt_location(float(ego_xy[0]), float(ego_xy[1]))
                self.messages.append(f"Agent ran a red light {lid} at {at}")


@dataclass
class StopSigns:
    """Stop-sign criterion: a sign whose trigger polygon (axis-aligned box (S, 4): xmin, ymin, xmax, ymax, already
    scaled x 1.2) contains an ego point 0..4 m ahead becomes the target; leaving it without having been below
    0.1 m/s is an infraction; once per sign."""

    boxes: F64
    ids: list[str]
    target: int | None = None
    stopped: bool = False
    fired: set[str] = field(default_factory=set)
    messages: list[str] = field(default_factory=list)

    def update(self, ego_xy: F64, yaw: float, speed: float) -> None:
        """One tick."""
        if not len(self.ids):
            return
        ahead = ego_xy + np.arange(0.0, 4.01, 0.5)[:, None] * np.array([np.cos(yaw), np.sin(yaw)])
        b = self.boxes
        inside = ((ahead[None, :, 0] >= b[:, None, 0]) & (ahead[None, :, 0] <= b[:, None, 2]) &
                  (ahead[None, :, 1] >= b[:, None, 1]) & (ahead[None, :, 1] <= b[:, None, 3])).any(1)
        if self.target is None:
            cand = [i for i in np.flatnonzero(inside) if self.ids[i] not in self.fired]
            if cand:
                self.target, self.stopped = int(cand[0]), False
        if self.target is not None:
            self.stopped |= speed < STOP_SPEED_MPS
            if not inside[self.target]:
                sid = self.ids[self.target]
                if not self.stopped:
                    self.messages.append(f"Agent ran a stop with id={sid} at "
                                         f"{fmt_location(float(ego_xy[0]), float(ego_xy[1]))}")
                self.fired.add(sid)
                self.target = None


@dataclass
class MinSpeed:
    """``min_speed_infractions`` (efficiency only): at 20 route checkpoints, ego mean speed / mean speed of the
    logged dynamic vehicles over the ticks since the previous checkpoint x 100 (100 if there were none)."""

    ego: list[float] = field(default_factory=list)
    others: list[float] = field(default_factory=list)
    next_checkpoint: int = 1
    messages: list[str] = field(default_factory=list)

    def update(self, completion: float, ego_speed: float, other_mean: float | None) -> None:
        """One tick at route completion (%)."""
        self.ego.append(ego_speed)
        if other_mean is not None:
            self.others.append(other_mean)
        while self.next_checkpoint <= MIN_SPEED_CHECKPOINTS and \
                completion >= 100.0 * self.next_checkpoint / MIN_SPEED_CHECKPOINTS:
            self._checkpoint()
            self.next_checkpoint += 1

    def _checkpoint(self) -> None:
        if self.ego:
            pct = 100.0 * float(np.mean(self.ego)) / float(np.mean(self.others)) \
                if self.others and np.mean(self.others) > 0 else 100.0
            self.messages.append(f"Average speed is {round(pct, 2)}% of the surrounding traffic's one")
        self.ego, self.others = [], []
