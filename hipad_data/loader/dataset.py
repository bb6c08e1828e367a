"""``ClipDataset``: a map-style ``torch.utils.data.Dataset`` over the keyframes of a clip cache (needs the
``[model]`` extra, torch 2.13).

Samples are numbered sequence after sequence (see ``loader.sequences``), frames in time order inside each, so that
``dataset.sequences[s]`` lists consecutive dataset indices. Each worker process opens clips lazily (memory-mapped,
never before the first ``__getitem__`` in that process) and keeps at most ``config.clip_cache_size`` of them, with
their ground truth; images are read through one :class:`~hipad_data.loader.images.ImageReader` per process.
"""

from __future__ import annotations

import itertools
import os
from collections import OrderedDict
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from hipad_data.cache.clip_file import read_columns
from hipad_data.cache.store import ClipStore
from hipad_data.clip import Clip
from hipad_data.errors import HipadInputError
from hipad_data.loader.config import LoaderConfig
from hipad_data.loader.gt_source import ClipGT, GTFile, compute_clip_gt
from hipad_data.loader.images import ImageReader
from hipad_data.loader.sample import build_sample
from hipad_data.loader.sequences import clip_sequences

try:
    from torch.utils.data import Dataset
except ImportError as e:  # pragma: no cover - depends on the environment
    raise ImportError("hipad_data.loader.dataset needs torch: pip install 'hipad-data[model]'") from e


class ClipDataset(Dataset[dict[str, Any]]):
    """Every keyframe of ``cache`` (optionally of one ``split``) as a sample dict (``loader.sample.SAMPLE_KEYS``).

    cache: a clip cache folder. gt: a ``GT.parquet`` path (with its ``GT.agents.parquet``), checked against each
    clip; None computes the ground truth from the clip (gen-gt array API, default GTConfig). split: keep clips
    whose index ``split`` equals it. config: :class:`LoaderConfig`. ``__getitem__`` takes a dataset index.
    """

    def __init__(self, cache: str | Path, gt: str | Path | None = None, split: str | None = None,
                 config: LoaderConfig | None = None) -> None:
        """Read the index and every clip's keyframe timestamps (not the clips) and build the sequences."""
        self.cache = Path(cache)
        self.config = config if config is not None else LoaderConfig()
        store = ClipStore(self.cache)
        rows = store.rows()
        self.clip_ids = [c for c in store.clip_ids() if split is None or rows[c].split == split]
        if not self.clip_ids:
            raise HipadInputError(f"no clip{'' if split is None else f' of split {split!r}'} in the cache",
                                  file=str(self.cache), field="split")
        self.gt_path = Path(gt) if gt is not None else None
        self._gt_file: GTFile | None = GTFile(self.gt_path) if self.gt_path is not None else None
        clip_of, frame_of, prev_of, seq_of, starts = [], [], [], [], []
        n = 0
        for ci, cid in enumerate(self.clip_ids):
            cols, _ = read_columns(self.cache / rows[cid].file, ["keyframes.timestamp_ns"])
            for seq in clip_sequences(cid, np.asarray(cols["keyframes.timestamp_ns"]), self.config.sequence_group,
                                      self.config.max_sequence_len):
                starts.append(n)
                length = len(seq.frames)
                clip_of.append(np.full(length, ci, np.int64))
                frame_of.append(seq.frames)
                prev_of.append(np.concatenate([[-1], seq.frames[:-1]]))
                seq_of.append(np.full(length, len(starts) - 1, np.int64))
                n += length
        self.sample_clip: NDArray[np.int64] = np.concatenate(clip_of)
        self.sample_frame: NDArray[np.int64] = np.concatenate(frame_of)
        self.sample_prev: NDArray[np.int64] = np.concatenate(prev_of)
        self.sample_sequence: NDArray[np.int64] = np.concatenate(seq_of)
        bounds = [*starts, n]
        #: Dataset indices of each sequence, in time order.
        self.sequences: list[NDArray[np.int64]] = [np.arange(a, b, dtype=np.int64)
                                                   for a, b in itertools.pairwise(bounds)]
        self.epoch = 0
        self._store: ClipStore | None = None
        self._pid = -1
        self._cache: OrderedDict[int, tuple[Clip, ClipGT]] = OrderedDict()
        self._reader: ImageReader | None = None
        self._n_cams: dict[int, int] = {}

    def __len__(self) -> int:
        return len(self.sample_clip)

    def set_epoch(self, epoch: int) -> None:
        """Draw the augmentation of ``epoch`` for bare indices (set it before the workers start; indices from
        :class:`TemporalBatchSampler` carry their epoch themselves)."""
        self.epoch = int(epoch)

    def _worker_state(self) -> tuple[ClipStore, ImageReader]:
        pid = os.getpid()
        if self._pid != pid or self._store is None or self._reader is None:
            # First use in this process (or a fresh worker after fork): nothing opened in the parent is reused.
            self._pid = pid
            # One OpenCV thread per process, the main process included: the workers are the parallelism (as mmcv
            # sets for its workers), and an OpenCV thread pool started in the main process (a sample read there)
            # is inherited broken by the workers that DataLoader forks later, which then hang in cv2.resize.
            from hipad_data._optional import has_module

            if has_module("cv2"):
                import cv2

                cv2.setNumThreads(1)
            from torch.utils.data import get_worker_info

            if self.config.worker_malloc_tuning and get_worker_info() is not None:
                from hipad_data.loader.malloc_tuning import keep_freed_memory

                keep_freed_memory()  # each image's buffers stay in the heap (``loader.malloc_tuning``)
            self._store = ClipStore(self.cache)
            self._cache = OrderedDict()
            self._reader = ImageReader(self.config.image_root)
        return self._store, self._reader

    def clip(self, clip_index: int) -> tuple[Clip, ClipGT]:
        """Clip ``clip_index`` (of ``clip_ids``) and its ground truth, from this process's bounded cache."""
        store, _ = self._worker_state()
        hit = self._cache.get(clip_index)
        if hit is not None:
            self._cache.move_to_end(clip_index)
            return hit
        clip = store.open(self.clip_ids[clip_index])  # lazy, zero-copy; validated when it was written
        cgt = self._gt_file.clip_gt(clip) if self._gt_file is not None else compute_clip_gt(clip)
        self._cache[clip_index] = (clip, cgt)
        while len(self._cache) > self.config.clip_cache_size:
            self._cache.popitem(last=False)
        return clip, cgt

    @property
    def missing_images(self) -> int:
        """Images replaced by black in this process (``on_missing_image = "black"``)."""
        return self._reader.missing if self._reader is not None else 0

    def __getitem__(self, index: int | tuple[int, int]) -> dict[str, Any]:
        """Sample ``index`` (0 <= index < len): :func:`~hipad_data.loader.sample.build_sample` of its keyframe,
        with its sequence's previous sample. ``(index, epoch)`` (what :class:`TemporalBatchSampler` yields, so
        that persistent workers see each epoch) draws that epoch's augmentation; a bare index uses
        :meth:`set_epoch`'s."""
        return self._sample(index)

    def __getitems__(self, indices: list[int | tuple[int, int]]) -> list[dict[str, Any]]:
        """The samples of one batch (what ``DataLoader`` calls with a batch sampler): the same dicts as
        :meth:`__getitem__`, except that ``images`` are torch views of one (B, C, 3, H, W) block, allocated in
        shared memory inside a ``DataLoader`` worker, so that :func:`~hipad_data.loader.collate.collate` hands the
        block on without stacking and the worker sends it without another copy."""
        block = self._image_block(indices)
        if block is None:
            return [self._sample(i) for i in indices]
        try:
            samples = [self._sample(i, block[b].numpy()) for b, i in enumerate(indices)]
        except BaseException:
            from hipad_data.loader.image_blocks import current_pool

            pool = current_pool()
            if pool is not None:  # the batch is never sent: its block is free again
                pool.give_back(block)
            raise
        for b, s in enumerate(samples):
            s["images"] = block[b]
        return samples

    def _image_block(self, indices: list[int | tuple[int, int]]) -> Any:
        """A (B, C, 3, H, W) tensor for the images of ``indices`` (in a worker: shared memory, a recycled block of
        ``loader.image_blocks``), or None when the batch has no images or its clips have different camera
        counts."""
        if not self.config.load_images or not indices:
            return None
        n_cams = {self._camera_count(int(self.sample_clip[self._index(i)[0]])) for i in indices}
        if len(n_cams) != 1:
            return None
        import torch
        from torch.utils.data import get_worker_info

        from hipad_data.loader.image_blocks import worker_pool

        fw, fh = self.config.final_wh
        dtype = torch.float32 if self.config.image_dtype == "float32" else torch.uint8
        shape = (len(indices), n_cams.pop(), 3, fh, fw)
        if get_worker_info() is None:
            return torch.empty(shape, dtype=dtype)
        return worker_pool(self.config.image_blocks).take(shape, dtype)

    def _camera_count(self, clip_index: int) -> int:
        """The camera count of clip ``clip_index`` (opened without its ground truth, remembered per process)."""
        n = self._n_cams.get(clip_index)
        if n is None:
            store, _ = self._worker_state()
            n = self._n_cams[clip_index] = store.open(self.clip_ids[clip_index]).cameras.n_cameras
        return n

    def _index(self, index: int | tuple[int, int]) -> tuple[int, int]:
        i, epoch = (int(index[0]), int(index[1])) if isinstance(index, tuple) else (int(index), self.epoch)
        if not 0 <= i < len(self):
            raise IndexError(f"sample {i} outside [0, {len(self)})")
        return i, epoch

    def _sample(self, index: int | tuple[int, int], images_out: NDArray[Any] | None = None) -> dict[str, Any]:
        i, epoch = self._index(index)
        clip, cgt = self.clip(int(self.sample_clip[i]))
        _, reader = self._worker_state()
        prev = int(self.sample_prev[i])
        return build_sample(clip, int(self.sample_frame[i]), cgt, self.config,
                            prev_frame_index=None if prev < 0 else prev, epoch=epoch, sample_key=i,
                            sequence_key=int(self.sample_sequence[i]), reader=reader, images_out=images_out)

    def __getstate__(self) -> dict[str, Any]:
        # Spawned workers get the index arrays, never open clips or readers.
        state = dict(self.__dict__)
        state.update(_store=None, _pid=-1, _cache=OrderedDict(), _reader=None)
        return state
