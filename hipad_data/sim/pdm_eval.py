"""``hipad-eval --metrics pdms``: the plans of a predictions file scored per keyframe with the PDM score (PDMS v1
and EPDMS v2, every sub-metric), and the plan conversions named in the report (reference/simulation.md 1.1).

Conversions: frame (lidar -> ego with the clip's calibration when ``pred_frame`` is lidar; Bench2Drive ego =
vehicle centre -> Pacifica rear axle 1.461 m behind it), headings from the points (central differences, a step
< 0.1 m keeps the previous heading), and a 6-point 3-s plan extended to 4 s by repeating its last displacement.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

from hipad_data.clip import Clip
from hipad_data.errors import HipadInputError
from hipad_data.metrics.predictions import Predictions
from hipad_data.sim.box_overlap import boxes_overlap
from hipad_data.sim.pdm_clip import clip_map_polygons, clip_pdm_map, keyframe_scene
from hipad_data.sim.pdm_comfort import extended_comfort
from hipad_data.sim.pdm_scene import PDMScene
from hipad_data.sim.pdm_score import SUB_METRICS, PDMConfig, aggregate, pdm_score
from hipad_data.sim.plan_resample import SCORE_DT_S, points_to_plan
from hipad_data.sim.vehicle_params import PACIFICA, center_boxes_corners, vehicle_corners

F64 = NDArray[np.float64]
PLAN_DT_S = 0.5


def _to_ego(points: F64, clip: Clip, frame: str) -> F64:
    if frame == "ego":
        return points
    if clip.ego_from_lidar is None:
        raise HipadInputError("lidar-frame plans need the clip's lidar calibration", file=clip.clip_id,
                              field="ego_from_lidar")
    m = clip.ego_from_lidar
    return points @ m[:2, :2].T + m[:2, 3]


def _rear_axle_plan(points_ego: F64, clip: Clip) -> tuple[F64, float]:
    """(8, 3) rear-axle poses relative to the rear axle at t = 0 and the extrapolated seconds."""
    poses, extra = points_to_plan(points_ego[None], PLAN_DT_S, 4.0)
    if clip.provenance.source == "bench2drive":  # the plan is of the vehicle centre
        d = PACIFICA.center_offset_m
        p = poses[0]
        p = np.stack([p[:, 0] - d * np.cos(p[:, 2]) + d, p[:, 1] - d * np.sin(p[:, 2]), p[:, 2]], -1)
        return p, extra
    return poses[0], extra


def _drop_overlapping(scene: PDMScene) -> PDMScene:
    """NAVSIM v2 log replay deletes every agent whose box overlaps the ego box at t = 0."""
    if not scene.objects.shape[1]:
        return scene
    ego = vehicle_corners(scene.initial_state[:3], PACIFICA)
    o = scene.objects[0]
    hit = boxes_overlap(ego[None], center_boxes_corners(o[:, :3], o[:, 3], o[:, 4])) & scene.object_valid[0]
    if not hit.any():
        return scene
    valid = scene.object_valid & ~hit[None]
    return PDMScene(scene.initial_state, scene.objects, valid, scene.object_speed, scene.object_is_agent,
                    scene.object_id, scene.red_lights, scene.red_light_active, scene.pdm_map,
                    scene.reference_progress_m, scene.history, scene.has_light_states)


def evaluate_pdms(clips: Sequence[Clip], preds: Predictions, plan_key: str = "temporal_2hz",
                  pred_frame: str = "ego", cfg: PDMConfig = PDMConfig()) -> tuple[dict[str, Any], dict[str, Any]]:
    """The ``pdms`` report section and the ``pdms_per_sample`` table (a dict of columns)."""
    scenes: list[PDMScene] = []
    plans: list[F64] = []
    keys: list[tuple[int, int]] = []
    tokens: list[str] = []
    extrapolated = 0.0
    skipped = 0
    for ci, clip in enumerate(clips):
        polys = None
        for k, tok in enumerate(clip.keyframes.token.tolist()):
            plan = preds.plans.get(tok, {}).get(plan_key)
            if plan is None:
                continue
            if polys is None:
                polys = clip_map_polygons(clip)
            if not np.isfinite(plan).all():
                raise HipadInputError("the plan has NaN or infinite values", file=clip.clip_id, record=tok,
                                      field=f"plan.{plan_key}")
            sc = keyframe_scene(clip, k, clip_pdm_map(clip, polys, k))
            if sc is None:
                skipped += 1
                continue
            p, extrapolated = _rear_axle_plan(_to_ego(np.asarray(plan, float), clip, pred_frame), clip)
            scenes.append(_drop_overlapping(sc))
            plans.append(p)
            keys.append((ci, k))
            tokens.append(tok)
    if not scenes:
        raise HipadInputError(f"no keyframe with a {plan_key!r} plan has 4 s of log after it", field="plan")
    res = pdm_score(scenes, np.stack(plans), cfg)
    m = dict(res.metrics)
    # EC: the same clip's sample 0.5 s earlier, when it is scored too
    index = {key: i for i, key in enumerate(keys)}
    ec = np.full(len(scenes), np.nan)
    for i, (ci, k) in enumerate(keys):
        t = clips[ci].keyframes.timestamp_ns
        j = int(np.argmin(np.abs(t - (t[k] - 500_000_000))))
        if abs(int(t[j]) - (int(t[k]) - 500_000_000)) < 50_000_000 and (ci, j) in index:
            ec[i] = extended_comfort(res.states[i:i + 1], res.states[index[(ci, j)]][None], SCORE_DT_S,
                                     PACIFICA.center_offset_m)[0]
    m["ec"] = ec
    pdms, epdms = aggregate(m)
    known = res.tlc_known
    report = {"pdms": float(pdms.mean()), "epdms": float(epdms.mean()), "n_samples": len(scenes),
              "sub_metrics": {k: float(np.nanmean(m[k])) if np.isfinite(m[k]).any() else None for k in SUB_METRICS},
              "notes": _notes(extrapolated, skipped, known, ec, pred_frame)}
    table: dict[str, Any] = {"token": tokens, "clip_id": [clips[c].clip_id for c, _ in keys],
                             "pdms": pdms.tolist(), "epdms": epdms.tolist()}
    for name in (*SUB_METRICS, "progress_m"):
        table[name] = m[name].tolist()
    return {"pdms": report}, {"pdms_per_sample": table}


def _notes(extrapolated: float, skipped: int, known: NDArray[np.bool_], ec: F64, frame: str) -> list[str]:
    notes = [f"plans converted: {frame} frame -> ego (rear axle of NAVSIM's Pacifica at the logged ego origin; "
             "Bench2Drive's centre pose is moved 1.461 m back), headings from the points (central differences, a "
             "step < 0.1 m keeps the previous heading)",
             "reference progress = the logged human's 4-s progress along the logged path (not PDM-Closed)",
             "the v2 human filter is off (the human's plan would be scored against the same logged scene)"]
    if extrapolated:
        notes.append(f"plans extended to 4 s by repeating the last displacement (extrapolated_s = {extrapolated:g})")
    if (~known).any():
        notes.append(f"TLC is 1 on {int((~known).sum())} sample(s) whose source logs no light states "
                     "(nuScenes)")
    if np.isnan(ec).any():
        notes.append(f"EC dropped (EPDMS over 14) on {int(np.isnan(ec).sum())} sample(s) without a scored "
                     "sample 0.5 s earlier")
    if skipped:
        notes.append(f"{skipped} sample(s) with less than 4 s of log after them were not scored")
    return notes
