"""Benchmark: vectorised planning metrics vs the loop references of tests/, on 6000 samples.

    python benchmarks/bench_planning.py [--samples 6000]

Random scenes: 6-step plans at 2 Hz and 30 obstacle boxes per step around them. Times SparseDrive's oriented-box
collisions (vectorised separating-axis test) against the loop reference (shapely, per sample and step) on every
sample (the full input; the loop is not timed on a part and scaled) and checks that they agree on every sample;
also times the raster protocols (stp3 / uniad at 0.5 m, bevplanner at 0.1 m), which are windowed per-step
rasterisations.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
from reference_planning import sparsedrive_collisions as loop_collisions

from hipad_data.metrics.planning import Raster, StepBoxes, raster_collisions, sparsedrive_collisions


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--samples", type=int, default=6000)
    ap.add_argument("--boxes", type=int, default=30)
    args = ap.parse_args()
    rng = np.random.default_rng(0)
    s, b = args.samples, args.boxes
    traj = np.cumsum(rng.normal([2.5, 0.0], [1.0, 0.3], (s, 6, 2)), axis=1)
    n = s * 6 * b
    sample = np.repeat(np.arange(s), 6 * b)
    step = np.tile(np.repeat(np.arange(6), b), s)
    center = traj[sample, step] + rng.normal(0, 8.0, (n, 2))
    boxes = StepBoxes(sample, step, center, rng.uniform(0.5, 8, n), rng.uniform(0.4, 3, n), rng.uniform(-3.2, 3.2, n))
    t0 = time.perf_counter()
    fast = sparsedrive_collisions(traj, boxes)
    t_fast = time.perf_counter() - t0
    t0 = time.perf_counter()  # the loop's own input: Python tuples (boxes are ordered by sample, then step)
    box_rows = list(zip(center[:, 0].tolist(), center[:, 1].tolist(), boxes.length_m.tolist(),
                        boxes.width_m.tolist(), boxes.yaw_rad.tolist(), strict=True))
    plans = traj.tolist()
    disagree = 0
    for i in range(s):
        per_step = [box_rows[(i * 6 + j) * b:(i * 6 + j + 1) * b] for j in range(6)]
        disagree += loop_collisions([tuple(p) for p in plans[i]], per_step) != fast[i].tolist()
    t_loop = time.perf_counter() - t0
    agree = disagree == 0
    print(f"{s} samples x 6 steps x {b} boxes ({n:,} box tests)")
    print(f"sparsedrive collisions, vectorised SAT : {t_fast:7.2f} s")
    print(f"sparsedrive collisions, loop reference : {t_loop:7.2f} s (every sample)")
    print(f"ratio {t_loop / t_fast:.0f}x; results agree on all {s} samples: {agree} ({disagree} differ)")
    for name, res, rotated in (("stp3 / uniad raster 0.5 m", 0.5, False), ("bevplanner raster 0.1 m", 0.1, True)):
        t0 = time.perf_counter()
        raster_collisions(traj, boxes, Raster(res), rotated=rotated)
        print(f"{name:27s}: {time.perf_counter() - t0:7.2f} s")
    return 0 if agree else 1


if __name__ == "__main__":
    raise SystemExit(main())
