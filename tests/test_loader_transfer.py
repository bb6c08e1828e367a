"""Worker -> main process transfer of collated batches (issue 13's loader speed): small tensors travel inline,
images through one shared-memory block written in place by ``ClipDataset.__getitems__``; values, dtypes and
shapes are those of the in-process path."""

from __future__ import annotations

import io
import pickle
from multiprocessing.reduction import ForkingPickler
from pathlib import Path

import numpy as np
import pytest
from loader_fixtures import nuscenes_with_images

from hipad_data.cache import ClipStore
from hipad_data.loader import LoaderConfig

torch = pytest.importorskip("torch")
pytest.importorskip("cv2")

from torch.multiprocessing import reductions  # noqa: E402  (registers the tensor reductions of ForkingPickler)
from torch.utils.data import DataLoader  # noqa: E402

from hipad_data.loader.collate import SHARED_MIN_BYTES, Batch, collate  # noqa: E402
from hipad_data.loader.dataset import ClipDataset  # noqa: E402
from hipad_data.loader.sampler import TemporalBatchSampler  # noqa: E402


@pytest.fixture(scope="module")
def nus(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, ClipStore]:
    return nuscenes_with_images(tmp_path_factory.mktemp("xfer"), n_scenes=2, samples=4, seed=5)


def _roundtrip(obj: object) -> object:
    assert reductions is not None
    buf = io.BytesIO()
    ForkingPickler(buf, pickle.HIGHEST_PROTOCOL).dump(obj)
    return pickle.loads(buf.getvalue())


def _assert_same(a: object, b: object, key: str = "") -> None:
    if isinstance(a, torch.Tensor):
        assert isinstance(b, torch.Tensor) and a.dtype == b.dtype and a.shape == b.shape, key
        np.testing.assert_array_equal(a.numpy(), b.numpy(), err_msg=key)
    elif isinstance(a, list):
        assert isinstance(b, list) and len(a) == len(b), key
        for x, y in zip(a, b, strict=True):
            _assert_same(x, y, key)
    else:
        assert a == b, key


def test_batch_sends_small_tensors_inline_and_large_ones_shared() -> None:
    big = (SHARED_MIN_BYTES // 4 + 1,)
    samples = [{"small": np.arange(6, dtype=np.int16) + i, "flag": np.array([True, False]), "id": f"s{i}",
                "big": np.full(big, float(i), np.float32), "gt_boxes": np.ones((i + 1, 9), np.float32),
                "target_point": None if i == 0 else np.ones(2)} for i in range(2)]
    batch = collate(samples)
    assert isinstance(batch, Batch)
    back = _roundtrip(batch)
    assert isinstance(back, Batch) and list(back) == list(batch)
    for key in batch:
        _assert_same(batch[key], back[key], key)
    assert back["big"].is_shared()  # through shared memory
    assert not back["small"].is_shared() and not back["flag"].is_shared()  # inline, no segment each
    assert not any(t.is_shared() for t in back["gt_boxes"])
    assert back["target_point"][0] is None and not back["target_point"][1].is_shared()


def test_getitems_writes_one_block_and_collate_keeps_it(nus: tuple[Path, ClipStore]) -> None:
    root, store = nus
    ds = ClipDataset(store.root, config=LoaderConfig(image_root=str(root), train=True, flip=True, seed=3))
    idx = [(0, 1), (1, 1), (2, 1)]
    many = ds.__getitems__(idx)
    one = [ds[i] for i in idx]
    for a, b in zip(many, one, strict=True):
        assert set(a) == set(b)
        np.testing.assert_array_equal(a["images"].numpy(), b["images"])
        np.testing.assert_array_equal(a["image_from_ego"], b["image_from_ego"])
    batch = collate(many)
    assert batch["images"].shape == (3, 6, 3, 352, 640)
    assert batch["images"].data_ptr() == many[0]["images"].data_ptr()  # the block itself, not a stacked copy
    np.testing.assert_array_equal(batch["images"].numpy(), collate(one)["images"].numpy())


def test_worker_batches_equal_in_process_batches(nus: tuple[Path, ClipStore]) -> None:
    root, store = nus
    ds = ClipDataset(store.root, config=LoaderConfig(image_root=str(root), train=True, flip=True, seed=4))
    sampler = TemporalBatchSampler(ds, batch_size=2, seed=1)
    sampler.set_epoch(1)
    expected = [collate([ds[i] for i in b]) for b in sampler]
    loader = DataLoader(ds, batch_sampler=sampler, collate_fn=collate, num_workers=2)
    got = list(loader)
    assert len(got) == len(expected)
    for g, e in zip(got, expected, strict=True):
        assert list(g) == list(e)
        for key in e:
            _assert_same(e[key], g[key], key)
        assert g["images"].is_shared()
