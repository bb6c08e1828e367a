"""Benchmark: the anchors' k-means (hipad_data.model.kmeans) against scipy's ``kmeans2`` (k-means++ seeding, the
same number of Lloyd iterations) on the official sets' sizes, and ``compute_anchors`` against its floor, the loader
pass alone, on a synthetic Bench2Drive cache.

    python benchmarks/bench_anchors.py [--scale 1.0] [--frames 201] [--clips 3]

k-means sets (samples x dims -> clusters, synthetic Gaussian mixtures; ``--scale`` multiplies the sample counts):
det 50000 x 3 -> 900, map centres 20000 x 2 -> 100, plan 5000 x 12 -> 8, motion 20000 x 12 -> 6. Prints the
seconds of each, the ratio ours / scipy and both inertias (lower is better; scipy has no empty-cluster relocation
and a different tolerance, so equal iteration counts are the fair comparison). scipy's kmeans2 uses BLAS-free loops
too, but no seeded greedy k-means++ (it draws one candidate per centre).
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from scipy.cluster.vq import kmeans2

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tests"))

from hipad_data.model.kmeans import kmeans

SETS = {"det": (50000, 3, 900), "map": (20000, 2, 100), "plan": (5000, 12, 8), "motion": (20000, 12, 6)}


def mixture(n: int, d: int, k: int, rng: np.random.Generator) -> np.ndarray:
    """``n`` samples of a ``d``-dim mixture of ``k`` Gaussians spread over +-30 (metres-like)."""
    centres = rng.uniform(-30, 30, (k, d))
    return centres[rng.integers(k, size=n)] + rng.normal(0, 2.0, (n, d))


def inertia(x: np.ndarray, c: np.ndarray) -> float:
    """Sum of squared distances of ``x`` to the nearest row of ``c``."""
    from hipad_data.model.kmeans import squared_distances

    return float(sum(squared_distances(x[a:a + 4096], c).min(axis=1).sum() for a in range(0, len(x), 4096)))


def bench_kmeans(scale: float) -> None:
    """Time ours and scipy's kmeans2 on each set."""
    rng = np.random.default_rng(0)
    print(f"{'set':8} {'shape':>16} {'iters':>5} {'ours s':>8} {'scipy s':>8} {'ratio':>6} {'ours inertia':>14} "
          f"{'scipy inertia':>14}")
    for name, (n, d, k) in SETS.items():
        x = mixture(int(n * scale), d, k, rng)
        t0 = time.perf_counter()
        res = kmeans(x, k, 0)
        ours = time.perf_counter() - t0
        t0 = time.perf_counter()
        centres, _ = kmeans2(x, k, iter=max(res.iterations, 1), minit="++", seed=np.random.default_rng(0))
        peer = time.perf_counter() - t0
        print(f"{name:8} {f'{len(x)}x{d}->{k}':>16} {res.iterations:5d} {ours:8.2f} {peer:8.2f} {ours / peer:6.2f} "
              f"{res.inertia:14.4g} {inertia(x, centres):14.4g}")


def bench_compute(frames: int, clips: int) -> None:
    """compute_anchors (tiny and paper-b2d) against the loader pass alone on a synthetic Bench2Drive cache."""
    from loader_fixtures import bench2drive_cache

    from hipad_data.loader.gt_source import compute_clip_gt
    from hipad_data.loader.sample import build_sample
    from hipad_data.model.anchors import anchor_loader_config, compute_anchors
    from hipad_data.model.config import get_config

    with tempfile.TemporaryDirectory() as tmp:
        _, store = bench2drive_cache(Path(tmp), n_frames=frames, n_clips=clips)
        cfg = get_config("tiny")
        t0 = time.perf_counter()
        lcfg = anchor_loader_config(cfg)
        n = 0
        for cid in store.clip_ids():
            clip = store.open(cid)
            cgt = compute_clip_gt(clip)
            for k in range(clip.n_frames):
                build_sample(clip, k, cgt, lcfg)
                n += 1
        floor = time.perf_counter() - t0
        print(f"loader pass (floor): {n} keyframes in {floor:.2f} s")
        for name in ("tiny", "paper-b2d"):
            t0 = time.perf_counter()
            compute_anchors(store.root, None, get_config(name), seed=0)
            took = time.perf_counter() - t0
            print(f"compute_anchors {name:10}: {took:.2f} s = {took / floor:.2f} x the loader pass")


def main() -> None:
    """Parse the options and run both benchmarks."""
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scale", type=float, default=1.0)
    ap.add_argument("--frames", type=int, default=201)
    ap.add_argument("--clips", type=int, default=3)
    args = ap.parse_args()
    bench_kmeans(args.scale)
    bench_compute(args.frames, args.clips)


if __name__ == "__main__":
    main()
