"""The route of a log-replay run and the leaderboard's ``RouteCompletionTest`` (reference/simulation.md 2.5).

Points are (x, y) in the right-handed world frame, metres.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

F64 = NDArray[np.float64]

HOP_RESOLUTION_M = 1.0
WINDOWS_SIZE = 2
COMPLETE_FRACTION = 0.99
COMPLETE_DISTANCE_M = 10.0


def resample_route(path: F64, step_m: float = HOP_RESOLUTION_M) -> F64:
    """The logged ego path (P, 2) resampled every ``step_m`` along its arc length (the end point kept)."""
    seg = np.linalg.norm(np.diff(path, axis=0), axis=1)
    keep = np.concatenate([[True], seg > 1e-9])
    path = path[keep]
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(path, axis=0), axis=1))])
    if s[-1] <= 0:
        raise ValueError("the logged ego path does not move: no route")
    q = np.arange(0.0, s[-1], step_m)
    if s[-1] - q[-1] > 1e-9:
        q = np.append(q, s[-1])
    return np.stack([np.interp(q, s, path[:, 0]), np.interp(q, s, path[:, 1])], axis=1)


@dataclass
class Route:
    """Resampled route points (R, 2), forward unit vectors (R, 2) and cumulative length (R,)."""

    points: F64
    forward: F64 = field(init=False)
    cum_m: F64 = field(init=False)

    def __post_init__(self) -> None:
        d = np.diff(self.points, axis=0)
        f = np.concatenate([d, d[-1:]], axis=0)
        self.forward = f / np.maximum(np.linalg.norm(f, axis=1, keepdims=True), 1e-12)
        self.cum_m = np.concatenate([[0.0], np.cumsum(np.linalg.norm(d, axis=1))])

    @property
    def length_m(self) -> float:
        """Polyline length (m)."""
        return float(self.cum_m[-1])

    def last_passed(self, start: int, window: int, ego_xy: F64) -> int | None:
        """The last of points ``start`` .. ``start + window`` the ego at ``ego_xy`` (2,) has passed
        ((ego - p) . forward > 0), or None when it passed none of them (the leaderboard's window scans)."""
        out = None
        for i in range(start, min(start + window + 1, len(self.points))):
            if float(np.dot(ego_xy - self.points[i], self.forward[i])) > 0:
                out = i
        return out


@dataclass
class RouteCompletion:
    """Stateful progress along a :class:`Route`: :meth:`update` once per tick with the ego centre (x, y)."""

    route: Route
    index: int = 0
    completion: float = 0.0
    complete: bool = False

    def update(self, ego_xy: F64) -> float:
        """Advance over points index .. index + 2 passed by the ego ((ego - p) . forward > 0); returns the
        completion in percent (2 decimals), 100 once the rounded completion is > 99 % and the ego is within 10 m of
        the last point."""
        r = self.route
        last = r.last_passed(self.index, WINDOWS_SIZE, ego_xy)
        if last is not None:
            self.index = last + 1
        passed = self.index - 1
        frac = r.cum_m[passed] / r.length_m if passed >= 0 else 0.0
        self.completion = round(100.0 * frac, 2)
        # the leaderboard compares the *rounded* percentage with 99
        if self.completion > 100 * COMPLETE_FRACTION and \
                float(np.linalg.norm(ego_xy - r.points[-1])) < COMPLETE_DISTANCE_M:
            self.complete = True
        if self.complete:
            self.completion = 100.0
        return self.completion
