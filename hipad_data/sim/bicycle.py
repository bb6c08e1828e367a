"""nuPlan / NAVSIM kinematic bicycle (``BatchKinematicBicycleModel``), rear-axle reference, forward Euler.

State (B, 11) indexed by :class:`StateIndex` (world frame, metres, seconds, radians): x, y, heading of the rear
axle, vx, vy (body frame), ax, ay, steering angle, steering rate, yaw rate, yaw acceleration.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum

import numpy as np
from numpy.typing import NDArray

from hipad_data.geometry import wrap_angle

F64 = NDArray[np.float64]


class StateIndex(IntEnum):
    """Columns of a bicycle state array (NAVSIM ``StateIndex``)."""

    X = 0
    Y = 1
    HEADING = 2
    VX = 3
    VY = 4
    AX = 5
    AY = 6
    STEERING_ANGLE = 7
    STEERING_RATE = 8
    YAW_RATE = 9
    YAW_ACCEL = 10


N_STATE = len(StateIndex)


@dataclass(frozen=True, slots=True)
class BicycleConfig:
    """Bicycle constants (nuPlan ``kinematic_bicycle.py`` defaults).

    wheelbase_m: rear -> front axle. accel_time_constant_s / steering_angle_time_constant_s: first-order lags.
    max_steering_angle_rad: road-wheel clip.
    """

    wheelbase_m: float = 3.089
    accel_time_constant_s: float = 0.2
    steering_angle_time_constant_s: float = 0.05
    max_steering_angle_rad: float = np.pi / 3


def bicycle_step(state: F64, accel_cmd: F64, steer_rate_cmd: F64, dt_s: float, cfg: BicycleConfig) -> F64:
    """One forward-Euler step of the bicycle.

    state: (B, 11). accel_cmd: (B,) m/s^2, steer_rate_cmd: (B,) rad/s. Returns the new (B, 11) state.
    """
    S = StateIndex
    x = state
    a_new = x[:, S.AX] + dt_s / (dt_s + cfg.accel_time_constant_s) * (accel_cmd - x[:, S.AX])
    delta = x[:, S.STEERING_ANGLE]
    delta_target = delta + dt_s * steer_rate_cmd
    delta_f = delta + dt_s / (dt_s + cfg.steering_angle_time_constant_s) * (delta_target - delta)
    rate = (delta_f - delta) / dt_s
    v, psi = x[:, S.VX], x[:, S.HEADING]
    out = np.zeros_like(x)
    out[:, S.X] = x[:, S.X] + v * np.cos(psi) * dt_s
    out[:, S.Y] = x[:, S.Y] + v * np.sin(psi) * dt_s
    out[:, S.HEADING] = wrap_angle(psi + v * np.tan(delta) / cfg.wheelbase_m * dt_s)
    out[:, S.VX] = v + a_new * dt_s
    out[:, S.STEERING_ANGLE] = np.clip(delta + rate * dt_s, -cfg.max_steering_angle_rad, cfg.max_steering_angle_rad)
    out[:, S.AX] = a_new
    out[:, S.STEERING_RATE] = rate
    out[:, S.YAW_RATE] = out[:, S.VX] * np.tan(out[:, S.STEERING_ANGLE]) / cfg.wheelbase_m
    out[:, S.YAW_ACCEL] = (out[:, S.YAW_RATE] - x[:, S.YAW_RATE]) / dt_s
    return out
