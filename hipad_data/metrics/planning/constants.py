"""The numbers the open-loop planning protocols share (reference/planning-metrics.md).

This is the one definition of the 2 Hz plan steps on the metrics side; ``gt.clip_gt`` keeps its own
``PRESET_STEP_S`` / ``PRESET_STEPS`` because gt is a lower layer and must not import metrics.
"""

from __future__ import annotations

import numpy as np

#: Seconds between plan steps: every protocol scores 2 Hz waypoints.
STEP_S = 0.5
#: Plan steps scored: 6 at 2 Hz = 3 s.
N_STEPS = 6
#: The reported horizons in seconds; horizon h covers the first ``round(h / STEP_S)`` steps.
HORIZONS_S = (1, 2, 3)

#: The ego box of every protocol (nuScenes' Renault Zoe as UniAD / SparseDrive / BEV-Planner define it), metres.
EGO_LENGTH_M = 4.084
EGO_WIDTH_M = 1.85
#: The ego box's centre lies this far ahead of the waypoint (the rear axle), along the box's heading.
EGO_FORWARD_SHIFT_M = 0.5
#: BEV-Planner moves its ego box a further 0.985793 m forward.
BEVPLANNER_EXTRA_SHIFT_M = 0.985793
#: BEV-Planner rotates its box by the step displacement's heading, or not at all for a displacement under this.
BEVPLANNER_STILL_M = 1.0
#: Every raster protocol's BEV grid covers [-RASTER_HALF_M, RASTER_HALF_M] m in x and y.
RASTER_HALF_M = 50.0

#: UniAD's and BEV-Planner's vehicle classes (their occupancy takes only these).
VEHICLE_CLASSES = ("car", "truck", "construction_vehicle", "bus", "trailer", "motorcycle", "bicycle")

#: SparseDrive's heading where a difference is exactly zero: ``atan2(0, 0) = 0`` in its lidar frame (x right,
#: y forward) is the lidar +x axis, the ego's right: -pi/2 in the forward-left frame.
SPARSEDRIVE_ZERO_DIFFERENCE_YAW_RAD = -np.pi / 2
#: SparseDrive's ``get_yaw``: a plan whose last point lies under this from its first is all "forward".
SPARSEDRIVE_STILL_M = 0.5

#: VAD's occupancy takes the current agents whose centre lies strictly inside +-15 m laterally and +-30 m
#: longitudinally (its ``point_cloud_range`` through mmdet3d's ``in_range_bev``, strict ``<``).
STP3_LATERAL_M = 15.0
STP3_LONGITUDINAL_M = 30.0


def horizon_steps(horizon_s: float) -> int:
    """The number of 2 Hz steps a horizon of ``horizon_s`` seconds covers (1 s -> 2, 2 s -> 4, 3 s -> 6)."""
    return round(horizon_s / STEP_S)
