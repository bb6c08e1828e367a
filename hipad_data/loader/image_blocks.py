"""Recycled shared-memory image blocks for ``DataLoader`` workers (needs torch).

A fresh shared-memory block costs its page faults: on first touch the kernel finds and zeroes every 4 KiB page
(about 9 ms of CPU for one 8 MiB batch of six 640 x 352 images here, 0.7 ms per image, half of the JPEG decode).
So each worker keeps up to ``LoaderConfig.image_blocks`` blocks and writes a batch into one the main process has
released.

A block is a shared uint8 storage of the images' bytes plus a :data:`TRAILER_BYTES` trailer whose first byte is
the block's state: :data:`BUSY` from the moment a worker takes it, :data:`FREE` once the main process has dropped
every tensor of that batch. The worker sends the whole storage (PyTorch passes its file descriptor, no copy); the
main process hands the consumer a tensor over the same memory whose last reference, wherever it dies (a view, a
``.numpy()``, the pin-memory thread), sets the trailer to :data:`FREE`. A consumer may keep a batch as long as it
likes: the worker never reuses a busy block and, when all of its blocks are busy, falls back to a fresh one.
"""

from __future__ import annotations

import weakref
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch

#: Bytes after the images in each block (the first is the state; the rest keeps the images' end aligned).
TRAILER_BYTES = 64
BUSY, FREE = 0, 1


def shared_empty(shape: tuple[int, ...], dtype: torch.dtype) -> torch.Tensor:
    """An uninitialised tensor in shared memory, allocated there directly (``share_memory_`` would allocate,
    then copy)."""
    storage = torch.empty(0, dtype=dtype)._typed_storage()._new_shared(  # type: ignore[no-untyped-call]
        int(np.prod(shape)), device="cpu")
    return torch.empty(0, dtype=dtype).new(storage).resize_(*shape)


@dataclass
class _Block:
    raw: torch.Tensor  # (nbytes + TRAILER_BYTES,) uint8, shared
    images: torch.Tensor  # the (B, ...) view of its first nbytes

    @property
    def state(self) -> int:
        return int(self.raw[-TRAILER_BYTES])

    def set_state(self, s: int) -> None:
        self.raw[-TRAILER_BYTES] = s


class BlockPool:
    """The blocks of one process (a ``DataLoader`` worker): at most ``limit`` of each (shape, dtype)."""

    def __init__(self, limit: int) -> None:
        """limit: blocks kept per (shape, dtype); 0 keeps none (every :meth:`take` is a fresh block)."""
        self.limit = limit
        self._blocks: dict[tuple[tuple[int, ...], torch.dtype], list[_Block]] = {}
        self._by_ptr: dict[int, _Block] = {}
        self.fresh = 0  # blocks taken outside the pool (all busy, or limit 0)

    def take(self, shape: tuple[int, ...], dtype: torch.dtype) -> torch.Tensor:
        """A (shape) ``dtype`` tensor in shared memory for one batch: a released block of the pool (now busy), a
        new pooled block while there are fewer than ``limit``, else a fresh unpooled one."""
        blocks = self._blocks.setdefault((tuple(shape), dtype), [])
        for b in blocks:
            if b.state == FREE:
                b.set_state(BUSY)
                return b.images
        if len(blocks) >= self.limit:
            self.fresh += 1
            return shared_empty(tuple(shape), dtype)
        nbytes = int(np.prod(shape)) * torch.empty(0, dtype=dtype).element_size()
        raw = shared_empty((nbytes + TRAILER_BYTES,), torch.uint8)
        images = raw[:nbytes].view(dtype).view(*shape)
        block = _Block(raw, images)
        block.set_state(BUSY)
        blocks.append(block)
        self._by_ptr[raw.untyped_storage().data_ptr()] = block
        return images

    def give_back(self, images: torch.Tensor) -> None:
        """Mark the block of ``images`` free again (a batch that failed before it was sent)."""
        block = self._by_ptr.get(images.untyped_storage().data_ptr())
        if block is not None:
            block.set_state(FREE)

    def block_of(self, t: torch.Tensor) -> _Block | None:
        """The pooled block whose images ``t`` is (the whole (B, ...) view), or None."""
        block = self._by_ptr.get(t.untyped_storage().data_ptr()) if t.device.type == "cpu" else None
        if block is None or t.shape != block.images.shape or t.dtype != block.images.dtype \
                or t.storage_offset() != 0 or not t.is_contiguous():
            return None
        return block

    def __len__(self) -> int:
        return sum(len(b) for b in self._blocks.values())


_POOL: BlockPool | None = None


def worker_pool(limit: int) -> BlockPool:
    """This process's :class:`BlockPool` (one per worker; created at first use, after the fork)."""
    global _POOL
    if _POOL is None or _POOL.limit != limit:
        _POOL = BlockPool(limit)
    return _POOL


def current_pool() -> BlockPool | None:
    """This process's pool if it has one (only ``DataLoader`` workers that loaded images do)."""
    return _POOL


class SentBlock:
    """A pooled block on its way to the main process: the whole shared storage (shared by file descriptor, no
    copy) and the images' shape and dtype."""

    __slots__ = ("dtype", "raw", "shape")

    def __init__(self, block: _Block) -> None:
        """block: the worker's pooled block of this batch."""
        self.raw = block.raw
        self.shape = tuple(block.images.shape)
        self.dtype = block.images.dtype


def _release(state: np.ndarray[Any, Any]) -> None:
    state[0] = FREE


def received_images(sent: SentBlock) -> torch.Tensor:
    """The consumer's images tensor of a received block: the same memory, which is marked free for its worker when
    the last tensor or array that uses it dies."""
    arr = sent.raw.numpy()
    nbytes = arr.size - TRAILER_BYTES
    np_dtype = torch.empty(0, dtype=sent.dtype).numpy().dtype
    view = arr[:nbytes].view(np_dtype).reshape(sent.shape)
    # ``torch.from_numpy`` keeps ``view`` alive for as long as any tensor over it lives; the finalizer holds the
    # trailer (and through it the mapping) until then.
    weakref.finalize(view, _release, arr[nbytes:nbytes + 1])
    return torch.from_numpy(view)
