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
from hipad_data.loader.image_blocks import FREE, BlockPool, SentBlock, current_pool, received_images  # noqa: E402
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
        assert g["images"].numel() == 2 * 6 * 3 * 352 * 640


def test_a_block_is_reused_only_after_every_tensor_of_its_batch_is_gone() -> None:
    pool = BlockPool(limit=2)
    shape = (2, 6, 3, 4, 5)
    a = pool.take(shape, torch.uint8)
    a.fill_(7)
    sent = _roundtrip(SentBlock(pool.block_of(a)))  # type: ignore[arg-type]
    got = received_images(sent)  # type: ignore[arg-type]
    del sent
    assert got.shape == shape and got.dtype == torch.uint8 and int(got.sum()) == 7 * a.numel()
    assert got.data_ptr() == a.data_ptr()  # the same memory (one process here: the same mapping)
    row = got[1]  # a view keeps the batch alive
    arr = row.numpy()  # and so does an array over it
    del got, row
    b = pool.take(shape, torch.uint8)
    assert b.data_ptr() != a.data_ptr()  # a's block is still in use: a second block
    del arr
    c = pool.take(shape, torch.uint8)
    assert c.data_ptr() == a.data_ptr()  # released by the last array: reused
    d = pool.take(shape, torch.uint8)  # both pooled blocks busy, the limit reached: a fresh one
    assert d.data_ptr() not in (a.data_ptr(), b.data_ptr()) and pool.fresh == 1 and len(pool) == 2
    assert pool.take((1, 6, 3, 4, 5), torch.uint8).shape == (1, 6, 3, 4, 5)  # another shape, its own blocks
    f = pool.take((2, 3), torch.float32)
    assert f.dtype == torch.float32 and f.shape == (2, 3)
    pool.give_back(b)  # a batch that failed before it was sent
    assert pool.block_of(b) is not None and int(pool.block_of(b).raw[-64]) == FREE  # type: ignore[union-attr]


def _collate_with_pool_stats(samples: list[dict[str, object]]) -> Batch:
    batch = collate(samples)  # in the worker
    pool = current_pool()
    batch["pool_blocks"] = torch.tensor(len(pool) if pool is not None else -1)
    batch["pool_fresh"] = torch.tensor(pool.fresh if pool is not None else -1)
    return batch


def test_workers_recycle_image_blocks_and_never_overwrite_a_held_batch(nus: tuple[Path, ClipStore]) -> None:
    root, store = nus
    # 3 blocks: while the loop still holds batch i (its variable is rebound only after next() returns), batch i + 1
    # arrives and the worker already takes a block for i + 2 (DataLoader sends that index on receiving i + 1)
    ds = ClipDataset(store.root, config=LoaderConfig(image_root=str(root), train=True, flip=True, seed=6,
                                                     image_blocks=3))
    sampler = TemporalBatchSampler(ds, batch_size=1, seed=2)
    loader = DataLoader(ds, batch_sampler=sampler, collate_fn=_collate_with_pool_stats, num_workers=1,
                        persistent_workers=True, prefetch_factor=1)
    expected = {}
    for epoch in (1, 2, 3):
        sampler.set_epoch(epoch)
        expected[epoch] = [collate([ds[i] for i in b])["images"].numpy() for b in sampler]
    sampler.set_epoch(1)
    dropped = [(int(b["pool_blocks"]), int(b["pool_fresh"]), b["images"].numpy().copy()) for b in loader]
    # each batch dropped after the next arrived: the worker cycles through its three blocks, never a fresh one
    assert max(n for n, _, _ in dropped) <= 3 and dropped[-1][1] == 0
    for (_, _, got), exp in zip(dropped, expected[1], strict=True):
        np.testing.assert_array_equal(got, exp)
    sampler.set_epoch(2)
    held = list(loader)  # every batch kept: the blocks run out, fresh ones are taken, nothing is overwritten
    assert int(held[-1]["pool_blocks"]) == 3 and int(held[-1]["pool_fresh"]) == len(held) - 3
    for b, exp in zip(held, expected[2], strict=True):
        np.testing.assert_array_equal(b["images"].numpy(), exp)
    del held, b
    sampler.set_epoch(3)
    again = [(int(b["pool_fresh"]), b["images"].numpy().copy()) for b in loader]
    fresh_before = again[0][0]
    assert again[-1][0] == fresh_before  # the released blocks are used again: no more fresh ones
    for (_, got), exp in zip(again, expected[3], strict=True):
        np.testing.assert_array_equal(got, exp)
