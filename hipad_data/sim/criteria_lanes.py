"""Lane and route criteria of the leaderboard on simulated states (reference/simulation.md 2.6), as scenario_runner's
``OutsideRouteLanesTest`` and ``InRouteTest`` (Bench2Drive v0.0.4) compute them, with :class:`LaneMap` standing in
for CARLA's ``map.get_waypoint``.

Right-handed world frame, metres, radians; CARLA's yaw differences are sign-symmetric, so they are taken here.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from hipad_data.sim.lane_map import LaneMap, LanePoint
from hipad_data.sim.records import fmt_location
from hipad_data.sim.route import Route

F64 = NDArray[np.float64]

ALLOWED_OUT_DISTANCE_M = 0.5
MAX_VEHICLE_ANGLE_DEG = 120.0
MAX_WAYPOINT_ANGLE_DEG = 150.0
OUTSIDE_WINDOWS_SIZE = 3
OFFROAD_MAX_M = 30.0
MAX_ROUTE_PERCENTAGE = 30.0
IN_ROUTE_WINDOWS_SIZE = 5


def _deg360(rad: float) -> float:
    return math.degrees(rad) % 360.0


@dataclass
class OutsideRouteLanes:
    """``outside_route_lanes``: each tick the ego location is outside the driving lanes when its distance to the
    nearest lane centre point exceeds that lane's width / 2 + 0.5 m; the wrong-lane flag is cleared in a junction,
    set on leaving a junction into a lane whose direction differs from the ego yaw by 120 deg or more, and
    toggled when the nearest lane changes outside junctions with a lane-direction jump strictly between 150 and
    210 deg. Route points current + 1 .. current + 3 passed this tick ((ego - p) . forward > 0) add the distance
    from the current point to them to the travelled metres, and to the wrong metres while outside or wrong.
    pct = wrong / travelled x 100, as of the last passed point. Without lanes nothing is ever outside."""

    route: Route
    lanes: LaneMap
    start_xy: F64
    index: int = 0
    total_m: float = 0.0
    wrong_m: float = 0.0
    outside: bool = False
    wrong_lane: bool = False
    _last_key: str | None = None
    _last_wp: LanePoint | None = field(default=None, repr=False)

    def __post_init__(self) -> None:
        self._last_wp = self.lanes.nearest(np.asarray(self.start_xy, float))

    def update(self, ego_xy: F64, yaw: float) -> None:
        """One tick with the ego location (2,) and yaw (rad)."""
        wp = self.lanes.nearest(ego_xy)
        if wp is not None:
            self.outside = wp.dist_m > wp.width_m / 2 + ALLOWED_OUT_DISTANCE_M
            self._wrong_lane(wp, yaw)
        r = self.route
        for i in range(self.index + 1, min(self.index + OUTSIDE_WINDOWS_SIZE + 1, len(r.points))):
            if float(np.dot(ego_xy - r.points[i], r.forward[i])) > 0:
                new = float(np.linalg.norm(r.points[i] - r.points[self.index]))
                self.total_m += new
                if self.outside or self.wrong_lane:
                    self.wrong_m += new
                self.index = i

    def _wrong_lane(self, wp: LanePoint, yaw: float) -> None:
        last = self._last_wp
        if wp.junction:
            self.wrong_lane = False
        elif wp.key != self._last_key and last is not None:
            if last.junction:
                angle = (_deg360(wp.yaw) - _deg360(yaw)) % 360.0
                self.wrong_lane = not (angle < MAX_VEHICLE_ANGLE_DEG or angle > 360.0 - MAX_VEHICLE_ANGLE_DEG)
            else:
                angle = (_deg360(last.yaw) - _deg360(wp.yaw)) % 360.0
                if MAX_WAYPOINT_ANGLE_DEG < angle < 360.0 - MAX_WAYPOINT_ANGLE_DEG:
                    self.wrong_lane = not self.wrong_lane
        self._last_key = wp.key
        self._last_wp = wp

    def result(self) -> tuple[float, list[str]]:
        """(pct, messages) at the end of the run (one message once any wrong metre was counted)."""
        if self.total_m <= 0 or self.wrong_m <= 0:
            return 0.0, []
        pct = self.wrong_m / self.total_m * 100
        return pct, [f"Agent went outside its route lanes for about {round(self.wrong_m, 3)} meters "
                     f"({round(pct, 2)}% of the completed route)"]


@dataclass
class InRoute:
    """``route_dev`` (``InRouteTest``, offroad_max 30 m): the closest route point among current .. current + 5
    (the later one on ties); off route when it is 30 m or more away; 'safe' while it is closer than 15 m; when the
    closest point advances, the metres advanced while not safe accumulate, and more than 30 % of the route length
    driven that way is also off route."""

    route: Route
    index: int = 0
    out_m: float = 0.0
    in_safe: bool = True
    message: str | None = None

    def update(self, ego_xy: F64) -> bool:
        """True when the ego deviated from the route this tick (message set)."""
        r = self.route
        pts = r.points[self.index:self.index + IN_ROUTE_WINDOWS_SIZE + 1]
        if not len(pts):
            return False
        dist = np.hypot(pts[:, 0] - ego_xy[0], pts[:, 1] - ego_xy[1])
        closest = self.index + int(len(dist) - 1 - np.argmin(dist[::-1]))
        shortest = float(dist.min())
        off = True
        if shortest < OFFROAD_MAX_M:
            off = False
            self.in_safe = shortest < OFFROAD_MAX_M / 2
        if closest != self.index:
            new = float(r.cum_m[closest] - r.cum_m[self.index])
            if not self.in_safe:
                self.out_m += new
                if 100 * self.out_m / r.length_m > MAX_ROUTE_PERCENTAGE:
                    off = True
            self.index = closest
        if off:
            self.message = f"Agent deviated from the route at {fmt_location(float(ego_xy[0]), float(ego_xy[1]))}"
        return off
