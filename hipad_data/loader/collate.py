"""``collate``: a batch of sample dicts -> one dict; fixed-shape arrays stacked into tensors, per-sample
variable-length fields (boxes, map vectors, ...) and strings kept as lists (needs torch)."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import torch

#: Fields whose first axis differs between samples (N boxes, K map vectors): always lists of tensors.
VARIABLE_KEYS = frozenset({"gt_boxes", "gt_labels", "gt_track_ids", "gt_agent_future", "gt_agent_future_valid",
                           "gt_map_points", "gt_map_labels"})


def collate(samples: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """B samples -> {key: (B, ...) tensor} for numeric fields of one shape, {key: [B tensors]} for
    ``VARIABLE_KEYS`` and fields whose shapes differ, {key: [B values]} for strings; a key some samples lack
    (``target_point`` outside Bench2Drive) is a list with None for them."""
    keys: list[str] = []
    for s in samples:
        keys.extend(k for k in s if k not in keys)
    out: dict[str, Any] = {}
    for key in keys:
        values = [s.get(key) for s in samples]
        if any(v is None for v in values) or any(isinstance(v, str) for v in values):
            out[key] = [torch.from_numpy(np.asarray(v)) if isinstance(v, np.ndarray) else v for v in values]
            continue
        tensors = [torch.as_tensor(np.asarray(v)) for v in values]
        if key in VARIABLE_KEYS or len({t.shape for t in tensors}) > 1:
            out[key] = tensors
        else:
            out[key] = torch.stack(tensors)
    return out
