"""Synthetic batches with the loader's keys (issue 13) for the model tests: forward-looking pinhole cameras."""

from __future__ import annotations

import math

import torch

from hipad_data.model.config import ModelConfig


def camera_rig(cfg: ModelConfig, batch: int = 1) -> torch.Tensor:
    """(B, Nc, 4, 4) ``image_from_ego``: camera k looks at yaw ``k * 2 pi / Nc`` (camera 0 forward), focal W/2,
    principal point at the image centre; rows ``[u d, v d, d, 1]``."""
    h, w = cfg.image_hw
    intr = torch.tensor([[w / 2, 0, w / 2, 0], [0, w / 2, h / 2, 0], [0, 0, 1, 0], [0, 0, 0, 1]], dtype=torch.float64)
    cam_from_body = torch.tensor([[0, -1, 0, 0], [0, 0, -1, 0], [1, 0, 0, 0], [0, 0, 0, 1]], dtype=torch.float64)
    mats = []
    for k in range(cfg.num_cams):
        a = k * 2 * math.pi / cfg.num_cams
        body_from_ego = torch.eye(4, dtype=torch.float64)
        body_from_ego[:2, :2] = torch.tensor([[math.cos(a), math.sin(a)], [-math.sin(a), math.cos(a)]])
        body_from_ego[2, 3] = -1.5
        mats.append(intr @ cam_from_body @ body_from_ego)
    return torch.stack(mats).float()[None].expand(batch, -1, -1, -1).clone()


def synthetic_batch(cfg: ModelConfig, batch: int = 1, t_s: float = 0.0, first: bool = True, seed: int = 0,
                    ego_from_prev: torch.Tensor | None = None) -> dict[str, torch.Tensor]:
    """A batch dict with the loader's keys: random normalised images, the rig, command 'straight', a target
    point 20 m ahead, ``timestamp_ns`` ``t_s`` and the temporal context."""
    g = torch.Generator().manual_seed(seed)
    h, w = cfg.image_hw
    command = torch.zeros(batch, cfg.num_commands)
    command[:, 2] = 1.0
    return {"images": torch.randn(batch, cfg.num_cams, 3, h, w, generator=g), "image_from_ego": camera_rig(cfg, batch),
            "command": command, "target_point": torch.tensor([[20.0, 1.0]]).expand(batch, 2).clone(),
            "timestamp_ns": torch.full((batch,), round(t_s * 1e9), dtype=torch.long),
            "ego_from_prev_ego": (torch.eye(4) if ego_from_prev is None else ego_from_prev)[None].expand(batch, 4, 4)
            .clone(),
            "is_first": torch.full((batch,), first), "dt_s": torch.full((batch,), 0.0 if first else 0.5)}
