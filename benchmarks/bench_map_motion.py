"""Benchmark: vector-map mAP (maptr and sparsedrive variants) and motion metrics (sparsedrive protocol) on
6000 synthetic samples, in memory, against loop restatements of the reference code (map_motion_peer.py).

    python benchmarks/bench_map_motion.py [--samples 6000] [--peer-samples 300] [--seed 0]

Each sample: 10 dividers, 2 ped-crossing rings and 4 boundaries of GT (2 - 40 vertices), 50 predicted lines of
20 points (MapTR's top 50: noisy copies and false lines); 30 GT agents with 12-step futures and 40 predicted
boxes with 6 x 12 forecasts. Times the vectorised metrics on all samples (best of --repeat) and, on the first
--peer-samples samples, both the peer and the vectorised metric, printing the ratio and checking that the
numbers agree (map AP equal, motion to 1e-12).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from map_motion_peer import maptr_ap, uniad_motion

from hipad_data.metrics.detection.config import CLASS_INDEX
from hipad_data.metrics.map import MAP_CLASSES, MapConfig, MapPolylines, evaluate_map
from hipad_data.metrics.motion import MotionConfig, MotionGT, MotionPreds, evaluate_motion


def _road_line(rng: np.random.Generator, offset: float, n_vertices: int, heading: float) -> np.ndarray:
    """A gently curved line across the region, ``offset`` metres to the side of the road's centre line."""
    s = np.linspace(-30, 30, n_vertices) + rng.uniform(-2, 2)
    lateral = offset + rng.uniform(-0.3, 0.3) + 1e-3 * rng.uniform(-3, 3) * s * s
    c, si = np.cos(heading), np.sin(heading)
    return np.stack([s * c - lateral * si, s * si + lateral * c], -1)


def map_data(n: int, rng: np.random.Generator) -> tuple[MapPolylines, MapPolylines]:
    """Per sample: 10 dividers 3.5 m apart and 4 boundaries (2 - 40 vertices), 2 ped-crossing rings (4 x 8 m);
    50 predictions of 20 points: noisy copies of 90 % of the GT, the rest false lines."""
    gs, gc, gl, ps, pc, pl, psc = [], [], [], [], [], [], []
    for s in range(n):
        heading = rng.uniform(-0.3, 0.3)
        lines = [(0, _road_line(rng, -15.75 + 3.5 * k, int(rng.integers(2, 16)), heading)) for k in range(10)]
        lines += [(2, _road_line(rng, o, int(rng.integers(5, 41)), heading)) for o in (-17.5, -16.5, 16.5, 17.5)]
        for x0 in (-20.0, 12.0):
            y0 = rng.uniform(-12, 4)
            lines.append((1, np.array([[x0, y0], [x0 + 4, y0], [x0 + 4, y0 + 8], [x0, y0 + 8], [x0, y0]])))
        for c, pts in lines:
            gs.append(s), gc.append(c), gl.append(pts)
        for j in range(50):
            if j < len(lines) and rng.random() < 0.9:
                c, pts = lines[j]
                idx = np.linspace(0, len(pts) - 1, 20)
                res = np.stack([np.interp(idx, np.arange(len(pts)), pts[:, d]) for d in (0, 1)], -1)
                q = res + rng.normal(0, rng.uniform(0.05, 0.8), res.shape)
            else:
                c = int(rng.integers(0, 3))
                a = rng.uniform([-28, -13], [28, 13])
                q = a + np.cumsum(rng.normal(0, 1, (20, 2)), axis=0)
            ps.append(s), pc.append(c), pl.append(q), psc.append(float(rng.uniform()))
    return (MapPolylines.from_lines(gs, gc, gl),
            MapPolylines.from_lines(ps, pc, pl, psc))


def motion_data(n: int, rng: np.random.Generator) -> tuple[MotionGT, MotionPreds]:
    T = 12
    m = 30 * n
    g_sample = np.repeat(np.arange(n), 30)
    g_xy = rng.uniform(-35, 35, (m, 2))  # within the 50 m car range of the ego at 0
    vel = rng.normal(0, 1.5, (m, 2))
    fut = g_xy[:, None] + np.arange(1, T + 1)[None, :, None] * vel[:, None]
    valid = np.arange(T)[None] < rng.integers(0, T + 1, m)[:, None]
    cls = np.where(rng.random(m) < 0.7, CLASS_INDEX["car"], CLASS_INDEX["pedestrian"])
    keep = rng.random(m) < 0.9
    src = np.flatnonzero(keep)[:40 * n]
    fp = 40 * n - len(src)
    p_sample = np.concatenate([g_sample[src], rng.integers(0, n, fp)])
    p_xy = np.concatenate([g_xy[src] + rng.normal(0, 0.5, (len(src), 2)), rng.uniform(-35, 35, (fp, 2))])
    trajs = np.concatenate([fut[src][:, None] + rng.normal(0, 1.0, (len(src), 6, T, 2)),
                            np.repeat(p_xy[len(src):, None, None], T, axis=2).repeat(6, axis=1)])
    p_cls = np.concatenate([cls[src], rng.choice([CLASS_INDEX["car"], CLASS_INDEX["pedestrian"]], fp)])
    order = np.argsort(p_sample, kind="stable")
    gt = MotionGT(g_sample, cls, g_xy, np.full(m, 5), fut, valid, np.zeros((n, 2)), np.zeros(n),
                  [str(i) for i in range(n)])
    pred = MotionPreds(p_sample[order], p_cls[order], p_xy[order], rng.uniform(0, 1, len(order)), trajs[order])
    return gt, pred


CPU: dict[str, float] = {"last": 0.0}  # the CPU time (s) of the best run of the last _best call


def _best(fn, repeat: int) -> tuple[float, object]:
    """(best wall time in s, the result); the best run's CPU time is left in CPU["last"] (robust to a shared
    machine: this process is single-threaded)."""
    best, out = float("inf"), None
    for _ in range(repeat):
        t0, c0 = time.perf_counter(), time.process_time()
        out = fn()
        if time.perf_counter() - t0 < best:
            best, CPU["last"] = time.perf_counter() - t0, time.process_time() - c0
    return best, out


def _subset_map(lines: MapPolylines, n: int) -> MapPolylines:
    return lines.take(np.flatnonzero(lines.sample < n))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--samples", type=int, default=6000)
    ap.add_argument("--peer-samples", type=int, default=300)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args()
    rng = np.random.default_rng(a.seed)
    n, k = a.samples, a.peer_samples
    gt, pred = map_data(n, rng)
    tokens = [str(i) for i in range(n)]
    print(f"map: {n} samples, {len(gt)} GT lines, {len(pred)} predicted lines")
    for variant in ("maptr", "sparsedrive"):
        cfg = MapConfig.for_variant(variant)
        t, r = _best(lambda cfg=cfg: evaluate_map(pred, gt, tokens, cfg), a.repeat)
        print(f"  {variant:11s} vectorised, {n} samples: {t:7.2f} s wall, {CPU['last']:7.2f} s CPU   "
              f"mAP {r.mean_ap:.4f}")  # type: ignore[attr-defined]
    # The peer on the first k samples (MapTR variant, the three thresholds), and ours on the same subset.
    g_k, p_k = _subset_map(gt, k), _subset_map(pred, k)
    samples = [([(int(p_k.cls[i]), float(p_k.score[i]), p_k.line(i)) for i in np.flatnonzero(p_k.sample == s)],
                [(int(g_k.cls[i]), g_k.line(i)) for i in np.flatnonzero(g_k.sample == s)]) for s in range(k)]
    cfg = MapConfig()
    t_peer, want = _best(lambda: [maptr_ap(samples, th) for th in cfg.thresholds_m], 1)
    t_ours, r = _best(lambda: evaluate_map(p_k, g_k, tokens[:k], cfg), a.repeat)
    got = [[r.ap[c][th] for c in MAP_CLASSES] for th in cfg.thresholds_m]  # type: ignore[attr-defined]
    print(f"  maptr on {k} samples: reference loops {t_peer:.2f} s, vectorised {t_ours:.3f} s -> "
          f"{t_peer / t_ours:.0f}x; per-class AP identical: {got == want}")
    gm, pm = motion_data(n, rng)
    print(f"motion: {n} samples, {len(gm)} GT agents, {len(pm)} predicted boxes (6 x 12 forecasts)")
    t, res = _best(lambda: evaluate_motion(pm, gm, MotionConfig()), a.repeat)
    car = res.per_class["car"].values  # type: ignore[attr-defined]
    print(f"  sparsedrive vectorised, {n} samples: {t:7.2f} s wall, {CPU['last']:.2f} s CPU   "
          f"car minADE {car['minADE']:.4f} EPA {car['EPA']:.4f}")
    for proto in ("vip3d", "vad"):
        t, _ = _best(lambda proto=proto: evaluate_motion(pm, gm, MotionConfig.for_protocol(proto)), a.repeat)
        print(f"  {proto:11s} vectorised, {n} samples: {t:7.2f} s wall, {CPU['last']:.2f} s CPU")
    gk = MotionGT(gm.sample[gm.sample < k], gm.cls[gm.sample < k], gm.center_m[gm.sample < k],
                  gm.num_pts[gm.sample < k], gm.future_m[gm.sample < k], gm.valid[gm.sample < k], gm.ego_xy_m[:k],
                  gm.ego_yaw_rad[:k], gm.tokens[:k])
    sel = pm.sample < k
    pk = MotionPreds(pm.sample[sel], pm.cls[sel], pm.center_m[sel], pm.score[sel], pm.trajs_m[sel])
    car_id = CLASS_INDEX["car"]
    n_valid = np.where(gk.valid.all(axis=1), 12, np.argmin(gk.valid, axis=1))
    per_sample = [[(gk.center_m[i], gk.future_m[i, :n_valid[i]]) for i in np.flatnonzero((gk.sample == s) &
                                                                                        (gk.cls == car_id))]
                  for s in range(k)]
    peer_pred = [(int(pk.sample[i]), float(pk.score[i]), pk.center_m[i], pk.trajs_m[i])
                 for i in np.flatnonzero(pk.cls == car_id)]
    t_peer, want_m = _best(lambda: uniad_motion(per_sample, peer_pred), 1)
    t_ours, res = _best(lambda: evaluate_motion(pk, gk, MotionConfig()), a.repeat)
    got_m = res.per_class["car"].values  # type: ignore[attr-defined]
    same = all(abs(got_m[key] - want_m[key]) <= 1e-12 for key in want_m)  # type: ignore[index]
    print(f"  sparsedrive car on {k} samples: reference loops {t_peer:.2f} s, vectorised {t_ours:.3f} s -> "
          f"{t_peer / t_ours:.0f}x; values equal to 1e-12: {same}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
