from __future__ import annotations

import os
from pathlib import Path

import pytest

from hipad_data.cache import ClipStore
from hipad_data.testing.clips import make_clip


@pytest.fixture
def small_cache(tmp_path: Path) -> ClipStore:
    store = ClipStore(tmp_path / "cache", create=True)
    store.commit([store.write_clip(make_clip(s), f"seed={s}") for s in range(3)])
    return ClipStore(tmp_path / "cache")


def reference_dir() -> Path | None:
    value = os.environ.get("HIPAD_REFERENCE_DIR")
    return Path(value) if value else None
