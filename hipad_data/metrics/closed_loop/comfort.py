"""Bench2Drive comfortness (smoothness) from ``metric_info.json``, official and corrected.

``official`` reproduces ``tools/efficiency_smoothness_benchmark.py``: chunks of 20 steps (an incomplete last
chunk dropped, an episode of at most 20 steps scored whole as 1 or 0), Savitzky-Golay (window 7, order 2) with
an assumed dt of 0.1 s although the agents log at 20 Hz, CARLA's angular velocity (deg/s) compared with rad/s
bounds, the "yaw acceleration" taken as the smoothed yaw *rate* (no derivative), strict bounds, and a bound of
0 treated as no bound. ``corrected`` uses the logged step (``dt_s``, 0.05 s), converts deg/s to rad/s and
differentiates the yaw rate for the yaw acceleration.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from hipad_data._checks import require
from hipad_data._values import is_number
from hipad_data.errors import HipadInputError

F64 = NDArray[np.float64]
BOUNDS = {"lon_acc": (-4.05, 2.40), "lat_acc": (-4.89, 4.89), "jerk": (-8.37, 8.37), "lon_jerk": (-4.13, 4.13),
          "yaw_acc": (-1.93, 1.93), "yaw_rate": (-0.95, 0.95)}
CHUNK_STEPS = 20
OFFICIAL_DT_S = 0.1
LOGGED_DT_S = 0.05


@dataclass(frozen=True)
class Trace:
    """One route's ego log from ``metric_info.json``, T steps (20 Hz as logged): world acceleration (m/s^2),
    CARLA's angular velocity (deg/s), the unit forward and right vectors (CARLA's world frame)."""

    acceleration: F64  # (T, 3) world
    angular_velocity: F64  # (T, 3) CARLA: deg/s
    forward_vector: F64  # (T, 3)
    right_vector: F64  # (T, 3)

    def validate(self) -> None:
        """Four finite float64 (T, 3) arrays of one length T >= 3; a :class:`HipadInputError` naming the field."""
        require("Trace.acceleration", self.acceleration, "f8", (None, 3), finite=True)
        n = len(self.acceleration)
        if n < 3:
            raise HipadInputError(f"expected at least 3 steps, got {n}", field="Trace.acceleration")
        for name in ("angular_velocity", "forward_vector", "right_vector"):
            require(f"Trace.{name}", getattr(self, name), "f8", (n, 3), finite=True)


def load_trace(path: Path) -> Trace:
    """The :class:`Trace` of a ``metric_info.json`` (an object or a list of at least 3 steps); every problem is
    a HipadInputError naming the step and the field."""
    try:
        data = json.loads(path.read_text())
    except OSError as e:
        raise HipadInputError(f"cannot read ({e.strerror})", file=str(path)) from e
    except json.JSONDecodeError as e:
        raise HipadInputError(f"invalid JSON ({e.msg}); the file may be truncated", file=str(path)) from e
    steps = list(data.values()) if isinstance(data, dict) else data
    if not isinstance(steps, list) or len(steps) < 3:
        n = len(steps) if isinstance(steps, list) else 0
        raise HipadInputError(f"expected an object or a list of at least 3 steps, got {n}", file=str(path))
    cols = {}
    for k in ("acceleration", "angular_velocity", "forward_vector", "right_vector"):
        for i, s in enumerate(steps):
            v = s.get(k) if isinstance(s, dict) else None
            if not isinstance(v, list) or len(v) != 3 or not all(is_number(x) for x in v):
                raise HipadInputError(f"expected 3 numbers, got {v!r}", file=str(path), record=f"step {i}",
                                      field=k)
        cols[k] = np.array([s[k] for s in steps], np.float64)
        bad = ~np.isfinite(cols[k]).all(axis=1)
        if bad.any():
            raise HipadInputError("non-finite value", file=str(path), record=f"step {int(np.argmax(bad))}", field=k)
    return Trace(**cols)


def _unwrap(h: F64) -> F64:
    adj = np.zeros_like(h)
    adj[1:] = np.cumsum(np.round(np.diff(h) / (2 * np.pi)))
    return np.asarray(h - 2 * np.pi * adj)


def _within(x: F64, lo: float, hi: float, official: bool) -> bool:
    if official:  # `min_bound if min_bound else -inf`: a bound of 0 is no bound
        lo = lo if lo else -np.inf
        hi = hi if hi else np.inf
    return bool(np.all((x > lo) & (x < hi)))


def chunk_ok(t: Trace, official: bool, dt_s: float) -> bool:
    """Whether one chunk (3 or more steps) stays strictly within every :data:`BOUNDS` after Savitzky-Golay
    smoothing (window 7, order 2), in the official (``official``) or corrected rules; ``dt_s``: the logged step,
    seconds, used by the corrected rules only."""
    n = len(t.acceleration)
    window = min(7, n)
    if not 2 < window:
        raise HipadInputError(f"a comfort chunk needs at least 3 steps, got {n}", field="metric_info")
    acc2 = t.acceleration[:, :2]
    lon = np.einsum("ij,ij->i", acc2, t.forward_vector[:, :2])
    lat = np.einsum("ij,ij->i", acc2, t.right_vector[:, :2])
    mag = np.hypot(acc2[:, 0], acc2[:, 1])
    rate = t.angular_velocity[:, 2] if official else np.deg2rad(t.angular_velocity[:, 2])
    rate = _unwrap(rate)
    dt = OFFICIAL_DT_S if official else dt_s

    from scipy.signal import savgol_filter  # here, so that importing the package (the CLI) stays light

    def sg(x: F64, deriv: int = 0) -> F64:
        return np.asarray(savgol_filter(x, window_length=window, polyorder=2, deriv=deriv, delta=dt, axis=-1))

    yaw_rate = sg(rate)
    yaw_acc = sg(rate) if official else sg(rate, deriv=1)
    lon_s, lat_s, mag_s = sg(lon), sg(lat), sg(mag)
    values = {"lon_acc": lon_s, "lat_acc": lat_s, "jerk": sg(mag_s, 1), "lon_jerk": sg(lon_s, 1),
              "yaw_acc": yaw_acc, "yaw_rate": yaw_rate}
    return all(_within(values[k], *BOUNDS[k], official) for k in BOUNDS)


def route_comfort(t: Trace, official: bool = True, dt_s: float = LOGGED_DT_S) -> float:
    """Fraction of complete 20-step chunks within every bound (an episode of <= 20 steps: 1 or 0)."""
    n = len(t.acceleration)
    if n <= CHUNK_STEPS:
        return 1.0 if chunk_ok(t, official, dt_s) else 0.0
    res = []
    for i in range(n // CHUNK_STEPS):
        sl = slice(i * CHUNK_STEPS, (i + 1) * CHUNK_STEPS)
        res.append(chunk_ok(Trace(t.acceleration[sl], t.angular_velocity[sl], t.forward_vector[sl],
                                  t.right_vector[sl]), official, dt_s))
    return res.count(True) / len(res)


def trace_from_arrays(acc: Any, ang: Any, fwd: Any, right: Any) -> Trace:
    """A :class:`Trace` from (T, 3) arrays: acceleration (m/s^2), angular velocity (deg/s), forward and right
    unit vectors."""
    return Trace(*(np.asarray(a, np.float64) for a in (acc, ang, fwd, right)))
