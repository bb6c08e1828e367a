"""``hipad-data export`` tables have explicit schemas: a cache with no agents, no map, no cameras (or no clips
at all) exports files whose columns and types equal those of a full cache's export, column by column."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest

from hipad_data.cache import ClipStore
from hipad_data.export import SCHEMAS, TABLES, export_table
from hipad_data.testing.clips import make_ego_clip


@pytest.fixture
def ego_only_cache(tmp_path: Path) -> ClipStore:
    """One clip with an ego track and 3 keyframes but no boxes, no map elements and no cameras."""
    t = np.arange(10, dtype=np.int64) * 100_000_000
    clip = make_ego_clip(t, np.stack([np.arange(10.0), np.zeros(10)], axis=1), np.zeros(10), [0, 4, 8])
    store = ClipStore(tmp_path / "ego-only", create=True)
    store.commit([store.write_clip(clip, "ego-only")])
    return ClipStore(tmp_path / "ego-only")


@pytest.fixture
def empty_cache(tmp_path: Path) -> ClipStore:
    ClipStore(tmp_path / "empty", create=True).commit([])
    return ClipStore(tmp_path / "empty")


@pytest.mark.parametrize("table", list(TABLES))
def test_empty_tables_have_the_full_tables_schema(small_cache: ClipStore, ego_only_cache: ClipStore,
                                                  empty_cache: ClipStore, tmp_path: Path, table: str) -> None:
    full = tmp_path / "full.parquet"
    assert export_table(small_cache, table, full) > 0
    full_schema = pq.read_schema(full)
    # ego-only clip: 3 keyframes, 10 ego poses, nothing else
    expected_rows = {"frames": 3, "ego": 10, "agents": 0, "cameras": 0, "map": 0}
    for store, rows in ((ego_only_cache, expected_rows[table]), (empty_cache, 0)):
        out = tmp_path / f"{store.root.name}.parquet"
        assert export_table(store, table, out) == rows
        schema = pq.read_schema(out)
        assert schema.names == full_schema.names
        for name in full_schema.names:
            assert schema.field(name).type == full_schema.field(name).type, name
        assert schema.equals(full_schema)
        assert pq.read_table(out).num_rows == rows
    assert full_schema.equals(SCHEMAS[table])
