"""nuScenes tracking (``tracking_nips_2019``), reproducing nuscenes-devkit 1.2.0 ``TrackingEval``, in memory.

    gt = tracking_gt(clips, TrackingConfig())
    pred = TrackBoxes.from_arrays(sample=..., cls=..., track=..., translation_m=..., score=...)
    result = evaluate_tracking(pred, gt, TrackingConfig())
    result.to_report()["amota"], result.tables()["tracking_per_track"]
"""

from hipad_data.metrics.tracking.boxes import TRACKING_INDEX, TrackBoxes
from hipad_data.metrics.tracking.config import (
    TRACKING_CLASSES,
    TRACKING_METRICS,
    TrackingConfig,
    load_tracking_config,
)
from hipad_data.metrics.tracking.ground_truth import TrackingGT, tracking_gt
from hipad_data.metrics.tracking.result import TrackingResult, evaluate_tracking

__all__ = ["TRACKING_CLASSES", "TRACKING_INDEX", "TRACKING_METRICS", "TrackBoxes", "TrackingConfig", "TrackingGT",
           "TrackingResult", "evaluate_tracking", "load_tracking_config", "tracking_gt"]
