"""A :class:`~hipad_data.sim.cameras.CameraFrame` as the training loader would have made it: the network-size
images and their augmented ``image_from_ego``, so that a model trained on the loader's samples (the reference
model's ``RoundRobinPlanner`` reads ``images`` and ``image_from_ego``) can be fed re-rendered cameras.

The test-time augmentation of :class:`~hipad_data.loader.config.LoaderConfig` (``test_resize``, ``test_crop``,
``aug_matrix``, ``channel_order``, ``image_dtype``) is applied exactly as ``build_sample`` applies it.
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

from hipad_data.loader.augment import draw_image_aug, image_aug_matrix
from hipad_data.loader.config import LoaderConfig
from hipad_data.loader.images import finish_image, warp
from hipad_data.loader.projection import image_from_ego
from hipad_data.sim.cameras import CameraFrame


def network_inputs(frame: CameraFrame, config: LoaderConfig | None = None) -> dict[str, NDArray[Any]]:
    """``images`` (C, 3, H, W) (uint8 in ``channel_order`` or float32 normalised, H, W = ``final_wh``),
    ``image_from_ego`` (C, 4, 4) with the augmentation applied, ``intrinsics`` (C, 3, 3) augmented,
    ``image_aug`` (C, 3, 3) and ``world_from_ego`` (4, 4) of one frame. Always the test-time augmentation (a
    ``train`` config is used with ``train=False``)."""
    cfg = replace(config, train=False) if config is not None and config.train else (config or LoaderConfig())
    n, h, w = frame.images.shape[:3]
    fw, fh = cfg.final_wh
    out = np.empty((n, 3, fh, fw), np.float32 if cfg.image_dtype == "float32" else np.uint8)
    aug_m = np.empty((n, 3, 3))
    for c in range(n):
        aug = draw_image_aug(cfg, w, h, None)
        aug_m[c] = image_aug_matrix(aug, w, h, cfg.aug_matrix)
        bgr = np.ascontiguousarray(frame.images[c][..., ::-1])
        finish_image(warp(bgr, aug, w, h, 1, cfg.final_wh), aug, cfg, out[c])
    k_aug = aug_m @ frame.intrinsics
    return {"images": out, "image_from_ego": image_from_ego(k_aug, frame.camera_from_ego), "intrinsics": k_aug,
            "image_aug": aug_m, "world_from_ego": frame.world_from_ego}
