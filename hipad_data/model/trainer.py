"""``train``: HiP-AD's training loop over a clip cache (``hipad-model train``).

The temporal batch sampler gives each batch slot one 2 Hz sequence after another, and the det cache is carried
from iteration to iteration (features detached), as the official ``GroupInBatchSampler`` training does; a slot
that starts a new sequence is ``is_first`` and ignores the cache. AdamW with the backbone lr factor, the
per-iteration cosine schedule with linear warm-up, gradient clipping, mixed precision for the backbone and neck on
CUDA, ``RUN_DIR/metrics.jsonl`` (one JSON line per logged step and per validation), periodic validation on a
second cache, and checkpoints that resume exactly (:mod:`hipad_data.model.train_state`).

Run folder::

    RUN_DIR/run.json            what was trained on, with which configs (written once, checked on --resume)
    RUN_DIR/metrics.jsonl       {"step", "lr", "loss", <every loss term>, "samples_per_s"} and validation lines
    RUN_DIR/checkpoints/step_N/ resumable checkpoints (the last one always written)
    RUN_DIR/model.safetensors   the final network (+ model.json): what ``hipad-model predict --ckpt`` reads
    RUN_DIR/val/step_N.json     the validation predictions (preds.json schema), scored by hipad-eval's code
"""

from __future__ import annotations

import json
import math
import os
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

from hipad_data._atomic import atomic_write_bytes
from hipad_data.cache.store import ClipStore
from hipad_data.errors import HipadInputError
from hipad_data.loader.collate import collate
from hipad_data.loader.dataset import ClipDataset
from hipad_data.loader.sampler import TemporalBatchSampler
from hipad_data.model.banks import DetMemory
from hipad_data.model.checkpoint import save_checkpoint
from hipad_data.model.config import GROUP_GRANULARITY, ModelConfig
from hipad_data.model.hipad import HipAD
from hipad_data.model.inputs import model_loader_config, network_batch, source_image_wh
from hipad_data.model.schedule import scheduled_lr
from hipad_data.model.stages import init_from_checkpoint, stage_anchors, stage_config
from hipad_data.model.train_config import TrainConfig, train_config_from_json
from hipad_data.model.train_state import TrainPosition, latest_checkpoint, load_train_state, save_train_state

Log = Callable[[str], None]


@dataclass
class TrainResult:
    """What a run did: the final step, the last logged losses, validation reports by step, the run folder."""

    run_dir: Path
    step: int
    losses: dict[str, float] = field(default_factory=dict)
    validation: dict[int, dict[str, Any]] = field(default_factory=dict)
    curve: list[dict[str, float]] = field(default_factory=list)


def batch_positions(sampler: TemporalBatchSampler, epoch: int, start_batch: int
                    ) -> Iterator[tuple[int, int, list[tuple[int, int]]]]:
    """``(epoch, batch index in the epoch, batch)`` forever from ``(epoch, start_batch)``: the deterministic data
    order (sequences shuffled with ``seed + epoch``), so that a resumed run reads what the straight run read."""
    b0 = start_batch
    while True:
        sampler.set_epoch(epoch)
        for b, batch in enumerate(sampler):
            if b >= b0:
                yield epoch, b, batch
        epoch, b0 = epoch + 1, 0


class _Batches(torch.utils.data.Sampler[list[tuple[int, int]]]):
    """The batch sampler the DataLoader iterates: :func:`batch_positions` of a sampler of its own, without the
    positions (the training loop walks a twin to know where it stands)."""

    def __init__(self, make_sampler: Callable[[], TemporalBatchSampler], epoch: int, start_batch: int) -> None:
        self.make_sampler, self.epoch, self.start_batch = make_sampler, epoch, start_batch

    def __iter__(self) -> Iterator[list[tuple[int, int]]]:
        for _, _, batch in batch_positions(self.make_sampler(), self.epoch, self.start_batch):
            yield batch


def required_granularities(cfg: ModelConfig) -> list[str]:
    """GT granularities that ``cfg``'s plan groups are trained on (a speed group uses its frequency's temporal
    GT; the reference mode uses spatial 2 m when the config has that group)."""
    names: list[str] = []
    for group, kind in cfg.plan_groups:
        g = GROUP_GRANULARITY[group]
        if kind == "speed":
            g = "temporal_" + g.split("_", 1)[1]
        if g not in names:
            names.append(g)
    return names


def check_cache_inputs(cache: Path, cfg: ModelConfig, split: str | None, what: str) -> None:
    """One-line errors for a cache the model cannot train / validate on: no clip (of the split), no cameras,
    another camera count than the config, or no camera image at all in its first clip."""
    store = ClipStore(cache)
    rows = store.rows()
    ids = [c for c in store.clip_ids() if split is None or rows[c].split == split]
    if not ids:
        raise HipadInputError(f"no clip{'' if split is None else f' of split {split!r}'} in the cache",
                              file=str(cache), field=what)
    rig = store.open(ids[0]).cameras
    if rig.n_cameras != cfg.num_cams:
        raise HipadInputError(f"clip {ids[0]} has {rig.n_cameras} cameras, config {cfg.name!r} needs "
                              f"{cfg.num_cams}", file=str(cache), field="cameras")
    if not np.asarray(rig.image_valid).any() or not any(str(p) for p in np.asarray(rig.image_path).ravel()):
        raise HipadInputError(f"clip {ids[0]} has no camera images (convert a dataset with its images, e.g. "
                              f"`hipad-data synth nuscenes --with-images`)", file=str(cache), field="cameras.images")


def check_gt_granularities(sample: dict[str, Any], cfg: ModelConfig, gt: Path | None) -> None:
    """A GT without a granularity that ``cfg`` trains on is a one-line error naming it."""
    missing = [g for g in required_granularities(cfg) if f"plan_{g}" not in sample]
    if missing:
        where = str(gt) if gt is not None else "the default GTConfig"
        raise HipadInputError(f"GT has no granularity {missing[0]!r}, which config {cfg.name!r} trains on "
                              f"(regenerate with gen-gt and a config that has it)", file=where,
                              field=f"granularities.{missing[0]}")


def module_names(tensor_names: list[str]) -> list[str]:
    """The sorted distinct modules owning ``tensor_names`` (the tensor's last name and trailing indices dropped:
    ``head.det_refine.0.layers.10.weight`` -> ``head.det_refine.0.layers``)."""
    out = set()
    for name in tensor_names:
        parts = name.split(".")[:-1]
        while parts and parts[-1].isdigit():
            parts.pop()
        out.add(".".join(parts))
    return sorted(out)


def make_optimizer(model: HipAD, tcfg: TrainConfig) -> torch.optim.AdamW:
    """AdamW over the trainable parameters: ``img_backbone.*`` at ``lr * backbone_lr_factor``, the rest at
    ``lr``; weight decay on every parameter (mmcv's default ``paramwise_cfg`` with the backbone's lr_mult)."""
    backbone = [p for n, p in model.named_parameters() if p.requires_grad and n.startswith("img_backbone.")]
    rest = [p for n, p in model.named_parameters() if p.requires_grad and not n.startswith("img_backbone.")]
    slow = tcfg.lr * tcfg.backbone_lr_factor
    groups = [{"params": backbone, "lr": slow, "base_lr": slow}, {"params": rest, "lr": tcfg.lr, "base_lr": tcfg.lr}]
    # torch's fused kernel (CPU and CUDA): the same update as the per-tensor loop, which costs 33 ms a step on the
    # 745 tensors of `tiny` on one CPU thread against 6 ms fused (about a tenth of its training step)
    fused = all(p.device.type in ("cpu", "cuda") and p.dtype in (torch.float32, torch.float64)
                for p in backbone + rest)
    return torch.optim.AdamW(groups, lr=tcfg.lr, weight_decay=tcfg.weight_decay, fused=fused or None)


def set_lr(opt: torch.optim.Optimizer, step: int, tcfg: TrainConfig) -> float:
    """Put the scheduled lr of 0-based ``step`` into every group; returns the base group's lr."""
    lr = tcfg.lr
    for g in opt.param_groups:
        g["lr"] = scheduled_lr(g["base_lr"], step, tcfg.steps, warmup_iters=tcfg.warmup_iters,
                               warmup_ratio=tcfg.warmup_ratio, min_lr_ratio=tcfg.min_lr_ratio)
        if g["base_lr"] == tcfg.lr:
            lr = g["lr"]
    return lr


def _detach(memory: DetMemory | None) -> DetMemory | None:
    if memory is None:
        return None
    return DetMemory(*(t.detach() for t in (memory.anchor, memory.feature, memory.confidence, memory.instance_id,
                                             memory.timestamp_s, memory.next_id)))


def _append_jsonl(path: Path, record: dict[str, Any]) -> None:
    with open(path, "a") as f:
        f.write(json.dumps(record) + "\n")


def _truncate_log(path: Path, step: int) -> None:
    """Drop the lines of steps after ``step`` (written after the checkpoint a resume starts from)."""
    if not path.exists():
        return
    keep = [line for line in path.read_text().splitlines() if line and json.loads(line).get("step", 0) <= step]
    atomic_write_bytes(path, ("\n".join(keep) + "\n" if keep else "").encode())


def _run_record(cfg: ModelConfig, tcfg: TrainConfig, cache: Path, gt: Path | None, split: str | None,
                init: Path | None, anchors: Path | None) -> dict[str, Any]:
    return {"model_config": cfg.to_json(), "train_config": tcfg.to_json(), "cache": str(cache),
            "gt": str(gt) if gt else None, "split": split, "init": str(init) if init else None,
            "anchors": str(anchors) if anchors else None}


def train(cfg: ModelConfig, tcfg: TrainConfig, cache: str | Path, run_dir: str | Path, *, gt: str | Path | None = None,
          split: str | None = None, val_cache: str | Path | None = None, val_gt: str | Path | None = None,
          init: str | Path | None = None, anchors: str | Path | None = None, resume: bool = False,
          device: str | None = None, image_root: str = "", log: Log | None = None,
          on_step: Callable[[int, dict[str, float]], None] | None = None) -> TrainResult:
    """Train ``cfg`` (stage ``tcfg.stage``: see :func:`~hipad_data.model.stages.stage_config`) on ``cache``
    (optionally one ``split``) for ``tcfg.steps`` iterations into ``run_dir``.

    gt: ``GT.parquet`` (else computed from the clips). val_cache / val_gt: scored every ``tcfg.val_every`` steps
    and at the end. init: a checkpoint loaded non-strictly (stage 2 from stage 1; the fresh tensors are logged).
    anchors: an ``anchors.safetensors`` of ``hipad-model anchors``. resume: continue from the run folder's latest
    checkpoint (the run's saved configs; ``tcfg.steps`` may extend it). device: ``cuda`` / ``cpu`` (default: CUDA
    when available). log: one line per event. on_step(step, losses): after each iteration."""
    prev = (torch.are_deterministic_algorithms_enabled(), torch.is_deterministic_algorithms_warn_only_enabled(),
            torch.get_num_threads())
    try:
        return _train(cfg, tcfg, Path(cache), Path(run_dir), gt=gt, split=split, val_cache=val_cache, val_gt=val_gt,
                      init=init, anchors=anchors, resume=resume, device=device, image_root=image_root, log=log,
                      on_step=on_step)
    finally:  # the process-wide settings a run changes
        torch.use_deterministic_algorithms(prev[0], warn_only=prev[1])
        torch.set_num_threads(prev[2])


def _train(cfg: ModelConfig, tcfg: TrainConfig, cache: Path, run: Path, *, gt: str | Path | None,
           split: str | None, val_cache: str | Path | None, val_gt: str | Path | None, init: str | Path | None,
           anchors: str | Path | None, resume: bool, device: str | None, image_root: str, log: Log | None,
           on_step: Callable[[int, dict[str, float]], None] | None) -> TrainResult:
    from hipad_data.model.losses import HipadLoss, LossWeights

    LossWeights().with_overrides(tcfg.loss_weights)  # an unknown name fails before anything is written
    say: Log = log if log is not None else (lambda _m: None)
    gt_path = Path(gt) if gt is not None else None
    dev = torch.device(device or ("cuda" if torch.cuda.is_available() else "cpu"))
    if tcfg.deterministic:
        os.environ.setdefault("CUBLAS_WORKSPACE_CONFIG", ":4096:8")
        torch.use_deterministic_algorithms(True, warn_only=True)
    if tcfg.threads and dev.type == "cpu":
        torch.set_num_threads(tcfg.threads)
    run.mkdir(parents=True, exist_ok=True)
    metrics_log = run / "metrics.jsonl"
    ckpt = latest_checkpoint(run) if resume else None
    if resume and ckpt is None:
        raise HipadInputError("nothing to resume: no complete checkpoint in the run folder", file=str(run),
                              field="--resume")
    if ckpt is not None:
        saved = json.loads((run / "run.json").read_text())
        tcfg = train_config_from_json({**saved["train_config"], "steps": tcfg.steps})
    net_cfg = stage_config(cfg, tcfg.stage)
    check_cache_inputs(cache, net_cfg, split, "--cache")
    if val_cache is not None:
        check_cache_inputs(Path(val_cache), net_cfg, None, "--val-cache")
    torch.manual_seed(tcfg.seed)
    loader_cfg = model_loader_config(net_cfg, source_image_wh(cache), train=tcfg.augment, seed=tcfg.seed,
                                     image_root=image_root, photometric=tcfg.photometric)
    dataset = ClipDataset(cache, gt=gt_path, split=split, config=loader_cfg)
    probe = dataset[0]
    check_gt_granularities(probe, net_cfg, gt_path)
    if not any(k.startswith("gt_depth_") for k in probe):
        say("depth loss off: the cache has no lidar points (nuScenes LIDAR_TOP .pcd.bin files)")

    def make_sampler() -> TemporalBatchSampler:
        return TemporalBatchSampler(dataset, tcfg.batch_size, seed=tcfg.seed)

    scaler = torch.amp.GradScaler("cuda", init_scale=32.0, growth_interval=2**31 - 1,
                                  enabled=tcfg.amp and dev.type == "cuda")

    def factory(m: HipAD) -> torch.optim.AdamW:
        return make_optimizer(m, tcfg)

    memory: DetMemory | None = None
    if ckpt is not None:
        model, opt, pos, memory, state = load_train_state(ckpt, factory, dev)
        if state.get("scaler") and scaler.is_enabled():
            scaler.load_state_dict(state["scaler"])
        _truncate_log(metrics_log, pos.step)
        say(f"resumed from {ckpt} at step {pos.step}")
    else:
        model = HipAD(net_cfg)
        if anchors is not None:
            from hipad_data.model.anchors import apply_anchors, load_anchors

            apply_anchors(model, stage_anchors(load_anchors(anchors), cfg, tcfg.stage))
            say(f"anchors from {anchors}")
        if init is not None:
            loaded, fresh = init_from_checkpoint(model, init)
            say(f"initialised from {init}: {len(loaded)} tensors loaded, {len(fresh)} fresh"
                + (f" ({', '.join(module_names(fresh))})" if fresh else ""))
        model = model.to(dev)
        opt = factory(model)
        pos = TrainPosition()
        if metrics_log.exists():
            metrics_log.unlink()
        atomic_write_bytes(run / "run.json", json.dumps(
            _run_record(net_cfg, tcfg, cache, gt_path, split, Path(init) if init else None,
                        Path(anchors) if anchors else None), indent=1).encode())
    model.amp_backbone = scaler.is_enabled()
    criterion = HipadLoss(net_cfg, stage=tcfg.stage, reg_score_threshold=tcfg.reg_score_threshold,
                          weights=LossWeights.for_stage(tcfg.stage).with_overrides(tcfg.loss_weights))
    # The loader's own generator: creating its iterator draws a seed, which must not move the global RNG that
    # dropout reads (a resumed run creates it at another step than the straight run).
    loader = torch.utils.data.DataLoader(dataset, batch_sampler=_Batches(make_sampler, pos.epoch, pos.batch_in_epoch),
                                         collate_fn=collate, num_workers=tcfg.num_workers,
                                         generator=torch.Generator().manual_seed(tcfg.seed))
    positions = batch_positions(make_sampler(), pos.epoch, pos.batch_in_epoch)
    result = TrainResult(run, pos.step)
    model.train()
    t0, seen = time.perf_counter(), 0
    data = iter(loader)
    while pos.step < tcfg.steps:
        epoch, b, _ = next(positions)
        batch = network_batch(next(data), net_cfg, dev)
        lr = set_lr(opt, pos.step, tcfg)
        if pos.step < tcfg.memory_warmup_steps:  # the training aid: single-frame iterations first
            memory = None
        out, memory = model(batch, memory)
        losses = criterion(out, batch)
        total = losses["loss"]
        if not torch.isfinite(total):
            raise FloatingPointError(f"loss is {float(total)} at step {pos.step} (terms: "
                                     f"{ {k: float(v) for k, v in losses.items()} })")
        opt.zero_grad(set_to_none=True)
        scaler.scale(total).backward()
        if tcfg.grad_clip > 0:
            scaler.unscale_(opt)
            grad_norm = float(torch.nn.utils.clip_grad_norm_(model.parameters(), tcfg.grad_clip))
        else:
            grad_norm = math.nan
        scaler.step(opt)
        scaler.update()
        memory = _detach(memory)
        pos = TrainPosition(pos.step + 1, epoch, b + 1)
        seen += len(batch["timestamp_ns"])
        values = {k: float(v.detach()) if isinstance(v, torch.Tensor) else float(v) for k, v in losses.items()}
        result.curve.append(values)
        result.losses, result.step = values, pos.step
        if tcfg.log_every and (pos.step % tcfg.log_every == 0 or pos.step == tcfg.steps):
            rate = seen / max(time.perf_counter() - t0, 1e-9)
            _append_jsonl(metrics_log, {"step": pos.step, "epoch": epoch, "lr": lr, "grad_norm": grad_norm,
                                        **values, "samples_per_s": rate})
        last = pos.step == tcfg.steps
        if (tcfg.ckpt_every and pos.step % tcfg.ckpt_every == 0) or last:
            save_train_state(run, model, opt, pos, memory, tcfg.to_json(), scaler)
        if val_cache is not None and ((tcfg.val_every and pos.step % tcfg.val_every == 0) or last):
            from hipad_data.model.validation import validate

            report = validate(model, Path(val_cache), Path(val_gt) if val_gt else None, run / "val",
                              pos.step, image_root)
            result.validation[pos.step] = report
            _append_jsonl(metrics_log, {"step": pos.step, "split": "val", **report})
            say(f"step {pos.step} validation: " + ", ".join(f"{k} {v:.4g}" for k, v in report.items()
                                                            if isinstance(v, float)))
            model.train()
        if on_step is not None:
            on_step(pos.step, values)
    save_checkpoint(model, run / "model.safetensors")
    return result
