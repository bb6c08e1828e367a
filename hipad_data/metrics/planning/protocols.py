"""The protocol table: every convention in which the published open-loop planning metrics differ, as data.

``PROTOCOLS[protocol]`` is the one place where sparsedrive / stp3 / uniad / bevplanner differ; the scoring code
(:mod:`.evaluate`) reads the spec and never tests a protocol's name. Each spec is written into the report's config
(``config.protocol_spec``). Sources: reference/planning-metrics.md, per protocol:

- ``sparsedrive``: exact oriented-box test (no raster), heading from the trajectory (SparseDrive's ``get_yaw``),
  box 0.5 m ahead; future GT boxes of every class with lidar points (> 0, or unknown); GT collisions subtracted;
  samples with 6 valid GT steps; value@h = the mean of steps 1..2h.
- ``stp3`` (VAD): 0.5 m raster, unrotated box 0.5 m ahead; the current agents (detection classes) moved along their
  GT futures; GT collisions subtracted; samples with 6 valid GT steps; mean of steps 1..2h.
- ``uniad``: 0.5 m raster, unrotated box 0.5 m ahead; future GT boxes of vehicles; steps past the scene's end fully
  occupied; GT collisions subtracted; every sample, each valid L2 step on its own; the value at step 2h.
- ``bevplanner``: 0.1 m raster, box 0.5 + 0.985793 m ahead rotated by the step displacement's heading; future GT
  boxes of vehicles; GT collisions not subtracted; samples with 6 valid GT steps; L2 the mean of steps 1..2h,
  collision@h = any collision in steps 1..2h.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import Any

from hipad_data._enums import ModeEnum, parse_mode
from hipad_data.errors import HipadInputError
from hipad_data.metrics.modes import Protocol
from hipad_data.metrics.planning.constants import BEVPLANNER_EXTRA_SHIFT_M, EGO_FORWARD_SHIFT_M, RASTER_HALF_M


class EgoYaw(ModeEnum):
    """How the ego box is oriented at each step: ``none`` (axis-aligned with the sample's frame), ``trajectory``
    (SparseDrive's ``get_yaw``, :func:`~hipad_data.metrics.planning.trajectory_yaw`) or ``step_displacement`` (the
    heading of p_k - p_{k-1}, 0 under 1 m: BEV-Planner)."""

    NONE = "none"
    TRAJECTORY = "trajectory"
    STEP_DISPLACEMENT = "step_displacement"


class ObstacleSource(ModeEnum):
    """``future_boxes``: the GT boxes at each step's time; ``current_agents``: the current keyframe's agents moved
    along their GT futures (VAD)."""

    FUTURE_BOXES = "future_boxes"
    CURRENT_AGENTS = "current_agents"


class ObstacleClasses(ModeEnum):
    """Which obstacle classes count: ``all``, the nuScenes ``detection`` classes, or ``vehicles``
    (:data:`~hipad_data.metrics.planning.constants.VEHICLE_CLASSES`)."""

    ALL = "all"
    DETECTION = "detection"
    VEHICLES = "vehicles"


class LidarPoints(ModeEnum):
    """``any``: every box; ``nonzero``: boxes with ``num_lidar_pts != 0`` (SparseDrive keeps > 0; an unknown count,
    -1, is kept too, see :mod:`.evaluate`)."""

    ANY = "any"
    NONZERO = "nonzero"


class PastEnd(ModeEnum):
    """A step later than the scene's last keyframe: ``no_obstacles`` (nothing to collide with) or
    ``fully_occupied`` (UniAD: the whole grid is occupied, so the GT collides too and nothing is reported)."""

    NO_OBSTACLES = "no_obstacles"
    FULLY_OCCUPIED = "fully_occupied"


class SampleRule(ModeEnum):
    """Which samples a collision rate counts: ``all`` or those with 6 valid GT steps (``full_gt``)."""

    ALL = "all"
    FULL_GT = "full_gt"


class L2Mask(ModeEnum):
    """Which L2 steps count: each GT-valid step of every sample (``valid_steps``, UniAD) or every step of the
    samples with 6 valid GT steps (``full_gt``)."""

    VALID_STEPS = "valid_steps"
    FULL_GT = "full_gt"


class Aggregation(ModeEnum):
    """Per-step rates -> value@h: ``at_step`` (the rate at step 2h, UniAD), ``mean_of_steps`` (the mean of the rates
    of steps 1..2h, stp3 / VAD / SparseDrive) or ``any_of_steps`` (the share of samples with any collision in steps
    1..2h, BEV-Planner)."""

    AT_STEP = "at_step"
    MEAN_OF_STEPS = "mean_of_steps"
    ANY_OF_STEPS = "any_of_steps"


_MODES: dict[str, type[ModeEnum]] = {"ego_yaw": EgoYaw, "obstacles": ObstacleSource, "classes": ObstacleClasses,
                                     "lidar_points": LidarPoints, "past_end": PastEnd,
                                     "collision_samples": SampleRule, "l2_mask": L2Mask,
                                     "l2_aggregation": Aggregation, "collision_aggregation": Aggregation}


@dataclass(frozen=True, slots=True)
class ProtocolSpec:
    """One open-loop planning protocol's conventions (the fields are the ways the published metrics differ).

    ``raster_res_m``: the BEV grid's cell size in metres, or None for the exact polygon test (touching counts);
    ``raster_half_m``: the grid covers [-half, half] m (unused without a raster); ``ego_forward_shift_m``: the ego
    box centre's distance ahead of the waypoint along the box heading, metres. Mode fields take their enum or its
    string value; :meth:`validate` runs on construction.
    """

    raster_res_m: float | None
    ego_yaw: EgoYaw
    ego_forward_shift_m: float
    obstacles: ObstacleSource
    classes: ObstacleClasses
    lidar_points: LidarPoints
    subtract_gt_collisions: bool
    past_end: PastEnd
    collision_samples: SampleRule
    l2_mask: L2Mask
    l2_aggregation: Aggregation
    collision_aggregation: Aggregation
    raster_half_m: float = RASTER_HALF_M

    def __post_init__(self) -> None:
        for name, cls in _MODES.items():
            object.__setattr__(self, name, parse_mode(cls, getattr(self, name), f"protocol_spec.{name}"))
        self.validate()

    def validate(self) -> None:
        """Raise :class:`HipadInputError` naming the field when a value, or a combination the scorer does not
        implement, is wrong."""
        for name in ("ego_forward_shift_m", "raster_half_m"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
                raise HipadInputError(f"must be a finite number of metres, got {v!r}", field=f"protocol_spec.{name}")
        res = self.raster_res_m
        if res is not None and (isinstance(res, bool) or not isinstance(res, int | float) or not math.isfinite(res)
                                or res <= 0):
            raise HipadInputError(f"must be None or a cell size > 0 m, got {res!r}", field="protocol_spec.raster_res_m")
        if not self.raster_half_m > 0:
            raise HipadInputError("must be > 0 m", field="protocol_spec.raster_half_m")
        if not isinstance(self.subtract_gt_collisions, bool):
            raise HipadInputError("must be a bool", field="protocol_spec.subtract_gt_collisions")
        # The polygon test orients the box along the trajectory (SparseDrive); the raster tests are unrotated
        # (UniAD, VAD) or rotated by the step displacement (BEV-Planner). Other pairings are not implemented.
        if (res is None) != (self.ego_yaw is EgoYaw.TRAJECTORY):
            raise HipadInputError(f"ego_yaw {self.ego_yaw} is not implemented "
                                  f"{'without' if res is None else 'with'} a raster", field="protocol_spec.ego_yaw")

    def to_report(self) -> dict[str, Any]:
        """The spec as the report's ``config.protocol_spec``: every field in order, modes as their values."""
        return {f.name: (v.value if isinstance(v := getattr(self, f.name), ModeEnum) else v) for f in fields(self)}


_MEAN, _AT, _ANY = Aggregation.MEAN_OF_STEPS, Aggregation.AT_STEP, Aggregation.ANY_OF_STEPS

#: The four published protocols, a plain dict (a registry, no decorators). Written from
#: reference/planning-metrics.md; tests/test_planning_protocols.py checks each field against a table typed from
#: that document.
PROTOCOLS: dict[Protocol, ProtocolSpec] = {
    Protocol.SPARSEDRIVE: ProtocolSpec(
        raster_res_m=None, ego_yaw=EgoYaw.TRAJECTORY, ego_forward_shift_m=EGO_FORWARD_SHIFT_M,
        obstacles=ObstacleSource.FUTURE_BOXES, classes=ObstacleClasses.ALL, lidar_points=LidarPoints.NONZERO,
        subtract_gt_collisions=True, past_end=PastEnd.NO_OBSTACLES, collision_samples=SampleRule.FULL_GT,
        l2_mask=L2Mask.FULL_GT, l2_aggregation=_MEAN, collision_aggregation=_MEAN),
    Protocol.STP3: ProtocolSpec(
        raster_res_m=0.5, ego_yaw=EgoYaw.NONE, ego_forward_shift_m=EGO_FORWARD_SHIFT_M,
        obstacles=ObstacleSource.CURRENT_AGENTS, classes=ObstacleClasses.DETECTION, lidar_points=LidarPoints.ANY,
        subtract_gt_collisions=True, past_end=PastEnd.NO_OBSTACLES, collision_samples=SampleRule.FULL_GT,
        l2_mask=L2Mask.FULL_GT, l2_aggregation=_MEAN, collision_aggregation=_MEAN),
    Protocol.UNIAD: ProtocolSpec(
        raster_res_m=0.5, ego_yaw=EgoYaw.NONE, ego_forward_shift_m=EGO_FORWARD_SHIFT_M,
        obstacles=ObstacleSource.FUTURE_BOXES, classes=ObstacleClasses.VEHICLES, lidar_points=LidarPoints.ANY,
        subtract_gt_collisions=True, past_end=PastEnd.FULLY_OCCUPIED, collision_samples=SampleRule.ALL,
        l2_mask=L2Mask.VALID_STEPS, l2_aggregation=_AT, collision_aggregation=_AT),
    Protocol.BEVPLANNER: ProtocolSpec(
        raster_res_m=0.1, ego_yaw=EgoYaw.STEP_DISPLACEMENT,
        ego_forward_shift_m=EGO_FORWARD_SHIFT_M + BEVPLANNER_EXTRA_SHIFT_M,
        obstacles=ObstacleSource.FUTURE_BOXES, classes=ObstacleClasses.VEHICLES, lidar_points=LidarPoints.ANY,
        subtract_gt_collisions=False, past_end=PastEnd.NO_OBSTACLES, collision_samples=SampleRule.FULL_GT,
        l2_mask=L2Mask.FULL_GT, l2_aggregation=_MEAN, collision_aggregation=_ANY),
}

#: The road-boundary rate is BEV-Planner's wherever it is reported: its raster, rotated box and any-of-steps
#: aggregation, over the samples with 6 valid GT steps.
BOUNDARY_PROTOCOL = Protocol.BEVPLANNER


def protocol_spec(protocol: Protocol | str) -> ProtocolSpec:
    """``PROTOCOLS[protocol]`` for a :class:`Protocol` or its value; a HipadInputError naming ``protocol`` for
    anything else."""
    return PROTOCOLS[parse_mode(Protocol, protocol, "protocol")]
