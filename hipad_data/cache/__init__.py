"""The clip cache: ``index.parquet`` plus one memory-mapped Arrow IPC file per clip."""

from hipad_data.cache.clip_file import read_clip, read_clip_header
from hipad_data.cache.store import ClipStore, IndexRow

__all__ = ["ClipStore", "IndexRow", "read_clip", "read_clip_header"]
