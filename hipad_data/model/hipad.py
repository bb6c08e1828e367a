"""The HiP-AD network: ResNet backbone, FPN, auxiliary depth head and the unified decoder head.

Input: a batch dict with the loader's keys (issue 13), all in the keyframe's ego frame (x forward, y left, z up):
``images`` (B, Nc, 3, H, W) float normalised, ``image_from_ego`` (B, Nc, 4, 4), ``command`` (B, n_cmd) one-hot,
``target_point`` (B, 2) metres (Bench2Drive), ``timestamp_ns`` (B,) int64, ``ego_from_prev_ego`` (B, 4, 4),
``is_first`` (B,) bool. Optional ``focal_px`` (B, Nc) for the depth head.
"""

from __future__ import annotations

from typing import Any

import torch
from torch import nn

from hipad_data.model.backbone import ResNet
from hipad_data.model.banks import DetMemory
from hipad_data.model.config import ModelConfig
from hipad_data.model.depth import DenseDepthNet
from hipad_data.model.fpn import FPN
from hipad_data.model.head import HipadHead

#: Batch keys the network reads (the loader's names).
INPUT_KEYS = ("images", "image_from_ego", "command", "timestamp_ns", "ego_from_prev_ego", "is_first")


def head_meta(batch: dict[str, Any], cfg: ModelConfig) -> dict[str, torch.Tensor]:
    """The head's per-frame inputs from a batch: adds ``image_wh`` (B, Nc, 2) from the image size and
    ``timestamp_s`` (B,) float64; a missing key raises ``KeyError`` naming it."""
    for key in INPUT_KEYS + (("target_point",) if cfg.use_target_point else ()):
        if key not in batch:
            raise KeyError(f"batch has no {key!r} (the model reads {', '.join(INPUT_KEYS)})")
    images = batch["images"]
    b, nc, _, h, w = images.shape
    meta = {k: torch.as_tensor(batch[k]) for k in ("image_from_ego", "command", "ego_from_prev_ego", "is_first")}
    meta["image_wh"] = images.new_tensor([w, h]).expand(b, nc, 2)
    meta["timestamp_s"] = torch.as_tensor(batch["timestamp_ns"]).to(torch.float64) / 1e9
    if cfg.use_target_point:
        meta["target_point"] = torch.as_tensor(batch["target_point"])
    return meta


class HipAD(nn.Module):
    """``img_backbone`` (ResNet, torchvision names), ``img_neck`` (mmdet FPN), ``depth_branch`` (training only),
    ``head`` (:class:`HipadHead`)."""

    def __init__(self, cfg: ModelConfig) -> None:
        super().__init__()
        self.cfg = cfg
        self.img_backbone = ResNet(cfg.backbone_depths, cfg.backbone_width)
        self.img_neck = FPN(cfg.level_channels, cfg.embed_dims)
        self.depth_branch = DenseDepthNet(cfg.embed_dims, 3)
        self.head = HipadHead(cfg)
        #: run the backbone and neck under fp16 autocast on CUDA (training with mixed precision, §12)
        self.amp_backbone = False

    def extract_feat(self, images: torch.Tensor) -> list[torch.Tensor]:
        """(B, Nc, 3, H, W) -> [(B, Nc, E, H / s, W / s)] for s = 4, 8, 16, 32."""
        b, nc = images.shape[:2]
        feats = self.img_neck(self.img_backbone(images.flatten(0, 1)))
        return [f.unflatten(0, (b, nc)) for f in feats]

    def forward(self, batch: dict[str, Any], memory: DetMemory | None = None
                ) -> tuple[dict[str, Any], DetMemory]:
        """One frame of a batch (see the module docstring) and the previous det cache -> (per-layer outputs of
        :meth:`HipadHead.forward`, plus ``depth`` in training when ``focal_px`` is given; the new cache)."""
        images = torch.as_tensor(batch["images"])
        if self.amp_backbone and images.is_cuda:
            with torch.autocast("cuda", dtype=torch.float16):
                feature_maps = self.extract_feat(images)
            feature_maps = [f.float() for f in feature_maps]
        else:
            feature_maps = self.extract_feat(images)
        out, memory = self.head(feature_maps, head_meta(batch, self.cfg), memory)
        if self.training and "focal_px" in batch:
            out["depth"] = self.depth_branch(feature_maps, torch.as_tensor(batch["focal_px"]))
        return out, memory
