"""A camera-based test planner for ``hipad-sim run``: it declares ``uses_cameras = True`` (so the simulator applies
the pose gate when it only has the log's images), checks the re-rendered :class:`~hipad_data.sim.cameras.
CameraFrame` it is given, and drives straight ahead at its current speed (so it leaves a curved logged path).
"""

from __future__ import annotations

import numpy as np

from hipad_data.sim.planners import (
    PATH_POINT_SPACING_M,
    SPEED_POINT_DT_S,
    Observation,
    PlannerOutput,
    straight_points,
)


class CameraConstantVelocity:
    """Constant velocity straight ahead, reading ``Observation.cameras`` when present: it raises (so the run fails
    naming the tick) unless the images are (C, H, W, 3) uint8, ``image_from_ego`` is (C, 4, 4) and puts a ground
    point 10 m ahead of the ego below the horizon of the front camera and inside its image."""

    uses_cameras = True

    def __init__(self) -> None:
        """Counts the camera frames it saw and the largest distance (m) between its pose and the logged one."""
        self.frames = 0
        self.max_deviation_m = 0.0

    def reset(self) -> None:
        """Forget the counts."""
        self.frames = 0
        self.max_deviation_m = 0.0

    def plan(self, obs: Observation) -> PlannerOutput:
        """Check the cameras (if any), then plan v x 0.2 k and 2 k straight ahead (ego frame, metres)."""
        logged = np.array([np.interp(obs.t_s, obs.logged_t_s, obs.logged_xy[:, k]) for k in range(2)])
        self.max_deviation_m = max(self.max_deviation_m, float(np.hypot(*(logged - obs.ego_xy))))
        cams = obs.cameras
        if cams is not None:
            self.frames += 1
            n = len(cams.names)
            if cams.images.dtype != np.uint8 or cams.images.ndim != 4 or cams.images.shape[0] != n \
                    or cams.images.shape[3] != 3 or cams.image_from_ego.shape != (n, 4, 4):
                raise ValueError(f"bad camera frame: images {cams.images.shape}, image_from_ego "
                                 f"{cams.image_from_ego.shape}")
            front = cams.names.index("CAM_FRONT")
            p = cams.image_from_ego[front] @ np.array([10.0, 0.0, 0.0, 1.0])
            u, v = p[0] / p[2], p[1] / p[2]
            h, w = cams.images.shape[1:3]
            if not (p[2] > 0 and 0 <= u < w and cams.intrinsics[front][1, 2] < v < h):
                raise ValueError(f"the ground 10 m ahead projects to ({u:.1f}, {v:.1f}), not below the horizon")
        return PlannerOutput(straight_points(obs.speed_mps * SPEED_POINT_DT_S), straight_points(PATH_POINT_SPACING_M))
