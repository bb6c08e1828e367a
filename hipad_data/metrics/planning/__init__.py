"""Open-loop planning metrics: L2 and collision rates at 1 / 2 / 3 s under each published protocol.

Every array is in the forward-left frame of the sample's current keyframe (x forward, y left, metres; plans
given in nuScenes' LIDAR_TOP frame are turned by :func:`planning_inputs`). Steps are at 2 Hz; horizon h s = the
first 2h steps. Shapes: plans (S, 6, 2); masks (S, 6); obstacles per step as :class:`StepBoxes`. The protocols'
differences are the table :data:`PROTOCOLS` (reference/planning-metrics.md).

In memory: ``evaluate_planning(planning_inputs(clips, plans_m, sample_clip, sample_frame), "uniad")``; streaming:
:class:`PlanningMetric`.
"""

from hipad_data.metrics.modes import Heading, PredFrame, Protocol
from hipad_data.metrics.planning.aggregate import (
    HorizonValues,
    StepStats,
    aggregate,
    horizon_values,
    l2_per_step,
    step_stats,
)
from hipad_data.metrics.planning.boxes import (
    StepBoxes,
    box_corners,
    boxes_intersect,
    sparsedrive_collisions,
    trajectory_yaw,
)
from hipad_data.metrics.planning.constants import (
    BEVPLANNER_EXTRA_SHIFT_M,
    EGO_FORWARD_SHIFT_M,
    EGO_LENGTH_M,
    EGO_WIDTH_M,
    HORIZONS_S,
    N_STEPS,
    STEP_S,
    VEHICLE_CLASSES,
    horizon_steps,
)
from hipad_data.metrics.planning.evaluate import boundary_hits, ego_collisions, evaluate_planning, select_obstacles
from hipad_data.metrics.planning.inputs import PlanningInputs, forward_left, gt_config, planning_inputs
from hipad_data.metrics.planning.obstacles import (
    FROM_KEYFRAME,
    INTERPOLATED,
    PAST_END,
    FutureObstacles,
    expand_ranges,
    future_obstacles,
)
from hipad_data.metrics.planning.protocols import (
    PROTOCOLS,
    Aggregation,
    EgoYaw,
    L2Mask,
    LidarPoints,
    ObstacleClasses,
    ObstacleSource,
    PastEnd,
    ProtocolSpec,
    SampleRule,
    protocol_spec,
)
from hipad_data.metrics.planning.raster import Raster, raster_collisions, unrotated_footprint
from hipad_data.metrics.planning.result import (
    ObstacleCounts,
    PlanningResult,
    PlanningStats,
    PlanningSummary,
    StepValues,
)
from hipad_data.metrics.planning.streaming import PlanningMetric

__all__ = [
    "BEVPLANNER_EXTRA_SHIFT_M",
    "EGO_FORWARD_SHIFT_M",
    "EGO_LENGTH_M",
    "EGO_WIDTH_M",
    "FROM_KEYFRAME",
    "HORIZONS_S",
    "INTERPOLATED",
    "N_STEPS",
    "PAST_END",
    "PROTOCOLS",
    "STEP_S",
    "VEHICLE_CLASSES",
    "Aggregation",
    "EgoYaw",
    "FutureObstacles",
    "Heading",
    "HorizonValues",
    "L2Mask",
    "LidarPoints",
    "ObstacleClasses",
    "ObstacleCounts",
    "ObstacleSource",
    "PastEnd",
    "PlanningInputs",
    "PlanningMetric",
    "PlanningResult",
    "PlanningStats",
    "PlanningSummary",
    "PredFrame",
    "Protocol",
    "ProtocolSpec",
    "Raster",
    "SampleRule",
    "StepBoxes",
    "StepStats",
    "StepValues",
    "aggregate",
    "boundary_hits",
    "box_corners",
    "boxes_intersect",
    "ego_collisions",
    "evaluate_planning",
    "expand_ranges",
    "forward_left",
    "future_obstacles",
    "gt_config",
    "horizon_steps",
    "horizon_values",
    "l2_per_step",
    "planning_inputs",
    "protocol_spec",
    "raster_collisions",
    "select_obstacles",
    "sparsedrive_collisions",
    "step_stats",
    "trajectory_yaw",
    "unrotated_footprint",
]
