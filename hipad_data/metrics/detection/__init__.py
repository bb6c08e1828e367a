"""nuScenes detection (``detection_cvpr_2019``), reproducing nuscenes-devkit 1.2.0, in memory.

    gt = gt_boxes(clips, DetectionConfig())
    pred = DetBoxes.from_arrays(sample=..., cls=..., translation_m=..., size_wlh_m=..., yaw_rad=..., score=...)
    result = evaluate_detection(pred, gt, DetectionConfig())
    result.to_report()["mAP"], result.per_box["tp@2.0"]
"""

from hipad_data.metrics.detection.boxes import UNKNOWN_POINTS, DetBoxes
from hipad_data.metrics.detection.config import (
    ATTRIBUTE_INDEX,
    ATTRIBUTE_NAMES,
    CLASS_INDEX,
    TP_METRICS,
    DetectionConfig,
    load_detection_config,
)
from hipad_data.metrics.detection.evaluate import ClassMetrics, MetricData, accumulate, calc_ap, calc_tp, class_metrics
from hipad_data.metrics.detection.ground_truth import (
    DetectionGT,
    EvalScene,
    filter_mask,
    gt_boxes,
    point_counts,
    yaw_of,
)
from hipad_data.metrics.detection.result import DetectionMatches, DetectionResult, evaluate_detection

__all__ = ["ATTRIBUTE_INDEX", "ATTRIBUTE_NAMES", "CLASS_INDEX", "TP_METRICS", "UNKNOWN_POINTS", "ClassMetrics",
           "DetBoxes", "DetectionConfig", "DetectionGT", "DetectionMatches", "DetectionResult", "EvalScene",
           "MetricData", "accumulate", "calc_ap", "calc_tp", "class_metrics", "evaluate_detection", "filter_mask",
           "gt_boxes", "load_detection_config", "point_counts", "yaw_of"]
