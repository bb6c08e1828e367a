"""The vectorised map and motion metrics against loop-by-loop restatements of the reference evaluation code
(``benchmarks/map_motion_peer.py``: MapTR's per-line interpolate / cdist / STRtree gate / eval_map; UniAD's
accumulate with the devkit's TP curve) on seeded random scenes: MapTR per-class AP bit-identical, motion values
to 1e-12."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

from hipad_data.metrics.detection.config import CLASS_INDEX
from hipad_data.metrics.map import MapConfig, MapPolylines, evaluate_map
from hipad_data.metrics.motion import MotionConfig, MotionGT, MotionPreds, evaluate_motion

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
from map_motion_peer import maptr_ap, uniad_motion


def map_scene(seed: int, n_samples: int = 8) -> tuple[list, MapPolylines, MapPolylines]:
    rng = np.random.default_rng(seed)
    samples, gts, preds = [], [], []
    for s in range(n_samples):
        g_s, p_s = [], []
        for _ in range(int(rng.integers(0, 9))):
            start = rng.uniform([-28, -13], [28, 13])
            pts = start + np.cumsum(rng.normal(0, 3, (int(rng.integers(2, 9)), 2)), axis=0)
            if rng.random() < 0.2:
                pts = np.vstack([pts, pts[:1]])  # a ring
            c = int(rng.integers(0, 3))
            g_s.append((c, pts))
            for _ in range(int(rng.integers(0, 3))):  # 0, 1 or 2 (a duplicate) predictions of it
                p_s.append((c, float(rng.uniform()), pts + rng.normal(0, rng.uniform(0.05, 1.5), pts.shape)))
        for _ in range(int(rng.integers(0, 4))):
            a = rng.uniform([-28, -13], [28, 13])
            p_s.append((int(rng.integers(0, 3)), float(rng.uniform()), np.stack([a, a + rng.normal(0, 4, 2)])))
        samples.append(([(c, sc, p) for c, sc, p in p_s], g_s))
        gts += [(s, c, p) for c, p in g_s]
        preds += [(s, c, sc, p) for c, sc, p in p_s]
    g = MapPolylines.from_lines([x[0] for x in gts], [x[1] for x in gts], [x[2] for x in gts])
    p = MapPolylines.from_lines([x[0] for x in preds], [x[1] for x in preds], [x[3] for x in preds],
                                [x[2] for x in preds])
    return samples, g, p


@pytest.mark.parametrize("seed", range(6))
def test_maptr_ap_equals_the_reference_loops_bit_for_bit(seed: int) -> None:
    samples, g, p = map_scene(seed)
    cfg = MapConfig()
    r = evaluate_map(p, g, [str(i) for i in range(len(samples))], cfg)
    for th in cfg.thresholds_m:
        want = maptr_ap(samples, th)
        got = [r.ap[c][th] for c in ("divider", "ped_crossing", "boundary")]
        assert got == want, (th, got, want)


def motion_scene(seed: int, n_samples: int = 8) -> tuple[MotionGT, MotionPreds]:
    rng = np.random.default_rng(seed)
    gs, gxy, fut, valid, ps, pxy, ptr = [], [], [], [], [], [], []
    T = 12
    for s in range(n_samples):
        for _ in range(int(rng.integers(0, 10))):
            p0 = rng.uniform(-20, 20, 2)
            f = p0 + np.arange(1, T + 1)[:, None] * rng.normal(0, 1.5, 2)
            gs.append(s), gxy.append(p0), fut.append(f), valid.append(np.arange(T) < int(rng.integers(0, T + 1)))
            if rng.random() < 0.8:
                ps.append(s), pxy.append(p0 + rng.normal(0, 0.7, 2))
                ptr.append(f[None] + rng.normal(0, rng.uniform(0.1, 2.5), (6, T, 2)))
        for _ in range(int(rng.integers(0, 3))):
            a = rng.uniform(-20, 20, 2)
            ps.append(s), pxy.append(a), ptr.append(np.broadcast_to(a, (6, T, 2)).copy())
    car = CLASS_INDEX["car"]
    g = MotionGT(np.array(gs, np.int64), np.full(len(gs), car), np.array(gxy).reshape(-1, 2),
                 np.full(len(gs), 3, np.int64), np.array(fut).reshape(-1, T, 2), np.array(valid).reshape(-1, T),
                 np.zeros((n_samples, 2)), np.zeros(n_samples), [str(i) for i in range(n_samples)])
    score = np.round(rng.uniform(0, 1, len(ps)), 2)  # ties on purpose: the later prediction goes first
    p = MotionPreds(np.array(ps, np.int64), np.full(len(ps), car), np.array(pxy), score, np.array(ptr))
    return g, p


@pytest.mark.parametrize("seed", range(6))
def test_sparsedrive_motion_equals_the_reference_loops(seed: int) -> None:
    g, p = motion_scene(seed)
    got = evaluate_motion(p, g, MotionConfig()).per_class["car"].values
    n_valid = [int(np.argmin(v)) if not v.all() else len(v) for v in g.valid]
    per_sample = [[(g.center_m[i], g.future_m[i, :n_valid[i]]) for i in np.flatnonzero(g.sample == s)]
                  for s in range(len(g.tokens))]
    want = uniad_motion(per_sample, [(int(p.sample[i]), float(p.score[i]), p.center_m[i], p.trajs_m[i])
                                     for i in range(len(p))])
    for k in want:
        assert got[k] == pytest.approx(want[k], abs=1e-12), (k, got, want)
