"""Checkpoints: a safetensors file of the state dict with its :class:`ModelConfig` beside it as JSON
(``model.safetensors`` + ``model.json``). Never pickle: a ``.pth`` / ``.pt`` / ``.ckpt`` file is refused with the
command that converts it."""

from __future__ import annotations

import json
from pathlib import Path

import torch

from hipad_data._atomic import atomic_write_bytes
from hipad_data.errors import HipadInputError
from hipad_data.model.config import ModelConfig, config_from_json
from hipad_data.model.hipad import HipAD

PICKLE_SUFFIXES = (".pth", ".pt", ".ckpt", ".pkl", ".bin")
CONVERT_HINT = ("convert it once, in an environment you trust: python -c \"import torch, safetensors.torch as st; "
                "sd = torch.load('IN.pth', map_location='cpu', weights_only=True); sd = sd.get('state_dict', sd); "
                "st.save_file({k: v.contiguous() for k, v in sd.items()}, 'OUT.safetensors')\" (official names need "
                "the README's mapping table)")


def config_path(ckpt: Path) -> Path:
    """The JSON config beside a checkpoint: ``model.safetensors`` -> ``model.json``."""
    return ckpt.with_suffix(".json")


def save_checkpoint(model: HipAD, path: str | Path) -> None:
    """Write ``path`` (safetensors) and its JSON config, each atomically."""
    from safetensors.torch import save

    p = Path(path)
    tensors = {k: v.detach().contiguous().cpu() for k, v in model.state_dict().items()}
    atomic_write_bytes(config_path(p), json.dumps(model.cfg.to_json(), indent=1).encode())
    atomic_write_bytes(p, save(tensors, metadata={"config": model.cfg.name}))


def load_checkpoint(path: str | Path, map_location: str = "cpu") -> HipAD:
    """The model of a checkpoint. Errors (:class:`HipadInputError`, naming the file): a pickle format, a
    missing or unreadable config, a tensor missing or unexpected, or the first tensor whose shape disagrees with
    the config's model."""
    from safetensors import SafetensorError
    from safetensors.torch import load_file

    p = Path(path)
    if p.suffix.lower() in PICKLE_SUFFIXES:
        raise HipadInputError(f"pickle checkpoints are not loaded (arbitrary code); {CONVERT_HINT}", file=str(p))
    cfg_file = config_path(p)
    try:
        cfg: ModelConfig = config_from_json(json.loads(cfg_file.read_text()))
    except FileNotFoundError:
        raise HipadInputError("no model config beside the checkpoint", file=str(cfg_file)) from None
    except (ValueError, TypeError) as e:
        raise HipadInputError(f"bad model config ({e})", file=str(cfg_file)) from None
    try:
        tensors = load_file(str(p), device=map_location)
    except (SafetensorError, OSError) as e:
        raise HipadInputError(f"not a readable safetensors file ({e})", file=str(p)) from None
    model = HipAD(cfg)
    expected = model.state_dict()
    for name, ref in expected.items():
        if name not in tensors:
            raise HipadInputError(f"tensor missing (config {cfg.name!r} expects shape {tuple(ref.shape)})",
                                  file=str(p), field=name)
        if tuple(tensors[name].shape) != tuple(ref.shape):
            raise HipadInputError(f"shape {tuple(tensors[name].shape)} != {tuple(ref.shape)} expected by config "
                                  f"{cfg.name!r}", file=str(p), field=name)
    extra = next((k for k in tensors if k not in expected), None)
    if extra is not None:
        raise HipadInputError(f"unexpected tensor (not in config {cfg.name!r})", file=str(p), field=extra)
    with torch.no_grad():
        model.load_state_dict(tensors, strict=True)
    return model
