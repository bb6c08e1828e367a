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


def report_value(report: dict[str, Any], path: tuple[str, ...]) -> float | None:
    """The number at key ``path`` of a nested report, or None where a key is missing or the value is no number."""
    node: Any = report
    for key in path:
        node = node.get(key) if isinstance(node, dict) else None
    return float(node) if isinstance(node, int | float) else None


def flat_report(report: dict[str, Any]) -> dict[str, float]:
    """The :data:`VALIDATION_KEYS` numbers of an open-loop report (missing ones left out)."""
    values = {name: report_value(report, path) for name, path in VALIDATION_KEYS.items()}
    return {name: v for name, v in values.items() if v is not None}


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


#: The loss terms of each task (``HipadLoss`` keys), for the per-task sums of :func:`task_losses`.
TASK_TERMS: dict[str, tuple[str, ...]] = {
    "det": ("det_cls", "det_box", "det_centerness", "det_yawness"), "map": ("map_cls", "map_line"),
    "motion": ("motion_cls", "motion_reg"), "plan": ("plan_cls", "plan_reg", "plan_style_cls", "plan_style_reg"),
    "ego": ("ego_status",), "depth": ("depth",),
}


def task_losses(terms: dict[str, float]) -> dict[str, float]:
    """Per task (:data:`TASK_TERMS`), the sum of its terms present in ``terms``."""
    return {task: sum(terms[k] for k in keys if k in terms) for task, keys in TASK_TERMS.items()
            if any(k in terms for k in keys)}


def loss_on_cache(model: HipAD, cache: Path, gt: Path | None = None, *, image_root: str = "",
                  reg_score_threshold: float = 0.05) -> dict[str, float]:
    """The mean of every :class:`~hipad_data.model.losses.HipadLoss` term over every keyframe of ``cache``, in
    eval mode (no dropout, no augmentation), each sequence in time order with the det memory carried: a fixed
    measure of how well the network fits a set of clips (e.g. before and after training). The depth head runs
    (it is trained-only) when the samples have depth targets."""
    import torch

    from hipad_data.loader.collate import collate
    from hipad_data.loader.dataset import ClipDataset
    from hipad_data.model.inputs import model_loader_config, network_batch, source_image_wh
    from hipad_data.model.losses import HipadLoss

    cfg = model.cfg
    ds = ClipDataset(cache, gt=gt, config=model_loader_config(cfg, source_image_wh(cache), image_root=image_root))
    crit = HipadLoss(cfg, reg_score_threshold=reg_score_threshold)
    sums: dict[str, float] = {}
    n = 0
    model.eval()
    with torch.no_grad():
        for seq in ds.sequences:
            memory = None
            for i in seq:
                batch = network_batch(collate([ds[int(i)]]), cfg)
                out, memory = model(batch, memory)
                if "focal_px" in batch:
                    feats = model.extract_feat(batch["images"])
                    out["depth"] = model.depth_branch(feats, batch["focal_px"])
                for k, v in crit(out, batch).items():
                    sums[k] = sums.get(k, 0.0) + float(v)
                n += 1
    return {k: v / max(n, 1) for k, v in sums.items()}
