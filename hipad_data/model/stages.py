"""HiP-AD's two training stages (``shared/reference/hipad-model.md`` §12): the stage-1 network and the
non-strict stage-2 initialisation from a stage-1 checkpoint."""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import numpy as np
import torch

from hipad_data.errors import HipadInputError
from hipad_data.model.config import ModelConfig
from hipad_data.model.hipad import HipAD

#: Stage 1 plans with one group: temp-2 Hz (48 queries initialised from the 5 m anchors).
STAGE1_PLAN_GROUPS: tuple[tuple[str, str], ...] = (("temp_2hz", "align"),)
#: Stage 2 initialises these afresh even where a stage-1 checkpoint has them (the official stage 1 has no motion).
FRESH_IN_STAGE2 = ("head.motion_refine.", "head.motion_anchor_encoder.")


def stage_config(cfg: ModelConfig, stage: int) -> ModelConfig:
    """The network of ``stage``: ``cfg`` itself for stage 2; for stage 1 the same network with the single
    temp-2 Hz plan group (its motion modules exist but get no loss)."""
    if stage == 2:
        return cfg
    if stage != 1:
        raise HipadInputError(f"stage must be 1 or 2, got {stage!r}", field="--stage")
    return dataclasses.replace(cfg, plan_groups=STAGE1_PLAN_GROUPS)


def stage_anchors(anchors: dict[str, Any], cfg: ModelConfig, stage: int) -> dict[str, Any]:
    """The anchors of ``cfg``'s full network (``hipad-model anchors``) for ``stage``'s network: stage 1 keeps the
    plan rows of the temp-2 Hz group (the 5 m set, as the official stage 1); stage 2 returns them as they are."""
    if stage == 2:
        return anchors
    names = [g for g, _ in cfg.plan_groups]
    plan = np.asarray(anchors["plan"])
    if "temp_2hz" not in names or plan.shape[0] != len(names) * cfg.num_plan_modes:
        return anchors  # not the full network's file: apply_anchors names the shape that disagrees
    rows = plan.reshape(len(names), cfg.num_plan_modes, -1)[names.index("temp_2hz")]
    return {**anchors, "plan": rows}


def init_from_checkpoint(model: HipAD, path: str | Path) -> tuple[list[str], list[str]]:
    """Load the tensors of safetensors checkpoint ``path`` whose name and shape the model shares, non-strictly
    (the official stage-2 start). Returns (loaded names, freshly initialised names: absent, of another shape, or
    in :data:`FRESH_IN_STAGE2`). A file sharing no tensor is an error."""
    from safetensors import SafetensorError
    from safetensors.torch import load_file

    p = Path(path)
    try:
        tensors = load_file(str(p))
    except (SafetensorError, OSError) as e:
        raise HipadInputError(f"not a readable safetensors file ({e})", file=str(p), field="--init") from None
    own = model.state_dict()
    loaded, fresh = [], []
    for name, ref in own.items():
        src = tensors.get(name)
        if src is None or tuple(src.shape) != tuple(ref.shape) or name.startswith(FRESH_IN_STAGE2):
            fresh.append(name)
            continue
        loaded.append(name)
        with torch.no_grad():
            ref.copy_(src.to(ref.dtype))
    if not loaded:
        raise HipadInputError("shares no tensor with the model (another config?)", file=str(p), field="--init")
    return loaded, fresh
