"""Decoded frames -> the toolkit's ``preds.json`` (``hipad_data/schemas/predictions.schema.json``).

Boxes become nuScenes submission boxes in the **global** frame (translation, size w/l/h, rotation quaternion
w, x, y, z, velocity vx, vy), with the bank's ``tracking_id`` (and ``tracking_name`` / ``tracking_score``) on
boxes of the tracking classes; classes without a nuScenes name (Bench2Drive's
traffic_sign, traffic_light, others) are left out. Plans stay in the ego frame (x forward, y left), one entry per
granularity. Every written box carries its motion forecasts (``trajs``: the M modes' positions at 2 Hz, global
frame, with ``traj_scores``), and the map polylines go to ``map`` (ego frame) when the config's map classes are the
schema's nuScenes ones (divider, ped_crossing, boundary); Bench2Drive's lane-line types have no place there.
"""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path
from typing import Any

import numpy as np
import orjson
from numpy.typing import NDArray

from hipad_data._atomic import atomic_write_bytes
from hipad_data.geometry import quat_from_matrix
from hipad_data.metrics.tracking.config import TRACKING_CLASSES
from hipad_data.model.config import ModelConfig
from hipad_data.model.decode import DecodedFrame


def global_boxes(frame: DecodedFrame, world_from_ego: NDArray[np.float64]) -> dict[str, NDArray[Any]]:
    """The frame's boxes in the global frame: ``translation`` (K, 3), ``size_wlh`` (K, 3), ``rotation_wxyz``
    (K, 4), ``velocity`` (K, 2). ``world_from_ego`` (4, 4) the sample's ego pose."""
    b = frame.boxes
    rot = world_from_ego[:3, :3]
    translation = b[:, 0:3] @ rot.T + world_from_ego[:3, 3]
    c, s = np.cos(b[:, 6]), np.sin(b[:, 6])
    rz = np.zeros((len(b), 3, 3))
    rz[:, 0, 0], rz[:, 0, 1], rz[:, 1, 0], rz[:, 1, 1], rz[:, 2, 2] = c, -s, s, c, 1.0
    rotation = np.array([quat_from_matrix(rot @ r) for r in rz]).reshape(-1, 4)
    velocity = (b[:, 7:10] @ rot.T)[:, :2]
    return {"translation": translation, "size_wlh": b[:, [4, 3, 5]], "rotation_wxyz": rotation, "velocity": velocity}


#: The map labels of the predictions schema.
SCHEMA_MAP_LABELS = ("divider", "ped_crossing", "boundary")


def map_entries(frame: DecodedFrame, cfg: ModelConfig) -> list[dict[str, Any]] | None:
    """The frame's map polylines as ``map`` entries (ego frame, metres), or None when the config's map classes are
    not the schema's."""
    if not set(cfg.map_classes) <= set(SCHEMA_MAP_LABELS):
        return None
    return [{"points": np.asarray(frame.map_points[q], np.float64).tolist(),
             "label": cfg.map_classes[int(frame.map_labels[q])], "score": float(frame.map_scores[q])}
            for q in range(len(frame.map_scores))]


def frame_record(frame: DecodedFrame, world_from_ego: NDArray[np.float64], cfg: ModelConfig) -> dict[str, Any]:
    """One ``results[token]`` entry: ``{"boxes": [...], "plan": {granularity: [[x, y], ...]}, "map": [...]}``;
    boxes with ``trajs`` (M, T, 2) global positions and ``traj_scores`` (M,)."""
    g = global_boxes(frame, world_from_ego)
    rot, t = world_from_ego[:2, :2], world_from_ego[:2, 3]
    trajs = np.asarray(frame.motion, np.float64) @ rot.T + t if len(frame.motion) else None
    boxes = []
    for k in range(len(frame.scores)):
        name = cfg.submission_names.get(cfg.det_classes[int(frame.labels[k])])
        if name is None:
            continue
        boxes.append({"translation": g["translation"][k].tolist(), "size": g["size_wlh"][k].tolist(),
                      "rotation": g["rotation_wxyz"][k].tolist(), "velocity": g["velocity"][k].tolist(),
                      "detection_name": name, "detection_score": float(frame.scores[k]),
                      "attribute_name": ""})
        if trajs is not None:
            boxes[-1].update(trajs=trajs[k].tolist(), traj_scores=np.asarray(frame.motion_scores[k]).tolist())
        if name in TRACKING_CLASSES:  # the tracking fields come as a set of three (the tracking metric's classes)
            boxes[-1].update(tracking_id=str(int(frame.track_ids[k])), tracking_name=name,
                             tracking_score=float(frame.scores[k]))
    record: dict[str, Any] = {"boxes": boxes,
                              "plan": {name: np.asarray(p, np.float64).tolist() for name, p in frame.plans.items()}}
    polylines = map_entries(frame, cfg)
    if polylines is not None:
        record["map"] = polylines
    return record


def write_predictions(path: str | Path, records: Iterable[tuple[str, dict[str, Any]]],
                      meta: dict[str, Any] | None = None) -> None:
    """Write ``{"meta": ..., "results": {token: record}}`` atomically (nothing partial on disk)."""
    doc = {"meta": {"use_camera": True, "use_lidar": False, "use_radar": False, "use_map": False,
                    "use_external": False, **(meta or {})},
           "results": dict(records)}
    atomic_write_bytes(Path(path), orjson.dumps(doc, option=orjson.OPT_SERIALIZE_NUMPY))
