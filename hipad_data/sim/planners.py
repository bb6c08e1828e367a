"""The planner protocol of ``hipad-sim run`` and two built-in planners (constant velocity, expert).

A planner gets an :class:`Observation` each 20 Hz tick and returns a :class:`PlannerOutput`: speed points at
0.2 s spacing and path points 2 m apart, both (K >= 2, 2) in the **ego frame** (x forward, y left, metres) -
what HiP-AD's ``plan_speed_5hz`` and ``plan_spat_2m`` hold (the simulator converts them to the lidar frame for
the PID controller).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np
from numpy.typing import NDArray

from hipad_data.sim.cameras import CameraFrame

F64 = NDArray[np.float64]
SPEED_POINT_DT_S = 0.2
PATH_POINT_SPACING_M = 2.0
N_POINTS = 6


@dataclass(frozen=True)
class Observation:
    """What a planner sees at one tick (privileged, BEV-level inputs; camera images when re-rendered).

    t_s: simulated time since the start. ego_xy (2,), ego_yaw (rad), speed_mps: the simulated ego (world).
    route_ego: (R, 2) the route points ahead in the ego frame. agents_ego: (M, 5) boxes x, y, yaw, length,
    width of the other actors in the ego frame. logged_t_s / logged_xy (T, 2) / logged_speed (T,): the log.
    keyframe: index of the logged keyframe at or before t_s (a camera-based planner without ``cameras`` reads
    that keyframe's images; they show the logged pose, not the simulated one - see the pose gate of ``SimConfig``).
    cameras: for a camera-based planner when the simulator re-renders the cameras (``hipad-sim run --cameras
    render``): the images drawn at the simulated pose and their calibration (:class:`CameraFrame`); else None.
    """

    t_s: float
    ego_xy: F64
    ego_yaw: float
    speed_mps: float
    route_ego: F64
    agents_ego: F64
    logged_t_s: F64
    logged_xy: F64
    logged_speed: F64
    keyframe: int = 0
    cameras: CameraFrame | None = None


@dataclass(frozen=True)
class PlannerOutput:
    """speed_points: (K, 2) ego-frame positions at 0.2 s, 0.4 s, ...; path_points: (K, 2) every 2 m along the
    path. Both exclude the origin."""

    speed_points: F64
    path_points: F64


@runtime_checkable
class Planner(Protocol):
    """``plan(observation) -> PlannerOutput``; ``reset()`` before each route. A camera-based planner sets a class
    attribute ``uses_cameras = True``: it gets ``Observation.cameras`` when the simulator re-renders them, else it
    reads the logged images and the simulator applies the pose gate. A planner that needs the clip's log (its
    logged images, source commands, route targets) may define ``prepare(clip)``: the simulator calls it after
    ``reset()``, before the first tick (a ``HipadInputError`` it raises stops the run as it is)."""

    def reset(self) -> None:
        """Forget any state of the previous route."""

    def plan(self, obs: Observation) -> PlannerOutput:
        """The plan at this tick."""
        ...


def world_to_ego(xy: F64, ego_xy: F64, yaw: float) -> F64:
    """Points (..., 2) in the world -> ego frame of a pose (ego_xy (2,), yaw)."""
    c, s = np.cos(yaw), np.sin(yaw)
    d = xy - ego_xy
    return np.stack([c * d[..., 0] + s * d[..., 1], -s * d[..., 0] + c * d[..., 1]], axis=-1)


def straight_points(step_m: float, n: int = N_POINTS) -> F64:
    """(n, 2) points step_m, 2 step_m, ... straight ahead."""
    return np.stack([step_m * np.arange(1, n + 1), np.zeros(n)], axis=-1)


def along_polyline(line: F64, distances: F64) -> F64:
    """Points at arc lengths ``distances`` (n,) along a polyline (P, 2) from its first point (extrapolated
    straight past its end)."""
    seg = np.linalg.norm(np.diff(line, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    if len(line) < 2 or s[-1] <= 0:
        return np.stack([distances, np.zeros_like(distances)], -1)
    d = (line[-1] - line[-2]) / max(seg[-1], 1e-9)
    inside = np.stack([np.interp(distances, s, line[:, 0]), np.interp(distances, s, line[:, 1])], -1)
    beyond = line[-1] + np.maximum(distances - s[-1], 0.0)[:, None] * d
    return np.where((distances > s[-1])[:, None], beyond, inside)


PATH_POINTS_M = np.arange(1.0, N_POINTS + 1) * PATH_POINT_SPACING_M


def _interp_line(line: F64, s: F64, d: F64) -> F64:
    """Points (n, 2) at arc lengths d (n,) of a polyline (P, 2) whose point arc lengths are s (P,)."""
    return np.stack([np.interp(d, s, line[:, 0]), np.interp(d, s, line[:, 1])], -1)


class ConstantVelocity:
    """Keeps the current speed straight ahead (the floor: it cannot follow a curve)."""

    def reset(self) -> None:
        """Stateless."""

    def plan(self, obs: Observation) -> PlannerOutput:
        """Speed points v x 0.2 k straight ahead; path points 2 k straight ahead."""
        return PlannerOutput(straight_points(obs.speed_mps * SPEED_POINT_DT_S), straight_points(PATH_POINT_SPACING_M))


class Expert:
    """Follows the logged path at the logged speeds (pulled towards the logged position, gain 0.5 1/s), slowed
    by IDM gaps to any actor on the path ahead (min gap 1 m, headway 1.5 s, a_max 1, b 2, exponent 4)."""

    def __init__(self, position_gain: float = 0.5, lane_half_width_m: float = 1.5) -> None:
        """position_gain: 1/s on the logged-minus-simulated arc length. lane_half_width_m: the leader corridor."""
        self.gain = position_gain
        self.half_width = lane_half_width_m

    def reset(self) -> None:
        """Stateless."""

    def plan(self, obs: Observation) -> PlannerOutput:
        """The plan at this tick."""
        route = obs.route_ego
        logged_xy = np.array([np.interp(obs.t_s, obs.logged_t_s, obs.logged_xy[:, k]) for k in range(2)])
        lag = float(world_to_ego(logged_xy, obs.ego_xy, obs.ego_yaw)[0])
        v_target = max(0.0, float(np.interp(obs.t_s, obs.logged_t_s, obs.logged_speed)) + self.gain * lag)
        v = obs.speed_mps
        a = obs.agents_ego
        if len(a):
            ahead = (a[:, 0] > 0.5) & (np.abs(a[:, 1]) < self.half_width + a[:, 4] / 2)
            if ahead.any():
                gap = float((a[ahead, 0] - a[ahead, 3] / 2).min()) - 2.45
                s_star = 1.0 + v * 1.5
                if gap < s_star:  # IDM only as the safety term: the clean log keeps its own gaps
                    v_idm = max(0.0, v + 1.0 * (1 - (s_star / max(gap, 0.1)) ** 2) * 0.5)
                    v_target = min(v_target, v_idm)
        d = np.asarray(v_target * SPEED_POINT_DT_S * np.arange(1, N_POINTS + 1), float)
        if len(route) < 2:
            return PlannerOutput(np.stack([d, np.zeros_like(d)], -1), straight_points(PATH_POINT_SPACING_M))
        # The route is resampled every 1 m, so the arc length of its points ahead is known without a norm.
        s = route[0, 0] + np.arange(len(route), dtype=np.float64)
        s[-1] = s[-2] + float(np.hypot(*(route[-1] - route[-2])))
        tail = route[-1] - route[-2]
        tail_n = max(float(np.hypot(*tail)), 1e-9)
        # past the route's end, keep going straight (a plan never runs out of points)
        line = np.concatenate([np.zeros((1, 2)), route, route[-1:] + 100.0 * tail / tail_n], axis=0)
        s = np.concatenate([[0.0], np.maximum(s, 1e-3), [s[-1] + 100.0]])
        return PlannerOutput(_interp_line(line, s, d), _interp_line(line, s, PATH_POINTS_M))


def load_planner(spec: str, options: tuple[tuple[str, str], ...] = ()) -> Planner:
    """'constant-velocity', 'expert' or 'package.module:Class' (instantiated with the keyword arguments
    ``options``, (name, value) string pairs; the built-in planners take none)."""
    if spec in ("constant-velocity", "expert"):
        if options:
            raise ValueError(f"planner {spec!r} takes no options (got {', '.join(k for k, _ in options)})")
        return ConstantVelocity() if spec == "constant-velocity" else Expert()
    if ":" not in spec:
        raise ValueError(f"unknown planner {spec!r} (constant-velocity, expert or module:Class)")
    import importlib

    mod, _, name = spec.partition(":")
    obj = getattr(importlib.import_module(mod), name)(**dict(options))
    if not isinstance(obj, Planner):
        raise ValueError(f"{spec} has no plan(observation) / reset() methods")
    return obj
