"""Loop-based planning references written from reference/planning-metrics.md (not from hipad_data's code)."""

from __future__ import annotations

import math

from shapely.geometry import Polygon


def rect(cx: float, cy: float, length: float, width: float, yaw: float) -> Polygon:
    c, s = math.cos(yaw), math.sin(yaw)
    pts = []
    for dx, dy in ((length / 2, width / 2), (length / 2, -width / 2), (-length / 2, -width / 2),
                   (-length / 2, width / 2)):
        pts.append((cx + c * dx - s * dy, cy + s * dx + c * dy))
    return Polygon(pts)


def sparsedrive_yaws(traj: list[tuple[float, float]], corrected: bool = False) -> list[float]:
    """SparseDrive's ``get_yaw`` (planning_eval.py, read at swc-17/SparseDrive ec0225d), step by step in its lidar
    frame (x right, y forward), returned in the forward-left frame (yaw_fl = yaw_lidar - pi/2).

    Under 0.5 m between the first and last point: pi/2 everywhere (forward). Else, with traj_cat = [0, p_0 ...
    p_{T-1}]: yaw[i] = atan2 of traj_cat[i+1] - traj_cat[i-1] for i = 1 .. T-1, yaw[T] = atan2 of traj_cat[T] -
    traj_cat[T-1], and the result is yaw[1:]. atan2(0, 0) = 0 there: the lidar x axis, the ego's right.
    ``corrected``: a zero difference keeps the previous step's heading (forward at the first step). The frame
    change writes 0.0 - y so that no -0.0 appears (torch's atan2(0, -0.0) = pi is not what is tested).
    """
    lid = [(0.0 - y, x) for x, y in traj]
    n = len(lid)
    if math.dist(lid[-1], lid[0]) < 0.5:
        return [0.0] * n
    cat = [(0.0, 0.0), *lid]
    diffs = [(cat[i + 1][0] - cat[i - 1][0], cat[i + 1][1] - cat[i - 1][1]) for i in range(1, n)]
    diffs.append((cat[n][0] - cat[n - 1][0], cat[n][1] - cat[n - 1][1]))
    out: list[float] = []
    for dx, dy in diffs:
        if corrected and dx == 0 and dy == 0:
            out.append(out[-1] if out else 0.0)
        else:
            out.append(math.atan2(dy, dx) - math.pi / 2)
    return out


def sparsedrive_collisions(traj: list[tuple[float, float]],
                           boxes_per_step: list[list[tuple[float, ...]]]) -> list[bool]:
    yaws = sparsedrive_yaws(traj)
    out = []
    for k, (p, yaw) in enumerate(zip(traj, yaws, strict=True)):
        ego = rect(p[0] + 0.5 * math.cos(yaw), p[1] + 0.5 * math.sin(yaw), 4.084, 1.85, yaw)
        out.append(any(ego.intersects(rect(*b)) for b in boxes_per_step[k]))
    return out


def stp3_mean(values: list[list[float]], horizon_steps: int) -> float:
    """Mean over samples of each step, then the mean of steps 1..n."""
    per_step = [sum(v[j] for v in values) / len(values) for j in range(horizon_steps)]
    return sum(per_step) / horizon_steps


def _grid_pts(corners: list[tuple[float, float]], res: float) -> list[list[int]]:
    """(forward, left) corners -> [col, row] grid points, round((c + 50) / res), columns to the right."""
    return [[round((-left + 50) / res), round((fwd + 50) / res)] for fwd, left in corners]


def _corners(cx: float, cy: float, length: float, width: float, yaw: float) -> list[tuple[float, float]]:
    return list(rect(cx, cy, length, width, yaw).exterior.coords)[:4]


def raster_collisions(traj: list[tuple[float, float]], boxes_per_step: list[list[tuple[float, ...]]], res: float,
                      rotated: bool) -> list[bool]:
    """Whole-grid rasterisation per step (no window), written from the reference document."""
    import cv2
    import numpy as np
    from shapely.geometry import Point

    n = round(100 / res)
    out = []
    lo = -50 + res / 2
    ego = Polygon([((-4.084 / 2 + 0.5 - lo) / res, (-1.85 / 2 - lo) / res), ((4.084 / 2 + 0.5 - lo) / res,
                   (-1.85 / 2 - lo) / res), ((4.084 / 2 + 0.5 - lo) / res, (1.85 / 2 - lo) / res),
                   ((-4.084 / 2 + 0.5 - lo) / res, (1.85 / 2 - lo) / res)])
    footprint = [(r, c) for r in range(n) for c in range(n) if 90 <= r <= 110 and 90 <= c <= 110
                 and ego.covers(Point(r, c))] if not rotated else []
    prev = (0.0, 0.0)
    for k, p in enumerate(traj):
        grid = np.zeros((n, n), np.uint8)
        for b in boxes_per_step[k]:
            cv2.fillPoly(grid, [np.array(_grid_pts(_corners(*b), res), np.int32)], 1)
        if rotated:
            d = (p[0] - prev[0], p[1] - prev[1])
            yaw = 0.0 if math.hypot(*d) < 1.0 else math.atan2(d[1], d[0])
            shift = 0.5 + 0.985793
            mask = np.zeros((n, n), np.uint8)
            cv2.fillPoly(mask, [np.array(_grid_pts(_corners(p[0] + shift * math.cos(yaw), p[1] + shift * math.sin(yaw),
                                                            4.084, 1.85, yaw), res), np.int32)], 1)
            out.append(bool((grid & mask).any()))
        else:
            hit = False
            for r, c in footprint:
                rr = min(max(int(r + p[0] / res), 0), n - 1)
                cc = min(max(int(c + (-p[1]) / res), 0), n - 1)
                hit |= bool(grid[rr, cc])
            out.append(hit)
        prev = p
    return out
