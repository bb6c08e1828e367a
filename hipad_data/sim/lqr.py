"""NAVSIM's ``BatchLQRTracker``: reference velocity / curvature profiles and the longitudinal + lateral LQR
(reference/simulation.md 1.2), vectorised over a batch of B plans.

Reference poses: (B, T + 1, 3) rear-axle x, y, heading at dt spacing (T = 40 steps of 0.1 s for the PDM score).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from hipad_data.geometry import wrap_angle
from hipad_data.sim.bicycle import BicycleConfig, StateIndex, bicycle_step

F64 = NDArray[np.float64]


@dataclass(frozen=True, slots=True)
class LQRConfig:
    """NAVSIM / nuPlan ``lqr_tracker.yaml`` constants.

    q_longitudinal / r_longitudinal: velocity LQR weights. q_lateral: diag weights of [lateral, heading, steering]
    errors; r_lateral: steering-rate weight. tracking_horizon: look-ahead steps. jerk_penalty /
    curvature_rate_penalty / initial_curvature_penalty: profile-fit regularisers. stopping_velocity_mps and
    stopping_proportional_gain: the stopping controller.
    """

    q_longitudinal: float = 10.0
    r_longitudinal: float = 1.0
    q_lateral: tuple[float, float, float] = (1.0, 10.0, 0.0)
    r_lateral: float = 1.0
    tracking_horizon: int = 10
    jerk_penalty: float = 1e-4
    curvature_rate_penalty: float = 1e-2
    initial_curvature_penalty: float = 1e-10
    stopping_velocity_mps: float = 0.2
    stopping_proportional_gain: float = 0.5
    bicycle: BicycleConfig = field(default_factory=BicycleConfig)


def _tril_design(weights: F64, dt_s: float) -> F64:
    """(B, N, N) design with column 0 = dt * w_i and columns 1..i = dt^2 * w_i (the nuPlan profile fits)."""
    n = weights.shape[1]
    m = np.tril(np.ones((n, n)), k=-1)[:, :-1]  # (n, n-1): displacement i uses the first i rates
    a = np.concatenate([np.full((n, 1), dt_s), dt_s * dt_s * m], axis=1)  # (n, n)
    return np.asarray(a[None] * weights[:, :, None], float)


def velocity_profile(poses: F64, dt_s: float, jerk_penalty: float) -> F64:
    """Fit v0 and T - 1 accelerations to the displacements of ``poses`` (B, T + 1, 3). Returns (B, T) speeds."""
    disp = np.diff(poses[:, :, :2], axis=1)  # (B, T, 2)
    t = disp.shape[1]
    h = poses[:, :-1, 2]
    a_base = _tril_design(np.ones((1, t)), dt_s)[0]  # (T, T), the same for every sample
    cos, sin = np.cos(h), np.sin(h)
    d = np.zeros((t - 2, t))
    idx = np.arange(t - 2)
    d[idx, idx + 1] = -1.0
    d[idx, idx + 2] = 1.0
    q = jerk_penalty * d.T @ d
    # The design stacks A diag(cos h) over A diag(sin h) (rows scaled per displacement), so its normal matrix is
    # A'(cos^2 + sin^2)A = A'A: one matrix for every sample; only the right-hand side depends on the headings.
    lhs = a_base.T @ a_base + q
    rhs = (disp[:, :, 0] * cos + disp[:, :, 1] * sin) @ a_base  # (B, T)
    x = np.linalg.solve(lhs, rhs.T).T
    v0, acc = x[:, 0], x[:, 1:]
    return np.concatenate([v0[:, None], v0[:, None] + dt_s * np.cumsum(acc, axis=1)], axis=1)


def curvature_profile(poses: F64, speeds: F64, dt_s: float, rate_penalty: float, initial_penalty: float) -> F64:
    """Fit kappa0 and T - 1 curvature rates to the heading changes of ``poses`` (B, T + 1, 3) at ``speeds``
    (B, T). Returns (B, T) curvatures (1/m)."""
    dh = wrap_angle(np.diff(poses[:, :, 2], axis=1))
    b, t = dh.shape
    # The design is A_b = diag(v_b) A0 (row k of the shared A0 scaled by the speed), so the normal matrix is
    # sum_k v_bk^2 a_k a_k' and the right-hand side (v_b * dh_b) A0: two matrix products for the whole batch.
    a0 = _tril_design(np.ones((1, t)), dt_s)[0]  # (T, T)
    outer = (a0[:, :, None] * a0[:, None, :]).reshape(t, t * t)
    q = rate_penalty * np.eye(t)
    q[0, 0] = initial_penalty
    lhs = ((speeds * speeds) @ outer).reshape(b, t, t) + q[None]
    rhs = (speeds * dh) @ a0
    x = np.linalg.solve(lhs, rhs[..., None])[..., 0]
    return np.concatenate([x[:, :1], x[:, :1] + dt_s * np.cumsum(x[:, 1:], axis=1)], axis=1)


def _lateral_rate(state: F64, ref_pose: F64, kappa: F64, accel: F64, dt_s: float, cfg: LQRConfig) -> F64:
    """Steering-rate command (B,) from the lateral LQR over the horizon (kappa: (B, H) curvature window)."""
    S = StateIndex
    wb = cfg.bicycle.wheelbase_m
    dx = state[:, S.X] - ref_pose[:, 0]
    dy = state[:, S.Y] - ref_pose[:, 1]
    psi_r = ref_pose[:, 2]
    e = np.stack([-dx * np.sin(psi_r) + dy * np.cos(psi_r), wrap_angle(state[:, S.HEADING] - psi_r),
                  state[:, S.STEERING_ANGLE]], axis=1)  # (B, 3)
    b, h = kappa.shape
    # Compose x_{k+1} = A_k x_k + B_k u + g_k over the horizon. Every A_k = I + a_k E01 + c_k E12 is upper
    # unitriangular, so the product keeps that form and is tracked by its three free entries (no 3x3 products).
    a01, a02, a12 = np.zeros(b), np.zeros(b), np.zeros(b)
    b0, b1, b2 = np.zeros(b), np.zeros(b), np.zeros(b)
    g0, g1 = np.zeros(b), np.zeros(b)
    v0 = state[:, S.VX]
    for k in range(h):
        vk = v0 + k * accel * dt_s
        ak, ck = vk * dt_s, vk * dt_s / wb
        a02 = a02 + ak * a12
        a01 = a01 + ak
        a12 = a12 + ck
        b0, b1, b2 = b0 + ak * b1, b1 + ck * b2, b2 + dt_s
        g0, g1 = g0 + ak * g1, g1 - vk * dt_s * kappa[:, k]
    free = np.stack([e[:, 0] + a01 * e[:, 1] + a02 * e[:, 2] + g0, e[:, 1] + a12 * e[:, 2] + g1, e[:, 2]], axis=1)
    b_tot = np.stack([b0, b1, b2], axis=1)
    free[:, 1] = wrap_angle(free[:, 1])
    free[:, 2] = wrap_angle(free[:, 2])
    q = np.asarray(cfg.q_lateral)
    num = np.sum(b_tot * q * free, axis=1)
    den = np.sum(b_tot * q * b_tot, axis=1) + cfg.r_lateral
    return np.asarray(-num / den, float)


def track(initial_state: F64, reference: F64, dt_s: float, cfg: LQRConfig) -> F64:
    """Track ``reference`` (B, T + 1, 3) from ``initial_state`` (B, 11) for T steps.

    Returns (B, T + 1, 11) simulated states (index 0 = the initial state).
    """
    S = StateIndex
    b, t1, _ = reference.shape
    t = t1 - 1
    speeds = velocity_profile(reference, dt_s, cfg.jerk_penalty)
    kappa = curvature_profile(reference, speeds, dt_s, cfg.curvature_rate_penalty, cfg.initial_curvature_penalty)
    h = cfg.tracking_horizon
    pad_k = np.concatenate([kappa, np.repeat(kappa[:, -1:], h, axis=1)], axis=1)
    out = np.empty((b, t1, initial_state.shape[1]))
    out[:, 0] = initial_state
    state = initial_state
    gain = h * dt_s * cfg.q_longitudinal / ((h * dt_s) ** 2 * cfg.q_longitudinal + cfg.r_longitudinal)
    for i in range(t):
        v_ref = speeds[:, min(i + h, t - 1)]
        v = state[:, S.VX]
        accel = gain * (v_ref - v)
        rate = _lateral_rate(state, reference[:, i], pad_k[:, i:i + h], accel, dt_s, cfg)
        stop = (v_ref <= cfg.stopping_velocity_mps) & (v <= cfg.stopping_velocity_mps)
        accel = np.where(stop, -cfg.stopping_proportional_gain * (v - v_ref), accel)
        rate = np.where(stop, 0.0, rate)
        state = bicycle_step(state, accel, rate, dt_s, cfg.bicycle)
        out[:, i + 1] = state
    return out
