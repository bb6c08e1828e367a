"""The nuScenes detection benchmark settings (``detection_cvpr_2019``), loadable from a devkit config JSON.

Classes are indexed by name, once: :data:`CLASS_INDEX` (the fixed :data:`DETECTION_CLASSES` order) is the index
of a class in every box array, GT and predictions alike. ``class_range`` is a mapping whose key order carries
no meaning (the devkit looks every range up by name); a config normalises it to the canonical order on
construction, so that a devkit JSON with its keys in any order gives the same config, the same numbers and the
same report, down to the echoed config.
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from hipad_data._values import is_number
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


def _number(value: Any, name: str) -> float:
    if not is_number(value) or not math.isfinite(float(value)):
        raise HipadInputError(f"expected a finite number, got {value!r}", field=name)
    return float(value)


@dataclass(frozen=True)
class DetectionConfig:
    """Defaults equal nuscenes-devkit 1.2.0 ``eval/detection/configs/detection_cvpr_2019.json``.

    Every field is checked on construction; ``class_range`` must name the 10 detection classes and is stored in
    the canonical (:data:`DETECTION_CLASSES`) order, as floats."""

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

    def __post_init__(self) -> None:
        if not isinstance(self.class_range, dict) or set(self.class_range) != set(DETECTION_CLASSES):
            raise HipadInputError(f"class_range must name the 10 detection classes ({', '.join(DETECTION_CLASSES)})",
                                  field="class_range")
        ranges = {n: _number(self.class_range[n], f"class_range.{n}") for n in DETECTION_CLASSES}
        if min(ranges.values()) <= 0:
            raise HipadInputError("class ranges must be > 0 m", field="class_range")
        object.__setattr__(self, "class_range", ranges)  # canonical order: the key order must not matter
        if self.dist_fcn != "center_distance":
            raise HipadInputError("only center_distance is supported", field="dist_fcn")
        ths = tuple(_number(v, "dist_ths") for v in self.dist_ths)
        if not ths or min(ths) <= 0:
            raise HipadInputError("expected one or more distance thresholds > 0 m", field="dist_ths")
        object.__setattr__(self, "dist_ths", ths)
        object.__setattr__(self, "dist_th_tp", _number(self.dist_th_tp, "dist_th_tp"))
        if self.dist_th_tp not in ths:
            raise HipadInputError("dist_th_tp must be one of dist_ths", field="dist_th_tp")
        for name in ("min_recall", "min_precision"):
            object.__setattr__(self, name, _number(getattr(self, name), name))
            if not 0 <= getattr(self, name) < 1:
                raise HipadInputError("must lie in [0, 1)", field=name)
        for name, low in (("max_boxes_per_sample", 1), ("mean_ap_weight", 0)):
            v = _number(getattr(self, name), name)
            if not v.is_integer() or v < low:
                raise HipadInputError(f"expected an integer >= {low}, got {getattr(self, name)!r}", field=name)
            object.__setattr__(self, name, int(v))

    @property
    def class_names(self) -> tuple[str, ...]:
        """The classes in the canonical order: ``class_names[i]`` is the class of box index ``i``."""
        return DETECTION_CLASSES

    def to_dict(self) -> dict[str, Any]:
        """The config as the devkit's JSON fields (written into every report's config)."""
        d = asdict(self)
        d["dist_ths"] = list(self.dist_ths)
        return d


def load_detection_config(path: str | Path | None) -> DetectionConfig:
    """A devkit detection config JSON (``detection_cvpr_2019.json`` format; ``class_range`` in metres,
    ``dist_ths`` / ``dist_th_tp`` in metres), or the defaults for None; a bad file is one HipadInputError."""
    if path is None:
        return DetectionConfig()
    p = Path(path)
    try:
        data = json.loads(p.read_text())
        ranges = data["class_range"]
        if not isinstance(ranges, dict):
            raise HipadInputError("expected an object {class: metres}", file=str(p), field="class_range")
        return DetectionConfig(class_range={str(k): v for k, v in ranges.items()}, dist_fcn=str(data["dist_fcn"]),
                               dist_ths=tuple(data["dist_ths"]), dist_th_tp=data["dist_th_tp"],
                               min_recall=data["min_recall"], min_precision=data["min_precision"],
                               max_boxes_per_sample=data["max_boxes_per_sample"],
                               mean_ap_weight=data["mean_ap_weight"])
    except HipadInputError as e:
        if e.file:
            raise
        raise HipadInputError(e.reason, file=str(p), field=e.field) from e
    except (OSError, json.JSONDecodeError, KeyError, TypeError, ValueError) as e:
        raise HipadInputError(f"not a devkit detection config ({e!r})", file=str(p)) from e
