"""Topic mappings for ROS 1 / ROS 2 logs, as TOML profiles.

Keys (all optional; the built-in ``ros2`` and ``ros1`` profiles are these defaults)::

    [ego]
    source = "odometry"        # "odometry" (nav_msgs/Odometry) or "tf" (tf2_msgs/TFMessage)
    topic = "/odom"            # the Odometry topic (source = "odometry")
    world_frame = "map"        # tf: the parent frame of the ego transform
    ego_frame = "base_link"    # tf: its child; boxes given in this frame are moved to the world

    [boxes]
    topic = "/detections"      # vision_msgs/Detection3DArray or visualization_msgs/MarkerArray (CUBE markers)
                               # one keyframe per message, at its header stamp

    [cameras]
    info_suffix = "/camera_info"         # sensor_msgs/CameraInfo on <prefix><info_suffix>; camera = <prefix>
    image_suffix = "/image/compressed"   # sensor_msgs/CompressedImage on <prefix><image_suffix>

    [categories]               # source label -> unified category; unlisted labels: nuScenes names and the
    "vehicle.car" = "car"      # unified names map themselves, anything else is "ignore"
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

import tomllib

from hipad_data.errors import HipadInputError

BUILTIN = ("ros2", "ros1")


@dataclass(frozen=True)
class RosProfile:
    """Which topics and frames of a ROS bag hold the ego pose, the boxes and the cameras (``--profile``: a builtin
    name of :data:`BUILTIN` or a JSON file with these fields)."""
    name: str = "ros2"
    ego_source: str = "odometry"
    ego_topic: str = "/odom"
    world_frame: str = "map"
    ego_frame: str = "base_link"
    boxes_topic: str = "/detections"
    info_suffix: str = "/camera_info"
    image_suffix: str = "/image/compressed"
    categories: dict[str, str] = field(default_factory=dict)


_KEYS = {("ego", "source"): "ego_source", ("ego", "topic"): "ego_topic", ("ego", "world_frame"): "world_frame",
         ("ego", "ego_frame"): "ego_frame", ("boxes", "topic"): "boxes_topic",
         ("cameras", "info_suffix"): "info_suffix", ("cameras", "image_suffix"): "image_suffix"}


def load_profile(spec: str) -> RosProfile:
    """``ros2``, ``ros1`` or the path of a TOML file (unknown keys are errors, so typos do not pass silently)."""
    if spec in BUILTIN:
        return RosProfile(name=spec)
    path = Path(spec)
    try:
        doc: dict[str, Any] = tomllib.loads(path.read_text())
    except (OSError, tomllib.TOMLDecodeError) as e:
        raise HipadInputError(f"unreadable profile ({e})", file=str(path)) from e
    values: dict[str, Any] = {"name": path.stem}
    for section, table in doc.items():
        if section == "categories":
            if not isinstance(table, dict) or not all(isinstance(v, str) for v in table.values()):
                raise HipadInputError("categories must map labels to category names", file=str(path),
                                      field="categories")
            values["categories"] = dict(table)
            continue
        if not isinstance(table, dict):
            raise HipadInputError("expected a table", file=str(path), field=section)
        for key, value in table.items():
            attr = _KEYS.get((section, key))
            if attr is None:
                raise HipadInputError("unknown key", file=str(path), field=f"{section}.{key}")
            if not isinstance(value, str):
                raise HipadInputError("expected a string", file=str(path), field=f"{section}.{key}")
            values[attr] = value
    if values.get("ego_source", "odometry") not in ("odometry", "tf"):
        raise HipadInputError("must be 'odometry' or 'tf'", file=str(path), field="ego.source")
    known = {f.name for f in fields(RosProfile)}
    return RosProfile(**{k: v for k, v in values.items() if k in known})
