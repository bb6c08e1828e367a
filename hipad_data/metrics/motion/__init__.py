"""Motion forecasting metrics on matched detections (minADE, minFDE, MR, EPA), protocols ``sparsedrive``
(default, = UniAD), ``vip3d`` and ``vad``, in memory.

    gt = motion_gt(clips)                      # gen-gt's agent futures, 12 steps at 2 Hz, world frame
    pred = MotionPreds.from_arrays(sample=..., cls=..., center_m=..., score=..., trajs_m=(N, K, T, 2))
    result = evaluate_motion(pred, gt, MotionConfig())
    result.to_report()["per_class"]["car"]["minADE"]
"""

from hipad_data.metrics.motion.config import DYNAMIC_CLASSES, MotionConfig, MotionProtocol
from hipad_data.metrics.motion.data import MotionGT, MotionPreds, motion_gt
from hipad_data.metrics.motion.evaluate import ClassMotion, greedy, motion_metrics, pair_errors, prefix_steps
from hipad_data.metrics.motion.result import MotionResult, evaluate_motion

__all__ = ["DYNAMIC_CLASSES", "ClassMotion", "MotionConfig", "MotionGT", "MotionPreds", "MotionProtocol",
           "MotionResult", "evaluate_motion", "greedy", "motion_gt", "motion_metrics", "pair_errors",
           "prefix_steps"]
