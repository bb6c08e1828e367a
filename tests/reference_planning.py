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


def sparsedrive_yaws(traj: list[tuple[float, float]]) -> list[float]:
    """Heading of (p[k+1] - p[k-1]) with p[-1] = origin; the last from the last two; 0 if moving < 0.5 m."""
    n = len(traj)
    if math.dist(traj[-1], traj[0]) < 0.5:
        return [0.0] * n
    yaws = []
    for k in range(n):
        a = traj[k - 1] if k > 0 else (0.0, 0.0)
        b = traj[k + 1] if k + 1 < n else traj[k]
        if k == n - 1:
            a = traj[k - 1]
        yaws.append(math.atan2(b[1] - a[1], b[0] - a[0]))
    return yaws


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
