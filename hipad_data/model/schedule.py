"""The learning-rate schedule of HiP-AD's training: mmcv's ``CosineAnnealingLrUpdaterHook`` per iteration with a
linear warm-up (``by_epoch=False``, ``warmup="linear"``), as a pure function of the iteration."""

from __future__ import annotations

import math


def cosine_lr(base_lr: float, iteration: int, total: int, min_lr_ratio: float) -> float:
    """mmcv ``annealing_cos`` from ``base_lr`` to ``base_lr * min_lr_ratio`` at progress ``iteration / total``."""
    target = base_lr * min_lr_ratio
    progress = min(max(iteration / max(total, 1), 0.0), 1.0)
    return target + 0.5 * (base_lr - target) * (math.cos(math.pi * progress) + 1.0)


def scheduled_lr(base_lr: float, iteration: int, total: int, *, warmup_iters: int, warmup_ratio: float,
                 min_lr_ratio: float) -> float:
    """The lr of 0-based ``iteration`` (set before its optimiser step): the cosine value, scaled during the
    warm-up by ``1 - (1 - iteration / warmup_iters) * (1 - warmup_ratio)`` (so it starts at ``warmup_ratio`` of
    the cosine value and joins it at ``warmup_iters``)."""
    lr = cosine_lr(base_lr, iteration, total, min_lr_ratio)
    if iteration < warmup_iters:
        k = (1.0 - iteration / warmup_iters) * (1.0 - warmup_ratio)
        lr *= 1.0 - k
    return lr
