"""The training data pipeline: one keyframe -> arrays (numpy, :func:`build_sample`), and, with torch
(``[model]``), :class:`ClipDataset`, :class:`TemporalBatchSampler` and :func:`collate` (``hipad_data.loader.dataset``,
``.sampler``, ``.collate``; imported lazily so that this package works without torch)."""

from hipad_data.loader.augment import BevAug, ImageAug
from hipad_data.loader.config import AugMatrix, LoaderConfig, OnMissingImage
from hipad_data.loader.gt_source import ClipGT, GTFile, compute_clip_gt
from hipad_data.loader.images import ImageReader
from hipad_data.loader.sample import SAMPLE_KEYS, build_sample
from hipad_data.loader.sequences import Sequence, clip_sequences

__all__ = [
    "SAMPLE_KEYS",
    "AugMatrix",
    "BevAug",
    "ClipGT",
    "GTFile",
    "ImageAug",
    "ImageReader",
    "LoaderConfig",
    "OnMissingImage",
    "Sequence",
    "build_sample",
    "clip_sequences",
    "compute_clip_gt",
]
