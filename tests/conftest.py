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


#: The public reference fixtures beside the checkout (``../shared/fixtures``). When they exist, the published-number
#: tests run under plain ``make test`` / ``pytest`` too, not only under ``.ci/run``; HIPAD_REFERENCE_DIR overrides.
SHARED_FIXTURES = Path(__file__).resolve().parents[1].parent / "shared" / "fixtures"
if "HIPAD_REFERENCE_DIR" not in os.environ and SHARED_FIXTURES.is_dir():
    os.environ["HIPAD_REFERENCE_DIR"] = str(SHARED_FIXTURES)


def reference_dir() -> Path | None:
    value = os.environ.get("HIPAD_REFERENCE_DIR")
    return Path(value) if value else None


@pytest.fixture(scope="session")
def synth_nuscenes(tmp_path_factory: pytest.TempPathFactory):  # type: ignore[no-untyped-def]
    """(dataroot, scene specs) of a small synthetic v1.0-mini dataset: 5 scenes x 20 samples."""
    from hipad_data.testing.nuscenes.generator import SynthConfig, generate

    root = tmp_path_factory.mktemp("nuscenes")
    specs = generate(root, SynthConfig(n_scenes=5, samples_per_scene=20, seed=3, tracks_per_scene=26))
    return root, specs


@pytest.fixture(scope="session")
def nuscenes_cache(synth_nuscenes, tmp_path_factory: pytest.TempPathFactory) -> ClipStore:  # type: ignore[no-untyped-def]
    from hipad_data.converters import nuscenes
    from hipad_data.converters.driver import run_conversion

    root, _ = synth_nuscenes
    out = tmp_path_factory.mktemp("nuscenes-cache")
    run_conversion(nuscenes.convert, nuscenes.list_units(root, "v1.0-mini"), out, executor="serial")
    return ClipStore(out)
