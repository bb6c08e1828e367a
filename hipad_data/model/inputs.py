"""The loader configuration that feeds a model config, and a collated loader batch -> the network's batch.

HiP-AD's recipe at any input size: at test a resize of ``W / source_width`` and a crop that keeps the bottom
``H`` rows (Bench2Drive: 0.4 and rows 8..360 of 1600 x 900 images); in training a resize factor uniform in
``[1, 0.47 / 0.40]`` times that and a random horizontal crop (``bot_pct_lim`` 0), photometric distortion on.
Classes, map classes, map points and commands come from the model config, so labels index its heads.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch

from hipad_data.cache.store import ClipStore
from hipad_data.errors import HipadInputError
from hipad_data.loader.config import (
    BENCH2DRIVE_MAP_CLASSES,
    NUSCENES_MAP_CLASSES,
    LoaderConfig,
    OnMissingImage,
)
from hipad_data.model.config import ModelConfig

#: HiP-AD's train resize range over its test resize (0.40 .. 0.47 around 0.40).
TRAIN_RESIZE_SPAN = 0.47 / 0.40
#: The source image size assumed when the cache does not record one (nuScenes / Bench2Drive cameras).
DEFAULT_SOURCE_WH = (1600, 900)


def map_class_spec(cfg: ModelConfig) -> tuple[tuple[str, tuple[str, ...], bool], ...]:
    """The loader's (name, cache selectors, closed) entries of ``cfg.map_classes`` (nuScenes or Bench2Drive
    names); an unknown class name is a ``HipadInputError``."""
    known = {name: spec for spec in (*NUSCENES_MAP_CLASSES, *BENCH2DRIVE_MAP_CLASSES) for name in [spec[0]]}
    missing = [c for c in cfg.map_classes if c not in known]
    if missing:
        raise HipadInputError(f"map class {missing[0]!r} has no cache selector (known: {', '.join(known)})",
                              field="map_classes")
    return tuple(known[c] for c in cfg.map_classes)


def source_image_wh(cache: Any) -> tuple[int, int]:
    """(width, height) of the first camera of the first clip of ``cache`` whose size is recorded, else
    :data:`DEFAULT_SOURCE_WH`."""
    store = ClipStore(cache)
    for cid in store.clip_ids()[:1]:
        sizes = np.asarray(store.open(cid).cameras.image_size)
        known = sizes[(sizes > 0).all(axis=1)] if sizes.size else sizes
        if len(known):
            return int(known[0, 0]), int(known[0, 1])
    return DEFAULT_SOURCE_WH


def model_loader_config(cfg: ModelConfig, source_wh: tuple[int, int] = DEFAULT_SOURCE_WH, *, train: bool = False,
                        seed: int = 0, image_root: str = "", missing_images_black: bool = False,
                        photometric: bool = True) -> LoaderConfig:
    """The :class:`LoaderConfig` whose samples ``cfg``'s network reads (float32 normalised images at
    ``cfg.image_hw``, its classes and commands). ``source_wh``: the cameras' full image size (pixels).
    ``train``: the training augmentation, with the photometric distortion unless ``photometric`` is False."""
    h, w = cfg.image_hw
    scale = w / float(source_wh[0])
    top = max(0, round(source_wh[1] * scale) - h)
    return LoaderConfig(
        final_wh=(w, h), train=train, resize_range=(scale, scale * TRAIN_RESIZE_SPAN), test_resize=scale,
        test_crop=(0, top, w, top + h), photometric=train and photometric, image_dtype="float32",
        n_commands=cfg.num_commands, class_names=cfg.det_classes, map_classes=map_class_spec(cfg),
        map_points=cfg.map_points, seed=seed, image_root=image_root,
        on_missing_image=OnMissingImage.BLACK if missing_images_black else OnMissingImage.ERROR)


def network_batch(batch: dict[str, Any], cfg: ModelConfig, device: torch.device | str = "cpu") -> dict[str, Any]:
    """A collated loader batch (``hipad_data.loader.collate``) on ``device``: tensors moved, float images, a zero
    ``target_point`` where a sample has none (``target_valid`` False); ``focal_px`` (with the depth targets) as the
    loader made it. Lists of per-sample tensors (boxes, map vectors) are moved element by element; strings are
    kept."""
    out: dict[str, Any] = {}
    for key, value in batch.items():
        if isinstance(value, torch.Tensor):
            out[key] = value.to(device, non_blocking=True)
        elif isinstance(value, list) and value and all(isinstance(v, torch.Tensor) for v in value):
            out[key] = [v.to(device, non_blocking=True) for v in value]
        else:
            out[key] = value
    if cfg.use_target_point:
        tp = batch.get("target_point")
        if isinstance(tp, list):  # some samples lack it: zeros for them
            out["target_point"] = torch.stack([torch.as_tensor(v, dtype=torch.float32) if v is not None
                                               else torch.zeros(2) for v in tp]).to(device)
        elif tp is None:
            out["target_point"] = torch.zeros(len(batch["timestamp_ns"]), 2, device=device)
    out["images"] = out["images"].float()
    return out
