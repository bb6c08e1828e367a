"""``collate``: a batch of sample dicts -> one dict; fixed-shape arrays stacked into tensors, per-sample
variable-length fields (boxes, map vectors, ...) and strings kept as lists (needs torch).

Transfer from ``DataLoader`` workers. PyTorch sends every tensor of a batch through its own shared-memory segment
(one segment, one file descriptor and one fresh set of page faults per tensor: about 0.5 ms per tensor here, and a
batch has ~40 of them). :class:`Batch` sends small tensors (< :data:`SHARED_MIN_BYTES`) inline with the pickle
instead and only the large ones (the images) through shared memory; inside a worker those are stacked straight
into a shared-memory block, so they are copied once, and that block is recycled once the consumer has dropped the
batch (``loader.image_blocks``). The receiving process gets the same keys, tensors and dtypes (a :class:`Batch`).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import torch
from torch.utils.data import get_worker_info

from hipad_data.loader.image_blocks import SentBlock, current_pool, received_images, shared_empty

__all__ = ["SHARED_MIN_BYTES", "VARIABLE_KEYS", "Batch", "collate", "shared_empty"]

#: Fields whose first axis differs between samples (N boxes, K map vectors): always lists of tensors.
VARIABLE_KEYS = frozenset({"gt_boxes", "gt_labels", "gt_track_ids", "gt_agent_future", "gt_agent_future_valid",
                           "gt_map_points", "gt_map_labels"})
#: Tensors of at least this many bytes travel between processes through shared memory; smaller ones inline.
SHARED_MIN_BYTES = 1 << 18


class Batch(dict[str, Any]):
    """A collated batch: a ``dict`` whose pickling (``DataLoader`` worker -> main process) sends tensors under
    :data:`SHARED_MIN_BYTES` inline as arrays and the others through shared memory."""

    def __reduce__(self) -> tuple[Any, tuple[dict[str, Any]]]:
        return _rebuild_batch, ({k: _pack(v) for k, v in self.items()},)


def _pack(v: Any) -> Any:
    if isinstance(v, torch.Tensor):
        if v.nbytes < SHARED_MIN_BYTES and v.device.type == "cpu":
            return _Inline(v.numpy())
        pool = current_pool()
        block = pool.block_of(v) if pool is not None else None
        return SentBlock(block) if block is not None else v
    if isinstance(v, list):
        return [_pack(x) for x in v]
    return v


class _Inline:
    """A small tensor's array, pickled by value; rebuilt as a tensor."""

    __slots__ = ("array",)

    def __init__(self, array: np.ndarray[Any, Any]) -> None:
        self.array = array


def _unpack(v: Any) -> Any:
    if isinstance(v, _Inline):
        return torch.from_numpy(v.array)
    if isinstance(v, SentBlock):
        return received_images(v)
    if isinstance(v, list):
        return [_unpack(x) for x in v]
    return v


def _rebuild_batch(packed: dict[str, Any]) -> Batch:
    return Batch({k: _unpack(v) for k, v in packed.items()})


def _block(tensors: list[torch.Tensor]) -> torch.Tensor | None:
    """The (B, ...) tensor that ``tensors`` are consecutive rows of (``ClipDataset.__getitems__``'s image
    block), or None."""
    first = tensors[0]
    storage = first.untyped_storage()
    n = len(tensors)
    # the storage may be longer than the rows (a pooled image block's trailer, ``loader.image_blocks``)
    if first.storage_offset() != 0 or storage.nbytes() < first.nbytes * n or not first.is_contiguous():
        return None
    for i, t in enumerate(tensors):
        if (t.untyped_storage().data_ptr() != storage.data_ptr() or t.dtype != first.dtype or t.shape != first.shape
                or not t.is_contiguous() or t.storage_offset() != i * first.numel()):
            return None
    return first.as_strided((n, *first.shape), (first.numel(), *first.stride()), 0)


def _stack(tensors: list[torch.Tensor]) -> torch.Tensor:
    """``torch.stack``, without a copy when ``tensors`` are the rows of one block; in a DataLoader worker, large
    results go straight into shared memory (as ``default_collate`` does), so sending them copies nothing more."""
    block = _block(tensors)
    if block is not None:
        return block
    first = tensors[0]
    if get_worker_info() is None or first.nbytes * len(tensors) < SHARED_MIN_BYTES:
        return torch.stack(tensors)
    return torch.stack(tensors, out=shared_empty((len(tensors), *first.shape), first.dtype))


def collate(samples: Sequence[dict[str, Any]]) -> Batch:
    """B samples -> {key: (B, ...) tensor} for numeric fields of one shape, {key: [B tensors]} for
    ``VARIABLE_KEYS`` and fields whose shapes differ, {key: [B values]} for strings; a key some samples lack
    (``target_point`` outside Bench2Drive) is a list with None for them. Returns a :class:`Batch` (a dict)."""
    keys: list[str] = []
    for s in samples:
        keys.extend(k for k in s if k not in keys)
    out = Batch()
    for key in keys:
        values = [s.get(key) for s in samples]
        if any(v is None for v in values) or any(isinstance(v, str) for v in values):
            out[key] = [torch.from_numpy(np.asarray(v)) if isinstance(v, np.ndarray) else v for v in values]
            continue
        tensors = [v if isinstance(v, torch.Tensor) else torch.as_tensor(np.asarray(v)) for v in values]
        if key in VARIABLE_KEYS or len({t.shape for t in tensors}) > 1:
            out[key] = tensors
        else:
            out[key] = _stack(tensors)
    return out
