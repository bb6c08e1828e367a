"""``hipad-eval --pred``: open-loop planning and nuScenes detection / tracking metrics on a cache's ground truth."""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow.parquet as pq
from numpy.typing import NDArray

from hipad_data._enums import parse_mode
from hipad_data._optional import has_module, opencv
from hipad_data.cache.store import ClipStore
from hipad_data.clip import Clip
from hipad_data.errors import HipadInputError
from hipad_data.metrics.detection import evaluate_detection, gt_boxes
from hipad_data.metrics.detection.config import DetectionConfig
from hipad_data.metrics.map.config import MapConfig
from hipad_data.metrics.modes import OpenLoopMetric
from hipad_data.metrics.motion.config import MotionConfig
from hipad_data.metrics.notes import nan_notes
from hipad_data.metrics.planning import (
    N_STEPS,
    PROTOCOLS,
    Heading,
    PlanningResult,
    PredFrame,
    Protocol,
    evaluate_planning,
    planning_inputs,
)
from hipad_data.metrics.predictions import Predictions, check_tokens, load_predictions
from hipad_data.metrics.tracking import TrackingConfig, TrackingResult, evaluate_tracking, tracking_gt

F64 = NDArray[np.float64]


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
    tracking: TrackingConfig = field(default_factory=TrackingConfig)
    map: MapConfig = field(default_factory=MapConfig)  # --metrics map (variant maptr by default)
    motion: MotionConfig = field(default_factory=MotionConfig)  # --metrics motion (protocol sparsedrive)

    def __post_init__(self) -> None:
        if isinstance(self.metrics, str) or not isinstance(self.metrics, tuple | list) or not self.metrics:
            raise HipadInputError("metrics must be a non-empty tuple of planning / detection / tracking / map / motion",
                                  field="metrics")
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
        if not isinstance(self.tracking, TrackingConfig):
            raise HipadInputError("tracking must be a TrackingConfig", field="tracking")


def _gt_file(clips: list[Clip], opts: OpenLoopOptions, path: str) -> tuple[F64, NDArray[np.bool_]]:
    """(K, 6, 2) GT positions and (K, 6) masks of every keyframe of ``clips``, in the prediction frame, from a
    gen-gt file (``--gt``)."""
    table = pq.ParquetFile(path).read()  # read_table would import pyarrow.dataset
    meta = table.schema.metadata or {}
    gcfg = json.loads(meta.get(b"hipad.gt_config", b"{}").decode())
    frame = "lidar" if gcfg.get("preset") else gcfg.get("frame", "ego")
    if gcfg.get("as_offsets"):
        raise HipadInputError("the GT file holds offsets; write positions (gen-gt without --as-offsets)",
                              file=path, field="hipad.gt_config")
    if frame != opts.pred_frame:
        raise HipadInputError(f"the GT file is in the {frame} frame but predictions are in the "
                              f"{opts.pred_frame} frame", file=path, field="hipad.gt_config")
    if opts.plan_key not in table.column_names:
        raise HipadInputError(f"no column {opts.plan_key!r}", file=path, field=opts.plan_key)
    by_token = {t: i for i, t in enumerate(table.column("token").to_pylist())}
    pts = table.column(opts.plan_key).to_pylist()
    ok = table.column(f"{opts.plan_key}_valid").to_pylist()
    tokens = [str(t) for c in clips for t in c.keyframes.token]
    missing = [t for t in tokens if t not in by_token]
    if missing:
        raise HipadInputError("the GT file lacks keyframes of the cache", file=path, record=missing[0],
                              field="token")
    gt = np.array([pts[by_token[t]] for t in tokens], np.float64)
    valid = np.array([ok[by_token[t]] for t in tokens], bool)
    if gt.shape[1] != N_STEPS:
        raise HipadInputError(f"the protocols need {N_STEPS} steps at 2 Hz; {opts.plan_key!r} has "
                              f"{gt.shape[1]}", field="--plan-key")
    return gt, valid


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
        if p.shape != (N_STEPS, 2):
            raise HipadInputError(f"expected {N_STEPS} points, got {len(p)}", file=str(pred_path), record=tokens[r],
                                  field=fld)
        plans.append(p)
    return np.asarray(rows, np.int64), np.asarray(plans, np.float64)


def _planning(clips: list[Clip], tokens: list[str], preds: Predictions, pred_path: str | Path, cache: str | Path,
              opts: OpenLoopOptions) -> tuple[PlanningResult, list[str]]:
    """The plans of the predictions file scored in memory (:func:`planning_inputs`, :func:`evaluate_planning`),
    and the report's planning notes."""
    notes = []
    if PROTOCOLS[opts.protocol].raster_res_m is not None:  # fail before the work, not after it
        opencv(f"the {opts.protocol.value} protocol (a BEV raster drawn with cv2.fillPoly)", field="--protocol")
    boundary = opts.boundary
    if boundary and not has_module("cv2"):
        boundary = False
        notes.append("planning: the road-boundary rate was not computed: it rasterises with OpenCV "
                     "(pip install 'hipad-data[images]')")
    rows, pred = _plans(preds, tokens, pred_path, opts)
    gt = _gt_file(clips, opts, opts.gt_path) if opts.gt_path else None  # else computed from the clips
    clip_of = np.repeat(np.arange(len(clips), dtype=np.int64), [c.n_frames for c in clips])
    local = np.concatenate([np.arange(c.n_frames, dtype=np.int64) for c in clips])
    inputs = planning_inputs(clips, pred, clip_of[rows], local[rows], frame=opts.pred_frame,
                             gt_m=None if gt is None else gt[0][rows], gt_valid=None if gt is None else gt[1][rows],
                             plan_key=opts.plan_key, boundaries=boundary, protocols=(opts.protocol,))
    result = evaluate_planning(inputs, opts.protocol, opts.heading)
    if result.summary.n_samples == 0:
        raise HipadInputError(f"no predicted sample can be scored: none has {N_STEPS} valid GT steps (the clips "
                              f"may be shorter than 3 s)", file=str(opts.gt_path or cache),
                              field=f"{opts.plan_key}_valid")
    return result, notes + [f"planning: {n}" for n in result.notes]


def _tracking(clips: list[Clip], preds: Predictions, pred_path: str | Path, opts: OpenLoopOptions) -> TrackingResult:
    """The tracked boxes of the predictions file scored in memory (:func:`tracking_gt`,
    :func:`evaluate_tracking`); an input error is named with the file."""
    gt = tracking_gt(clips, opts.tracking)
    try:
        return evaluate_tracking(preds.track_boxes(gt.tokens, pred_path), gt, opts.tracking)
    except HipadInputError as e:
        if e.file:
            raise
        raise HipadInputError(e.reason, file=str(pred_path), record=e.record, field=e.field) from e


def evaluate_open_loop(cache: str | Path, pred_path: str | Path, opts: OpenLoopOptions) -> tuple[dict[str, Any],
                                                                                                 dict[str, Any]]:
    """The report and the per-sample tables for --csv, by name (``planning_per_sample``; with ``opts.tables``
    also ``detection_boxes`` and ``detection_per_sample``), each a dict of columns.

    A thin wrapper: it reads the cache, the predictions file and ``--gt``; the planning numbers are
    :func:`~hipad_data.metrics.planning.planning_inputs` + :func:`~hipad_data.metrics.planning.evaluate_planning`
    on those arrays (the same result in memory, without files)."""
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
    report["config"]["protocol_spec"] = PROTOCOLS[opts.protocol].to_report()  # the one key added by issue 12
    tables: dict[str, Any] = {}
    notes: list[str] = []
    if "detection" in opts.metrics:
        gt = gt_boxes(clips, opts.detection)
        det = evaluate_detection(preds.det_boxes(gt.tokens), gt, opts.detection)
        report["detection"] = det.to_report()
        if opts.tables:
            tables.update(det.tables())
        notes += [f"detection: {n}" for n in det.notes]
    if "tracking" in opts.metrics:
        report["config"]["tracking"] = opts.tracking.to_dict()
        trk = _tracking(clips, preds, pred_path, opts)
        report["tracking"] = trk.to_report()
        if opts.tables:
            tables.update(trk.tables())
    if "map" in opts.metrics or "motion" in opts.metrics:
        from hipad_data.metrics.open_loop_perception import perception_sections

        report["config"]["map"], report["config"]["motion"] = opts.map.to_dict(), opts.motion.to_dict()
        section, section_tables, section_notes = perception_sections(
            clips, preds, pred_path, opts.metrics, opts.map, opts.motion, opts.pred_frame.value, opts.tables)
        report.update(section)
        tables.update(section_tables)
        notes += section_notes
    if "planning" in opts.metrics:
        result, planning_notes = _planning(clips, tokens, preds, pred_path, cache, opts)
        notes += planning_notes
        report["planning"] = result.to_report()
        tables["planning_per_sample"] = result.per_sample_table()
    report["notes"] = notes + nan_notes(report)
    return report, tables
