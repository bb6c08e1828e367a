"""Comfort of simulated ego states (NAVSIM ``pdm_comfort_metrics``, nuPlan ``ego_is_comfortable``; reference 1.4):
C (v1), HC (v2, with the logged history prepended) and EC (v2, against the same scene 0.5 s earlier).

States: (N, T, 11) bicycle states (``bicycle.StateIndex``) at dt seconds. Quirks kept: the even Savitzky-Golay
window 8 (scipy accepts it; it evaluates half a sample late), and the "lateral acceleration" is the rear-axle ay
shifted along x only, so it is 0 for every bicycle state.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.signal import savgol_filter

from hipad_data.sim.bicycle import StateIndex

F64 = NDArray[np.float64]
BOOL = NDArray[np.bool_]


@dataclass(frozen=True, slots=True)
class ComfortBounds:
    """nuPlan's comfort bounds (strict): m/s^2, m/s^3, rad/s^2, rad/s."""

    min_lon_accel: float = -4.05
    max_lon_accel: float = 2.40
    max_abs_lat_accel: float = 4.89
    max_abs_jerk: float = 8.37
    max_abs_lon_jerk: float = 4.13
    max_abs_yaw_accel: float = 1.93
    max_abs_yaw_rate: float = 0.95


@dataclass(frozen=True, slots=True)
class ExtendedComfortBounds:
    """NAVSIM v2 EC thresholds on the RMS difference over the overlap (m/s^2, m/s^3, rad/s, rad/s^2)."""

    acceleration: float = 0.7
    jerk: float = 0.5
    yaw_rate: float = 0.1
    yaw_accel: float = 0.1


ACCEL_WINDOW = 8
JERK_WINDOW = 15
YAW_WINDOW = 5
DECIMALS = 8


def _savgol(y: F64, window: int, order: int, deriv: int = 0, delta: float = 1.0) -> F64:
    w = min(window, y.shape[-1])
    if order >= w:
        raise ValueError(f"Savitzky-Golay order {order} needs more than {w} samples")
    return np.asarray(savgol_filter(y, w, order, deriv=deriv, delta=delta, axis=-1), float)


def accelerations(states: F64, rear_to_center_m: float) -> tuple[F64, F64, F64]:
    """Smoothed, rounded (lon, lat, magnitude) accelerations (N, T): lon/lat of the box centre (nuPlan's
    ``get_acceleration_shifted``: + d * (yaw_rate^2 + yaw_accel) along x only), magnitude of the rear axle."""
    S = StateIndex
    ax, ay = states[..., S.AX], states[..., S.AY]
    w, dw = states[..., S.YAW_RATE], states[..., S.YAW_ACCEL]
    lon = ax + rear_to_center_m * (w * w + dw)
    mag = np.hypot(ax, ay)
    return tuple(np.round(_savgol(a, ACCEL_WINDOW, 2), DECIMALS) for a in (lon, ay, mag))  # type: ignore[return-value]


def jerk(accel: F64, dt_s: float) -> F64:
    """First derivative (N, T) of a smoothed acceleration (window 15, order 2)."""
    return _savgol(accel, JERK_WINDOW, 2, deriv=1, delta=dt_s)


def yaw_rate_accel(states: F64, dt_s: float, accel_order: int = 3) -> tuple[F64, F64]:
    """Yaw rate (window 5, order 2) and yaw acceleration (window 5, order ``accel_order``) of the unwrapped heading,
    both (N, T)."""
    h = np.unwrap(states[..., StateIndex.HEADING], axis=-1)
    return (_savgol(h, YAW_WINDOW, 2, deriv=1, delta=dt_s), _savgol(h, YAW_WINDOW, accel_order, deriv=2, delta=dt_s))


def is_comfortable(states: F64, dt_s: float, rear_to_center_m: float, bounds: ComfortBounds = ComfortBounds()) -> BOOL:
    """(N,) whether every one of the six bounds holds at every step of ``states`` (N, T, 11)."""
    lon, lat, mag = accelerations(states, rear_to_center_m)
    yr, ya = yaw_rate_accel(states, dt_s)
    ok = ((lon > bounds.min_lon_accel) & (lon < bounds.max_lon_accel)).all(-1)
    ok &= (np.abs(lat) < bounds.max_abs_lat_accel).all(-1)
    ok &= (np.abs(jerk(mag, dt_s)) < bounds.max_abs_jerk).all(-1)
    ok &= (np.abs(jerk(lon, dt_s)) < bounds.max_abs_lon_jerk).all(-1)
    ok &= (np.abs(ya) < bounds.max_abs_yaw_accel).all(-1)
    ok &= (np.abs(yr) < bounds.max_abs_yaw_rate).all(-1)
    return np.asarray(ok, bool)


def extended_comfort(states: F64, previous: F64, dt_s: float, rear_to_center_m: float, shift: int = 5,
                     bounds: ExtendedComfortBounds = ExtendedComfortBounds()) -> BOOL:
    """(N,) EC: RMS over the overlap of (this plan's states[:T - shift]) vs (previous[shift:]) of acceleration
    magnitude, jerk magnitude, yaw rate and yaw acceleration (order 2) below their thresholds."""
    t = states.shape[1] - shift

    def series(x: F64) -> list[F64]:
        _, _, mag = accelerations(x, rear_to_center_m)
        yr, ya = yaw_rate_accel(x, dt_s, accel_order=2)
        return [mag, jerk(mag, dt_s), yr, ya]

    now, prev = series(states), series(previous)
    limits = (bounds.acceleration, bounds.jerk, bounds.yaw_rate, bounds.yaw_accel)
    ok = np.ones(states.shape[0], bool)
    for a, b, lim in zip(now, prev, limits, strict=True):
        rms = np.sqrt(np.mean((a[:, :t] - b[:, shift:shift + t]) ** 2, axis=-1))
        ok &= rms <= lim
    return ok
