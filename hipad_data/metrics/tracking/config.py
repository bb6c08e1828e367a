"""The nuScenes tracking benchmark settings (``tracking_nips_2019``), loadable from a devkit config JSON.

Classes are named by their detection-class names; a box array stores the class's detection
:data:`~hipad_data.metrics.detection.config.CLASS_INDEX`, so that one box type serves both metrics.
:data:`TRACKING_CLASSES` is the devkit's ``tracking_names`` order (alphabetical), the order of the report.
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from hipad_data._values import is_number
from hipad_data.errors import HipadInputError

#: The seven tracking classes, in the devkit's ``tracking_names`` order.
TRACKING_CLASSES = ("bicycle", "bus", "car", "motorcycle", "pedestrian", "trailer", "truck")
#: The devkit's per-class metrics (``TRACKING_METRICS``), in its order.
TRACKING_METRICS = ("amota", "amotp", "recall", "motar", "gt", "mota", "motp", "mt", "ml", "faf", "tp", "fp", "fn",
                    "ids", "frag", "tid", "lgd")
#: Metrics that the over-class value sums (nan-aware); every other one is a nan-aware mean (``gt`` too).
SUMMED_METRICS = ("mt", "ml", "tp", "fp", "fn", "ids", "frag")


def _default_worst() -> dict[str, float]:
    return {"amota": 0.0, "amotp": 2.0, "recall": 0.0, "motar": 0.0, "mota": 0.0, "motp": 2.0, "mt": 0.0, "ml": -1.0,
            "faf": 500.0, "gt": -1.0, "tp": 0.0, "fp": -1.0, "fn": -1.0, "ids": -1.0, "frag": -1.0, "tid": 20.0,
            "lgd": 20.0}


@dataclass(frozen=True)
class TrackingConfig:
    """Defaults equal nuscenes-devkit 1.2.0 ``eval/tracking/configs/tracking_nips_2019.json``.

    ``class_range``: metres (xy distance from the LIDAR_TOP ego pose, strict ``<``) of the seven classes;
    ``dist_th_tp``: metres, a match needs a centre distance strictly below it; ``min_recall``: the lowest target
    recall; ``num_thresholds``: target recalls ``linspace(min_recall, 1, num_thresholds)``;
    ``metric_worst``: the values of an unachieved threshold or a class without any match (-1: a count the
    devkit derives, see :func:`~hipad_data.metrics.tracking.summary.class_values`)."""

    class_range: dict[str, float] = field(default_factory=lambda: {
        "car": 50.0, "truck": 50.0, "bus": 50.0, "trailer": 50.0, "pedestrian": 40.0, "motorcycle": 40.0,
        "bicycle": 40.0})
    dist_fcn: str = "center_distance"
    dist_th_tp: float = 2.0
    min_recall: float = 0.1
    max_boxes_per_sample: int = 500
    num_thresholds: int = 40
    metric_worst: dict[str, float] = field(default_factory=_default_worst)

    def __post_init__(self) -> None:
        if not isinstance(self.class_range, dict) or set(self.class_range) != set(TRACKING_CLASSES):
            raise HipadInputError(f"class_range must name the 7 tracking classes ({', '.join(TRACKING_CLASSES)})",
                                  field="class_range")
        ranges = {n: _number(self.class_range[n], f"class_range.{n}") for n in TRACKING_CLASSES}
        if min(ranges.values()) <= 0:
            raise HipadInputError("class ranges must be > 0 m", field="class_range")
        object.__setattr__(self, "class_range", ranges)
        if self.dist_fcn != "center_distance":
            raise HipadInputError("only center_distance is supported", field="dist_fcn")
        object.__setattr__(self, "dist_th_tp", _number(self.dist_th_tp, "dist_th_tp"))
        if self.dist_th_tp <= 0:
            raise HipadInputError("must be > 0 m", field="dist_th_tp")
        object.__setattr__(self, "min_recall", _number(self.min_recall, "min_recall"))
        if not 0 <= self.min_recall < 1:
            raise HipadInputError("must lie in [0, 1)", field="min_recall")
        for name in ("max_boxes_per_sample", "num_thresholds"):
            v = _number(getattr(self, name), name)
            if not v.is_integer() or v < 1:
                raise HipadInputError(f"expected an integer >= 1, got {getattr(self, name)!r}", field=name)
            object.__setattr__(self, name, int(v))
        if not isinstance(self.metric_worst, dict) or set(self.metric_worst) != set(TRACKING_METRICS):
            raise HipadInputError("metric_worst must name every tracking metric", field="metric_worst")
        object.__setattr__(self, "metric_worst", {k: _number(self.metric_worst[k], f"metric_worst.{k}")
                                                  for k in TRACKING_METRICS})

    def to_dict(self) -> dict[str, Any]:
        """The config as the devkit's JSON fields (echoed in the report)."""
        return asdict(self)


def _number(value: Any, name: str) -> float:
    if not is_number(value) or not math.isfinite(float(value)):
        raise HipadInputError(f"expected a finite number, got {value!r}", field=name)
    return float(value)


def load_tracking_config(path: str | Path | None) -> TrackingConfig:
    """A devkit tracking config JSON (``tracking_nips_2019.json`` format), or the defaults for None; a bad file is
    one HipadInputError naming the file and the field."""
    if path is None:
        return TrackingConfig()
    p = Path(path)
    try:
        data = json.loads(p.read_text())
        return TrackingConfig(class_range=dict(data["class_range"]), dist_fcn=str(data["dist_fcn"]),
                              dist_th_tp=data["dist_th_tp"], min_recall=data["min_recall"],
                              max_boxes_per_sample=data["max_boxes_per_sample"],
                              num_thresholds=data["num_thresholds"], metric_worst=dict(data["metric_worst"]))
    except HipadInputError as e:
        raise HipadInputError(e.reason, file=str(p), field=e.field) from e
    except (OSError, json.JSONDecodeError, KeyError, TypeError, ValueError) as e:
        raise HipadInputError(f"not a devkit tracking config ({e!r})", file=str(p)) from e
