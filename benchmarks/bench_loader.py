"""Benchmark: the training loader against its floor and the naive pipeline, sample assembly, clip open, memory.

    python benchmarks/bench_loader.py [--scenes 2] [--samples 10] [--epochs 2] [--memory-samples 10000]

Synthesises a nuScenes set with rendered 1600 x 900 JPEGs (6 cameras) into a temporary folder, converts it, then
measures in the same run, each with 2 worker processes, images / s:
  (a) the decode floor: the same JPEGs decoded with the same reduced decode (``cv2.IMREAD_REDUCED_COLOR_2``,
      what the loader uses for resize factors <= 0.5) and nothing else, in 2 processes;
  (b) the naive pipeline (mmdet3d's): full-size decode, ``cv2.resize`` to int(W r) x int(H r), crop to 640 x 352;
  (c) the loader: ``ClipDataset`` (train augmentation: resize [0.40, 0.47], crop 640 x 352, flip) through
      ``DataLoader(num_workers=2, persistent_workers=True)`` with ``TemporalBatchSampler`` and ``collate``,
      then the same with ``image_blocks=0`` (a fresh shared-memory block per batch, as before recycling).
and prints loader / floor (goal >= 0.80) and loader / naive (goal >= 1.5). Then: sample assembly without images
(ms per sample, wall and CPU; goal < 2 ms), opening a clip for random access (``ClipStore.open``) against a bare
``pyarrow.ipc`` memory-mapped open of the same file (+ ``get_batch(0)``) and the validated full read (goal
<= 200 us), the time to the first array both ways, and the RSS of each worker over ``--memory-samples``
samples (no images; goal: flat).
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from multiprocessing import get_context
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")
import cv2
import numpy as np
import pyarrow as pa

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "tests"))

from hipad_data.cache import ClipStore  # noqa: E402
from hipad_data.loader import LoaderConfig, build_sample, compute_clip_gt  # noqa: E402

cv2.setNumThreads(1)
FINAL_W, FINAL_H = 640, 352


def _floor(paths: list[str]) -> int:
    cv2.setNumThreads(1)
    for p in paths:
        img = cv2.imdecode(np.fromfile(p, np.uint8), cv2.IMREAD_REDUCED_COLOR_2)
        assert img is not None
    return len(paths)


def _naive(args: tuple[list[str], int]) -> int:
    paths, seed = args
    cv2.setNumThreads(1)
    rng = np.random.default_rng(seed)
    for p in paths:
        img = cv2.imdecode(np.fromfile(p, np.uint8), cv2.IMREAD_COLOR)
        r = rng.uniform(0.40, 0.47)
        w, h = int(img.shape[1] * r), int(img.shape[0] * r)
        img = cv2.resize(img, (w, h))
        x0 = int(rng.uniform(0, max(0, w - FINAL_W)))
        out = np.ascontiguousarray(img[h - FINAL_H:h, x0:x0 + FINAL_W])
        assert out.shape == (FINAL_H, FINAL_W, 3)
    return len(paths)


def _proc_cpu_s(pid: int) -> float:
    """User + system CPU seconds of process ``pid`` so far (Linux /proc)."""
    fields = Path(f"/proc/{pid}/stat").read_text().rpartition(")")[2].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _in_two_processes(fn: object, chunks: list[object], reps: int) -> tuple[float, float]:
    """Images / s of ``fn`` over ``chunks`` in a pool of 2 (started and warmed before the clock), and the pool's
    CPU ms per image (robust to a shared machine)."""
    with get_context("fork").Pool(2) as pool:
        pool.map(fn, chunks[:2])  # type: ignore[arg-type]  # warm-up: page cache, imports
        pids = [p.pid for p in pool._pool]  # type: ignore[attr-defined]
        cpu = sum(_proc_cpu_s(p) for p in pids)
        t = time.perf_counter()
        n = sum(sum(pool.map(fn, chunks)) for _ in range(reps))  # type: ignore[arg-type]
        rate = n / (time.perf_counter() - t)
        return rate, (sum(_proc_cpu_s(p) for p in pids) - cpu) / n * 1e3


def _loader_rate(cache: Path, data: Path, epochs: int, image_blocks: int = 8) -> tuple[float, int, float]:
    """Images / s through the DataLoader, the image count, and the CPU ms per image of the workers and the main
    process together."""
    from torch.utils.data import DataLoader

    from hipad_data.loader.collate import collate
    from hipad_data.loader.dataset import ClipDataset
    from hipad_data.loader.sampler import TemporalBatchSampler

    ds = ClipDataset(cache, config=LoaderConfig(image_root=str(data), train=True, flip=True,
                                                image_blocks=image_blocks))
    sampler = TemporalBatchSampler(ds, batch_size=2, seed=0)
    loader = DataLoader(ds, batch_sampler=sampler, collate_fn=collate, num_workers=2, persistent_workers=True,
                        prefetch_factor=4)
    sampler.set_epoch(0)
    for _ in loader:  # warm-up epoch: worker start, clip and GT caches, page cache
        pass
    pids = [w.pid for w in loader._iterator._workers]  # type: ignore[union-attr]
    cpu = sum(_proc_cpu_s(p) for p in pids) + time.process_time()
    n, t = 0, time.perf_counter()
    for epoch in range(1, epochs + 1):
        sampler.set_epoch(epoch)
        for batch in loader:
            n += int(batch["images"].shape[0] * batch["images"].shape[1])
    rate = n / (time.perf_counter() - t)
    return rate, n, (sum(_proc_cpu_s(p) for p in pids) + time.process_time() - cpu) / n * 1e3


def _cpu_per_image(store: ClipStore, data: Path, paths: list[str]) -> tuple[float, float, float]:
    """CPU ms per image in this one process (robust to a shared machine): reduced decode only, the loader's
    build_sample with images (train augmentation), and full decode + cv2.resize + crop."""
    cv2.setNumThreads(1)
    clips = [store.open(c) for c in store.clip_ids()]
    gts = [compute_clip_gt(c) for c in clips]
    cfg = LoaderConfig(image_root=str(data), train=True, flip=True)
    jobs = [(c, g, k) for c, g in zip(clips, gts, strict=True) for k in range(c.n_frames)]
    build_sample(jobs[0][0], 0, jobs[0][1], cfg)
    t = time.process_time()
    _floor(paths)
    floor = (time.process_time() - t) / len(paths)
    t = time.process_time()
    for c, g, k in jobs:
        build_sample(c, k, g, cfg, sample_key=k)
    ours = (time.process_time() - t) / (6 * len(jobs))
    t = time.process_time()
    _naive((paths, 0))
    naive = (time.process_time() - t) / len(paths)
    return floor * 1e3, ours * 1e3, naive * 1e3


def _assembly(store: ClipStore, reps: int) -> tuple[float, float]:
    cfg = LoaderConfig(load_images=False, train=True, flip=True)
    clips = [store.open(c) for c in store.clip_ids()]
    gts = [compute_clip_gt(c) for c in clips]
    jobs = [(c, g, k) for c, g in zip(clips, gts, strict=True) for k in range(c.n_frames)]
    for c, g, k in jobs[:5]:
        build_sample(c, k, g, cfg)
    t, cpu = time.perf_counter(), time.process_time()
    for _ in range(reps):
        for c, g, k in jobs:
            build_sample(c, k, g, cfg, prev_frame_index=k - 1 if k else None)
    n = reps * len(jobs)
    return (time.perf_counter() - t) / n * 1e3, (time.process_time() - cpu) / n * 1e3


def _open_times(store: ClipStore, reps: int) -> tuple[float, float, float, float, float, float, float]:
    """Median us: ClipStore.open; bare pyarrow open + get_batch(0) (``MemoryMappedFile``); the validated full read
    (mean); the time to the first array (open + the keyframe timestamps) ours vs bare (open + get_batch + that
    column to numpy); and both bare timings with the reader over the mapped buffer, as ``ClipStore.open`` reads."""
    paths = {c: str(store.root / store.rows()[c].file) for c in store.clip_ids()}
    ids = list(paths)
    rng = np.random.default_rng(0)
    ours, bare, ours_first, bare_first, bare_buf, bare_buf_first = [], [], [], [], [], []
    for _ in range(reps):
        for cid in rng.permutation(ids):
            t = time.perf_counter()
            pa.ipc.open_file(pa.memory_map(paths[cid])).get_batch(0)
            bare.append(time.perf_counter() - t)
            t = time.perf_counter()
            pa.ipc.open_file(pa.memory_map(paths[cid]).read_buffer()).get_batch(0)
            bare_buf.append(time.perf_counter() - t)
            t = time.perf_counter()
            batch = pa.ipc.open_file(pa.memory_map(paths[cid]).read_buffer()).get_batch(0)
            batch.column(batch.schema.get_field_index("keyframes.timestamp_ns")).flatten().to_numpy()
            bare_buf_first.append(time.perf_counter() - t)
            t = time.perf_counter()
            store.open(str(cid))
            ours.append(time.perf_counter() - t)
            t = time.perf_counter()
            batch = pa.ipc.open_file(pa.memory_map(paths[cid])).get_batch(0)
            batch.column(batch.schema.get_field_index("keyframes.timestamp_ns")).flatten().to_numpy()
            bare_first.append(time.perf_counter() - t)
            t = time.perf_counter()
            _ = store.open(str(cid)).keyframes.timestamp_ns
            ours_first.append(time.perf_counter() - t)
    t = time.perf_counter()
    for cid in ids:
        store.read(cid, validate=True)
    full = (time.perf_counter() - t) / len(ids)
    med = [float(np.median(x)) * 1e6 for x in (ours, bare, ours_first, bare_first, bare_buf, bare_buf_first)]
    return med[0], med[1], full * 1e6, med[2], med[3], med[4], med[5]


def _rss_kb(pid: int) -> int:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1])
    return 0


def _memory(cache: Path, n_samples: int) -> list[tuple[int, list[int]]]:
    """Worker RSS (kB) every ~n/10 samples, without images."""
    import torch.multiprocessing  # noqa: F401
    from torch.utils.data import DataLoader

    from hipad_data.loader.collate import collate
    from hipad_data.loader.dataset import ClipDataset
    from hipad_data.loader.sampler import TemporalBatchSampler

    ds = ClipDataset(cache, config=LoaderConfig(load_images=False, train=True, clip_cache_size=2))
    sampler = TemporalBatchSampler(ds, batch_size=4, seed=0)
    loader = DataLoader(ds, batch_sampler=sampler, collate_fn=collate, num_workers=2, persistent_workers=True)
    seen, out, epoch = 0, [], 0
    it = iter(loader)
    step = max(1, n_samples // 10)
    next_report = 0
    while seen < n_samples:
        try:
            batch = next(it)
        except StopIteration:
            epoch += 1
            sampler.set_epoch(epoch)
            it = iter(loader)
            continue
        seen += len(batch["clip_id"])
        if seen >= next_report:
            pids = [w.pid for w in getattr(it, "_workers", [])]
            out.append((seen, [_rss_kb(p) for p in pids if p]))
            next_report += step
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scenes", type=int, default=2)
    ap.add_argument("--samples", type=int, default=10)
    ap.add_argument("--epochs", type=int, default=2)
    ap.add_argument("--memory-samples", type=int, default=10_000)
    ap.add_argument("--work", type=Path, default=None, help="keep the synthetic data here (default: a temp dir)")
    ap.add_argument("--no-images", action="store_true", help="skip the image throughput runs (a, b, c)")
    args = ap.parse_args()
    from loader_fixtures import nuscenes_with_images

    work = args.work or Path(tempfile.mkdtemp(prefix="bench-loader-"))
    if (work / "cache" / "index.parquet").exists():
        data, store = work / "data", ClipStore(work / "cache")
    else:
        t = time.perf_counter()
        data, store = nuscenes_with_images(work, n_scenes=args.scenes, samples=args.samples, seed=1)
        print(f"synthesised {args.scenes} scenes x {args.samples} samples x 6 cameras in "
              f"{time.perf_counter() - t:.1f} s")
    paths = sorted(str(p) for p in (data / "samples").rglob("*.jpg"))
    chunks = [paths[i::8] for i in range(8)]
    print(f"{len(paths)} JPEGs 1600 x 900 -> 640 x 352, 2 worker processes, cpu count {os.cpu_count()}, "
          f"load average {os.getloadavg()[0]:.1f}")
    if not args.no_images:
        _image_runs(store, data, paths, chunks, args.epochs)
    _rest(store, args.memory_samples)


def _image_runs(store: ClipStore, data: Path, paths: list[str], chunks: list[list[str]], epochs: int) -> None:
    """(a) the floor, (b) the naive pipeline, (c) the loader; the CPU time per image in one process."""
    floor, floor_cpu = _in_two_processes(_floor, chunks, epochs)
    naive, naive_cpu = _in_two_processes(_naive, [(c, i) for i, c in enumerate(chunks)], epochs)
    rate, n, rate_cpu = _loader_rate(store.root, data, epochs)
    rate0, _, rate0_cpu = _loader_rate(store.root, data, epochs, image_blocks=0)
    floor2, floor2_cpu = _in_two_processes(_floor, chunks, epochs)  # again after the loader (shared machine)
    floor, floor_cpu = max(floor, floor2), min(floor_cpu, floor2_cpu)
    print(f"(a) decode floor (IMREAD_REDUCED_COLOR_2)   {floor:8.1f} images/s")
    print(f"(b) naive (full decode + cv2.resize + crop)  {naive:8.1f} images/s")
    print(f"(c) loader (ClipDataset + DataLoader)         {rate:8.1f} images/s  ({n} images)")
    print(f"    the same without recycled image blocks    {rate0:8.1f} images/s  (image_blocks=0: ratio "
          f"{rate / rate0:.2f})")
    print(f"loader / floor = {rate / floor:.2f}  (goal >= 0.80)")
    print(f"loader / naive = {rate / naive:.2f}  (goal >= 1.5)")
    print(f"CPU ms per image in those runs (all processes): floor {floor_cpu:.2f}, naive {naive_cpu:.2f}, loader "
          f"{rate_cpu:.2f} (without recycled blocks {rate0_cpu:.2f}): loader / floor = {floor_cpu / rate_cpu:.2f}, "
          f"loader / naive = {naive_cpu / rate_cpu:.2f} (throughput ratios on an idle machine)")
    f_ms, o_ms, n_ms = _cpu_per_image(store, data, paths)
    print(f"one process, CPU time per image: decode floor {f_ms:.2f} ms, loader {o_ms:.2f} ms, naive {n_ms:.2f} ms: "
          f"loader / floor = {f_ms / o_ms:.2f}, loader / naive = {n_ms / o_ms:.2f} (throughput ratios)")


def _rest(store: ClipStore, memory_samples: int) -> None:
    """Sample assembly, clip open, worker memory."""
    wall, cpu = _assembly(store, reps=5)
    print(f"sample assembly without images: {wall:.3f} ms wall, {cpu:.3f} ms CPU per sample (goal < 2 ms)")
    ours, bare, full, ours_first, bare_first, bare_buf, bare_buf_first = _open_times(store, reps=50)
    print(f"clip open: ClipStore.open {ours:.0f} us (the record batch is read at the first array; goal <= 200 us), "
          f"bare pyarrow.ipc open + get_batch {bare:.0f} us over the MemoryMappedFile (ratio {ours / bare:.2f}), "
          f"{bare_buf:.0f} us over the mapped buffer (ratio {ours / bare_buf:.2f}); validated full read "
          f"{full:.0f} us (medians over {50 * len(store.clip_ids())} opens)")
    print(f"open + first array (keyframe timestamps): ours {ours_first:.0f} us, bare pyarrow {bare_first:.0f} us "
          f"over the MemoryMappedFile (ratio {ours_first / bare_first:.2f}), {bare_buf_first:.0f} us over the mapped "
          f"buffer (ratio {ours_first / bare_buf_first:.2f})")
    if memory_samples:
        rows = _memory(store.root, memory_samples)
        for seen, rss in rows:
            print(f"  after {seen:6d} samples: worker RSS {', '.join(f'{r / 1024:.1f}' for r in rss)} MiB")
        first, last = rows[1][1], rows[-1][1]  # rows[0] is taken before the workers warmed up
        growth = max(b - a for a, b in zip(first, last, strict=False)) / 1024 if first and last else float("nan")
        print(f"worker RSS growth from {rows[1][0]} to {rows[-1][0]} samples: {growth:+.1f} MiB (goal: flat)")


if __name__ == "__main__":
    main()
