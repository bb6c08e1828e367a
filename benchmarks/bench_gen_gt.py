"""Benchmark: ``gen-gt`` throughput (keyframes/s on one core) against a per-sample loop in the official style.

    python benchmarks/bench_gen_gt.py [--cache DIR] [--scenes 850]

Uses a converted synthetic cache (``--cache``; by default it synthesises and converts ``--scenes`` scenes of 40
keyframes into bench-out/). Reports, on one core:
  1. the vectorised planning ground truth on arrays already in memory (temporal 2 Hz / 5 Hz, spatial 2 m / 5 m
     in arc and nearest mode, style, command, ego state), keyframes/s;
  2. ``generate_gt`` end to end (read every clip, compute, write GT.parquet), with and without agent futures;
  3. the peer: a per-keyframe Python loop written from the official HiP-AD rules (the spatial nearest rule and
     temporal points by index, as ``get_ego_spatial_trajs`` / ``get_ego_temporal_trajs`` run per sample in the
     data loader), on the same keyframes, and the ratio.
"""

from __future__ import annotations

import argparse
import math
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")
import numpy as np
import pandas  # noqa: F401  pyarrow imports it when it first builds an array: keep that one-off 0.2 s out of the timings

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "tests"))

from reference_hipad_gt import official_spatial  # noqa: E402

from hipad_data.cache import ClipStore  # noqa: E402
from hipad_data.cache.clip_file import read_columns  # noqa: E402
from hipad_data.gt import GTConfig, GTInput, batch_ground_truth, generate_gt  # noqa: E402


def loop_reference(inputs: list[GTInput]) -> int:
    """Per keyframe: future positions in the current ego frame, temporal points by index, nearest spatial."""
    n = 0
    for x in inputs:
        idx = np.searchsorted(x.ego_t, x.kf_t)
        yaw = [math.atan2(2 * (q[0] * q[3] + q[1] * q[2]), 1 - 2 * (q[2] ** 2 + q[3] ** 2)) for q in x.ego_rot]
        for k in range(len(x.kf_t)):
            i0 = int(idx[k])
            c, s = math.cos(yaw[i0]), math.sin(yaw[i0])
            ox, oy = x.ego_trans[i0, 0], x.ego_trans[i0, 1]
            future = []
            for j in range(i0 + 1, len(x.ego_t)):
                dx, dy = x.ego_trans[j, 0] - ox, x.ego_trans[j, 1] - oy
                future.append((c * dx + s * dy, -s * dx + c * dy))
            for step in (10, 4):  # 2 Hz and 5 Hz at 20 Hz poses, by index
                [future[step * (m + 1) - 1] for m in range(6) if step * (m + 1) - 1 < len(future)]
            official_spatial(future, 2.0, 6)
            official_spatial(future, 5.0, 6)
            n += 1
    return n


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cache", type=Path, default=REPO / "bench-out" / "cache-trainval")
    ap.add_argument("--scenes", type=int, default=850)
    ap.add_argument("--peer-clips", type=int, default=40, help="clips timed with the slow loop (then scaled)")
    args = ap.parse_args()
    if not (args.cache / "index.parquet").exists():
        data = args.cache.parent / "nuscenes-gt-bench"
        hd = [sys.executable, "-m", "hipad_data.cli.data_app"]
        subprocess.run([*hd, "synth", "nuscenes", "--out", str(data), "--version", "v1.0-trainval", "--scenes",
                        str(args.scenes), "--samples-per-scene", "40"], check=True)
        subprocess.run([*hd, "convert", "nuscenes", "--dataroot", str(data), "--version", "v1.0-trainval", "--out",
                        str(args.cache), "--workers", "2"], check=True)
    store = ClipStore(args.cache)
    rows = store.rows()
    names = list(GTInput.COLUMNS + GTInput.AGENT_COLUMNS)
    inputs = [GTInput.from_columns(*read_columns(store.root / rows[c].file, names))
              for c in store.clip_ids()]
    n_kf = sum(len(x.kf_t) for x in inputs)
    print(f"cache {args.cache}: {len(inputs)} clips, {n_kf} keyframes, "
          f"{sum(len(x.ego_t) for x in inputs)} ego poses, {sum(len(x.agent_frame) for x in inputs)} boxes")

    results = {}
    for mode in ("arc", "nearest"):
        cfg = GTConfig(spatial_mode=mode)
        best = math.inf
        for _ in range(3):
            t0 = time.perf_counter()
            for i in range(0, len(inputs), 64):
                batch_ground_truth(inputs[i:i + 64], cfg, with_agents=False)
            best = min(best, time.perf_counter() - t0)
        results[mode] = n_kf / best
        print(f"vectorised planning GT on arrays ({mode:7s} spatial): {best:6.3f} s, {n_kf / best:10,.0f} keyframes/s")
    t0 = time.perf_counter()
    for i in range(0, len(inputs), 64):
        batch_ground_truth(inputs[i:i + 64], GTConfig())
    dt = time.perf_counter() - t0
    print(f"  + agent futures (12 x 2 Hz per box): {dt:6.3f} s, {n_kf / dt:10,.0f} keyframes/s")

    with tempfile.TemporaryDirectory() as tmp:
        for agents in (False, True):
            t0 = time.perf_counter()
            generate_gt(args.cache, Path(tmp) / "GT.parquet", GTConfig(), workers=1, with_agents=agents)
            dt = time.perf_counter() - t0
            print(f"generate_gt end to end, 1 worker, agents={agents!s:5}: {dt:6.3f} s, "
                  f"{n_kf / dt:10,.0f} keyframes/s")

    sub = inputs[: args.peer_clips]
    t0 = time.perf_counter()
    n = loop_reference(sub)
    dt = time.perf_counter() - t0
    peer = n / dt
    print(f"peer: per-keyframe loop (official rules), {n} keyframes: {dt:6.3f} s, {peer:10,.0f} keyframes/s")
    print(f"ratio vectorised/loop: arc {results['arc'] / peer:.0f}x, nearest {results['nearest'] / peer:.0f}x")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
