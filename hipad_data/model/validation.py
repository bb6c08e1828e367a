"""Periodic validation while training: predict every keyframe of a validation cache with the current network and
score it with the code of ``hipad-eval open-loop`` (planning L2 / collision under the sparsedrive protocol and
nuScenes detection), so the numbers in ``metrics.jsonl`` are the ones ``hipad-eval`` would print."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from hipad_data.metrics.modes import OpenLoopMetric
from hipad_data.metrics.open_loop import OpenLoopOptions, evaluate_open_loop
from hipad_data.model.hipad import HipAD
from hipad_data.model.predict import predict_cache

#: The flat numbers a validation line carries: (report section, key path).
VALIDATION_KEYS: dict[str, tuple[str, ...]] = {
    "L2_1s": ("planning", "L2", "1s"), "L2_2s": ("planning", "L2", "2s"), "L2_3s": ("planning", "L2", "3s"),
    "L2_avg": ("planning", "L2", "avg"), "collision_avg": ("planning", "collision", "avg"),
    "mAP": ("detection", "mAP"), "NDS": ("detection", "NDS"),
}


def flat_report(report: dict[str, Any]) -> dict[str, float]:
    """The :data:`VALIDATION_KEYS` numbers of an open-loop report (missing ones left out)."""
    out: dict[str, float] = {}
    for name, path in VALIDATION_KEYS.items():
        node: Any = report
        for key in path:
            node = node.get(key) if isinstance(node, dict) else None
        if isinstance(node, int | float):
            out[name] = float(node)
    return out


def validate(model: HipAD, cache: Path, gt: Path | None, out_dir: Path, step: int, image_root: str = "",
             metrics: tuple[str, ...] = ("planning", "detection")) -> dict[str, float]:
    """Predict ``cache`` into ``out_dir/step_<step>.json`` and score it; returns :func:`flat_report`'s numbers.
    The model is left in eval mode."""
    out_dir.mkdir(parents=True, exist_ok=True)
    preds = out_dir / f"step_{step:06d}.json"
    predict_cache(model, cache, preds, gt, image_root=image_root)
    opts = OpenLoopOptions(metrics=tuple(OpenLoopMetric(m) for m in metrics),
                           gt_path=str(gt) if gt is not None else None)
    report, _ = evaluate_open_loop(cache, preds, opts)
    return flat_report(report)
