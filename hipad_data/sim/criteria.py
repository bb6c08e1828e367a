"""Collision and blocked criteria of the leaderboard evaluated on simulated states (reference/simulation.md 2.6),
as scenario_runner's ``CollisionTest`` and ``ActorBlockedTest`` (Bench2Drive v0.0.4) compute them; one
:meth:`update` per tick. The lane, signal and route criteria live in ``criteria_lanes``, ``criteria_signals``
and ``criteria_route``.

World frame right-handed (metres, radians); messages keep the leaderboard's wording (the scorer parses them).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from hipad_data.sim.box_overlap import boxes_overlap_sparse
from hipad_data.sim.records import fmt_location
from hipad_data.sim.route import Route

F64 = NDArray[np.float64]
STR = NDArray[np.str_]

EPSILON_MPS = 0.1
MAX_ID_TIME_S = 5.0
COLLISION_RADIUS_M = 5.0
BLOCKED_SPEED_MPS = 0.1
BLOCKED_TIME_S = 60.0
OFFROAD_MAX_M = 30.0
OFFROUTE_WINDOW = 5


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
    """Collision criterion (``CollisionTest``): each tick, every overlapping actor is an event, checked in order:
    ignored when it is the last counted actor (that id is forgotten once more than 5 s passed), when the ego is
    within 5 m of the last counted collision (forgotten once it is more than 5 m away), or when the ego is
    slower than 0.1 m/s. The forgetting runs after the events, as the criterion's ``update`` runs after the
    collision sensor's callbacks."""

    messages: dict[str, list[str]] = field(default_factory=lambda: {
        "collisions_pedestrian": [], "collisions_vehicle": [], "collisions_layout": []})
    last_id: str | None = None
    last_time: float | None = None
    last_location: F64 | None = None

    def update(self, t_s: float, ego_corners: F64, ego_xy: F64, speed: float, objs: TickObjects) -> None:
        """Check the ego box (4, 2) at centre ego_xy (2,) and speed (m/s) against ``objs`` at time t_s."""
        for i in self._hits(ego_corners, ego_xy, objs):
            aid = str(objs.ids[i])
            if self.last_id == aid:
                continue
            if self.last_location is not None and \
                    float(np.linalg.norm(ego_xy - self.last_location)) <= COLLISION_RADIUS_M:
                continue
            if speed < EPSILON_MPS:
                continue
            self.last_time, self.last_location, self.last_id = t_s, np.array(ego_xy, float), aid
            self.messages[str(objs.key[i])].append(
                f"Agent collided against object with type={objs.type_ids[i]} and id={aid} at "
                f"{fmt_location(float(ego_xy[0]), float(ego_xy[1]))}")
        if self.last_location is not None and float(np.linalg.norm(ego_xy - self.last_location)) > COLLISION_RADIUS_M:
            self.last_location = None
        if self.last_id is not None and self.last_time is not None and t_s - self.last_time > MAX_ID_TIME_S:
            self.last_id = None

    @staticmethod
    def _hits(ego_corners: F64, ego_xy: F64, objs: TickObjects) -> NDArray[np.int64]:
        if not len(objs.ids):
            return np.zeros(0, np.int64)
        c = objs.corners.mean(1)
        reach = np.abs(objs.corners[:, 0] - c).sum(1) + np.abs(ego_corners[0] - ego_xy).sum()  # >= the radii sum
        near = np.flatnonzero(np.abs(c - ego_xy).sum(1) <= reach)
        if not len(near):
            return np.zeros(0, np.int64)
        return near[boxes_overlap_sparse(ego_corners[None], objs.corners[near])]


@dataclass
class Blocked:
    """``vehicle_blocked`` (``ActorBlockedTest``): the time of the last tick at or above 0.1 m/s (the first tick
    counts as one) is kept; slower than 0.1 m/s for more than 60 s after it terminates the run."""

    last_valid_s: float | None = None
    message: str | None = None

    def update(self, t_s: float, speed: float, ego_xy: F64) -> bool:
        """True when the run is blocked (message set)."""
        if speed < BLOCKED_SPEED_MPS and self.last_valid_s is not None:
            if t_s - self.last_valid_s > BLOCKED_TIME_S:
                self.message = f"Agent got blocked at {fmt_location(float(ego_xy[0]), float(ego_xy[1]))}"
                return True
            return False
        self.last_valid_s = t_s
        return False


def route_deviated(route: Route, index: int, ego_xy: F64) -> bool:
    """Whether the ego is 30 m or more from every route point index .. index + 5."""
    pts = route.points[index:index + OFFROUTE_WINDOW + 1]
    return bool((np.linalg.norm(pts - ego_xy, axis=1) >= OFFROAD_MAX_M).all()) if len(pts) else False
