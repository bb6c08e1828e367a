"""It learns (issue 15): ``tiny`` trained on one synthetic clip (rendered cameras, lidar sweeps, 16 keyframes) with
the real recipe (anchors clustered from the clip, HiP-AD's losses and matching with ``tiny``'s loss weights, the
temporal sampler carrying the det memory from the second step on) fits every task: each task loss falls by at
least 80 %, planning L2 (temporal 2 Hz, avg) on the clip is below 0.5 m and detection mAP on the clip above 0.3.
The losses are measured before and after training by :func:`loss_on_cache` with the paper's loss weights (eval
mode, every keyframe in time order, every matched query regressed), not read from the noisy per-batch curve.
700 steps: about 5 to 6 minutes on one idle core."""

from __future__ import annotations

import pytest

torch = pytest.importorskip("torch")
pytest.importorskip("safetensors")

from hipad_data.converters import nuscenes  # noqa: E402
from hipad_data.converters.driver import run_conversion  # noqa: E402
from hipad_data.metrics.modes import OpenLoopMetric  # noqa: E402
from hipad_data.metrics.open_loop import OpenLoopOptions, evaluate_open_loop  # noqa: E402
from hipad_data.model.anchors import apply_anchors, compute_anchors, load_anchors, save_anchors  # noqa: E402
from hipad_data.model.checkpoint import load_checkpoint  # noqa: E402
from hipad_data.model.config import get_config  # noqa: E402
from hipad_data.model.hipad import HipAD  # noqa: E402
from hipad_data.model.predict import predict_cache  # noqa: E402
from hipad_data.model.train_config import train_preset  # noqa: E402
from hipad_data.model.trainer import train  # noqa: E402
from hipad_data.model.validation import loss_on_cache, task_losses  # noqa: E402
from hipad_data.testing.nuscenes.generator import SynthConfig, generate  # noqa: E402

STEPS = 700


@pytest.mark.slow
def test_tiny_fits_one_clip(tmp_path) -> None:
    data, cache = tmp_path / "data", tmp_path / "cache"
    generate(data, SynthConfig(n_scenes=1, samples_per_scene=16, seed=1, with_images=True, with_lidar=True,
                               tracks_per_scene=30))
    run_conversion(nuscenes.convert, nuscenes.list_units(data, "v1.0-mini"), cache, executor="serial")
    cfg = get_config("tiny")
    anchors = tmp_path / "anchors.safetensors"
    save_anchors(anchors, compute_anchors(cache, None, cfg), cfg)
    tcfg = train_preset("tiny", steps=STEPS, batch_size=1, augment=False, ckpt_every=0, log_every=50)
    torch.manual_seed(tcfg.seed)
    start_model = HipAD(cfg)
    apply_anchors(start_model, load_anchors(anchors))
    before = task_losses(loss_on_cache(start_model, cache, image_root=str(data), reg_score_threshold=0.0))
    logs: list[str] = []
    train(cfg, tcfg, cache, tmp_path / "run", anchors=anchors, image_root=str(data), log=logs.append)
    assert not any("depth loss off" in m for m in logs)  # the lidar sweeps give depth targets
    model = load_checkpoint(tmp_path / "run" / "model.safetensors")
    after = task_losses(loss_on_cache(model, cache, image_root=str(data), reg_score_threshold=0.0))
    falls = {task: 1 - after[task] / before[task] for task in before}
    print({t: (round(before[t], 3), round(after[t], 3), f"{100 * f:.0f}%") for t, f in falls.items()})
    preds = tmp_path / "preds.json"
    predict_cache(model, cache, preds, image_root=str(data))
    report, _ = evaluate_open_loop(cache, preds, OpenLoopOptions(metrics=(OpenLoopMetric.PLANNING,
                                                                          OpenLoopMetric.DETECTION)))
    print("L2", report["planning"]["L2"], "mAP", report["detection"]["mAP"])
    assert report["planning"]["L2"]["avg"] < 0.5  # temporal 2 Hz, metres
    for task in ("det", "map", "motion", "plan", "ego", "depth"):
        assert falls[task] >= 0.8, (task, falls)
    # 700 steps, tiny's loss weights (det classification 16, depth 0.4): det -85 %, map -83 %, depth -82 %, mAP
    # 0.41 (BENCHMARKS.md "tiny on one clip"; with the paper's weights mAP stays at 0.003-0.04)
    assert report["detection"]["mAP"] > 0.3
