"""``evaluate_planning``: one protocol's per-sample values, statistics and summary from :class:`PlanningInputs`.

Every convention comes from the protocol's :class:`~.protocols.ProtocolSpec` (``PROTOCOLS[protocol]``): which
obstacles (future boxes or moved current agents, classes, lidar points), the collision geometry (polygon or raster,
ego box heading and shift), past-the-end steps, GT-collision subtraction, which samples and steps count, and the
aggregation. Arrays are in each sample's forward-left frame (x forward, y left, metres).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from hipad_data._enums import parse_mode
from hipad_data.categories import DETECTION_CLASSES
from hipad_data.errors import HipadInputError
from hipad_data.metrics.modes import Heading, Protocol
from hipad_data.metrics.planning.aggregate import l2_per_step, step_stats
from hipad_data.metrics.planning.boxes import StepBoxes, sparsedrive_collisions
from hipad_data.metrics.planning.constants import VEHICLE_CLASSES
from hipad_data.metrics.planning.inputs import PlanningInputs
from hipad_data.metrics.planning.obstacles import FROM_KEYFRAME, INTERPOLATED, PAST_END
from hipad_data.metrics.planning.protocols import (
    BOUNDARY_PROTOCOL,
    PROTOCOLS,
    EgoYaw,
    L2Mask,
    LidarPoints,
    ObstacleClasses,
    ObstacleSource,
    PastEnd,
    ProtocolSpec,
    SampleRule,
)
from hipad_data.metrics.planning.raster import Raster, raster_collisions
from hipad_data.metrics.planning.result import ObstacleCounts, PlanningResult, PlanningStats, StepValues

F64 = NDArray[np.float64]
B = NDArray[np.bool_]

#: The class names behind each :class:`ObstacleClasses` choice (``all`` filters nothing).
CLASS_NAMES: dict[ObstacleClasses, tuple[str, ...]] = {ObstacleClasses.DETECTION: DETECTION_CLASSES,
                                                       ObstacleClasses.VEHICLES: VEHICLE_CLASSES}


def select_obstacles(x: PlanningInputs, spec: ProtocolSpec) -> tuple[StepBoxes, ObstacleCounts]:
    """The obstacles ``spec`` collides with, and the counts the report gives of the future boxes.

    SparseDrive keeps the boxes with num_lidar_pts > 0. A count of -1 is unknown (MCAP / ROS logs, Bench2Drive
    lights and signs): dropping those would drop every obstacle of such a clip, so they stay (as Bench2DriveZoo's
    VAD dataset keeps num_points != 0) and the counts say how many.
    """
    src = x.step_source
    future = x.future_boxes
    dropped = unknown = None
    if spec.lidar_points is LidarPoints.NONZERO:
        if future.num_lidar_pts is None:
            raise HipadInputError("this protocol filters on lidar points; the boxes have no num_lidar_pts",
                                  field="PlanningInputs.future_boxes.num_lidar_pts")
        keep = future.num_lidar_pts != 0
        dropped, unknown = int((~keep).sum()), int((future.num_lidar_pts < 0).sum())
        future = future.take(keep)
    counts = ObstacleCounts(int((src == FROM_KEYFRAME).sum()), int((src == INTERPOLATED).sum()),
                            int((src == PAST_END).sum()), dropped, unknown, len(future))
    if spec.obstacles is ObstacleSource.CURRENT_AGENTS:
        if x.agent_boxes is None:
            raise HipadInputError("this protocol moves the current agents: build the inputs with it among "
                                  "planning_inputs(..., protocols=...)", field="PlanningInputs.agent_boxes")
        boxes = x.agent_boxes
    else:
        boxes = future
    if spec.classes is not ObstacleClasses.ALL:
        if boxes.category is None:
            raise HipadInputError("this protocol filters obstacle classes; the boxes have no category",
                                  field="StepBoxes.category")
        boxes = boxes.take(np.isin(boxes.category, CLASS_NAMES[spec.classes]))
    return boxes, counts


def ego_collisions(traj: F64, boxes: StepBoxes, spec: ProtocolSpec, heading: Heading = Heading.OFFICIAL,
                   full: B | None = None) -> B:
    """(S, T) collisions of the ego box along (S, T, 2) waypoints with ``boxes``, by ``spec``'s geometry: the exact
    oriented box (heading from the trajectory, ``heading`` choosing SparseDrive's quirk or the corrected rule) or
    the raster (unrotated, or rotated by the step displacement). ``full`` (S, T): steps that collide whatever the
    obstacles (a fully occupied grid)."""
    if spec.raster_res_m is None:
        hit = sparsedrive_collisions(traj, boxes, heading, forward_shift_m=spec.ego_forward_shift_m)
        return hit if full is None else hit | full
    return raster_collisions(traj, boxes, Raster(spec.raster_res_m, spec.raster_half_m),
                             rotated=spec.ego_yaw is EgoYaw.STEP_DISPLACEMENT, full=full,
                             forward_shift_m=spec.ego_forward_shift_m)


def boundary_hits(traj: F64, lines: list[list[F64]], spec: ProtocolSpec) -> B:
    """(S, T) contacts of the ego box along (S, T, 2) waypoints with each sample's road-boundary polylines
    (``lines[s]``, each (P, 2) metres), drawn 1 cell wide into ``spec``'s raster (BEV-Planner's 0.1 m)."""
    if spec.raster_res_m is None:
        raise HipadInputError("the road-boundary test needs a raster", field="protocol_spec.raster_res_m")
    no_boxes = StepBoxes(np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros((0, 2)), np.zeros(0), np.zeros(0),
                         np.zeros(0))
    return raster_collisions(traj, no_boxes, Raster(spec.raster_res_m, spec.raster_half_m),
                             rotated=spec.ego_yaw is EgoYaw.STEP_DISPLACEMENT, lines=lines,
                             forward_shift_m=spec.ego_forward_shift_m)


def evaluate_planning(inputs: PlanningInputs, protocol: Protocol | str = Protocol.SPARSEDRIVE,
                      heading: Heading | str = Heading.OFFICIAL) -> PlanningResult:
    """Score S plans under one protocol: per-step L2 (metres), collision and GT collision (S, 6) with their
    validity, the road-boundary hits when the inputs carry boundaries, the additive statistics and the summary
    (``result.to_report()`` is report.json's ``planning``). ``heading`` is the sparsedrive ego heading
    (:func:`~.boxes.trajectory_yaw`); the other protocols do not use it."""
    protocol = parse_mode(Protocol, protocol, "protocol")
    heading = parse_mode(Heading, heading, "heading")
    if not isinstance(inputs, PlanningInputs):
        raise HipadInputError(f"expected PlanningInputs, got {type(inputs).__name__}", field="inputs")
    spec = PROTOCOLS[protocol]
    x = inputs
    l2 = l2_per_step(x.plan_m, x.gt_m)
    counted: B = np.broadcast_to(np.asarray(x.gt_valid.all(axis=1))[:, None], x.gt_valid.shape)
    mask = counted if spec.collision_samples is SampleRule.FULL_GT else np.ones_like(x.gt_valid)
    boxes, counts = select_obstacles(x, spec)
    full = x.beyond_end if spec.past_end is PastEnd.FULLY_OCCUPIED else None
    col_pred = ego_collisions(x.plan_m, boxes, spec, heading, full)
    col_gt = ego_collisions(x.gt_m, boxes, spec, heading, full)
    reported = col_pred & ~col_gt if spec.subtract_gt_collisions else col_pred
    l2_valid = x.gt_valid & counted if spec.l2_mask is L2Mask.FULL_GT else x.gt_valid

    bspec = PROTOCOLS[BOUNDARY_PROTOCOL]
    b_mask = counted if bspec.collision_samples is SampleRule.FULL_GT else np.ones_like(x.gt_valid)
    boundary: StepValues | None = None
    if x.boundaries_m is not None:
        boundary = StepValues(boundary_hits(x.plan_m, x.boundaries_m, bspec), np.array(b_mask))
    no_hit = np.zeros(x.gt_valid.shape)
    stats = PlanningStats(
        protocol, int(mask[:, 0].sum()), step_stats(l2, l2_valid), step_stats(reported.astype(float), mask),
        step_stats(col_gt.astype(float), mask),
        step_stats(no_hit if boundary is None else boundary.value.astype(float), b_mask), boundary is not None,
        counts)
    return PlanningResult(x.token, StepValues(l2, np.array(l2_valid)), StepValues(reported, np.array(mask)),
                          StepValues(col_gt, np.array(mask)), boundary, stats, stats.summary())
