"""``hipad-eval --pred``: open-loop planning and nuScenes detection metrics on a cache's ground truth."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow.parquet as pq
from numpy.typing import NDArray

from hipad_data.cache.store import ClipStore
from hipad_data.categories import DETECTION_CLASSES
from hipad_data.clip import Clip
from hipad_data.errors import HipadInputError
from hipad_data.geometry import invert_rigid, matrix_from_pose
from hipad_data.gt import GTConfig, GTInput, batch_ground_truth, load_config
from hipad_data.metrics.detection.config import DetectionConfig
from hipad_data.metrics.detection.report import detection_report
from hipad_data.metrics.planning import VEHICLE_CLASSES, PlanningInputs, Protocol, StepBoxes, planning_metrics
from hipad_data.metrics.predictions import check_tokens, load_predictions

F64 = NDArray[np.float64]
STEPS = 6


@dataclass(frozen=True)
class OpenLoopOptions:
    metrics: tuple[str, ...] = ("planning", "detection")
    protocol: Protocol = Protocol.SPARSEDRIVE
    plan_key: str = "temporal_2hz"
    pred_frame: str = "ego"  # ego | lidar
    allow_missing: bool = False
    gt_path: str | None = None
    detection: DetectionConfig = field(default_factory=DetectionConfig)
    boundary: bool = True
    source: str | None = None  # score only the clips of this source (e.g. nuscenes); None: every clip
    tables: bool = False  # also build the per-box / per-sample detection tables (--csv)


def _forward_left(xy: F64, frame: str) -> F64:
    """Lidar (x right, y forward) -> (forward, left); ego frames are already forward-left."""
    return np.stack([xy[..., 1], -xy[..., 0]], -1) if frame == "lidar" else xy


def _gt_trajectories(clips: list[Clip], opts: OpenLoopOptions) -> tuple[F64, NDArray[np.bool_], Any]:
    """(S, 6, 2) GT positions and masks, in the prediction frame, from --gt or computed from the cache."""
    if opts.gt_path:
        table = pq.ParquetFile(opts.gt_path).read()  # read_table would import pyarrow.dataset
        meta = table.schema.metadata or {}
        cfg_json = meta.get(b"hipad.gt_config", b"{}").decode()
        import json

        gcfg = json.loads(cfg_json)
        frame = "lidar" if gcfg.get("preset") else gcfg.get("frame", "ego")
        if gcfg.get("as_offsets"):
            raise HipadInputError("the GT file holds offsets; write positions (gen-gt without --as-offsets)",
                                  file=opts.gt_path, field="hipad.gt_config")
        if frame != opts.pred_frame:
            raise HipadInputError(f"the GT file is in the {frame} frame but predictions are in the "
                                  f"{opts.pred_frame} frame", file=opts.gt_path, field="hipad.gt_config")
        if opts.plan_key not in table.column_names:
            raise HipadInputError(f"no column {opts.plan_key!r}", file=opts.gt_path, field=opts.plan_key)
        by_token = {t: i for i, t in enumerate(table.column("token").to_pylist())}
        pts = table.column(opts.plan_key).to_pylist()
        ok = table.column(f"{opts.plan_key}_valid").to_pylist()
        tokens = [str(t) for c in clips for t in c.keyframes.token]
        missing = [t for t in tokens if t not in by_token]
        if missing:
            raise HipadInputError("the GT file lacks keyframes of the cache", file=opts.gt_path, record=missing[0],
                                  field="token")
        gt = np.array([pts[by_token[t]] for t in tokens], np.float64)
        valid = np.array([ok[by_token[t]] for t in tokens], bool)
        return gt, valid, None
    cfg = load_config(None, preset="sparsedrive") if opts.pred_frame == "lidar" else GTConfig()
    batch = batch_ground_truth([GTInput.from_clip(c) for c in clips], cfg, with_agents=False)  # positions only
    return batch.points[opts.plan_key], batch.valid[opts.plan_key], batch


def _frames(clips: list[Clip], frame: str) -> list[F64]:
    out = []
    for c in clips:
        world_from_ego = matrix_from_pose(c.keyframes.ego_translation_m, c.keyframes.ego_rotation_wxyz)
        if frame == "lidar":
            if c.ego_from_lidar is None:
                raise HipadInputError("--pred-frame lidar needs the LIDAR_TOP calibration", record=c.clip_id,
                                      field="ego_from_lidar")
            world_from_ego = world_from_ego @ c.ego_from_lidar
        out.append(invert_rigid(world_from_ego))
    return out


def _planning_inputs(clips: list[Clip], rows: NDArray[np.int64], pred: F64, gt: F64, gt_valid: NDArray[np.bool_],
                     opts: OpenLoopOptions) -> PlanningInputs:
    """Obstacles per sample and step, in the current keyframe's forward-left frame."""
    frames = _frames(clips, opts.pred_frame)
    clip_of = np.concatenate([np.full(c.n_frames, i) for i, c in enumerate(clips)])
    local = np.concatenate([np.arange(c.n_frames) for c in clips])
    fb: dict[str, list[Any]] = {k: [] for k in ("sample", "step", "center", "length", "width", "yaw", "veh")}
    ab: dict[str, list[Any]] = {k: [] for k in ("sample", "step", "center", "length", "width", "yaw")}
    beyond = np.zeros((len(rows), STEPS), bool)
    boundaries: list[list[F64]] = []
    agent_gt = (batch_ground_truth([GTInput.from_clip(c) for c in clips], load_config(None, frame=opts.pred_frame))
                .agents if Protocol.STP3 == opts.protocol else None)
    ag_start = np.concatenate([[0], np.cumsum([len(c.agents) for c in clips])[:-1]])
    for si, row in enumerate(rows):
        c = clips[int(clip_of[row])]
        k = int(local[row])
        ff = frames[int(clip_of[row])][k]
        yaw0 = np.arctan2(ff[1, 0], ff[0, 0])
        rot_fl = -np.pi / 2 if opts.pred_frame == "lidar" else 0.0
        for j in range(STEPS):
            kk = k + 1 + j
            if kk >= c.n_frames:
                beyond[si, j] = True
                continue
            sl = c.agents_at(kk)
            a = c.agents
            pts = a.center_m[sl] @ ff[:3, :3].T + ff[:3, 3]
            fb["sample"].append(np.full(len(pts), si))
            fb["step"].append(np.full(len(pts), j))
            fb["center"].append(_forward_left(pts[:, :2], opts.pred_frame))
            fb["length"].append(a.size_m[sl, 0])
            fb["width"].append(a.size_m[sl, 1])
            fb["yaw"].append(a.yaw_rad[sl] + yaw0 + rot_fl)
            fb["veh"].append(np.stack([np.isin(a.category[sl], VEHICLE_CLASSES), a.num_lidar_pts[sl] > 0], -1))
        if agent_gt is not None:
            sl = c.agents_at(k)
            base = int(ag_start[int(clip_of[row])])
            idx = np.arange(sl.start, sl.stop) + base
            cur = _forward_left(agent_gt["current"][idx], opts.pred_frame)
            near = (np.abs(cur[:, 1]) <= 15.0) & (np.abs(cur[:, 0]) <= 30.0) & np.isin(
                c.agents.category[sl], DETECTION_CLASSES)
            for j in range(STEPS):
                ok = near & agent_gt["valid"][idx, j]
                ab["sample"].append(np.full(int(ok.sum()), si))
                ab["step"].append(np.full(int(ok.sum()), j))
                ab["center"].append(_forward_left(agent_gt["future"][idx[ok], j], opts.pred_frame))
                ab["length"].append(c.agents.size_m[sl][ok, 0])
                ab["width"].append(c.agents.size_m[sl][ok, 1])
                ab["yaw"].append(c.agents.yaw_rad[sl][ok] + yaw0 + rot_fl)
        if opts.boundary:
            lines = []
            m = c.map
            for e in np.nonzero(m.kind == "road_boundary")[0]:
                p = m.points(int(e)) @ ff[:3, :3].T + ff[:3, 3]
                lines.append(_forward_left(p[:, :2], opts.pred_frame))
            boundaries.append(lines)

    def boxes(d: dict[str, list[Any]]) -> StepBoxes:
        cat = {k: np.concatenate(v) if v else np.zeros((0, 2) if k == "center" else 0) for k, v in d.items()}
        return StepBoxes(cat["sample"].astype(np.int64), cat["step"].astype(np.int64), cat["center"],
                         cat["length"], cat["width"], cat["yaw"])

    veh = np.concatenate(fb["veh"]) if fb["veh"] else np.zeros((0, 2), bool)
    future = boxes({k: v for k, v in fb.items() if k != "veh"})
    # SparseDrive counts only boxes with lidar points; the raster protocols use every vehicle box.
    if opts.protocol is Protocol.SPARSEDRIVE:
        future = future.take(veh[:, 1])
        veh = veh[veh[:, 1]]
    has_map = opts.boundary and any(len(c.map) and (c.map.kind == "road_boundary").any() for c in clips)
    return PlanningInputs(_forward_left(pred, opts.pred_frame), _forward_left(gt, opts.pred_frame), gt_valid,
                          future, veh[:, 0] if len(veh) else np.zeros(0, bool), boxes(ab), beyond,
                          boundaries if has_map else None)


def evaluate_open_loop(cache: str | Path, pred_path: str | Path, opts: OpenLoopOptions) -> tuple[dict[str, Any],
                                                                                                 dict[str, Any]]:
    """The report and the per-sample tables for --csv, by name (``planning_per_sample``; with ``opts.tables``
    also ``detection_boxes`` and ``detection_per_sample``), each a dict of columns."""
    store = ClipStore(cache)
    ids = [c for c, r in store.rows().items() if opts.source is None or r.source == opts.source]
    if not ids:
        raise HipadInputError(f"no clip of source {opts.source!r} in the cache", file=str(cache), field="--source")
    clips = [store.read(c) for c in sorted(ids)]
    tokens = [str(t) for c in clips for t in c.keyframes.token]
    index = {t: i for i, t in enumerate(tokens)}
    preds = load_predictions(pred_path, opts.detection.max_boxes_per_sample)
    check_tokens(preds, tokens, pred_path, opts.allow_missing)
    report: dict[str, Any] = {"config": {"metrics": list(opts.metrics), "protocol": opts.protocol.value,
                                         "plan_key": opts.plan_key, "pred_frame": opts.pred_frame,
                                         "allow_missing": opts.allow_missing,
                                         "detection": opts.detection.to_dict()}}
    tables: dict[str, Any] = {}
    if "detection" in opts.metrics:
        report["detection"], det_tables = detection_report(clips, preds, tokens, opts.detection, opts.tables)
        tables.update(det_tables)
    if "planning" in opts.metrics:
        rows = np.array([index[t] for t in tokens if t in preds.plans and opts.plan_key in preds.plans[t]],
                        np.int64)
        if len(rows) == 0:
            raise HipadInputError(f"no prediction has a {opts.plan_key!r} plan", file=str(pred_path),
                                  field=f"plan.{opts.plan_key}")
        pred = []
        for r in rows:
            p = preds.plans[tokens[r]][opts.plan_key]
            if p.shape != (STEPS, 2):
                raise HipadInputError(f"expected {STEPS} points, got {len(p)}", file=str(pred_path), record=tokens[r],
                                      field=f"plan.{opts.plan_key}")
            pred.append(p)
        gt_traj, gt_valid, _ = _gt_trajectories(clips, opts)
        if gt_traj.shape[1] != STEPS:
            raise HipadInputError(f"the protocols need {STEPS} steps at 2 Hz; {opts.plan_key!r} has "
                                  f"{gt_traj.shape[1]}", field="--plan-key")
        x = _planning_inputs(clips, rows, np.asarray(pred), gt_traj[rows], gt_valid[rows], opts)
        plan_report, samples = planning_metrics(x, opts.protocol)
        report["planning"] = plan_report
        tables["planning_per_sample"] = {"token": [tokens[r] for r in rows], **samples}
    return report, tables
