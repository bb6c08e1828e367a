"""Vector-map mAP (Chamfer AP at 0.5 / 1.0 / 1.5 m) as MapTR (``maptr``) or SparseDrive (``sparsedrive``)
computes it, in memory.

    gt, tokens = map_gt(clips, MapConfig())
    pred = MapPolylines.from_lines(sample=..., cls=["divider", ...], lines=[(n, 2) arrays], score=...)
    result = evaluate_map(pred, gt, tokens, MapConfig())
    result.to_report()["mAP"], result.tables()["map_lines"]
"""

from hipad_data.metrics.map.config import DEFAULT_KIND_CLASSES, MAP_CLASS_INDEX, MAP_CLASSES, MapConfig, MapVariant
from hipad_data.metrics.map.evaluate import MapMatching, average_precision, chamfer, match_lines
from hipad_data.metrics.map.ground_truth import frame_poses, map_gt, simplify_lines
from hipad_data.metrics.map.polylines import MapPolylines, concat_polylines
from hipad_data.metrics.map.resample import resample_polylines
from hipad_data.metrics.map.result import MapResult, evaluate_map

__all__ = ["DEFAULT_KIND_CLASSES", "MAP_CLASSES", "MAP_CLASS_INDEX", "MapConfig", "MapMatching", "MapPolylines",
           "MapResult", "MapVariant", "average_precision", "chamfer", "concat_polylines", "evaluate_map",
           "frame_poses", "map_gt", "match_lines", "resample_polylines", "simplify_lines"]
