"""The training recipe: optimiser, schedule, batch, logging and checkpoint cadence (``hipad-model train``).

Defaults are HiP-AD's (``shared/reference/hipad-model.md`` §12): AdamW lr 2e-4, weight decay 1e-3, backbone lr
x 0.5, gradient clipping at norm 25, cosine annealing per iteration to 1e-3 x lr with a linear warm-up over 500
iterations from lr / 3. :func:`train_preset` gives the recipe of a model config (``tiny`` trains on a CPU in
minutes: a shorter warm-up, a higher lr, heavier det classification and depth losses, no photometric distortion,
chosen on the training clip only).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any

from hipad_data.errors import HipadInputError


@dataclass(frozen=True)
class TrainConfig:
    """One training run. Iterations are optimiser steps; times in seconds.

    ``steps``: total iterations of this stage (the cosine schedule's length). ``batch_size``: temporal batch slots
    (each walks one 2 Hz sequence after another, the det cache carried between iterations). ``lr`` /
    ``weight_decay`` / ``backbone_lr_factor``: AdamW. ``warmup_iters`` / ``warmup_ratio``: linear warm-up from
    ``lr * warmup_ratio`` (mmcv's rule). ``min_lr_ratio``: the cosine floor, x lr. ``grad_clip``: max total
    gradient norm (0: off). ``stage``: 1 (det, map, one temp-2 Hz plan group, plan / ego losses 0, no motion
    loss) or 2 (everything). ``amp``: mixed precision for the backbone and neck on CUDA (ignored on CPU).
    ``log_every`` / ``val_every`` / ``ckpt_every``: iterations (0: never; the last step always checkpoints).
    ``num_workers``: DataLoader worker processes (0: in the main process). ``seed``: parameters, dropout,
    sampler and augmentation. ``augment``: the loader's training augmentation (resize / crop jitter, flips off
    as HiP-AD). ``photometric``: with ``augment``, also BEVFormer's photometric distortion (brightness, contrast,
    saturation, hue), as HiP-AD trains. ``deterministic``: ``torch.use_deterministic_algorithms`` (what makes a
    resume exact on CPU).
    ``reg_score_threshold``: matched predictions regress only above this max sigmoid score (0.05, §9).
    ``threads``: torch intra-op threads on CPU (0: torch's default; ``tiny``'s ops are too small to share: 1 is
    several times faster on a busy 2-core machine).
    ``memory_warmup_steps``: a training aid, not in the official recipe (0: off, the official behaviour). For the
    first N iterations the det memory is not carried (every frame is trained single-frame, as a sequence start),
    so the temporal layers first see caches of a network that already localises; after it the memory is carried
    as usual. For CPU budgets of a few hundred iterations, where early caches of random boxes are otherwise what
    the temporal layers learn from.
    ``loss_weights``: overrides of the stage's official loss weights (:class:`~hipad_data.model.losses.LossWeights`
    field -> weight), e.g. ``{"det_cls": 16.0}``; empty: the paper's weights.
    """

    steps: int = 1000
    batch_size: int = 1
    lr: float = 2e-4
    weight_decay: float = 1e-3
    backbone_lr_factor: float = 0.5
    warmup_iters: int = 500
    warmup_ratio: float = 1.0 / 3.0
    min_lr_ratio: float = 1e-3
    grad_clip: float = 25.0
    stage: int = 2
    amp: bool = True
    log_every: int = 10
    val_every: int = 0
    ckpt_every: int = 500
    num_workers: int = 0
    seed: int = 0
    augment: bool = True
    photometric: bool = True
    deterministic: bool = True
    reg_score_threshold: float = 0.05
    threads: int = 0
    memory_warmup_steps: int = 0
    loss_weights: dict[str, float] = field(default_factory=dict)

    def __post_init__(self) -> None:
        """Check every field; a :class:`HipadInputError` names the first bad one."""
        for name in ("steps", "batch_size"):
            if not isinstance(getattr(self, name), int) or getattr(self, name) < 1:
                raise HipadInputError(f"must be an integer >= 1, got {getattr(self, name)!r}", field=name)
        for name in ("warmup_iters", "log_every", "val_every", "ckpt_every", "num_workers", "seed", "threads",
                     "memory_warmup_steps"):
            if not isinstance(getattr(self, name), int) or getattr(self, name) < 0:
                raise HipadInputError(f"must be an integer >= 0, got {getattr(self, name)!r}", field=name)
        for name in ("lr", "weight_decay", "backbone_lr_factor", "warmup_ratio", "min_lr_ratio", "grad_clip",
                     "reg_score_threshold"):
            v = getattr(self, name)
            if not isinstance(v, int | float) or not math.isfinite(v) or v < 0:
                raise HipadInputError(f"must be a finite number >= 0, got {v!r}", field=name)
        if self.stage not in (1, 2):
            raise HipadInputError(f"must be 1 or 2, got {self.stage!r}", field="stage")
        if not isinstance(self.loss_weights, dict):
            raise HipadInputError(f"must be a mapping of loss names to weights, got {self.loss_weights!r}",
                                  field="loss_weights")
        for name, v in self.loss_weights.items():
            if not isinstance(name, str) or isinstance(v, bool) or not isinstance(v, int | float) \
                    or not math.isfinite(v) or v < 0:
                raise HipadInputError(f"must map a loss name to a finite weight >= 0, got {name!r}: {v!r}",
                                      field="loss_weights")

    def to_json(self) -> dict[str, Any]:
        """A JSON-ready dict that :func:`train_config_from_json` reads back."""
        return dataclasses.asdict(self)


def train_config_from_json(doc: dict[str, Any]) -> TrainConfig:
    """The :class:`TrainConfig` of a :meth:`TrainConfig.to_json` dict; an unknown key is a ``HipadInputError``."""
    names = {f.name for f in dataclasses.fields(TrainConfig)}
    unknown = sorted(set(doc) - names)
    if unknown:
        raise HipadInputError("unknown training config field", field=unknown[0])
    return TrainConfig(**doc)


#: ``tiny``'s loss weights over the paper's (det classification 2.0, depth 0.2): see :data:`PRESETS`.
TINY_LOSS_WEIGHTS: dict[str, float] = {"det_cls": 16.0, "depth": 0.4}
#: Per model config: the fields that differ from the paper recipe.
PRESETS: dict[str, dict[str, Any]] = {
    "paper-b2d": {"batch_size": 6},
    "paper-nuscenes": {"batch_size": 6},
    # 2 CPU cores, a few hundred iterations: the warm-up would never end at 500 iterations. The det
    # classification weighs 16 and the depth 0.4 (the paper's: 2.0, 0.2): with the paper's weights the
    # regression terms (box, motion, plan) steer the shared features of the from-scratch network and its class
    # scores stay near their constant optimum (mAP 0.003-0.04 on the training clip of tests/test_model_learns.py);
    # the depth weight keeps the dense depth head learning beside the heavier classification. Chosen on that one
    # training clip (BENCHMARKS.md, "tiny on one clip"), never on a validation split. No photometric distortion:
    # on that clip it cut the 700-step mAP from 0.41 to 0.06 (the resize / crop jitter alone: 0.32); a few
    # thousand CPU iterations are too few to learn colour invariance from scratch.
    "tiny": {"batch_size": 2, "lr": 2e-3, "warmup_iters": 20, "log_every": 5, "ckpt_every": 100, "threads": 1,
             "photometric": False, "loss_weights": TINY_LOSS_WEIGHTS},
    "tiny-b2d": {"batch_size": 2, "lr": 2e-3, "warmup_iters": 20, "log_every": 5, "ckpt_every": 100, "threads": 1,
                 "photometric": False, "loss_weights": TINY_LOSS_WEIGHTS},
}


def train_preset(config_name: str, **overrides: Any) -> TrainConfig:
    """The recipe of model config ``config_name`` (:data:`PRESETS` over the paper defaults), with ``overrides``
    (None values ignored) on top; ``loss_weights`` overrides are merged into the preset's."""
    preset = PRESETS.get(config_name, {})
    fields = {**preset, **{k: v for k, v in overrides.items() if v is not None}}
    fields["loss_weights"] = {**preset.get("loss_weights", {}), **(overrides.get("loss_weights") or {})}
    return TrainConfig(**fields)
