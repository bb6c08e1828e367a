"""How far ``tiny`` learns one synthetic clip (issue 15): the setup of ``tests/test_model_learns.py`` with any
:class:`~hipad_data.model.train_config.TrainConfig` fields overridden, printing the per-term and per-task losses
before / after (``loss_on_cache``: eval mode, the det memory carried), planning L2 and detection mAP on the clip.
The numbers of BENCHMARKS.md ("tiny on one clip") came from it.

    .venv/bin/python benchmarks/learn_one_clip.py --steps 700 [--set '{"loss_weights": {"det_cls": 2.0}}']

The clip, its cache and anchors are made once under ``--work`` and reused; each run trains into ``--work/run``.
"""

from __future__ import annotations

import argparse
import json
import shutil
import time
from dataclasses import replace
from pathlib import Path

import torch

from hipad_data.converters import nuscenes
from hipad_data.converters.driver import run_conversion
from hipad_data.metrics.modes import OpenLoopMetric
from hipad_data.metrics.open_loop import OpenLoopOptions, evaluate_open_loop
from hipad_data.model.anchors import apply_anchors, compute_anchors, load_anchors, save_anchors
from hipad_data.model.checkpoint import load_checkpoint
from hipad_data.model.config import get_config
from hipad_data.model.hipad import HipAD
from hipad_data.model.predict import predict_cache
from hipad_data.model.train_config import train_preset
from hipad_data.model.trainer import train
from hipad_data.model.validation import loss_on_cache, task_losses
from hipad_data.testing.nuscenes.generator import SynthConfig, generate


def main() -> None:
    """Parse the arguments, make the clip once, train, print before / after."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=700, help="iterations (the test's: 700)")
    ap.add_argument("--work", type=Path, default=Path("/tmp/learn_one_clip"))
    ap.add_argument("--set", default="{}", help="JSON object of TrainConfig fields to override")
    ap.add_argument("--frames", type=int, default=16, help="keyframes of the clip (the test's: 16)")
    ap.add_argument("--model-set", default="{}", help="JSON object of ModelConfig fields of tiny to override "
                    "(lists for tuples), e.g. '{\"image_hw\": [128, 256]}'")
    args = ap.parse_args()
    torch.set_num_threads(1)
    data, cache, anchors = args.work / "data", args.work / "cache", args.work / "anchors.safetensors"
    cfg = replace(get_config("tiny"), **{k: tuple(v) if isinstance(v, list) else v
                                         for k, v in json.loads(args.model_set).items()})
    if not anchors.exists():
        generate(data, SynthConfig(n_scenes=1, samples_per_scene=args.frames, seed=1, with_images=True, with_lidar=True,
                                   tracks_per_scene=30))
        run_conversion(nuscenes.convert, nuscenes.list_units(data, "v1.0-mini"), cache, executor="serial")
        save_anchors(anchors, compute_anchors(cache, None, cfg), cfg)
    tcfg = train_preset("tiny", **{"steps": args.steps, "batch_size": 1, "augment": False, "ckpt_every": 0,
                                   "log_every": 50, **json.loads(args.set)})
    torch.manual_seed(tcfg.seed)
    start = HipAD(cfg)
    apply_anchors(start, load_anchors(anchors))
    before = loss_on_cache(start, cache, image_root=str(data), reg_score_threshold=0.0)
    run = args.work / "run"
    shutil.rmtree(run, ignore_errors=True)
    t0 = time.perf_counter()
    train(cfg, tcfg, cache, run, anchors=anchors, image_root=str(data))
    print(f"train {args.steps} steps: {time.perf_counter() - t0:.1f} s")
    model = load_checkpoint(run / "model.safetensors")
    after = loss_on_cache(model, cache, image_root=str(data), reg_score_threshold=0.0)
    print("terms", {k: (round(before[k], 3), round(after[k], 3)) for k in before})
    tb, ta = task_losses(before), task_losses(after)
    print("tasks", {k: (round(tb[k], 3), round(ta[k], 3), f"-{100 * (1 - ta[k] / tb[k]):.0f}%") for k in tb})
    preds = run / "preds.json"
    predict_cache(model, cache, preds, image_root=str(data))
    report, _ = evaluate_open_loop(cache, preds, OpenLoopOptions(metrics=(OpenLoopMetric.PLANNING,
                                                                          OpenLoopMetric.DETECTION)))
    print("L2 avg", report["planning"]["L2"]["avg"], "mAP", report["detection"]["mAP"])


if __name__ == "__main__":
    main()
