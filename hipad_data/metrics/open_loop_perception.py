"""The map and motion sections of ``hipad-eval --pred`` (:func:`~hipad_data.metrics.open_loop.evaluate_open_loop`):
the prediction file's arrays and the cache's GT into :func:`evaluate_map` / :func:`evaluate_motion`."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from hipad_data.clip import Clip
from hipad_data.errors import HipadInputError
from hipad_data.metrics.map import MapConfig, MapPolylines, MapResult, evaluate_map, map_gt
from hipad_data.metrics.motion import MotionConfig, MotionPreds, MotionResult, evaluate_motion, motion_gt
from hipad_data.metrics.predictions import Predictions


def map_section(clips: list[Clip], preds: Predictions, pred_path: str | Path, config: MapConfig,
                frame: str) -> MapResult:
    """The predicted map lines (in ``frame``: ego or lidar) scored against the cache's map GT."""
    if preds.map_lines is None:
        raise HipadInputError('no prediction has a "map" list (--metrics map needs results[token].map)',
                              file=str(pred_path), field="map")
    gt, tokens = map_gt(clips, config, frame)
    lines = preds.map_lines
    to_eval = preds.eval_samples(tokens)
    pred = MapPolylines(to_eval[lines.sample] if len(lines) else lines.sample, lines.cls, lines.score, lines.offsets,
                        lines.points_m)
    return evaluate_map(pred, gt, tokens, config)


def motion_section(clips: list[Clip], preds: Predictions, pred_path: str | Path, config: MotionConfig) -> MotionResult:
    """The boxes' forecasts scored against gen-gt's agent futures of the cache (world frame)."""
    if preds.has_boxes and preds.trajs_m is None:
        raise HipadInputError("no box carries trajs (--metrics motion needs K x T x 2 forecasts on every box)",
                              file=str(pred_path), field="boxes[0].trajs")
    gt = motion_gt(clips, steps=max(config.steps, 1))
    n = len(preds.box_sample)
    trajs = preds.trajs_m if preds.trajs_m is not None else np.zeros((0, 1, config.steps, 2))
    if n and trajs.shape[2] < config.steps:
        raise HipadInputError(f"forecasts have {trajs.shape[2]} steps; the {config.protocol.value} protocol scores "
                              f"{config.steps}", file=str(pred_path), field="boxes[0].trajs")
    to_eval = preds.eval_samples(gt.tokens)
    pred = MotionPreds(to_eval[preds.box_sample] if n else np.zeros(0, np.int64), preds.cls,
                       preds.translation_m[:, :2].copy(), preds.score, trajs)
    return evaluate_motion(pred, gt, config)


def perception_sections(clips: list[Clip], preds: Predictions, pred_path: str | Path, metrics: tuple[Any, ...],
                        map_config: MapConfig, motion_config: MotionConfig, frame: str,
                        tables: bool) -> tuple[dict[str, Any], dict[str, Any], list[str]]:
    """``report["map"]`` / ``report["motion"]`` for the requested ones among ``metrics``, their tables (with
    ``tables``) and notes."""
    report: dict[str, Any] = {}
    out: dict[str, Any] = {}
    notes: list[str] = []
    names = {str(m) for m in metrics}
    if "map" in names:
        cfg = map_config
        r = map_section(clips, preds, pred_path, cfg, frame)
        report["map"] = r.to_report()
        if tables:
            out.update(r.tables())
        missing = [c for c, n in r.n_gt.items() if n == 0]
        if missing:
            notes.append(f"map: no GT line of {', '.join(missing)} in the cache's map: those classes count AP 0 in "
                         f"mAP (as both references count them)")
    if "motion" in names:
        m = motion_section(clips, preds, pred_path, motion_config)
        report["motion"] = m.to_report()
        if tables:
            out.update(m.tables())
    return report, out, notes
