"""Multiply-accumulate counting with forward hooks (§14 of the model reference).

Convention B (the paper's 256.9 "GFLOPs"): every convolution and linear layer, including the attention
in-projections (applied with functional ``linear`` inside :class:`MultiheadAttention`, so counted from its inputs'
shapes), without the attention core (QK^T, AV; flash-attention in the official model) and without the deformable
weighted sum (the CUDA kernel). ``attention_core=True`` adds the core (Convention A minus the DFA sum).
BN, ReLU, LN and other element-wise work is not counted.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, cast

import torch
from torch import nn

from hipad_data.model.attention import MultiheadAttention
from hipad_data.model.config import ModelConfig
from hipad_data.model.params import module_row


def count_macs(model: nn.Module, run: Callable[[], Any], attention_core: bool = False) -> dict[str, int]:
    """MACs of ``run()`` (a forward of ``model``), per §13.1 row of the module that did the work.

    Returns row -> MACs (integers). Hooks are removed afterwards, also on error."""
    totals: dict[str, int] = {}
    names = {m: module_row(n + ".x") if n else "" for n, m in model.named_modules()}

    def add(module: nn.Module, macs: int) -> None:
        row = names.get(module, "")
        totals[row] = totals.get(row, 0) + int(macs)

    def conv_hook(m: nn.Module, inp: Any, out: torch.Tensor) -> None:
        m = cast(nn.Conv2d, m)  # registered on Conv2d modules only
        kh, kw = m.kernel_size
        add(m, out.numel() * (m.in_channels // m.groups) * kh * kw)

    def linear_hook(m: nn.Module, inp: Any, out: torch.Tensor) -> None:
        m = cast(nn.Linear, m)  # registered on Linear modules only
        add(m, out.numel() * m.in_features)

    def attn_hook(m: nn.Module, inp: Any, out: torch.Tensor) -> None:
        m = cast(MultiheadAttention, m)  # registered on MultiheadAttention modules only
        q, k, _ = inp
        e = m.embed_dims
        macs = (q.shape[:-1].numel() + 2 * k.shape[:-1].numel()) * e * e
        if attention_core:
            macs += 2 * q.shape[0] * q.shape[1] * k.shape[1] * e
        add(m, macs)

    handles = []
    for m in model.modules():
        if isinstance(m, nn.Conv2d):
            handles.append(m.register_forward_hook(conv_hook))
        elif isinstance(m, nn.Linear):
            handles.append(m.register_forward_hook(linear_hook))
        elif isinstance(m, MultiheadAttention):
            handles.append(m.register_forward_hook(attn_hook))
    try:
        with torch.no_grad():
            run()
    finally:
        for h in handles:
            h.remove()
    return totals


def config_macs(cfg: ModelConfig, attention_core: bool = False) -> dict[str, int]:
    """MACs per §13.1 row of one first-frame inference of ``cfg`` at batch 1 and its input size, counted on the
    ``meta`` device (shapes only: seconds, no memory)."""
    from hipad_data.model.hipad import HipAD

    with torch.device("meta"):
        model = HipAD(cfg).eval()
        h, w = cfg.image_hw
        batch = {"images": torch.zeros(1, cfg.num_cams, 3, h, w), "image_from_ego": torch.zeros(1, cfg.num_cams, 4, 4),
                 "command": torch.zeros(1, cfg.num_commands), "target_point": torch.zeros(1, 2),
                 "timestamp_ns": torch.zeros(1, dtype=torch.long), "ego_from_prev_ego": torch.zeros(1, 4, 4),
                 "is_first": torch.ones(1, dtype=torch.bool)}
        return count_macs(model, lambda: model(batch), attention_core)
