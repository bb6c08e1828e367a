"""Benchmark: ``gen-gt`` throughput (keyframes/s on one core) against per-keyframe loops of the same methods.

    python benchmarks/bench_gen_gt.py [--cache DIR] [--scenes 850] [--check-clips 40]

Uses a converted synthetic cache (``--cache``; by default it synthesises and converts ``--scenes`` scenes of 40
keyframes into bench-out/). Reports, on one core:
  1. the vectorised planning ground truth on arrays already in memory (temporal 2 Hz / 5 Hz, spatial 2 m / 5 m
     in arc and nearest mode, style, command, ego state), keyframes/s;
  2. ``generate_gt`` end to end (read every clip, compute, write GT.parquet), with and without agent futures;
  3. the peers, like for like, on every keyframe of the cache: a per-keyframe Python loop of the **same** method
     as each vectorised mode (temporal points by timestamp in both; spatial points by arc length for ``arc``, by
     the official nearest rule, ``get_ego_spatial_trajs`` as tests/reference_hipad_gt.py writes it, for
     ``nearest``), and the ratio of each mode to its own peer. The arc loop's points are checked against the
     vectorised ones on the first ``--check-clips`` clips.
"""

from __future__ import annotations

import argparse
import bisect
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

Row = list[tuple[float, float] | None]  # one granularity's points of one keyframe, None where invalid


def _frame(q: np.ndarray, o: np.ndarray) -> tuple[list[list[float]], list[float]]:
    """The keyframe's rotation (3 x 3, world_from_ego) and origin, as Python lists."""
    w, x, y, z = (float(v) for v in q / np.linalg.norm(q))
    r = [[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
         [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
         [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]]
    return r, [float(v) for v in o]


def _local(r: list[list[float]], o: list[float], a: tuple[float, ...], b: tuple[float, ...],
           f: float) -> tuple[float, float]:
    """The point a + f (b - a) in the keyframe's frame (x, y)."""
    d = (a[0] + f * (b[0] - a[0]) - o[0], a[1] + f * (b[1] - a[1]) - o[1], a[2] + f * (b[2] - a[2]) - o[2])
    return (r[0][0] * d[0] + r[1][0] * d[1] + r[2][0] * d[2], r[0][1] * d[0] + r[1][1] * d[1] + r[2][1] * d[2])


def loop_peer(inputs: list[GTInput], cfg: GTConfig, mode: str) -> tuple[int, dict[str, list[Row]]]:
    """Per keyframe, in Python, the planning points of ``batch_ground_truth`` with the same rules: temporal points
    by timestamp (linear between the bracketing poses; invalid past the track's end and from a gap over
    max_gap_s on); spatial points by arc length along the future path from the interpolated origin (``arc``:
    ending at a gap or where the ego reverses) or by the official nearest rule (``nearest``)."""
    gap_ns = round(cfg.max_gap_s * 1e9)
    out: dict[str, list[Row]] = {s.name: [] for s in (*cfg.temporal, *cfg.spatial)}
    n = 0
    for x in inputs:
        t = x.ego_timestamp_ns.tolist()
        xyz = [tuple(p) for p in x.ego_translation_m.tolist()]
        yaw = [math.atan2(2 * (q[0] * q[3] + q[1] * q[2]), 1 - 2 * (q[2] ** 2 + q[3] ** 2))
               for q in x.ego_rotation_wxyz.tolist()]
        seg = [math.hypot(xyz[i + 1][0] - xyz[i][0], xyz[i + 1][1] - xyz[i][1]) for i in range(len(t) - 1)]
        last = len(t) - 2
        for k, origin in enumerate(x.kf_timestamp_ns.tolist()):
            n += 1
            r, o = _frame(x.kf_rotation_wxyz[k], x.kf_translation_m[k])
            j0 = min(max(bisect.bisect_right(t, origin) - 1, 0), last)
            inside = t[0] <= origin <= t[-1]
            for spec in cfg.temporal:
                row: Row = []
                ok = inside
                for off in spec.offsets_s:
                    q = origin + round(off * 1e9)
                    s1 = max(min(max(bisect.bisect_left(t, q) - 1, 0), last), j0)
                    ok = ok and q <= t[-1] and all(t[i + 1] - t[i] <= gap_ns for i in range(j0, s1 + 1))
                    if not ok:
                        row.append(None)
                        continue
                    j = min(max(bisect.bisect_right(t, q) - 1, 0), last)
                    row.append(_local(r, o, xyz[j], xyz[j + 1], min(max((q - t[j]) / (t[j + 1] - t[j]), 0.0), 1.0)))
                out[spec.name].append(row)
            for sspec in cfg.spatial:
                if mode == "arc":
                    out[sspec.name].append(_arc(t, xyz, yaw, seg, origin, j0, inside, sspec.spacing_m, sspec.n,
                                                gap_ns, r, o))
                else:
                    future = [_local(r, o, xyz[i], xyz[i], 0.0) for i in range(j0, len(t)) if t[i] > origin]
                    offsets, mask = official_spatial(future, sspec.spacing_m, sspec.n)
                    out[sspec.name].append([p if m else None for p, m in zip(offsets, mask, strict=True)])
    return n, out


def _arc(t: list[int], xyz: list[tuple[float, ...]], yaw: list[float], seg: list[float], origin: int, j0: int,
         inside: bool, spacing: float, n: int, gap_ns: int, r: list[list[float]], o: list[float]) -> Row:
    """Points every ``spacing`` metres of arc length from the origin; a point on or past the start of a segment
    where the path stops (a gap, reversing) or past the track's end is invalid."""
    if not inside:
        return [None] * n
    f0 = min(max((origin - t[j0]) / (t[j0 + 1] - t[j0]), 0.0), 1.0)
    j, along = j0, -seg[j0] * f0  # arc length from the origin to the start of segment j
    row: Row = []
    for i in range(1, n + 1):
        target = spacing * i
        while along + seg[j] < target and j < len(seg) - 1 and not _stops(t, xyz, yaw, seg, j, gap_ns):
            along += seg[j]
            j += 1
        if target > along + seg[j] + 1e-9 or (_stops(t, xyz, yaw, seg, j, gap_ns) and target > along + 1e-9):
            return row + [None] * (n - len(row))
        f = min(max((target - along) / seg[j], 0.0), 1.0) if seg[j] > 0 else 0.0
        row.append(_local(r, o, xyz[j], xyz[j + 1], f))
    return row


def _stops(t: list[int], xyz: list[tuple[float, ...]], yaw: list[float], seg: list[float], j: int,
           gap_ns: int) -> bool:
    """The path ends at segment j: a gap over max_gap_s, or the ego moving against its heading (> 1 cm)."""
    if t[j + 1] - t[j] > gap_ns:
        return True
    dx, dy = xyz[j + 1][0] - xyz[j][0], xyz[j + 1][1] - xyz[j][1]
    return seg[j] > 0.01 and dx * math.cos(yaw[j]) + dy * math.sin(yaw[j]) < 0


def check_arc_peer(inputs: list[GTInput], cfg: GTConfig) -> int:
    """The arc loop's points equal the vectorised ones (1e-6 m, same validity); returns the points compared."""
    _, loop = loop_peer(inputs, cfg, "arc")
    batch = batch_ground_truth(inputs, cfg, with_agents=False)
    compared = 0
    for name, rows in loop.items():
        valid = np.array([[p is not None for p in row] for row in rows])
        want_valid = np.asarray(batch.valid[name])
        if not np.array_equal(valid, want_valid):
            raise SystemExit(f"arc peer: {name} validity differs at {np.argwhere(valid != want_valid)[:5].tolist()}")
        got = np.array([[p if p is not None else (0.0, 0.0) for p in row] for row in rows])
        want = np.where(want_valid[..., None], np.asarray(batch.points_m[name]), 0.0)
        if not np.allclose(got, want, atol=1e-6, rtol=0):
            raise SystemExit(f"arc peer: {name} points differ by {np.abs(got - want).max():.3g} m")
        compared += int(valid.sum())
    return compared


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cache", type=Path, default=REPO / "bench-out" / "cache-trainval")
    ap.add_argument("--scenes", type=int, default=850)
    ap.add_argument("--check-clips", type=int, default=40, help="clips on which the arc loop is checked")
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
    n_kf = sum(len(x.kf_timestamp_ns) for x in inputs)
    print(f"cache {args.cache}: {len(inputs)} clips, {n_kf} keyframes, "
          f"{sum(len(x.ego_timestamp_ns) for x in inputs)} ego poses, "
          f"{sum(len(x.agent_frame_index) for x in inputs)} boxes")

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

    checked = check_arc_peer(inputs[: args.check_clips], GTConfig())
    print(f"arc loop peer agrees with the vectorised points on the first {args.check_clips} clips "
          f"({checked} points, 1e-6 m)")
    for mode in ("arc", "nearest"):
        t0 = time.perf_counter()
        n, _ = loop_peer(inputs, GTConfig(spatial_mode=mode), mode)
        dt = time.perf_counter() - t0
        peer = n / dt
        print(f"peer: per-keyframe loop, {mode:7s} spatial, {n} keyframes: {dt:6.3f} s, {peer:10,.0f} keyframes/s"
              f" -> vectorised/loop, like for like: {results[mode] / peer:.0f}x")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
