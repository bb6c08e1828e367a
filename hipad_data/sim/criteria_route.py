"""Route-long criteria of the leaderboard on simulated states (reference/simulation.md 2.6-2.7), as Bench2Drive
v0.0.4 computes them: ``MinimumSpeedRouteTest`` (20 checkpoints), ``RouteTimeoutBehavior`` and
``YieldToEmergencyVehicleTest``.

Right-handed world frame, metres, seconds.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from hipad_data.sim.route import Route

F64 = NDArray[np.float64]

MIN_SPEED_CHECKPOINTS = 20
MIN_SPEED_WINDOWS_SIZE = 2
MIN_SPEED_END_FRACTION = 0.95
MIN_TIMEOUT_S = 300.0
TIMEOUT_ROUTE_PERC = 10.0
TIMEOUT_WINDOWS_SIZE = 3
#: CARLA's default speed limit where no sign sets one (km/h); the cache has no speed limits.
DEFAULT_SPEED_LIMIT_KMH = 30.0
EMERGENCY_TYPES = ("ambulance", "police", "firetruck")


def _last_passed(route: Route, index: int, window: int, ego_xy: F64) -> int:
    """The last route point among index .. index + window that the ego passed (:meth:`Route.last_passed`), else
    ``index``."""
    last = route.last_passed(index, window, ego_xy)
    return index if last is None else last


@dataclass
class MinSpeed:
    """``min_speed_infractions`` (efficiency only, no penalty): the route is cut into 20 equal lengths; when the
    last passed point (window 2) is more than one length past the previous checkpoint, a checkpoint value is
    recorded *before* this tick's speeds are added: round(mean ego speed / mean background speed x 100, 2) over
    the ticks that had background vehicles, or the integer 100 when there were none (or their speeds sum to
    0). :meth:`terminate` adds one more when the last passed point is beyond 95 % of the route."""

    route: Route
    checkpoints: int = MIN_SPEED_CHECKPOINTS
    index: int = 0
    current_m: float = 0.0
    mean_speed: float = 0.0
    actor_speed: float = 0.0
    points: int = 0
    messages: list[str] = field(default_factory=list)
    values: list[float] = field(default_factory=list)

    def update(self, ego_xy: F64, ego_speed: float, background_mean: float | None) -> None:
        """One tick: ego location (2,), speed (m/s), this tick's mean background speed (None without any)."""
        self.index = _last_passed(self.route, self.index, MIN_SPEED_WINDOWS_SIZE, ego_xy)
        cum = self.route.cum_m
        if cum[self.index] - self.current_m > cum[-1] / self.checkpoints:
            self._event()
            self.current_m = float(cum[self.index])
            self.mean_speed = self.actor_speed = 0.0
            self.points = 0
        if background_mean is not None:
            self.mean_speed += background_mean
            self.actor_speed += ego_speed
            self.points += 1

    def _event(self) -> None:
        value: float
        if self.points > 0 and self.mean_speed:
            mean, actor = self.mean_speed / self.points, self.actor_speed / self.points
            value = round(actor / mean * 100, 2)
        else:
            value = 100
        self.values.append(value)
        self.messages.append(f"Average speed is {value}% of the surrounding traffic's one")

    def terminate(self) -> None:
        """At the end of the run: the last checkpoint when more than 95 % of the route was passed."""
        cum = self.route.cum_m
        if cum[self.index] / cum[-1] > MIN_SPEED_END_FRACTION:
            self._event()


@dataclass
class RouteTimeout:
    """``route_timeout`` (``RouteTimeoutBehavior``): the timeout starts at 300 s and grows by the metres the last
    passed point (window 3) advances / (10 % of the speed limit in m/s); the run times out when the elapsed
    simulated time exceeds it."""

    route: Route
    speed_limit_kmh: float = DEFAULT_SPEED_LIMIT_KMH
    index: int = 0
    timeout_s: float = MIN_TIMEOUT_S

    def update(self, ego_xy: F64, elapsed_s: float) -> bool:
        """True once ``elapsed_s`` (s since the start) exceeds the timeout."""
        new = _last_passed(self.route, self.index, TIMEOUT_WINDOWS_SIZE, ego_xy)
        if new > self.index:
            dist = float(self.route.cum_m[new] - self.route.cum_m[self.index])
            self.timeout_s += dist / (self.speed_limit_kmh / 3.6 * TIMEOUT_ROUTE_PERC / 100)
            self.index = new
        return elapsed_s > self.timeout_s


def is_emergency(type_id: str) -> bool:
    """Whether a CARLA type_id is an emergency vehicle (ambulance, police car, fire truck)."""
    return any(k in type_id for k in EMERGENCY_TYPES)


@dataclass
class YieldToEmergencyVehicle:
    """``yield_emergency_vehicle_infractions`` (YieldToEmergencyVehicle scenarios): each tick the EV is present,
    the test fails when EV forward . (ego - EV) > 0 (the EV still behind the ego) and succeeds otherwise; the
    status of the last such tick decides at the end of the run."""

    failed: bool | None = None

    def update(self, ego_xy: F64, ev_xy: F64 | None, ev_yaw: float) -> None:
        """One tick: ego location (2,); the EV's location (2,) and yaw, or None when it is absent."""
        if ev_xy is None:
            return
        f = np.array([math.cos(ev_yaw), math.sin(ev_yaw)])
        self.failed = float(np.dot(f, ego_xy - ev_xy)) > 0

    def messages(self) -> list[str]:
        """The infraction list at the end of the run."""
        return ["Agent failed to yield to an emergency vehicle"] if self.failed else []
