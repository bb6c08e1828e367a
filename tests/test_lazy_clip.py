"""ClipStore.open / read: a lazy, zero-copy, unvalidated clip equal to the validated full read."""

from __future__ import annotations

import dataclasses
import os

import numpy as np
import pyarrow as pa
import pytest

from hipad_data.cache import ClipStore
from hipad_data.cache.lazy_clip import open_clip
from hipad_data.clip import Agents, CameraRig, Clip, clip_differences
from hipad_data.errors import CacheError


def test_open_equals_validated_read(small_cache: ClipStore) -> None:
    for cid in small_cache.clip_ids():
        full = small_cache.read(cid, validate=True)
        lazy = small_cache.open(cid)
        assert isinstance(lazy, Clip) and isinstance(lazy.agents, Agents) and isinstance(lazy.cameras, CameraRig)
        assert clip_differences(full, lazy) == []
        assert lazy.problems() == []
        assert small_cache.read(cid).clip_id == cid  # the default read is the lazy one


def test_lazy_arrays_are_zero_copy_and_cached(small_cache: ClipStore) -> None:
    clip = small_cache.open(small_cache.clip_ids()[0])
    a = clip.agents.center_m
    assert not a.flags.writeable and not a.flags.owndata  # a view of the memory map
    assert clip.agents.center_m is a  # loaded once, then kept
    with pytest.raises(dataclasses.FrozenInstanceError):
        clip.agents.center_m = np.zeros((0, 3))  # type: ignore[misc]
    # dataclasses.replace builds an ordinary, validated part from the lazy one
    moved = dataclasses.replace(clip.agents, center_m=np.asarray(a) + 1.0)
    np.testing.assert_allclose(moved.center_m, a + 1.0)


def _mapped_ranges(path: str) -> list[tuple[int, int]]:
    """Address ranges of this process's memory mappings of ``path`` (Linux /proc/self/maps)."""
    out = []
    with open("/proc/self/maps") as f:
        for line in f:
            parts = line.rstrip("\n").split(maxsplit=5)  # the path (6th field) may hold spaces
            if len(parts) == 6 and parts[5] == path:
                lo, hi = (int(x, 16) for x in parts[0].split("-"))
                out.append((lo, hi))
    return out


@pytest.mark.skipif(not os.path.exists("/proc/self/maps"), reason="needs Linux /proc/self/maps")
def test_lazy_arrays_live_in_the_mapped_file(small_cache: ClipStore) -> None:
    cid = small_cache.clip_ids()[0]
    clip = small_cache.open(cid)
    before = pa.total_allocated_bytes()
    arrays = [clip.agents.center_m, clip.keyframes.timestamp_ns, clip.ego.translation_m]
    assert pa.total_allocated_bytes() == before  # nothing copied into Arrow's memory pool
    ranges = _mapped_ranges(str(small_cache._path_of(cid).resolve()))
    assert ranges, "the clip file is not memory-mapped"
    for a in arrays:
        addr = a.__array_interface__["data"][0]
        assert any(lo <= addr < hi for lo, hi in ranges), "array is not a view of the mapped file"


def test_open_checks_the_file(small_cache: ClipStore, tmp_path) -> None:  # type: ignore[no-untyped-def]
    bad = tmp_path / "x.arrow"
    bad.write_bytes(b"not arrow")
    with pytest.raises(CacheError, match="unreadable clip file"):
        open_clip(bad)
    with pytest.raises(CacheError, match="no clip"):
        small_cache.open("nope")
