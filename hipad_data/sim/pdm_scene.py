"""One PDM-score scene (NAVSIM's metric cache, reference/simulation.md 1.3) as arrays in a scene frame.

The scene frame is any right-handed metric frame (the toolkit uses the world frame of the clip); the plan is
given relative to the rear axle at t = 0 and placed with ``initial_state``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from shapely.geometry.base import BaseGeometry

from hipad_data.sim.bicycle import N_STATE
from hipad_data.sim.pdm_map import PDMMap

F64 = NDArray[np.float64]
BOOL = NDArray[np.bool_]
STR = NDArray[np.str_]


@dataclass(frozen=True)
class PDMScene:
    """Everything the PDM score reads about one scene.

    initial_state: (11,) bicycle state of the logged ego at t = 0 (rear axle, see ``bicycle.StateIndex``).
    objects: (S, M, 5) centre x, y, yaw, length, width of M tracks at S 10 Hz steps (S >= 41; v1 reads 51).
    object_valid: (S, M) bool, present at that step. object_speed: (S, M) m/s. object_is_agent: (M,) bool,
    vehicle / pedestrian / bicycle (an at-fault hit scores 0; a static object scores 0.5). object_id: (M,).
    red_lights: polygons of red-light lane connectors; red_light_active: (S, R) bool.
    pdm_map: drivable area, lanes, intersections, centreline. reference_progress_m: progress of the reference
    (PDM-Closed, or the logged human) already multiplied by its multiplicative metrics.
    history: (H, 11) logged past states (10 Hz, oldest first, t < 0) for v2 history comfort; may be empty.
    has_light_states: False where the source logs no light states (nuScenes): TLC is 1 and flagged.
    """

    initial_state: F64
    objects: F64
    object_valid: BOOL
    object_speed: F64
    object_is_agent: BOOL
    object_id: STR
    red_lights: Sequence[BaseGeometry]
    red_light_active: BOOL
    pdm_map: PDMMap
    reference_progress_m: float
    history: F64
    has_light_states: bool = True

    def __post_init__(self) -> None:
        s, m = self.objects.shape[:2]
        checks = [("initial_state", self.initial_state.shape == (N_STATE,)),
                  ("objects", self.objects.ndim == 3 and self.objects.shape[2] == 5),
                  ("object_valid", self.object_valid.shape == (s, m)),
                  ("object_speed", self.object_speed.shape == (s, m)),
                  ("object_is_agent", self.object_is_agent.shape == (m,)),
                  ("object_id", self.object_id.shape == (m,)),
                  ("red_light_active", self.red_light_active.shape == (s, len(self.red_lights))),
                  ("history", self.history.ndim == 2 and self.history.shape[1] == N_STATE),
                  ("steps", s >= 41)]
        for name, ok in checks:
            if not ok:
                raise ValueError(f"PDMScene.{name} has the wrong shape")

    @property
    def n_steps(self) -> int:
        """S, the number of 10 Hz object steps."""
        return int(self.objects.shape[0])


def empty_objects(n_steps: int) -> dict[str, NDArray[np.generic]]:
    """Keyword arguments for a scene without objects and red lights (S = n_steps)."""
    return {"objects": np.zeros((n_steps, 0, 5)), "object_valid": np.zeros((n_steps, 0), bool),
            "object_speed": np.zeros((n_steps, 0)), "object_is_agent": np.zeros(0, bool),
            "object_id": np.zeros(0, "<U1"), "red_light_active": np.zeros((n_steps, 0), bool)}
