"""``hipad-eval --pred``: open-loop planning and nuScenes detection metrics on a cache's ground truth."""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow.parquet as pq
from numpy.typing import NDArray

from hipad_data._enums import parse_mode
from hipad_data._optional import has_module, opencv
from hipad_data.cache.store import ClipStore
from hipad_data.categories import DETECTION_CLASSES
from hipad_data.clip import Clip
from hipad_data.errors import HipadInputError
from hipad_data.geometry import invert_rigid, matrix_from_pose
from hipad_data.gt import GTConfig, GTInput, batch_ground_truth, load_config
from hipad_data.gt.waypoints import KEYFRAME_TOLERANCE_S
from hipad_data.metrics.detection import evaluate_detection, gt_boxes
from hipad_data.metrics.detection.config import DetectionConfig
from hipad_data.metrics.modes import OpenLoopMetric
from hipad_data.metrics.notes import nan_notes
from hipad_data.metrics.obstacles import FROM_KEYFRAME, INTERPOLATED, PAST_END, expand_ranges, future_obstacles
from hipad_data.metrics.planning import (
    VEHICLE_CLASSES,
    Heading,
    PlanningInputs,
    PredFrame,
    Protocol,
    StepBoxes,
    planning_metrics,
)
from hipad_data.metrics.predictions import Predictions, check_tokens, load_predictions

F64 = NDArray[np.float64]
STEPS = 6
#: VAD's occupancy takes the current agents whose centre lies strictly inside +-15 m laterally and +-30 m
#: longitudinally (its ``point_cloud_range`` through mmdet3d's ``in_range_bev``, strict ``<``).
STP3_LATERAL_M = 15.0
STP3_LONGITUDINAL_M = 30.0


@dataclass(frozen=True)
class OpenLoopOptions:
    """What ``hipad-eval --pred`` scores and how. Mode fields take their enum or its string value; every field is
    checked on construction (a HipadInputError naming the field)."""

    metrics: tuple[OpenLoopMetric, ...] = (OpenLoopMetric.PLANNING, OpenLoopMetric.DETECTION)
    protocol: Protocol = Protocol.SPARSEDRIVE
    plan_key: str = "temporal_2hz"
    pred_frame: PredFrame = PredFrame.EGO
    heading: Heading = Heading.OFFICIAL  # the sparsedrive ego heading (metrics.planning.trajectory_yaw)
    allow_missing: bool = False
    gt_path: str | None = None
    detection: DetectionConfig = field(default_factory=DetectionConfig)
    boundary: bool = True
    source: str | None = None  # score only the clips of this source (e.g. nuscenes); None: every clip
    tables: bool = False  # also build the per-box / per-sample detection tables (--csv)

    def __post_init__(self) -> None:
        if isinstance(self.metrics, str) or not isinstance(self.metrics, tuple | list) or not self.metrics:
            raise HipadInputError("metrics must be a non-empty tuple of planning / detection", field="metrics")
        chosen = tuple(dict.fromkeys(parse_mode(OpenLoopMetric, m, "metrics") for m in self.metrics))
        object.__setattr__(self, "metrics", chosen)
        for name, cls in (("protocol", Protocol), ("pred_frame", PredFrame), ("heading", Heading)):
            object.__setattr__(self, name, parse_mode(cls, getattr(self, name), name))
        if not isinstance(self.plan_key, str) or not self.plan_key:
            raise HipadInputError("plan_key must be a non-empty string", field="plan_key")
        for name in ("allow_missing", "boundary", "tables"):
            if not isinstance(getattr(self, name), bool):
                raise HipadInputError(f"{name} must be a bool, got {getattr(self, name)!r}", field=name)
        for name in ("gt_path", "source"):
            v = getattr(self, name)
            if v is not None and (not isinstance(v, str) or not v):
                raise HipadInputError(f"{name} must be None or a non-empty string, got {v!r}", field=name)
        if not isinstance(self.detection, DetectionConfig):
            raise HipadInputError("detection must be a DetectionConfig", field="detection")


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
                     opts: OpenLoopOptions) -> tuple[PlanningInputs, dict[str, int]]:
    """Obstacles per sample and step, in the current keyframe's forward-left frame, and counts for the report."""
    frames = _frames(clips, opts.pred_frame)
    clip_of = np.concatenate([np.full(c.n_frames, i) for i, c in enumerate(clips)]).astype(np.int64)
    local = np.concatenate([np.arange(c.n_frames) for c in clips]).astype(np.int64)
    s_clip, s_kf = clip_of[rows], local[rows]
    ff = np.stack([frames[c][k] for c, k in zip(s_clip.tolist(), s_kf.tolist(), strict=True)])  # (S, 4, 4)
    yaw0 = np.arctan2(ff[:, 1, 0], ff[:, 0, 0])
    rot_fl = -np.pi / 2 if opts.pred_frame == "lidar" else 0.0

    # Future boxes at each step's time (by timestamp: metrics.obstacles), moved into the sample's frame.
    ob = future_obstacles(clips, s_clip, s_kf, STEPS)
    m = ob.sample
    pts = np.einsum("nij,nj->ni", ff[m, :3, :3], ob.center_m) + ff[m, :3, 3]
    yaw = ob.yaw_rad + yaw0[m] + rot_fl
    future = StepBoxes(m, ob.step, _forward_left(pts[:, :2], opts.pred_frame), ob.length_m, ob.width_m, yaw)
    vehicle = np.isin(ob.category, VEHICLE_CLASSES)
    stats = {"steps_at_keyframes": int((ob.step_source == FROM_KEYFRAME).sum()),
             "steps_interpolated": int((ob.step_source == INTERPOLATED).sum()),
             "steps_past_end": int((ob.step_source == PAST_END).sum())}
    if opts.protocol is Protocol.SPARSEDRIVE:
        # SparseDrive keeps the boxes with num_lidar_pts > 0. A count of -1 is unknown (MCAP / ROS logs, Bench2Drive
        # lights and signs): dropping those would drop every obstacle of such a clip, so they stay (as
        # Bench2DriveZoo's VAD dataset keeps num_points != 0) and the report counts them.
        keep = ob.num_lidar_pts != 0
        stats["zero_lidar_pts_dropped"] = int((~keep).sum())
        stats["unknown_lidar_pts_kept"] = int((ob.num_lidar_pts < 0).sum())
        future, vehicle = future.take(keep), vehicle[keep]
    stats["boxes"] = len(future.sample)

    ab: dict[str, list[Any]] = {k: [] for k in ("sample", "step", "center", "length", "width", "yaw")}
    if opts.protocol is Protocol.STP3:
        # VAD: the current agents inside its window, moved along their GT futures (by timestamp, gt.clip_gt).
        agent_gt = batch_ground_truth([GTInput.from_clip(c) for c in clips],
                                      load_config(None, frame=opts.pred_frame.value)).agents
        n_ag = np.array([len(c.agents) for c in clips], np.int64)
        ag_start = np.concatenate([[0], np.cumsum(n_ag)[:-1]]).astype(np.int64)
        size = np.concatenate([c.agents.size_m for c in clips])
        a_yaw = np.concatenate([c.agents.yaw_rad for c in clips])
        category = np.concatenate([c.agents.category for c in clips])
        slices = [clips[c].agents_at(k) for c, k in zip(s_clip.tolist(), s_kf.tolist(), strict=True)]
        bounds = np.array([[sl.start, sl.stop] for sl in slices], np.int64).reshape(-1, 2)
        owner, idx = expand_ranges(bounds[:, 0], bounds[:, 1])
        idx = idx + ag_start[s_clip[owner]]
        cur = _forward_left(agent_gt["current"][idx], opts.pred_frame)
        near = (np.abs(cur[:, 1]) < STP3_LATERAL_M) & (np.abs(cur[:, 0]) < STP3_LONGITUDINAL_M) & np.isin(
            category[idx], DETECTION_CLASSES)
        box, step = np.nonzero(near[:, None] & agent_gt["valid"][idx, :STEPS])
        ab = {"sample": [owner[box]], "step": [step], "length": [size[idx[box], 0]], "width": [size[idx[box], 1]],
              "center": [_forward_left(agent_gt["future"][idx[box], step], opts.pred_frame)],
              "yaw": [a_yaw[idx[box]] + yaw0[owner[box]] + rot_fl]}
    boundaries: list[list[F64]] = []
    if opts.boundary:
        for si in range(len(rows)):
            c, f = clips[int(s_clip[si])], ff[si]
            mp = c.map
            boundaries.append([_forward_left((mp.points(int(e)) @ f[:3, :3].T + f[:3, 3])[:, :2], opts.pred_frame)
                               for e in np.nonzero(mp.kind == "road_boundary")[0]])

    def boxes(d: dict[str, list[Any]]) -> StepBoxes:
        cat = {k: np.concatenate(v) if v else np.zeros((0, 2) if k == "center" else 0) for k, v in d.items()}
        return StepBoxes(cat["sample"].astype(np.int64), cat["step"].astype(np.int64), cat["center"],
                         cat["length"], cat["width"], cat["yaw"])

    has_map = opts.boundary and any(len(c.map) and (c.map.kind == "road_boundary").any() for c in clips)
    return PlanningInputs(_forward_left(pred, opts.pred_frame), _forward_left(gt, opts.pred_frame), gt_valid,
                          future, vehicle, boxes(ab), ob.beyond_end, boundaries if has_map else None), stats


def _plans(preds: Predictions, tokens: list[str], pred_path: str | Path,
           opts: OpenLoopOptions) -> tuple[NDArray[np.int64], F64]:
    """The cache rows with a plan and the (S, 6, 2) plans; a predicted sample without the plan is an error unless
    ``allow_missing`` (then it is not scored, like a missing token)."""
    fld = f"plan.{opts.plan_key}"
    rows = [r for r, t in enumerate(tokens) if opts.plan_key in preds.plans.get(t, {})]
    if not rows:
        raise HipadInputError(f"no prediction has a {opts.plan_key!r} plan (--metrics detection scores boxes only)",
                              file=str(pred_path), field=fld)
    if not opts.allow_missing and len(rows) < len(tokens):
        predicted = set(preds.tokens)
        lacking = next((t for t in tokens if t in predicted and opts.plan_key not in preds.plans.get(t, {})), None)
        if lacking is not None:
            raise HipadInputError(f"this sample has a prediction but no {opts.plan_key!r} plan (--allow-missing "
                                  f"leaves it out of planning)", file=str(pred_path), record=lacking, field=fld)
    plans = []
    for r in rows:
        p = preds.plans[tokens[r]][opts.plan_key]
        if p.shape != (STEPS, 2):
            raise HipadInputError(f"expected {STEPS} points, got {len(p)}", file=str(pred_path), record=tokens[r],
                                  field=fld)
        plans.append(p)
    return np.asarray(rows, np.int64), np.asarray(plans, np.float64)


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
    preds = load_predictions(pred_path, opts.detection.max_boxes_per_sample)
    check_tokens(preds, tokens, pred_path, opts.allow_missing)
    report: dict[str, Any] = {"config": {"metrics": [m.value for m in opts.metrics], "protocol": opts.protocol.value,
                                         "plan_key": opts.plan_key, "pred_frame": opts.pred_frame.value,
                                         "heading": opts.heading.value, "allow_missing": opts.allow_missing,
                                         "detection": opts.detection.to_dict()}}
    tables: dict[str, Any] = {}
    notes: list[str] = []
    if "detection" in opts.metrics:
        gt = gt_boxes(clips, opts.detection)
        det = evaluate_detection(preds.det_boxes(gt.tokens), gt, opts.detection)
        report["detection"] = det.to_report()
        if opts.tables:
            tables.update(det.tables())
        notes += [f"detection: {n}" for n in det.notes]
    if "planning" in opts.metrics:
        if opts.protocol is not Protocol.SPARSEDRIVE:  # fail before the work, not after it
            opencv(f"the {opts.protocol.value} protocol (a BEV raster drawn with cv2.fillPoly)", field="--protocol")
        if opts.boundary and not has_module("cv2"):
            opts = replace(opts, boundary=False)
            notes.append("planning: the road-boundary rate was not computed: it rasterises with OpenCV "
                         "(pip install 'hipad-data[images]')")
        rows, pred = _plans(preds, tokens, pred_path, opts)
        gt_traj, gt_valid, _ = _gt_trajectories(clips, opts)
        if gt_traj.shape[1] != STEPS:
            raise HipadInputError(f"the protocols need {STEPS} steps at 2 Hz; {opts.plan_key!r} has "
                                  f"{gt_traj.shape[1]}", field="--plan-key")
        x, stats = _planning_inputs(clips, rows, pred, gt_traj[rows], gt_valid[rows], opts)
        plan_report, samples = planning_metrics(x, opts.protocol, opts.heading)
        if plan_report["n_samples"] == 0:
            raise HipadInputError(f"no predicted sample can be scored: none has {STEPS} valid GT steps (the clips "
                                  f"may be shorter than 3 s)", file=str(opts.gt_path or cache),
                                  field=f"{opts.plan_key}_valid")
        if opts.protocol is not Protocol.STP3:  # stp3 moves the current agents instead
            plan_report["obstacles"] = stats
        if stats.get("unknown_lidar_pts_kept"):
            notes.append(f"planning: {stats['unknown_lidar_pts_kept']} of {stats['boxes']} obstacle boxes have an "
                         f"unknown lidar point count (-1) and were kept by SparseDrive's num_lidar_pts > 0 filter")
        if stats["steps_interpolated"] and opts.protocol is not Protocol.STP3:
            notes.append(f"planning: {stats['steps_interpolated']} sample steps had no keyframe within "
                         f"{KEYFRAME_TOLERANCE_S} s of their time; their obstacles were interpolated along the tracks")
        report["planning"] = plan_report
        tables["planning_per_sample"] = {"token": [tokens[r] for r in rows], **samples}
    report["notes"] = notes + nan_notes(report)
    return report, tables
