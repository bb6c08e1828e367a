"""ClipDataset, TemporalBatchSampler and collate (torch): temporal order per slot, Bench2Drive's 5 interleaved
2 Hz sequences, DataLoader with 2 persistent workers, and every bad-input case."""

from __future__ import annotations

import itertools
import shutil
from pathlib import Path

import numpy as np
import pytest
from loader_fixtures import bench2drive_cache, nuscenes_with_images

from hipad_data.cache import ClipStore
from hipad_data.errors import HipadInputError
from hipad_data.gt import GTConfig, generate_gt
from hipad_data.loader import LoaderConfig, build_sample

torch = pytest.importorskip("torch")
pytest.importorskip("cv2")

from torch.utils.data import DataLoader  # noqa: E402

from hipad_data.loader.collate import collate  # noqa: E402
from hipad_data.loader.dataset import ClipDataset  # noqa: E402
from hipad_data.loader.sampler import TemporalBatchSampler  # noqa: E402


@pytest.fixture(scope="module")
def nus(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, ClipStore]:
    return nuscenes_with_images(tmp_path_factory.mktemp("ds-nus"), n_scenes=3, samples=6, seed=9)


@pytest.fixture(scope="module")
def b2d(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, ClipStore]:
    return bench2drive_cache(tmp_path_factory.mktemp("ds-b2d"))


def _check_slots(ds: ClipDataset, batches: list[list[tuple[int, int]]]) -> None:
    """Each slot's consecutive samples are consecutive within one sequence, or the second starts a sequence."""
    starts = {int(s[0]) for s in ds.sequences}
    for slot in range(len(batches[0])):
        idx = [b[slot][0] for b in batches]
        for a, b in itertools.pairwise(idx):
            same_seq = ds.sample_sequence[a] == ds.sample_sequence[b] and b == a + 1
            assert same_seq or b in starts, (slot, a, b)


def test_nuscenes_one_sequence_per_clip(nus: tuple[Path, ClipStore]) -> None:
    root, store = nus
    ds = ClipDataset(store.root, config=LoaderConfig(image_root=str(root), load_images=False))
    assert len(ds) == sum(store.rows()[c].n_frames for c in store.clip_ids())
    assert len(ds.sequences) == len(store.clip_ids())
    sampler = TemporalBatchSampler(ds, batch_size=2, seed=1)
    batches = list(sampler)
    assert len(batches) == len(sampler) and all(len(b) == 2 for b in batches)
    _check_slots(ds, batches)
    for b in batches[:6]:
        for idx, _ in b:
            s = ds[idx]
            assert bool(s["is_first"]) == (ds.sample_prev[idx] < 0) == (int(s["frame_index"]) == 0)
    # every sample is visited at least once per epoch; shuffling depends on the epoch
    seen = {i for b in batches for i, _ in b}
    assert seen == set(range(len(ds)))
    sampler.set_epoch(1)
    assert [b for b in sampler] != batches or len(ds.sequences) < 3


def test_bench2drive_five_interleaved_sequences(b2d: tuple[Path, ClipStore]) -> None:
    _, store = b2d
    ds = ClipDataset(store.root, config=LoaderConfig(load_images=False, n_commands=6))
    assert len(ds.sequences) == 5 * len(store.clip_ids())
    batches = list(TemporalBatchSampler(ds, batch_size=3, seed=0))
    _check_slots(ds, batches)
    for b in batches[:8]:
        for idx, epoch in b:
            s = ds[(idx, epoch)]
            if not s["is_first"]:
                assert float(s["dt_s"]) == pytest.approx(0.5, abs=1e-9)
            else:
                assert int(s["frame_index"]) < 5
            assert s["command"].shape == (6,) and s["command"].sum() == 1
            assert s["target_point"].shape == (2,)
    # the 2 Hz sequences of one clip: frames g, g + 5, ...
    seq = ds.sequences[1]
    np.testing.assert_array_equal(ds.sample_frame[seq][:3], [1, 6, 11])


def test_sampler_splits_and_distributes(b2d: tuple[Path, ClipStore]) -> None:
    _, store = b2d
    ds = ClipDataset(store.root, config=LoaderConfig(load_images=False, max_sequence_len=3))
    assert max(len(s) for s in ds.sequences) == 3
    a = list(TemporalBatchSampler(ds, batch_size=2, seed=5, num_replicas=2, rank=0))
    b = list(TemporalBatchSampler(ds, batch_size=2, seed=5, num_replicas=2, rank=1))
    assert len(a) == len(b)
    _check_slots(ds, a)
    _check_slots(ds, b)
    first = {i for batch in a[:1] for i, _ in batch} | {i for batch in b[:1] for i, _ in batch}
    assert len(first) == 4  # four different sequence starts


def test_dataloader_two_persistent_workers(nus: tuple[Path, ClipStore]) -> None:
    root, store = nus
    ds = ClipDataset(store.root, config=LoaderConfig(image_root=str(root), train=True, flip=True, seed=2))
    sampler = TemporalBatchSampler(ds, batch_size=2, seed=0)
    loader = DataLoader(ds, batch_sampler=sampler, collate_fn=collate, num_workers=2, persistent_workers=True)
    got = []
    for epoch in range(2):
        sampler.set_epoch(epoch)
        for batch in loader:
            got.append(batch)
    assert len(got) == 2 * len(sampler)
    batch = got[0]
    assert batch["images"].shape == (2, 6, 3, 352, 640) and batch["images"].dtype == torch.uint8
    assert batch["image_from_ego"].shape == (2, 6, 4, 4) and batch["image_from_ego"].dtype == torch.float64
    assert isinstance(batch["gt_boxes"], list) and batch["gt_boxes"][0].shape[1] == 9
    assert isinstance(batch["clip_id"], list) and batch["is_first"].shape == (2,)
    # deterministic: the same (index, epoch) gives the same sample in the main process
    sampler.set_epoch(0)
    idx = next(iter(sampler))[0]
    again = ds[idx]
    first = next(iter(DataLoader(ds, batch_sampler=sampler, collate_fn=collate, num_workers=2)))
    np.testing.assert_array_equal(first["images"][0].numpy(), again["images"])


def test_collate_keeps_variable_fields_as_lists() -> None:
    a = {"x": np.zeros((2, 3), np.float32), "gt_boxes": np.zeros((1, 9)), "clip_id": "a"}
    b = {"x": np.ones((2, 3), np.float32), "gt_boxes": np.zeros((4, 9)), "clip_id": "b", "target_point": np.ones(2)}
    out = collate([a, b])
    assert out["x"].shape == (2, 2, 3)
    assert [t.shape[0] for t in out["gt_boxes"]] == [1, 4]
    assert out["clip_id"] == ["a", "b"]
    assert out["target_point"][0] is None and out["target_point"][1].shape == (2,)


@pytest.fixture
def broken(nus: tuple[Path, ClipStore], tmp_path: Path) -> tuple[Path, ClipStore]:
    root, store = nus
    data = tmp_path / "data"
    shutil.copytree(root, data)
    return data, store


def test_missing_image_names_clip_frame_camera_path(broken: tuple[Path, ClipStore]) -> None:
    data, store = broken
    clip = store.read(store.clip_ids()[0])
    rel = str(clip.cameras.image_path[1, 2])
    (data / rel).unlink()
    with pytest.raises(HipadInputError) as e:
        build_sample(clip, 1, None, LoaderConfig(image_root=str(data)))
    msg = str(e.value)
    assert clip.clip_id in msg and "frame 1" in msg and str(clip.cameras.name[2]) in msg and rel in msg
    assert "\n" not in msg


def test_corrupt_image_and_black_mode(broken: tuple[Path, ClipStore]) -> None:
    data, store = broken
    clip = store.read(store.clip_ids()[0])
    (data / str(clip.cameras.image_path[0, 4])).write_bytes(b"\xff\xd8 not a jpeg")
    with pytest.raises(HipadInputError, match="corrupt image"):
        build_sample(clip, 0, None, LoaderConfig(image_root=str(data)))
    from hipad_data.loader import ImageReader

    reader = ImageReader(data)
    s = build_sample(clip, 0, None, LoaderConfig(image_root=str(data), on_missing_image="black"), reader=reader)
    assert reader.missing == 1
    assert (s["images"][4] == 0).all() and s["images"][0].any()


def test_gt_from_another_cache_or_missing_rows(nus: tuple[Path, ClipStore], b2d: tuple[Path, ClipStore],
                                               tmp_path: Path) -> None:
    _, store = nus
    _, other = b2d
    wrong = tmp_path / "other.parquet"
    generate_gt(other.root, wrong, GTConfig(), executor="serial")
    with pytest.raises(HipadInputError, match="another cache"):
        ClipDataset(store.root, gt=wrong, config=LoaderConfig(load_images=False))[0]
    partial = tmp_path / "partial.parquet"
    generate_gt(store.root, partial, GTConfig(), executor="serial", clip_ids=store.clip_ids()[:1])
    ds = ClipDataset(store.root, gt=partial, config=LoaderConfig(load_images=False))
    ds[0]  # the first clip has its rows
    with pytest.raises(HipadInputError, match="no GT rows") as e:
        ds[len(ds) - 1]
    assert store.clip_ids()[-1] in str(e.value)
    lidar = tmp_path / "lidar.parquet"
    generate_gt(store.root, lidar, GTConfig(frame="lidar"), executor="serial")
    with pytest.raises(HipadInputError, match="ego-frame positions"):
        ClipDataset(store.root, gt=lidar)
