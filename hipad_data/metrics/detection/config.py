"""The nuScenes detection benchmark settings (``detection_cvpr_2019``), loadable from a devkit config JSON."""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from hipad_data.categories import DETECTION_CLASSES
from hipad_data.errors import HipadInputError

TP_METRICS = ("trans_err", "scale_err", "orient_err", "vel_err", "attr_err")
#: The nuScenes attributes; a box's attribute is one of these or ''.
ATTRIBUTE_NAMES = ("cycle.with_rider", "cycle.without_rider", "pedestrian.moving", "pedestrian.sitting_lying_down",
                   "pedestrian.standing", "vehicle.moving", "vehicle.parked", "vehicle.stopped")
#: Index of each detection class and attribute (boxes store these; '' is -1).
CLASS_INDEX = {n: i for i, n in enumerate(DETECTION_CLASSES)}
ATTRIBUTE_INDEX = {n: i for i, n in enumerate(ATTRIBUTE_NAMES)}
#: TP metrics that are undefined for a class (the devkit reports NaN for them and skips them in the means).
UNDEFINED_TP: dict[str, tuple[str, ...]] = {"traffic_cone": ("attr_err", "vel_err", "orient_err"),
                                            "barrier": ("attr_err", "vel_err")}


@dataclass(frozen=True)
class DetectionConfig:
    """Defaults equal nuscenes-devkit 1.2.0 ``eval/detection/configs/detection_cvpr_2019.json``."""

    class_range: dict[str, float] = field(default_factory=lambda: {
        "car": 50, "truck": 50, "bus": 50, "trailer": 50, "construction_vehicle": 50, "pedestrian": 40,
        "motorcycle": 40, "bicycle": 40, "traffic_cone": 30, "barrier": 30})
    dist_fcn: str = "center_distance"
    dist_ths: tuple[float, ...] = (0.5, 1.0, 2.0, 4.0)
    dist_th_tp: float = 2.0
    min_recall: float = 0.1
    min_precision: float = 0.1
    max_boxes_per_sample: int = 500
    mean_ap_weight: int = 5

    @property
    def class_names(self) -> tuple[str, ...]:
        return tuple(self.class_range)

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["dist_ths"] = list(self.dist_ths)
        return d


def load_detection_config(path: str | Path | None) -> DetectionConfig:
    if path is None:
        return DetectionConfig()
    p = Path(path)
    try:
        data = json.loads(p.read_text())
        cfg = DetectionConfig(class_range={str(k): float(v) for k, v in data["class_range"].items()},
                              dist_fcn=str(data["dist_fcn"]), dist_ths=tuple(float(v) for v in data["dist_ths"]),
                              dist_th_tp=float(data["dist_th_tp"]), min_recall=float(data["min_recall"]),
                              min_precision=float(data["min_precision"]),
                              max_boxes_per_sample=int(data["max_boxes_per_sample"]),
                              mean_ap_weight=int(data["mean_ap_weight"]))
    except (OSError, json.JSONDecodeError, KeyError, TypeError, ValueError) as e:
        raise HipadInputError(f"not a devkit detection config ({e!r})", file=str(p)) from e
    if set(cfg.class_range) != set(DETECTION_CLASSES):
        raise HipadInputError("class_range must name the 10 detection classes", file=str(p), field="class_range")
    if cfg.dist_fcn != "center_distance":
        raise HipadInputError("only center_distance is supported", file=str(p), field="dist_fcn")
    if cfg.dist_th_tp not in cfg.dist_ths:
        raise HipadInputError("dist_th_tp must be one of dist_ths", file=str(p), field="dist_th_tp")
    return cfg
