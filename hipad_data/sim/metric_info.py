"""The per-tick comfort log ``metric_info.json`` that the closed-loop scorer reads (reference/simulation.md 2.8):
keyed by tick ("0", "1", ...), CARLA's left-handed world (y flipped, yaw clockwise), angular velocity in deg/s."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from hipad_data.sim.vehicle_model import VehicleState


@dataclass
class MetricLog:
    """Collects one entry per tick of ``dt_s``; acceleration and yaw rate by finite differences."""

    dt_s: float
    entries: list[dict[str, Any]] = field(default_factory=list)
    _prev: tuple[float, float, float] | None = None  # vx, vy, yaw of the previous tick

    def add(self, s: VehicleState) -> None:
        """Log the state after a tick (right-handed world; converted to CARLA's frame here)."""
        vx, vy = s.speed * np.cos(s.yaw), s.speed * np.sin(s.yaw)
        if self._prev is None:
            ax = ay = 0.0
            yaw_rate = 0.0
        else:
            ax, ay = (vx - self._prev[0]) / self.dt_s, (vy - self._prev[1]) / self.dt_s
            yaw_rate = float((s.yaw - self._prev[2] + np.pi) % (2 * np.pi) - np.pi) / self.dt_s
        self._prev = (vx, vy, s.yaw)
        c, sn = np.cos(s.yaw), np.sin(s.yaw)
        self.entries.append({
            "acceleration": [float(ax), float(-ay), 0.0],
            "angular_velocity": [0.0, 0.0, float(-np.degrees(yaw_rate))],
            "forward_vector": [float(c), float(-sn), 0.0],
            "right_vector": [float(sn), float(c), 0.0],
            "location": [float(s.x), float(-s.y), 0.0],
            "rotation": [0.0, 0.0, float(-np.degrees(s.yaw))],
        })

    def to_json(self) -> dict[str, Any]:
        """{"0": entry, "1": entry, ...}."""
        return {str(i): e for i, e in enumerate(self.entries)}
