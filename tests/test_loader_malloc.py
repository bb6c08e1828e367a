"""DataLoader workers keep freed image buffers in the heap (``loader.malloc_tuning``): measured by the minor page
faults of an allocate / free loop of image-size buffers in a fresh process, with and without the tuning."""

from __future__ import annotations

import os
import platform
import subprocess
import sys
from pathlib import Path

import pytest
from loader_fixtures import nuscenes_with_images

from hipad_data.cache import ClipStore
from hipad_data.loader import LoaderConfig

pytestmark = pytest.mark.skipif(platform.libc_ver()[0] != "glibc", reason="glibc's mallopt")

_LOOP = """
import sys
import numpy as np
from hipad_data.loader.malloc_tuning import keep_freed_memory
if sys.argv[1] == "tuned":
    assert keep_freed_memory()
def faults():
    return int(open("/proc/self/stat").read().split(")")[1].split()[7])
for _ in range(3):  # the decode, resize and flip buffers of one image, as the loader allocates them
    a = np.ones(800 * 450 * 3, np.uint8); b = np.ones(688 * 387 * 3, np.uint8); c = np.ones(640 * 352 * 3, np.uint8)
    del a, b, c
before = faults()
for _ in range(50):
    a = np.ones(800 * 450 * 3, np.uint8); b = np.ones(688 * 387 * 3, np.uint8); c = np.ones(640 * 352 * 3, np.uint8)
    del a, b, c
print(faults() - before)
"""


def _loop_faults(mode: str) -> int:
    out = subprocess.run([sys.executable, "-c", _LOOP, mode], capture_output=True, text=True, check=True)
    return int(out.stdout.strip())


def test_tuned_malloc_keeps_image_buffers_instead_of_faulting_them_back_in() -> None:
    untuned, tuned = _loop_faults("default"), _loop_faults("tuned")
    pages_per_image = (800 * 450 * 3 + 688 * 387 * 3 + 640 * 352 * 3) // 4096
    assert untuned > 50 * pages_per_image // 4  # glibc's defaults give the memory back and fault it in again
    assert tuned < 50  # kept in the heap


torch = pytest.importorskip("torch")
pytest.importorskip("cv2")


def _collate_reporting_tuning(samples: list[dict[str, object]]) -> object:
    from hipad_data.loader.collate import collate

    batch = collate(samples)
    batch["tuned"] = torch.tensor(os.environ.get("HIPAD_TEST_TUNED") == str(os.getpid()))
    return batch


def _mark_tuned() -> bool:
    os.environ["HIPAD_TEST_TUNED"] = str(os.getpid())
    return True


@pytest.mark.parametrize("enabled", [True, False])
def test_each_worker_tunes_malloc_unless_disabled(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                                  enabled: bool) -> None:
    from torch.utils.data import DataLoader

    from hipad_data.loader import malloc_tuning
    from hipad_data.loader.dataset import ClipDataset

    root, store = nuscenes_with_images(tmp_path, n_scenes=1, samples=2, seed=2)
    assert isinstance(store, ClipStore)
    monkeypatch.setattr(malloc_tuning, "keep_freed_memory", _mark_tuned)  # forked workers inherit the patch
    monkeypatch.delenv("HIPAD_TEST_TUNED", raising=False)
    ds = ClipDataset(store.root, config=LoaderConfig(image_root=str(root), worker_malloc_tuning=enabled))
    got = [bool(b["tuned"]) for b in DataLoader(ds, batch_size=1, collate_fn=_collate_reporting_tuning,
                                                num_workers=2, multiprocessing_context="fork")]
    assert got == [enabled] * len(ds)
    assert "HIPAD_TEST_TUNED" not in os.environ  # never in the main process
