"""Open-loop inference over a clip cache: each sequence in time order with its det memory carried, decoded and
written as ``preds.json`` (:mod:`hipad_data.model.submission`).

:func:`predict_samples` runs on any iterable of loader-style samples (one keyframe each, no batch axis) and is
what the tests drive; :func:`loader_samples` yields them from a cache through ``hipad_data.loader`` (issue 13).
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Iterator
from pathlib import Path
from typing import Any

import numpy as np
import torch

from hipad_data.geometry import matrix_from_pose
from hipad_data.model.banks import DetMemory
from hipad_data.model.decode import decode
from hipad_data.model.hipad import HipAD
from hipad_data.model.submission import frame_record, write_predictions

#: A sample's keys that the model reads, given a batch axis by :func:`as_batch`.
BATCHED_KEYS = ("images", "image_from_ego", "command", "target_point", "timestamp_ns", "ego_from_prev_ego",
                "is_first", "dt_s")


def as_batch(sample: dict[str, Any], model: HipAD) -> dict[str, torch.Tensor]:
    """One loader sample -> a batch of 1 (float32 images, a zero target point where the clip has none)."""
    batch: dict[str, torch.Tensor] = {}
    for key in BATCHED_KEYS:
        if key == "target_point" and key not in sample:
            batch[key] = torch.zeros(1, 2)
            continue
        value = torch.as_tensor(np.asarray(sample[key]))
        batch[key] = (value.float() if value.is_floating_point() and key != "ego_from_prev_ego" else value)[None]
    return batch


def predict_samples(model: HipAD, samples: Iterable[tuple[dict[str, Any], np.ndarray]],
                    progress: Callable[[], None] | None = None) -> Iterator[tuple[str, dict[str, Any]]]:
    """``samples``: (loader sample, ``world_from_ego`` (4, 4)) in time order per sequence (``is_first`` marks a
    start). Yields ``(token, preds.json record)``; the det memory is carried from sample to sample."""
    model.eval()
    memory: DetMemory | None = None
    with torch.no_grad():
        for sample, world_from_ego in samples:
            out, memory = model(as_batch(sample, model), memory)
            frame = decode(out, model.cfg)[0]
            yield str(sample["token"]), frame_record(frame, world_from_ego, model.cfg)
            if progress is not None:
                progress()


def loader_samples(model: HipAD, cache: str | Path, gt: str | Path | None, image_root: str = "",
                   missing_images_black: bool = False) -> tuple[int, Iterator[tuple[dict[str, Any], np.ndarray]]]:
    """(number of samples, iterator of (sample, world_from_ego)) over every sequence of ``cache`` in time order,
    read by ``hipad_data.loader.ClipDataset`` at the model's input size (HiP-AD's test-time resize and bottom crop
    of the cache's image size, :func:`~hipad_data.model.inputs.model_loader_config`).
    ``image_root``: the folder relative image paths start from; ``missing_images_black``: a missing image is
    black (counted by the loader) instead of an error."""
    from hipad_data.loader.dataset import ClipDataset
    from hipad_data.model.inputs import model_loader_config, source_image_wh

    loader_cfg = model_loader_config(model.cfg, source_image_wh(cache), image_root=image_root,
                                     missing_images_black=missing_images_black)
    ds = ClipDataset(cache, gt=gt, config=loader_cfg)

    def gen() -> Iterator[tuple[dict[str, Any], np.ndarray]]:
        for seq in ds.sequences:
            for i in seq:
                sample = ds[int(i)]
                clip, _ = ds.clip(int(ds.sample_clip[int(i)]))
                k = int(sample["frame_index"])
                pose = matrix_from_pose(clip.keyframes.ego_translation_m[k], clip.keyframes.ego_rotation_wxyz[k])
                yield sample, pose

    return len(ds), gen()


def predict_cache(model: HipAD, cache: str | Path, out: str | Path, gt: str | Path | None = None,
                  progress: Callable[[int], Callable[[], None]] | None = None, image_root: str = "",
                  missing_images_black: bool = False) -> int:
    """Predict every keyframe of ``cache`` and write ``out`` (preds.json) atomically; returns the sample count.
    ``progress(total)`` returns the per-sample callback; ``image_root``, ``missing_images_black``: see
    :func:`loader_samples`."""
    total, samples = loader_samples(model, cache, gt, image_root, missing_images_black)
    tick = progress(total) if progress is not None else None
    records = list(predict_samples(model, samples, tick))
    write_predictions(out, records, {"model": model.cfg.name})
    return len(records)
