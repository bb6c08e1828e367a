"""Training checkpoints that resume exactly: the model (safetensors + JSON config, loadable by
:func:`~hipad_data.model.checkpoint.load_checkpoint`), the AdamW state and the carried det memory (safetensors),
the random-number generators, the step and the data position (JSON). No pickle anywhere.

Layout of one checkpoint folder (written under a temporary name, then renamed: a crash leaves the previous one)::

    RUN_DIR/checkpoints/step_000100/
        model.safetensors  model.json      the network and its ModelConfig
        optimizer.safetensors              AdamW moments and step counts, the carried det memory, RNG states
        state.json                         step, data position, param groups, train config, grad-scaler state
"""

from __future__ import annotations

import json
import os
import shutil
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import torch

from hipad_data._atomic import atomic_write_bytes
from hipad_data.errors import HipadInputError
from hipad_data.model.banks import DetMemory
from hipad_data.model.checkpoint import load_checkpoint, save_checkpoint
from hipad_data.model.hipad import HipAD

MEMORY_FIELDS = ("anchor", "feature", "confidence", "instance_id", "timestamp_s", "next_id")


@dataclass
class TrainPosition:
    """Where a run stands after ``step`` optimiser steps: the data stream's ``epoch`` and batch index in it."""

    step: int = 0
    epoch: int = 0
    batch_in_epoch: int = 0
    extra: dict[str, Any] = field(default_factory=dict)


def checkpoint_dir(run_dir: Path, step: int) -> Path:
    """``RUN_DIR/checkpoints/step_<step:06d>``."""
    return run_dir / "checkpoints" / f"step_{step:06d}"


def latest_checkpoint(run_dir: Path) -> Path | None:
    """The complete checkpoint folder with the highest step (one with ``state.json``), or None."""
    root = run_dir / "checkpoints"
    if not root.is_dir():
        return None
    done = sorted(p for p in root.glob("step_*") if (p / "state.json").is_file() and not p.name.endswith(".tmp"))
    return done[-1] if done else None


def _optimizer_tensors(opt: torch.optim.Optimizer) -> tuple[dict[str, torch.Tensor], list[dict[str, Any]]]:
    sd = opt.state_dict()
    tensors = {f"optimizer.{i}.{k}": v.detach().cpu().contiguous() for i, st in sd["state"].items()
               for k, v in st.items() if isinstance(v, torch.Tensor)}
    return tensors, sd["param_groups"]


def save_train_state(run_dir: Path, model: HipAD, opt: torch.optim.Optimizer, pos: TrainPosition,
                     memory: DetMemory | None, train_config: dict[str, Any],
                     scaler: torch.amp.GradScaler | None = None) -> Path:
    """Write ``checkpoint_dir(run_dir, pos.step)`` atomically (a temporary folder renamed) and return it."""
    from safetensors.torch import save

    final = checkpoint_dir(run_dir, pos.step)
    tmp = final.with_name(final.name + ".tmp")
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir(parents=True)
    save_checkpoint(model, tmp / "model.safetensors")
    tensors, groups = _optimizer_tensors(opt)
    if memory is not None:
        tensors.update({f"memory.{k}": getattr(memory, k).detach().cpu().contiguous() for k in MEMORY_FIELDS})
    tensors["rng.torch"] = torch.get_rng_state()
    if torch.cuda.is_available():
        for i, s in enumerate(torch.cuda.get_rng_state_all()):
            tensors[f"rng.cuda.{i}"] = s
    atomic_write_bytes(tmp / "optimizer.safetensors", save(tensors))
    state = {"step": pos.step, "epoch": pos.epoch, "batch_in_epoch": pos.batch_in_epoch, "extra": pos.extra,
             "param_groups": groups, "train_config": train_config,
             "scaler": scaler.state_dict() if scaler is not None and scaler.is_enabled() else None}
    atomic_write_bytes(tmp / "state.json", json.dumps(state, indent=1).encode())
    if final.exists():
        shutil.rmtree(final)
    os.replace(tmp, final)
    return final


def load_train_state(ckpt_dir: Path, opt_factory: Any, device: torch.device | str = "cpu"
                     ) -> tuple[HipAD, torch.optim.Optimizer, TrainPosition, DetMemory | None, dict[str, Any]]:
    """Read a checkpoint folder: (model on ``device``, its optimizer built by ``opt_factory(model)`` with the saved
    state loaded, position, det memory or None, the state JSON). Restores the torch (and CUDA) RNG states.
    Errors name the folder's file (``HipadInputError``)."""
    from safetensors import SafetensorError
    from safetensors.torch import load_file

    state_file = ckpt_dir / "state.json"
    try:
        state = json.loads(state_file.read_text())
    except (OSError, ValueError) as e:
        raise HipadInputError(f"unreadable training state ({e})", file=str(state_file)) from None
    model = load_checkpoint(ckpt_dir / "model.safetensors").to(device)
    opt = opt_factory(model)
    try:
        tensors = load_file(str(ckpt_dir / "optimizer.safetensors"))
    except (SafetensorError, OSError) as e:
        raise HipadInputError(f"unreadable optimizer state ({e})", file=str(ckpt_dir / "optimizer.safetensors")) \
            from None
    per_param: dict[int, dict[str, torch.Tensor]] = {}
    for name, t in tensors.items():
        if name.startswith("optimizer."):
            _, idx, key = name.split(".", 2)
            per_param.setdefault(int(idx), {})[key] = t.to(device) if key != "step" else t
    opt.load_state_dict({"state": per_param, "param_groups": state["param_groups"]})
    memory = None
    if "memory.anchor" in tensors:
        memory = DetMemory(**{k: tensors[f"memory.{k}"].to(device) for k in MEMORY_FIELDS})
    torch.set_rng_state(tensors["rng.torch"])
    cuda = sorted((k for k in tensors if k.startswith("rng.cuda.")), key=lambda k: int(k.rsplit(".", 1)[1]))
    if cuda and torch.cuda.is_available():
        torch.cuda.set_rng_state_all([tensors[k] for k in cuda])
    pos = TrainPosition(int(state["step"]), int(state["epoch"]), int(state["batch_in_epoch"]),
                        dict(state.get("extra", {})))
    return model, opt, pos, memory, state
