"""A vehicle driven by CARLA-style controls: ``carla_mkz_fit`` (reference/simulation.md 2.3) - the
World-on-Rails lateral fit and the PDM-Lite longitudinal polynomials for the Lincoln MKZ 2020 - and the weaker
``wor_linear`` alternative.

State: pose (x, y, yaw) of the actor location (the logged ego pose) in a right-handed world frame, speed (m/s).
CARLA's steer +1 = full right = a negative yaw rate here. One step = 0.05 s (20 Hz) for the polynomials.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

F64 = NDArray[np.float64]

DT_S = 0.05
BRAKE_COEFFS = (9.31711370e-03, 8.20967431e-02, -2.83832427e-03, 5.06587474e-05, -4.90357228e-07,
                2.44419284e-09, -4.91381935e-12)
THROTTLE_COEFFS = (9.63873001e-01, 4.37535692e-04, -3.80192912e-01, 1.74950069e+00, 9.16787414e-02,
                   -7.05461530e-02, -1.05996152e-03, 6.71079346e-04)


@dataclass(frozen=True, slots=True)
class VehicleModelParams:
    """Parameters of ``carla_mkz_fit``.

    steer_gain_rad: road-wheel angle per unit steer. front_wb_m, rear_wb_m: the World-on-Rails fit.
    brake_coeffs: u_next = sum b_k u^k (u in km/h). throttle_coeffs: u_next = c . (u, u^2, t, t^2, u t, u t^2,
    u^2 t, u^2 t^2). throttle_hold: below it the speed is held. max_decel_mps2: optional cap on the deceleration
    (None = upstream behaviour).
    """

    steer_gain_rad: float = 0.36848336
    front_wb_m: float = -0.090769015
    rear_wb_m: float = 1.4178275
    brake_coeffs: tuple[float, ...] = BRAKE_COEFFS
    throttle_coeffs: tuple[float, ...] = THROTTLE_COEFFS
    throttle_hold: float = 0.3
    max_decel_mps2: float | None = None


CARLA_MKZ_FIT = VehicleModelParams()


def throttle_features(u_kmh: F64, t: F64) -> F64:
    """(..., 8) features (u, u^2, t, t^2, u t, u t^2, u^2 t, u^2 t^2) of the throttle polynomial."""
    return np.stack([u_kmh, u_kmh ** 2, t, t ** 2, u_kmh * t, u_kmh * t ** 2, u_kmh ** 2 * t, u_kmh ** 2 * t ** 2], -1)


def next_speed(speed_mps: F64 | float, throttle: F64 | float, brake: F64 | float,
               p: VehicleModelParams = CARLA_MKZ_FIT, dt_s: float = DT_S) -> F64:
    """Speed (m/s) after one 0.05 s step (vectorised): brake > 0 uses the brake polynomial; else throttle < 0.3
    holds the speed; else the throttle polynomial; never below 0."""
    v = np.asarray(speed_mps, float)
    u = 3.6 * v
    u, t = np.broadcast_arrays(u, np.clip(np.asarray(throttle, float), 0.0, 1.0))
    ub = sum(b * u ** (k + 1) for k, b in enumerate(p.brake_coeffs))
    ut = throttle_features(u, t) @ np.asarray(p.throttle_coeffs)
    un = np.where(np.asarray(brake, float) > 0, ub, np.where(t < p.throttle_hold, u, ut))
    out = np.maximum(0.0, un / 3.6)
    if p.max_decel_mps2 is not None:
        out = np.maximum(out, v - p.max_decel_mps2 * dt_s)
    return np.asarray(out, float)


def next_speed_scalar(v: float, throttle: float, brake: float, p: VehicleModelParams = CARLA_MKZ_FIT,
                      dt_s: float = DT_S) -> float:
    """:func:`next_speed` for one vehicle in plain float arithmetic (the per-tick path of the simulator)."""
    u = 3.6 * v
    if brake > 0:
        un = sum(b * u ** (k + 1) for k, b in enumerate(p.brake_coeffs))
    else:
        t = min(max(throttle, 0.0), 1.0)
        if t < p.throttle_hold:
            un = u
        else:
            c = p.throttle_coeffs
            un = (c[0] * u + c[1] * u * u + c[2] * t + c[3] * t * t + c[4] * u * t + c[5] * u * t * t
                  + c[6] * u * u * t + c[7] * u * u * t * t)
    out = max(0.0, un / 3.6)
    if p.max_decel_mps2 is not None:
        out = max(out, v - p.max_decel_mps2 * dt_s)
    return out


def slip_angle(steer: F64 | float, p: VehicleModelParams = CARLA_MKZ_FIT) -> F64:
    """Slip angle beta (rad, CARLA sign: + for steer right) of the World-on-Rails lateral fit."""
    delta = p.steer_gain_rad * np.asarray(steer, float)
    return np.asarray(np.arctan(p.rear_wb_m / (p.front_wb_m + p.rear_wb_m) * np.tan(delta)), float)


def turn_radius_m(steer: float, p: VehicleModelParams = CARLA_MKZ_FIT) -> float:
    """Path radius rear_wb / sin(beta) (m) at a constant steer."""
    return float(p.rear_wb_m / np.sin(abs(float(slip_angle(steer, p)))))


@dataclass(frozen=True, slots=True)
class VehicleState:
    """x, y (m), yaw (rad) of the actor location, speed (m/s), in the right-handed world frame."""

    x: float
    y: float
    yaw: float
    speed: float


def step(state: VehicleState, steer: float, throttle: float, brake: float, p: VehicleModelParams = CARLA_MKZ_FIT,
         dt_s: float = DT_S) -> VehicleState:
    """One 0.05 s step: the speed update of :func:`next_speed`, then position += v (cos(yaw - beta),
    sin(yaw - beta)) dt and yaw -= v / rear_wb sin(beta) dt (toolkit sign) with v the step's mean speed."""
    beta = math.atan(p.rear_wb_m / (p.front_wb_m + p.rear_wb_m) * math.tan(p.steer_gain_rad * steer))
    v_new = next_speed_scalar(state.speed, throttle, brake, p, dt_s)
    # The position uses the mean of the old and the new speed over the step (the reference's full-brake stopping
    # distance of 4.45 m from 10 m/s is this trapezoid; the old speed alone gives 4.70 m, the new one 4.20 m).
    v = 0.5 * (state.speed + v_new)
    x = state.x + v * math.cos(state.yaw - beta) * dt_s
    y = state.y + v * math.sin(state.yaw - beta) * dt_s
    yaw = state.yaw - v / p.rear_wb_m * math.sin(beta) * dt_s
    yaw = (yaw + math.pi) % (2 * math.pi) - math.pi
    return VehicleState(x, y, yaw, v_new)
