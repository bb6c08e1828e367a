"""HiP-AD multi-granularity planning ground truth: temporal, spatial and driving-style waypoints."""

from hipad_data.gt.clip_gt import batch_ground_truth, clip_ground_truth
from hipad_data.gt.config import GTConfig, SpatialSpec, TemporalSpec, load_config
from hipad_data.gt.inputs import GTBatch, GTInput
from hipad_data.gt.waypoints import (
    spatial_waypoints_arc,
    spatial_waypoints_nearest,
    style_speed,
    temporal_waypoints,
)
from hipad_data.gt.writer import generate_gt

__all__ = [
    "GTBatch",
    "GTConfig",
    "GTInput",
    "SpatialSpec",
    "TemporalSpec",
    "batch_ground_truth",
    "clip_ground_truth",
    "generate_gt",
    "load_config",
    "spatial_waypoints_arc",
    "spatial_waypoints_nearest",
    "style_speed",
    "temporal_waypoints",
]
