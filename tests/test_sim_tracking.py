"""The LQR tracker's pieces against independent computations: the closed-form horizon composition equals the
explicit product of the 3x3 error dynamics, a constant-speed circle is tracked closely, plan conversions."""

from __future__ import annotations

import numpy as np
import pytest

from hipad_data.geometry import wrap_angle
from hipad_data.sim.bicycle import N_STATE, StateIndex
from hipad_data.sim.lqr import LQRConfig, _lateral_rate, track
from hipad_data.sim.plan_resample import extend_plan, headings_from_points, resample_plan


def _explicit_rate(state: np.ndarray, ref: np.ndarray, kappa: np.ndarray, accel: float, dt: float,
                   cfg: LQRConfig) -> float:
    wb = cfg.bicycle.wheelbase_m
    dx, dy = state[0] - ref[0], state[1] - ref[1]
    e = np.array([-dx * np.sin(ref[2]) + dy * np.cos(ref[2]), wrap_angle(state[2] - ref[2]), state[7]])
    a, bu, g = np.eye(3), np.zeros(3), np.zeros(3)
    for k in range(len(kappa)):
        vk = state[3] + k * accel * dt
        ak = np.array([[1, vk * dt, 0], [0, 1, vk * dt / wb], [0, 0, 1]])
        a, bu, g = ak @ a, ak @ bu + np.array([0, 0, dt]), ak @ g + np.array([0, -vk * dt * kappa[k], 0])
    free = a @ e + g
    free[1:] = wrap_angle(free[1:])
    q = np.diag(cfg.q_lateral)
    return float(-(bu @ q @ free) / (bu @ q @ bu + cfg.r_lateral))


def test_closed_form_horizon_equals_matrix_product() -> None:
    rng = np.random.default_rng(3)
    cfg = LQRConfig()
    states = np.zeros((20, N_STATE))
    states[:, :3] = rng.normal(0, 1, (20, 3))
    states[:, StateIndex.VX] = rng.uniform(0, 15, 20)
    states[:, StateIndex.STEERING_ANGLE] = rng.uniform(-0.3, 0.3, 20)
    ref = rng.normal(0, 1, (20, 3))
    kappa = rng.normal(0, 0.05, (20, 10))
    accel = rng.normal(0, 1, 20)
    got = _lateral_rate(states, ref, kappa, accel, 0.1, cfg)
    want = [_explicit_rate(states[i], ref[i], kappa[i], accel[i], 0.1, cfg) for i in range(20)]
    np.testing.assert_allclose(got, want, rtol=1e-10, atol=1e-12)


def test_tracks_a_circle() -> None:
    r, v = 50.0, 10.0
    t = np.arange(41) * 0.1
    th = v * t / r
    ref = np.stack([r * np.sin(th), r * (1 - np.cos(th)), th], -1)[None]
    s0 = np.zeros((1, N_STATE))
    s0[0, StateIndex.VX] = v
    s0[0, StateIndex.STEERING_ANGLE] = np.arctan(3.089 / r)
    out = track(s0, ref, 0.1, LQRConfig())
    assert np.linalg.norm(out[0, -1, :2] - ref[0, -1, :2]) < 0.3


def test_resample_headings_and_extension() -> None:
    plan = np.stack([np.arange(1, 9) * 5.0, np.zeros(8), np.zeros(8)], -1)[None]
    r = resample_plan(plan)
    np.testing.assert_allclose(r[0, :, 0], np.arange(41) * 1.0, atol=1e-12)  # constant velocity between knots
    pts = np.stack([np.arange(1, 7) * 1.0, np.arange(1, 7) * 1.0], -1)[None]
    np.testing.assert_allclose(headings_from_points(pts), np.pi / 4)
    standing = np.zeros((1, 6, 2))
    assert (headings_from_points(standing) == 0).all()  # steps < 0.1 m keep the initial heading
    poses, extra = extend_plan(np.concatenate([pts, headings_from_points(pts)[..., None]], -1), 0.5)
    assert extra == pytest.approx(1.0) and poses.shape == (1, 8, 3)
    np.testing.assert_allclose(poses[0, 6:, :2], [[7.0, 7.0], [8.0, 8.0]])


def test_velocity_profile_equals_the_regularised_least_squares() -> None:
    """The shared normal matrix gives the same fit as solving the stacked (2T + jerk rows) system directly."""
    from hipad_data.sim.lqr import velocity_profile

    rng = np.random.default_rng(5)
    poses = np.cumsum(rng.normal(0.8, 0.3, (3, 41, 3)), axis=1)
    poses[..., 2] = rng.normal(0, 0.3, (3, 41))
    got = velocity_profile(poses, 0.1, 1e-4)
    t, dt = 40, 0.1
    a = np.zeros((t, t))
    a[:, 0] = dt
    for i in range(t):
        a[i, 1:i + 1] = dt * dt
    d = np.zeros((t - 2, t))
    d[np.arange(t - 2), np.arange(1, t - 1)] = -1
    d[np.arange(t - 2), np.arange(2, t)] = 1
    for b in range(3):
        h = poses[b, :-1, 2]
        disp = np.diff(poses[b, :, :2], axis=0)
        big = np.concatenate([a * np.cos(h)[:, None], a * np.sin(h)[:, None], np.sqrt(1e-4) * d])
        y = np.concatenate([disp[:, 0], disp[:, 1], np.zeros(t - 2)])
        x = np.linalg.lstsq(big, y, rcond=None)[0]
        want = np.concatenate([[x[0]], x[0] + dt * np.cumsum(x[1:])])
        np.testing.assert_allclose(got[b], want, rtol=1e-7, atol=1e-9)
