"""The reference model's decoded plans -> the simulator's :class:`~hipad_data.sim.planners.PlannerOutput`.

``DecodedFrame.plans`` (``hipad_data.model.decode``) holds, per granularity, (T, 2) **cumulative positions** in the
ego frame (x forward, y left, metres) without the origin: ``spatial_2m`` at about 2, 4, .. 12 m of path,
``style_5hz`` / ``temporal_5hz`` at 0.2, 0.4, .. 1.2 s, ``temporal_2hz`` at 0.5 .. 3 s. The controller reads the
lateral ``spatial_2m`` as the path points and the longitudinal plan as the speed points (simulation.md 2.2).

Longitudinal plan, ``mode``:
- ``official`` (HiP-AD's ``hipad_b2d_agent.py``): the chosen driving style's 5 Hz points, ``style_5hz``;
- ``paper`` (the paper's inference rule): ``style_5hz`` when its speed (HiP-AD's style speed: path length over
  n x 0.2 s) lies in the chosen style's bin ([0, 0.4), [0.4, 3), [3, inf) m/s), else ``temporal_5hz``.
A config without driving styles (``paper-nuscenes``) uses ``temporal_5hz`` or, lacking that, ``temporal_2hz``
linearly interpolated in time (origin at 0 s) at 0.2, .. 1.2 s. A zeroed style plan (every speed bin collided)
stays zero: the controller then brakes.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
from numpy.typing import NDArray

from hipad_data.sim.planners import PATH_POINT_SPACING_M, SPEED_POINT_DT_S, PlannerOutput

F64 = NDArray[np.float64]

LATERAL = "spatial_2m"
LONGITUDINAL = "style_5hz"
#: HiP-AD's driving-style speed bins (m/s), in the order of the speed groups.
STYLE_BINS_MPS = ((0.0, 0.4), (0.4, 3.0), (3.0, float("inf")))
MODES = ("official", "paper")
N_SPEED_POINTS = 6


def resample_in_time(points: F64, dt_s: float, n: int = N_SPEED_POINTS) -> F64:
    """Points (T, 2) at dt_s, 2 dt_s, .. (origin excluded) -> (n, 2) at 0.2, 0.4, .. s, linear in time from the
    origin at 0 s (held past the last point)."""
    t = np.arange(len(points) + 1) * dt_s
    full = np.concatenate([np.zeros((1, 2)), points], axis=0)
    q = SPEED_POINT_DT_S * np.arange(1, n + 1)
    return np.stack([np.interp(q, t, full[:, 0]), np.interp(q, t, full[:, 1])], axis=-1)


def style_speed_mps(points: F64) -> float:
    """HiP-AD's style speed of 0.2-s points (T, 2): path length from the origin / (T x 0.2 s)."""
    steps = np.diff(np.concatenate([np.zeros((1, 2)), points], axis=0), axis=0)
    return float(np.hypot(steps[:, 0], steps[:, 1]).sum() / (len(points) * SPEED_POINT_DT_S))


def longitudinal_points(plans: Mapping[str, F64], style_bin: int = -1, mode: str = "official") -> F64:
    """(T, 2) ego-frame speed points at 0.2 s of one decoded frame; see the module docstring. ``style_bin``: the
    chosen speed bin (``DecodedFrame.style_bins['style_5hz']``; -1: every bin collided)."""
    if mode not in MODES:
        raise ValueError(f"unknown longitudinal mode {mode!r} ({' or '.join(MODES)})")
    if LONGITUDINAL in plans:
        style = np.asarray(plans[LONGITUDINAL], np.float64)
        if mode == "official" or style_bin < 0 or "temporal_5hz" not in plans:
            return style
        lo, hi = STYLE_BINS_MPS[style_bin]
        return style if lo <= style_speed_mps(style) < hi else np.asarray(plans["temporal_5hz"], np.float64)
    if "temporal_5hz" in plans:
        return np.asarray(plans["temporal_5hz"], np.float64)
    if "temporal_2hz" in plans:
        return resample_in_time(np.asarray(plans["temporal_2hz"], np.float64), 0.5)
    raise ValueError(f"the model has no 5 Hz or 2 Hz plan (has {', '.join(plans)})")


def planner_output(plans: Mapping[str, F64], style_bin: int = -1, mode: str = "official") -> PlannerOutput:
    """The :class:`PlannerOutput` of one decoded frame's ``plans`` (granularity -> (T, 2) ego-frame cumulative
    positions): path points = ``spatial_2m``, speed points = :func:`longitudinal_points`."""
    if LATERAL not in plans:
        raise ValueError(f"the model has no {LATERAL} plan (has {', '.join(plans)}); the controller aims on it")
    path = np.asarray(plans[LATERAL], np.float64)
    if path.shape[0] < 2:
        raise ValueError(f"{LATERAL} has {path.shape[0]} points; the controller needs >= 2 "
                         f"({PATH_POINT_SPACING_M:g} m apart)")
    return PlannerOutput(longitudinal_points(plans, style_bin, mode).copy(), path.copy())
