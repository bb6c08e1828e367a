"""Baseline predictions, so that the pipeline is scored end to end (``hipad-data baseline``).

The plans are in the ego frame (x forward, y left, metres) at every granularity of the GT config; the boxes
(``gt-noise`` only) in the global frame, with the devkit's fields (see :mod:`hipad_data.metrics.predictions`).

- ``stationary``: every plan stays at the origin.
- ``constant-velocity``: extrapolates the ego's speed and yaw rate at the keyframe (a unicycle): temporal points at
  their times, spatial points at their arc lengths.
- ``gt-noise``: the GT boxes with seeded noise, misses and false positives (it exercises the detection metric),
  and the GT plans with noise, noisy GT map lines (``map``, ego frame) and six noisy forecasts per box (``trajs``,
  world positions; :mod:`hipad_data.metrics.baseline_perception`), so that every open-loop metric scores it.
  Boxes of the tracking classes also carry ``tracking_id`` / ``tracking_name`` /
  ``tracking_score`` (the tracking metric): the GT track id, switched to a new id with probability 4 % per
  frame (identity switches), the misses leave gaps (fragments, filled by the interpolation when inside a
  track), each false positive is a one-frame false track; the tracking score is the detection score. These
  draws come from generators of their own, so the detection fields are those of the earlier versions.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import orjson
import pyarrow.parquet as pq

from hipad_data._atomic import atomic_write_bytes
from hipad_data.cache.store import ClipStore
from hipad_data.categories import DETECTION_CLASSES
from hipad_data.errors import HipadInputError
from hipad_data.geometry import quat_from_yaw
from hipad_data.gt import GTConfig, GTInput, batch_ground_truth
from hipad_data.metrics.detection.config import ATTRIBUTE_NAMES
from hipad_data.metrics.tracking.config import TRACKING_CLASSES

KINDS = ("constant-velocity", "stationary", "gt-noise")


def _unicycle(speed: float, yaw_rate: float, s: np.ndarray) -> np.ndarray:
    """(n, 2) ego-frame positions (metres) after the (n,) arc lengths ``s`` (metres) at the constant curvature
    ``yaw_rate`` (rad/s) / ``speed`` (m/s); a straight line when either is about zero."""
    if speed < 1e-3 or abs(yaw_rate) < 1e-6:
        return np.stack([s, np.zeros_like(s)], -1)
    k = yaw_rate / speed
    return np.stack([np.sin(k * s) / k, (1 - np.cos(k * s)) / k], -1)


def _gt_rows(cache: ClipStore, gt_path: str | None, cfg: GTConfig) -> dict[str, dict[str, Any]]:
    if gt_path:
        table = pq.read_table(gt_path)
        return {r["token"]: r for r in table.to_pylist()}
    clips = [cache.read(c) for c in cache.clip_ids()]
    b = batch_ground_truth([GTInput.from_clip(c) for c in clips], cfg, with_agents=False)
    rows: dict[str, dict[str, Any]] = {}
    for i, tok in enumerate(b.token.to_pylist()):
        row: dict[str, Any] = {"ego_speed_mps": float(b.ego_speed_mps[i]),
                               "ego_yaw_rate_radps": float(b.ego_yaw_rate_radps[i])}
        for name in b.points_m:
            row[name] = b.points_m[name][i].tolist()
            row[f"{name}_valid"] = b.valid[name][i].tolist()
        rows[tok] = row
    return rows


def make_baseline(kind: str, cache_dir: str | Path, out: str | Path, gt_path: str | None = None, seed: int = 0,
                  cfg: GTConfig | None = None, source: str | None = None) -> int:
    """Write the ``kind`` baseline's predictions (one of :data:`KINDS`) for every keyframe of the cache, or of
    the clips of ``source`` only (e.g. ``nuscenes``), to the JSON ``out`` (atomically); return the number of
    samples. ``gt_path``: a GT.parquet (ego-frame positions) to read the plans' GT from, else it is computed
    with ``cfg`` (default :class:`GTConfig`); ``seed``: of the ``gt-noise`` noise. A ``source`` without a clip
    in the cache is an error."""
    if kind not in KINDS:
        raise HipadInputError(f"unknown baseline {kind!r}; choose {', '.join(KINDS)}", field="--kind")
    cfg = cfg or GTConfig()
    store = ClipStore(cache_dir)
    if source is not None and not any(r.source == source for r in store.rows().values()):
        sources = sorted({r.source for r in store.rows().values()})
        raise HipadInputError(f"no clip of source {source!r} in the cache (it holds {', '.join(sources) or 'none'})",
                              file=str(cache_dir), field="--source")
    rows = _gt_rows(store, gt_path, cfg)
    rng = np.random.default_rng(seed)
    trk_rng = np.random.default_rng([seed, 16])  # tracking ids: a stream of their own (detection stays as it was)
    switches: dict[str, int] = {}
    rng_perception = np.random.default_rng([seed, 1])  # its own stream: the boxes and plans of a seed stay put
    results: dict[str, Any] = {}
    classes = set(DETECTION_CLASSES)
    for clip_id in store.clip_ids():
        if source is not None and store.rows()[clip_id].source != source:
            continue
        clip = store.read(clip_id)
        a = clip.agents
        if kind == "gt-noise":
            from hipad_data.metrics.baseline_perception import agent_forecasts, noisy_map, still_forecast

            map_of = noisy_map(clip, rng_perception)
            forecasts = agent_forecasts(clip, rng_perception)
        for k, token in enumerate(clip.keyframes.token.tolist()):
            row = rows.get(token)
            if row is None:
                raise HipadInputError("the GT file lacks this keyframe", file=str(gt_path), record=token, field="token")
            plan: dict[str, list[list[float]]] = {}
            for spec in cfg.temporal:
                if kind == "stationary":
                    pts = np.zeros((spec.n, 2))
                elif kind == "constant-velocity":
                    v = float(np.nan_to_num(row["ego_speed_mps"]))
                    w = float(np.nan_to_num(row["ego_yaw_rate_radps"]))
                    pts = _unicycle(v, w, v * np.asarray(spec.offsets_s))
                else:
                    pts = np.asarray(row[spec.name], np.float64) + rng.normal(0, 0.15, (spec.n, 2)) * np.arange(
                        1, spec.n + 1)[:, None] / spec.n
                plan[spec.name] = pts.tolist()
            for sspec in cfg.spatial:
                s = sspec.spacing_m * np.arange(1, sspec.n + 1)
                if kind == "gt-noise":
                    pts = np.asarray(row[sspec.name], np.float64) + rng.normal(0, 0.1, (sspec.n, 2))
                elif kind == "constant-velocity":
                    w = float(np.nan_to_num(row["ego_yaw_rate_radps"]))
                    v = float(np.nan_to_num(row["ego_speed_mps"]))
                    pts = _unicycle(max(v, 1e-3), w, s)
                else:
                    pts = np.zeros((sspec.n, 2))
                plan[sspec.name] = pts.tolist()
            boxes: list[dict[str, Any]] = []
            if kind == "gt-noise":
                sl = clip.agents_at(k)
                ego = clip.keyframes.ego_translation_m[k]
                for r in range(sl.start, sl.stop):
                    if a.category[r] not in classes or rng.random() < 0.1:  # misses
                        continue
                    yaw = a.yaw_rad[r] + rng.normal(0, 0.08)
                    vel = np.nan_to_num(a.velocity_mps[r]) + rng.normal(0, 0.3, 2)
                    size = a.size_m[r][[1, 0, 2]] * np.exp(rng.normal(0, 0.05, 3))
                    attr = str(a.attribute[r]) if rng.random() < 0.9 else ""
                    boxes.append({"sample_token": token,
                                  "translation": (a.center_m[r] + rng.normal(0, 0.25, 3) * [1, 1, 0.2]).tolist(),
                                  "size": size.tolist(), "rotation": quat_from_yaw(yaw).tolist(),
                                  "velocity": vel.tolist(), "detection_name": str(a.category[r]),
                                  "detection_score": float(rng.uniform(0.3, 1.0)), "attribute_name": attr,
                                  "trajs": forecasts[r].tolist()})
                    if a.category[r] in TRACKING_CLASSES:
                        tid = f"{clip_id}/{a.track_id[r]}"
                        switches[tid] = switches.get(tid, 0) + int(trk_rng.random() < 0.04)
                        boxes[-1].update(tracking_id=f"{tid}#{switches[tid]}", tracking_name=str(a.category[r]),
                                         tracking_score=boxes[-1]["detection_score"])
                for _ in range(int(rng.poisson(2.0))):  # false positives around the ego
                    cls = DETECTION_CLASSES[int(rng.integers(0, len(DETECTION_CLASSES)))]
                    ang, dist = rng.uniform(-math.pi, math.pi), rng.uniform(2, 45)
                    boxes.append({"sample_token": token, "translation": [ego[0] + dist * math.cos(ang),
                                                                         ego[1] + dist * math.sin(ang), ego[2] + 1],
                                  "size": [1.9, 4.5, 1.6], "rotation": quat_from_yaw(rng.uniform(-3, 3)).tolist(),
                                  "velocity": [0.0, 0.0], "detection_name": cls,
                                  "detection_score": float(rng.uniform(0.0, 0.5)),
                                  "attribute_name": ATTRIBUTE_NAMES[5] if cls in ("car", "truck", "bus") else ""})
                    if cls in TRACKING_CLASSES:
                        boxes[-1].update(tracking_id=f"fp/{token}/{len(boxes)}", tracking_name=cls,
                                         tracking_score=boxes[-1]["detection_score"])
                    boxes[-1]["trajs"] = still_forecast(np.asarray(boxes[-1]["translation"]))
            results[token] = {"boxes": boxes, "plan": plan}
            if kind == "gt-noise":
                results[token]["map"] = map_of[token]
    doc = {"meta": {"baseline": kind, "seed": seed, "frame": "ego", "use_camera": False, "use_lidar": False,
                    "use_radar": False, "use_map": False, "use_external": True}, "results": results}
    atomic_write_bytes(Path(out), orjson.dumps(doc, option=orjson.OPT_SERIALIZE_NUMPY))
    return len(results)
