"""HiP-AD's PID controller (``hipad_b2d_agent.py`` + ``PIDController``; reference/simulation.md 2.2), with the
Bench2DriveZoo UniAD / VAD settings as an option.

Plans are in the Bench2Drive lidar frame (x right, y forward), metres; outputs are CARLA controls: steer in
[-1, 1] (+1 = full right), throttle in [0, max_throttle], brake in {0, 1}.
"""

from __future__ import annotations

import itertools
import math
from collections import deque
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

F64 = NDArray[np.float64]


@dataclass(frozen=True, slots=True)
class PIDGains:
    """K_P, K_I, K_D and the integral window n (ticks)."""

    k_p: float
    k_i: float
    k_d: float
    n: int


@dataclass(frozen=True, slots=True)
class ControllerConfig:
    """Controller constants. HIPAD (default) and BENCH2DRIVE_ZOO below.

    waypoint_time_s: spacing of the speed points. aim_time_s: aim distance = v x aim_time_s (None: the fixed
    aim_distance_m). brake_speed_mps / brake_ratio / clip_delta_mps / max_throttle: as upstream.
    throttle_cut_speed_mps: throttle forced to 0 above it (Bench2DriveZoo), None = never.
    """

    turn: PIDGains = PIDGains(1.0, 0.75, 0.0, 10)
    speed: PIDGains = PIDGains(5.0, 0.5, 1.0, 10)
    waypoint_time_s: float = 0.2
    aim_time_s: float | None = 1.0
    aim_distance_m: float = 4.0
    brake_speed_mps: float = 0.4
    brake_ratio: float = 1.1
    clip_delta_mps: float = 0.25
    max_throttle: float = 0.75
    throttle_cut_speed_mps: float | None = None


HIPAD = ControllerConfig()
BENCH2DRIVE_ZOO = ControllerConfig(turn=PIDGains(0.75, 0.75, 0.3, 40), speed=PIDGains(5.0, 0.5, 1.0, 40),
                                   waypoint_time_s=0.5, aim_time_s=None, aim_distance_m=4.0,
                                   throttle_cut_speed_mps=5.0)


class PID:
    """``PID.step``: window of n errors initialised with zeros; derivative per tick (not divided by dt)."""

    def __init__(self, gains: PIDGains) -> None:
        """gains: :class:`PIDGains`."""
        self.gains = gains
        self.window: deque[float] = deque([0.0] * gains.n, maxlen=gains.n)

    def step(self, error: float) -> float:
        """Push ``error`` and return K_P e + K_I mean(window) + K_D (e_last - e_prev)."""
        self.window.append(error)
        integral = sum(self.window) / len(self.window) if self.window else 0.0
        derivative = self.window[-1] - self.window[-2] if len(self.window) >= 2 else 0.0
        g = self.gains
        return g.k_p * error + g.k_i * integral + g.k_d * derivative


@dataclass(frozen=True, slots=True)
class Controls:
    """CARLA-style controls: steer [-1, 1] (+ = right), throttle [0, 1], brake [0, 1]."""

    steer: float
    throttle: float
    brake: float


class PIDController:
    """Stateful controller: one :meth:`control` call per 20 Hz tick."""

    def __init__(self, cfg: ControllerConfig = HIPAD) -> None:
        """cfg: :class:`ControllerConfig` (HIPAD or BENCH2DRIVE_ZOO)."""
        self.cfg = cfg
        self.turn = PID(cfg.turn)
        self.speed = PID(cfg.speed)

    def aim_point(self, spatial: F64, speed_mps: float) -> F64:
        """The aim point (2,) among spatial points (K, 2) (lidar frame): the first point of the pair whose
        midpoint distance is closest to the aim distance (ties keep the earlier pair)."""
        aim_dist = speed_mps * self.cfg.aim_time_s if self.cfg.aim_time_s is not None else self.cfg.aim_distance_m
        pts = spatial.tolist()
        aim = pts[0]
        best = 1e5
        for i in range(len(pts) - 1):
            m = math.hypot((pts[i][0] + pts[i + 1][0]) / 2.0, (pts[i][1] + pts[i + 1][1]) / 2.0)
            if abs(aim_dist - best) > abs(aim_dist - m):
                aim = pts[i]
                best = m
        return np.asarray(aim, float)

    def control(self, speed_points: F64, spatial_points: F64, speed_mps: float) -> Controls:
        """Controls from speed points (K, 2) at waypoint_time_s spacing and spatial points (K, 2), both in the
        lidar frame (x right, y forward), at the current speed (m/s)."""
        c = self.cfg
        sp = speed_points.tolist()
        steps = [math.hypot(b[0] - a[0], b[1] - a[1]) for a, b in itertools.pairwise(sp)]
        desired = sum(steps) / len(steps) / c.waypoint_time_s
        aim = self.aim_point(spatial_points, speed_mps)
        angle = math.degrees(math.pi / 2 - math.atan2(aim[1], aim[0])) / 90.0
        steer = min(max(self.turn.step(angle), -1.0), 1.0)
        brake = desired < c.brake_speed_mps or (speed_mps / desired if desired > 0 else np.inf) > c.brake_ratio
        delta = min(max(desired - speed_mps, 0.0), c.clip_delta_mps)
        throttle = min(max(self.speed.step(delta), 0.0), c.max_throttle)
        if brake:
            throttle = 0.0
        if c.throttle_cut_speed_mps is not None and speed_mps > c.throttle_cut_speed_mps:
            throttle = 0.0
        b = 1.0 if brake else 0.0
        # The agent zeroes a brake below 0.05 or below the throttle, so brake is 0 or 1 and never with throttle.
        if b < 0.05 or throttle > b:
            b = 0.0
        return Controls(steer, throttle, b)
