"""The route-side inputs of the reference model in the closed loop: where the simulated ego is along the log, the
driving command and the Bench2Drive target point, each at the simulated pose.

- **Progress time**: the logged time at which the logged ego was where the simulated ego is now - the projection
  of the simulated position on the logged path; where several logged times project equally close (the log stood
  still there, or the path crosses itself) the one nearest the simulated time.
- **nuScenes command** (3-way, left / right / straight): gen-gt's rule (``hipad_data.gt.waypoints.
  driving_command``) on the logged path ahead: the logged positions at progress time + the command granularity's
  offsets (``GTConfig.command_source``, temporal 2 Hz: 0.5 .. 3 s; invalid past the log's end or across a gap over
  ``max_gap_s``), the last valid one expressed in the **simulated** ego frame, |lateral| >= ``command_lateral_m``
  (2 m) turns (y > 0 left). At the logged pose of a keyframe this is the keyframe's GT command.
- **Bench2Drive command** (6-way) and **target point**: the logged ``command_near`` / ``target_near_xy`` of the
  keyframe nearest the progress time (a negative or unknown command is LANEFOLLOW, the loader's rule), the target
  in the simulated ego frame.

Frames: world right-handed, ego x forward / y left / z up; metres, int64 nanoseconds.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from hipad_data.gt.config import GTConfig
from hipad_data.gt.waypoints import driving_command, temporal_waypoints

F64 = NDArray[np.float64]
I64 = NDArray[np.int64]
F32 = NDArray[np.float32]

#: The loader's 3-way command order (``hipad_data.loader.targets.NUSCENES_COMMANDS``).
NUSCENES_COMMANDS = ("left", "right", "straight")
#: Bench2Drive's 6-way one-hot: RoadOption 1..6 at index 0..5; anything else is LANEFOLLOW (index 3).
LANEFOLLOW_INDEX = 3
#: Logged times projecting within this distance (m) of the closest one count as equally close.
TIE_M = 0.05


def progress_time_ns(log_t_ns: I64, log_xy: F64, ego_xy: F64, t_ns: int) -> int:
    """The logged time (ns) at which the logged path (T, 2) world metres, times (T,) int64 ns, passes closest to
    ``ego_xy`` (2,); ties (within :data:`TIE_M`) go to the time nearest ``t_ns`` (the simulated time)."""
    if len(log_t_ns) < 2:
        return int(log_t_ns[0])
    a, d = log_xy[:-1], np.diff(log_xy, axis=0)
    l2 = np.einsum("ij,ij->i", d, d)
    u = np.where(l2 > 0, np.einsum("ij,ij->i", ego_xy - a, d) / np.where(l2 > 0, l2, 1.0), 0.0).clip(0.0, 1.0)
    dist = np.hypot(*(a + u[:, None] * d - ego_xy).T)
    cand = np.flatnonzero(dist <= dist.min() + TIE_M)
    t0, t1 = log_t_ns[cand].astype(np.float64), log_t_ns[cand + 1].astype(np.float64)
    # a segment where the log stood still covers its whole time span
    t_c = np.where(l2[cand] > 0, t0 + u[cand] * (t1 - t0), np.clip(float(t_ns), t0, t1))
    return round(float(t_c[np.argmin(np.abs(t_c - t_ns))]))


def nuscenes_command(log_t_ns: I64, log_xyz: F64, origin_ns: int, ego_from_world: F64,
                     gt_config: GTConfig | None = None) -> str:
    """'left' | 'right' | 'straight': gen-gt's command rule on the logged ego positions (T, 3) world metres at
    (T,) int64 ns, from the logged time ``origin_ns`` (the progress time), seen from ``ego_from_world`` (4, 4) the
    simulated ego. ``gt_config``: the granularity, threshold and gap limit (default :class:`GTConfig`)."""
    cfg = gt_config if gt_config is not None else GTConfig()
    spec = next(s for s in cfg.temporal if s.name == cfg.command_source)
    pts, ok = temporal_waypoints(log_t_ns, log_xyz, np.array([origin_ns], np.int64), np.asarray(spec.offsets_s),
                                 cfg.max_gap_s)
    ego = pts[0] @ ego_from_world[:3, :3].T + ego_from_world[:3, 3]
    return str(driving_command(ego[None, :, :2], ok, 1, 1.0, cfg.command_lateral_m)[0])


def command_one_hot(n_commands: int, nuscenes: str, source_command: int) -> F32:
    """(n_commands,) float32 one-hot as the loader makes it: 3 -> ``nuscenes`` in (left, right, straight), an
    unknown word is straight; 6 -> Bench2Drive RoadOption ``source_command`` 1..6, else LANEFOLLOW."""
    out = np.zeros(n_commands, np.float32)
    if n_commands == 3:
        out[NUSCENES_COMMANDS.index(nuscenes) if nuscenes in NUSCENES_COMMANDS else 2] = 1.0
    else:
        out[source_command - 1 if 1 <= source_command <= 6 else LANEFOLLOW_INDEX] = 1.0
    return out


def nearest_keyframe(keyframe_t_ns: I64, t_ns: int) -> int:
    """Index of the keyframe (K,) int64 ns nearest ``t_ns`` (the earlier one on a tie)."""
    return int(np.argmin(np.abs(keyframe_t_ns.astype(np.float64) - float(t_ns))))


def target_point_ego(target_xy: F64, z_m: float, ego_from_world: F64) -> F32:
    """(2,) float32 ego-frame metres of a world target (2,) at height ``z_m`` (the loader puts it at the
    keyframe ego's height); zeros where it is not finite (the loader's ``target_valid`` False)."""
    p = ego_from_world[:3, :3] @ np.array([target_xy[0], target_xy[1], z_m]) + ego_from_world[:3, 3]
    xy = p[:2]
    return np.where(np.isfinite(xy).all(), xy, 0.0).astype(np.float32)
