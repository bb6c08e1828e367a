"""Clip -> cache -> Clip is exact; files are versioned, deterministic, memory-mapped."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hipad_data.cache import ClipStore, read_clip
from hipad_data.cache.clip_file import META_VERSION, clip_to_bytes
from hipad_data.clip import clip_differences
from hipad_data.errors import CacheError
from hipad_data.testing.clips import make_clip


def _roundtrip(tmp_path: Path, clip):  # type: ignore[no-untyped-def]
    store = ClipStore(tmp_path / "c", create=True)
    store.commit([store.write_clip(clip)])
    return ClipStore(tmp_path / "c").read(clip.clip_id)


@pytest.mark.parametrize("kwargs", [{}, {"agents_per_frame": 0}, {"n_cameras": 0}, {"with_map": False},
                                    {"with_lidar": False}, {"n_frames": 1}],
                         ids=["full", "no-agents", "no-cameras", "no-map", "no-lidar", "one-frame"])
def test_roundtrip_exact(tmp_path: Path, kwargs: dict[str, object]) -> None:
    clip = make_clip(7, **kwargs)  # type: ignore[arg-type]
    back = _roundtrip(tmp_path, clip)
    assert clip_differences(clip, back) == []
    assert np.isnan(back.agents.velocity_mps).any() == np.isnan(clip.agents.velocity_mps).any()
    assert back.keyframes.extra.keys() == {"command", "can_speed_mps"}
    assert back.provenance.attributes == {"weather": "clear"}


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 10_000), n_frames=st.integers(1, 12), per_frame=st.integers(0, 6),
       cams=st.integers(0, 3))
def test_roundtrip_property(tmp_path_factory: pytest.TempPathFactory, seed: int, n_frames: int, per_frame: int,
                            cams: int) -> None:
    clip = make_clip(seed, n_frames=n_frames, agents_per_frame=per_frame, n_cameras=cams)
    assert clip_differences(clip, _roundtrip(tmp_path_factory.mktemp("rt"), clip)) == []


def test_roundtrip_detects_a_difference(tmp_path: Path) -> None:
    # The comparison itself must be able to fail: a different clip is not equal.
    back = _roundtrip(tmp_path, make_clip(1))
    assert "agents.center_m" in clip_differences(make_clip(2), back)


def test_bytes_are_deterministic() -> None:
    assert clip_to_bytes(make_clip(3), "f") == clip_to_bytes(make_clip(3), "f")


def test_read_is_zero_copy_memory_mapped(small_cache: ClipStore) -> None:
    clip = small_cache.read(small_cache.clip_ids()[0])
    for arr in (clip.agents.center_m, clip.ego.timestamp_ns, clip.map.points_m):
        assert not arr.flags.writeable  # a view of the mapped file, not a private copy
        with pytest.raises(ValueError):
            arr[...] = 0


def _rewrite_with_version(src: Path, dst: Path, version: bytes) -> None:
    with pa.memory_map(str(src)) as mm:
        reader = pa.ipc.open_file(mm)
        batch = reader.get_batch(0)
        meta = dict(reader.schema.metadata)
    meta[META_VERSION] = version
    batch = batch.replace_schema_metadata(meta)
    with pa.OSFile(str(dst), "wb") as f, pa.ipc.new_file(f, batch.schema) as w:
        w.write_batch(batch)


def test_unknown_clip_schema_version_is_a_clear_error(small_cache: ClipStore, tmp_path: Path) -> None:
    src = small_cache.clip_path(small_cache.clip_ids()[0])
    dst = tmp_path / "future.arrow"
    _rewrite_with_version(src, dst, b"99")
    with pytest.raises(CacheError, match="schema version 99 is not supported") as info:
        read_clip(dst)
    assert str(dst) in str(info.value)


def test_unknown_index_version_is_a_clear_error(small_cache: ClipStore) -> None:
    table = pq.read_table(small_cache.index_path)
    pq.write_table(table.replace_schema_metadata({b"hipad.schema_version": b"7"}), small_cache.index_path)
    with pytest.raises(CacheError, match="index schema version 7"):
        ClipStore(small_cache.root).rows()


def test_index_lists_summary(small_cache: ClipStore) -> None:
    rows = small_cache.rows()
    assert sorted(rows) == ["synthetic-0000", "synthetic-0001", "synthetic-0002"]
    r = rows["synthetic-0001"]
    clip = small_cache.read("synthetic-0001")
    assert (r.n_frames, r.n_agents, r.n_cameras) == (8, 40, 2)
    assert r.t0_ns == clip.keyframes.timestamp_ns[0]
    assert sum(json.loads(r.category_counts).values()) == 40
    assert r.fingerprint == "seed=1"


def test_not_a_cache(tmp_path: Path) -> None:
    with pytest.raises(CacheError, match=r"index\.parquet is missing"):
        ClipStore(tmp_path)


def test_no_pickle_in_the_package() -> None:
    root = Path(__file__).resolve().parents[1] / "hipad_data"
    offenders = [p for p in root.rglob("*.py") if "import pickle" in p.read_text() and "restricted" not in p.name]
    assert offenders == []


def test_schema1_clip_file_asks_to_re_convert(small_cache: ClipStore, tmp_path: Path) -> None:
    """Caches written before the drivable_area / lane / intersection layers (schema 1) are refused in one line."""
    src = small_cache.clip_path(small_cache.clip_ids()[0])
    dst = tmp_path / "old.arrow"
    _rewrite_with_version(src, dst, b"1")
    with pytest.raises(CacheError, match="re-convert the cache with --overwrite") as info:
        read_clip(dst)
    assert "\n" not in str(info.value) and "lane" in str(info.value)
