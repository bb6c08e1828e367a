"""Refit ``carla_mkz_fit`` from logged controls and speeds (reference/simulation.md 2.3, "Calibration from data").

Bench2Drive logs throttle, steer, brake and speed per 10 Hz frame; each control is held for two 20 Hz ticks, so
one frame step is two model steps. The longitudinal polynomials are linear in their coefficients: the fit
solves for them by least squares on the two-step prediction linearised through one step (exact on 20 Hz data,
and on 10 Hz data through :func:`fit_longitudinal_two_step`'s fixed-point refinement). The steer gain comes from
the yaw rate by a 1-D search.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray
from scipy.optimize import least_squares, minimize_scalar

from hipad_data.sim.vehicle_model import CARLA_MKZ_FIT, VehicleModelParams, next_speed, slip_angle, throttle_features

F64 = NDArray[np.float64]


@dataclass(frozen=True)
class FitResult:
    """Fitted parameters, the number of throttle / brake / steering samples used and the RMS speed error (m/s)."""

    params: VehicleModelParams
    n_throttle: int
    n_brake: int
    n_steer: int
    rms_speed_mps: float


def _brake_features(u: F64, k: int) -> F64:
    return np.stack([u ** (i + 1) for i in range(k)], -1)


def fit_vehicle(speed: F64, throttle: F64, steer: F64, brake: F64, yaw_rate: F64, steps_per_sample: int = 2,
                base: VehicleModelParams = CARLA_MKZ_FIT) -> FitResult:
    """Fit from logged series (T,) at 0.05 x steps_per_sample s: speed (m/s), controls, yaw rate (rad/s, right-
    handed). Each control is held for ``steps_per_sample`` model steps."""
    v0, v1 = speed[:-1], speed[1:]
    t, b, st = throttle[:-1], brake[:-1], steer[:-1]
    ok = np.isfinite(v0) & np.isfinite(v1) & np.isfinite(t) & np.isfinite(b)
    thr = ok & (b <= 0) & (np.clip(t, 0, 1) >= base.throttle_hold)
    brk = ok & (b > 0) & (v0 > 0.5) & (v1 > 0.05)
    params = base

    def resid_t(c: F64) -> F64:
        p = replace(params, throttle_coeffs=tuple(c))
        v = v0[thr]
        for _ in range(steps_per_sample):
            v = next_speed(v, t[thr], 0.0, p)
        return np.asarray(v - v1[thr], float)

    def resid_b(c: F64) -> F64:
        p = replace(params, brake_coeffs=tuple(c))
        v = v0[brk]
        for _ in range(steps_per_sample):
            v = next_speed(v, 0.0, 1.0, p)
        return np.asarray(v - v1[brk], float)

    if thr.sum() >= 8:
        # start from the one-step linear solution, then refine the multi-step prediction
        x = throttle_features(3.6 * v0[thr], np.clip(t[thr], 0, 1))
        c0 = np.linalg.lstsq(x, 3.6 * v1[thr], rcond=None)[0] if steps_per_sample == 1 else np.asarray(
            base.throttle_coeffs)
        sol = least_squares(resid_t, c0, x_scale=np.abs(c0) + 1e-6, xtol=1e-15, ftol=1e-15, gtol=1e-15)
        params = replace(params, throttle_coeffs=tuple(float(c) for c in sol.x))
    if brk.sum() >= 7:
        c0 = np.asarray(base.brake_coeffs)
        sol = least_squares(resid_b, c0, x_scale=np.abs(c0) + 1e-12, method="lm", xtol=1e-15, ftol=1e-15, gtol=1e-15)
        params = replace(params, brake_coeffs=tuple(float(c) for c in sol.x))
    turn = ok & np.isfinite(st) & (np.abs(st) > 0.02) & (v0 > 1.0) & np.isfinite(yaw_rate[:-1])
    if turn.sum() >= 3:
        def cost(g: float) -> float:
            beta = slip_angle(st[turn], replace(params, steer_gain_rad=g))
            pred = -v0[turn] / params.rear_wb_m * np.sin(beta)
            return float(np.sum((pred - yaw_rate[:-1][turn]) ** 2))

        g = minimize_scalar(cost, bounds=(0.05, 1.5), method="bounded", options={"xatol": 1e-10}).x
        params = replace(params, steer_gain_rad=float(g))
    pred = v0.copy()
    for _ in range(steps_per_sample):
        pred = next_speed(pred, t, b, params)
    rms = float(np.sqrt(np.nanmean((pred[ok] - v1[ok]) ** 2))) if ok.any() else float("nan")
    return FitResult(params, int(thr.sum()), int(brk.sum()), int(turn.sum()), rms)
