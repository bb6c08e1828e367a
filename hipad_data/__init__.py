"""hipad-data: unified clip cache, HiP-AD planning ground truth and exact driving metrics.

The names a researcher needs, without their module paths (each is imported on first use, so ``import hipad_data``
stays instant)::

    import hipad_data as hd

    store = hd.ClipStore("cache/")                        # the clip cache
    clip = store.read(store.clip_ids()[0])                # one clip: keyframes, ego, agents, map, cameras
    gt = hd.clip_ground_truth(clip, hd.GTConfig())       # HiP-AD's planning GT of every keyframe
    inputs = hd.planning_inputs([clip], plans_m, sample_clip, sample_frame)
    hd.evaluate_planning(inputs, "sparsedrive").to_report()

Frames: the ego frame is x forward, y left, z up; metres, seconds, radians everywhere (``DESIGN.md``).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from hipad_data._lazy import lazy_exports
from hipad_data.version import __version__

_EXPORTS = {
    # the data model and the cache
    **dict.fromkeys(("Clip", "Keyframes", "EgoTrack", "Agents", "MapElements", "CameraRig", "Provenance"),
                    "hipad_data.clip"),
    **dict.fromkeys(("ClipStore", "IndexRow", "read_clip"), "hipad_data.cache"),
    "validate_cache": "hipad_data.cache.validate",
    # conversion
    **dict.fromkeys(("CONVERTERS", "Source", "converter", "register"), "hipad_data.converters.registry"),
    "run_conversion": "hipad_data.converters.driver",
    # ground truth
    **dict.fromkeys(("GTConfig", "GTInput", "GTBatch", "batch_ground_truth", "clip_ground_truth", "generate_gt",
                     "load_config"), "hipad_data.gt"),
    "read_gt": "hipad_data.gt.writer",
    # open-loop planning
    **dict.fromkeys(("PROTOCOLS", "Protocol", "ProtocolSpec", "PlanningInputs", "PlanningMetric", "PlanningResult",
                     "StepBoxes", "evaluate_planning", "planning_inputs"), "hipad_data.metrics.planning"),
    # detection
    **dict.fromkeys(("DetBoxes", "DetectionConfig", "DetectionGT", "DetectionResult", "evaluate_detection",
                     "gt_boxes", "load_detection_config"), "hipad_data.metrics.detection"),
    # tracking, vector map and motion
    **dict.fromkeys(("TrackBoxes", "TrackingConfig", "TrackingResult", "evaluate_tracking", "tracking_gt"),
                    "hipad_data.metrics.tracking"),
    **dict.fromkeys(("MapConfig", "MapPolylines", "MapResult", "evaluate_map", "map_gt"), "hipad_data.metrics.map"),
    **dict.fromkeys(("MotionConfig", "MotionPreds", "MotionResult", "evaluate_motion", "motion_gt"),
                    "hipad_data.metrics.motion"),
    # predictions files and whole-file evaluation
    **dict.fromkeys(("Predictions", "load_predictions"), "hipad_data.metrics.predictions"),
    **dict.fromkeys(("OpenLoopOptions", "evaluate_open_loop"), "hipad_data.metrics.open_loop"),
    **dict.fromkeys(("write_report", "write_tables"), "hipad_data.metrics.report_files"),
    # closed loop
    **dict.fromkeys(("ClosedLoopConfig", "ClosedLoopResult", "RouteRow", "evaluate_closed_loop", "load_records",
                     "load_routes", "route_rows", "driving_score", "success_rate", "efficiency", "comfortness",
                     "multi_ability"), "hipad_data.metrics.closed_loop"),
    # the training data pipeline (ClipDataset / TemporalBatchSampler / collate need the [model] extra)
    **dict.fromkeys(("LoaderConfig", "SAMPLE_KEYS", "build_sample"), "hipad_data.loader"),
    "ClipDataset": "hipad_data.loader.dataset",
    "TemporalBatchSampler": "hipad_data.loader.sampler",
    "collate": "hipad_data.loader.collate",
    # exporters
    **dict.fromkeys(("export_table", "export_mcap"), "hipad_data.export"),
    # errors
    **dict.fromkeys(("HipadError", "HipadInputError", "ClipValidationError", "CacheError", "ConversionError",
                     "MissingDependencyError"), "hipad_data.errors"),
}

__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
__all__ = ["__version__", *sorted(_EXPORTS)]

if TYPE_CHECKING:  # what static checkers and IDEs see; at run time each name is imported on first use
    from hipad_data.cache import ClipStore, IndexRow, read_clip
    from hipad_data.cache.validate import validate_cache
    from hipad_data.clip import Agents, CameraRig, Clip, EgoTrack, Keyframes, MapElements, Provenance
    from hipad_data.converters.driver import run_conversion
    from hipad_data.converters.registry import CONVERTERS, Source, converter, register
    from hipad_data.errors import (
        CacheError,
        ClipValidationError,
        ConversionError,
        HipadError,
        HipadInputError,
        MissingDependencyError,
    )
    from hipad_data.export import export_mcap, export_table
    from hipad_data.gt import (
        GTBatch,
        GTConfig,
        GTInput,
        batch_ground_truth,
        clip_ground_truth,
        generate_gt,
        load_config,
    )
    from hipad_data.gt.writer import read_gt
    from hipad_data.loader import SAMPLE_KEYS, LoaderConfig, build_sample
    from hipad_data.loader.collate import collate
    from hipad_data.loader.dataset import ClipDataset
    from hipad_data.loader.sampler import TemporalBatchSampler
    from hipad_data.metrics.closed_loop import (
        ClosedLoopConfig,
        ClosedLoopResult,
        RouteRow,
        comfortness,
        driving_score,
        efficiency,
        evaluate_closed_loop,
        load_records,
        load_routes,
        multi_ability,
        route_rows,
        success_rate,
    )
    from hipad_data.metrics.detection import (
        DetBoxes,
        DetectionConfig,
        DetectionGT,
        DetectionResult,
        evaluate_detection,
        gt_boxes,
        load_detection_config,
    )
    from hipad_data.metrics.map import MapConfig, MapPolylines, MapResult, evaluate_map, map_gt
    from hipad_data.metrics.motion import MotionConfig, MotionPreds, MotionResult, evaluate_motion, motion_gt
    from hipad_data.metrics.open_loop import OpenLoopOptions, evaluate_open_loop
    from hipad_data.metrics.planning import (
        PROTOCOLS,
        PlanningInputs,
        PlanningMetric,
        PlanningResult,
        Protocol,
        ProtocolSpec,
        StepBoxes,
        evaluate_planning,
        planning_inputs,
    )
    from hipad_data.metrics.predictions import Predictions, load_predictions
    from hipad_data.metrics.report_files import write_report, write_tables
    from hipad_data.metrics.tracking import TrackBoxes, TrackingConfig, TrackingResult, evaluate_tracking, tracking_gt
