"""Metrics as pure array functions: detection (nuScenes), planning (open loop), closed loop (Bench2Drive).

Each family has arrays in and a frozen result out (``to_report()`` gives the ``report.json`` keys):

- :mod:`~hipad_data.metrics.planning`: ``evaluate_planning(planning_inputs(...), protocol)``, ``PlanningMetric``;
- :mod:`~hipad_data.metrics.detection`: ``evaluate_detection(DetBoxes.from_arrays(...), gt_boxes(clips, cfg), cfg)``;
- :mod:`~hipad_data.metrics.closed_loop`: ``evaluate_closed_loop(records, routes, cfg)``, ``route_rows`` and the
  named aggregations;
- whole files: ``evaluate_open_loop(cache, preds_json, OpenLoopOptions())``, ``write_report``, ``write_tables``.

The names below are importable from here (lazily: nothing is imported until used).
"""

from __future__ import annotations

from hipad_data._lazy import lazy_exports

_EXPORTS = {
    **dict.fromkeys(("PROTOCOLS", "Protocol", "ProtocolSpec", "PlanningInputs", "PlanningMetric", "PlanningResult",
                     "StepBoxes", "evaluate_planning", "planning_inputs"), "hipad_data.metrics.planning"),
    **dict.fromkeys(("DetBoxes", "DetectionConfig", "DetectionGT", "DetectionResult", "evaluate_detection",
                     "gt_boxes", "load_detection_config"), "hipad_data.metrics.detection"),
    **dict.fromkeys(("ClosedLoopConfig", "ClosedLoopResult", "RouteRow", "evaluate_closed_loop", "load_records",
                     "load_routes", "route_rows", "driving_score", "success_rate", "efficiency", "comfortness",
                     "multi_ability"), "hipad_data.metrics.closed_loop"),
    # tracking, vector map and motion
    **dict.fromkeys(("TrackBoxes", "TrackingConfig", "TrackingResult", "evaluate_tracking", "tracking_gt"),
                    "hipad_data.metrics.tracking"),
    **dict.fromkeys(("MapConfig", "MapPolylines", "MapResult", "evaluate_map", "map_gt"), "hipad_data.metrics.map"),
    **dict.fromkeys(("MotionConfig", "MotionPreds", "MotionResult", "evaluate_motion", "motion_gt"),
                    "hipad_data.metrics.motion"),
    **dict.fromkeys(("Predictions", "load_predictions"), "hipad_data.metrics.predictions"),
    **dict.fromkeys(("OpenLoopOptions", "evaluate_open_loop"), "hipad_data.metrics.open_loop"),
    **dict.fromkeys(("write_report", "write_tables"), "hipad_data.metrics.report_files"),
    **dict.fromkeys(("KINDS", "make_baseline"), "hipad_data.metrics.baselines"),
}

__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
__all__ = sorted(_EXPORTS)
