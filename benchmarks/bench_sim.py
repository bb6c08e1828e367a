"""PDM score throughput and log-replay speed (issue 17).

PDMS: 6,000 nuScenes-size samples (150 scenes x 40 keyframes; 40 tracked objects per sample, 24 lane polygons
per scene map), scored vectorised over samples in batches vs the floor, the same code one sample at a time.
Goal: >= 1,000 samples/s on one core. Log replay: the expert planner on a 200 s synthetic route (4,000 ticks)
at 20 Hz. Goal: >= 50x real time (< 4 s). Both report process CPU time (one core: BLAS is held to one thread
unless OMP_NUM_THREADS says otherwise) and wall time.

    .venv/bin/python benchmarks/bench_sim.py [--samples 6000] [--batch 500]
"""

from __future__ import annotations

import argparse
import os
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")  # one core: BLAS threads would add their CPU time (and spin)
import numpy as np
from shapely.geometry import box

from hipad_data.sim.bicycle import N_STATE, StateIndex
from hipad_data.sim.log_replay import run_route
from hipad_data.sim.pdm_map import PDMMap
from hipad_data.sim.pdm_scene import PDMScene
from hipad_data.sim.pdm_score import pdm_score
from hipad_data.sim.planners import Expert
from hipad_data.testing.sim_clips import make_sim_clip

STEPS = 51


def _map(rng: np.random.Generator) -> PDMMap:
    lanes, on_route = [], []
    for i in range(6):  # 6 parallel lanes x 4 segments of 60 m
        for j in range(4):
            lanes.append(box(-60 + 60 * j, -10.5 + 3.5 * i, 60 * j, -7.0 + 3.5 * i))
            on_route.append(i == 3)
    return PDMMap(drivable=[box(-60, -10.5, 180, 10.5)], lanes=lanes, lane_on_route=np.array(on_route),
                  intersections=[box(55, -10.5, 75, 10.5)], centerline=np.array([[-60.0, 1.75], [180.0, 1.75]]))


def _scene(rng: np.random.Generator, m: PDMMap, n_obj: int = 40) -> PDMScene:
    s = np.zeros(N_STATE)
    s[StateIndex.Y] = 1.75
    v = rng.uniform(0, 12)
    s[StateIndex.VX] = v
    obj = np.zeros((STEPS, n_obj, 5))
    start = np.stack([rng.uniform(-50, 150, n_obj), rng.uniform(-9, 9, n_obj)], -1)
    vel = rng.uniform(0, 10, n_obj)
    t = np.arange(STEPS) * 0.1
    obj[..., 0] = start[:, 0] + vel * t[:, None]
    obj[..., 1] = start[:, 1]
    obj[..., 3], obj[..., 4] = 4.5, 1.9
    hist = np.zeros((15, N_STATE))
    hist[:, StateIndex.X] = v * 0.1 * np.arange(-15, 0)
    hist[:, StateIndex.Y] = 1.75
    hist[:, StateIndex.VX] = v
    return PDMScene(initial_state=s, objects=obj, object_valid=np.ones((STEPS, n_obj), bool),
                    object_speed=np.broadcast_to(vel, (STEPS, n_obj)).copy(),
                    object_is_agent=rng.random(n_obj) < 0.8, object_id=np.array([f"o{i}" for i in range(n_obj)]),
                    red_lights=[], red_light_active=np.zeros((STEPS, 0), bool), pdm_map=m,
                    reference_progress_m=40.0, history=hist)


def _plans(rng: np.random.Generator, n: int, speeds: np.ndarray) -> np.ndarray:
    k = np.arange(1, 9) * 0.5
    acc = rng.uniform(-1, 1, n)
    x = speeds[:, None] * k + 0.5 * acc[:, None] * k ** 2
    y = rng.uniform(-1, 1, n)[:, None] * (k / 4) ** 2
    return np.stack([np.maximum.accumulate(np.maximum(x, 0), axis=1), y, np.arctan2(np.gradient(y, axis=1),
                                                                                    np.gradient(x, axis=1) + 1e-3)], -1)


def bench_pdms(n: int, batch: int, floor_n: int) -> None:
    rng = np.random.default_rng(0)
    maps = [_map(rng) for _ in range(max(n // 40, 1))]
    scenes = [_scene(rng, maps[i // 40]) for i in range(n)]
    plans = _plans(rng, n, np.array([s.initial_state[StateIndex.VX] for s in scenes]))
    c0, w0 = time.process_time(), time.perf_counter()
    out = [pdm_score(scenes[i:i + batch], plans[i:i + batch]).pdms for i in range(0, n, batch)]
    cpu, wall = time.process_time() - c0, time.perf_counter() - w0
    pdms = np.concatenate(out)
    c1 = time.process_time()
    one = [pdm_score(scenes[i:i + 1], plans[i:i + 1]).pdms[0] for i in range(floor_n)]
    cpu_floor = (time.process_time() - c1) / floor_n * n
    assert np.allclose(one, pdms[:floor_n])
    print(f"PDMS: {n} samples in {cpu:.2f} s CPU ({wall:.2f} s wall): {n / cpu:,.0f} samples/s per core "
          f"(goal >= 1,000); mean PDMS {pdms.mean():.3f}")
    print(f"  floor (one sample per call, {floor_n} samples timed): {n / cpu_floor:,.0f} samples/s; "
          f"vectorised / floor = {cpu_floor / cpu:.1f}x")


def bench_replay() -> None:
    clip = make_sim_clip("curve", duration_s=200.0)
    c0, w0 = time.process_time(), time.perf_counter()
    r = run_route(clip, Expert())
    cpu, wall = time.process_time() - c0, time.perf_counter() - w0
    sim_s = r.outcome.duration_game_s
    print(f"log replay (expert, {sim_s:.1f} s route, {round(sim_s / 0.05)} ticks): {cpu:.2f} s CPU ({wall:.2f} s "
          f"wall) = {sim_s / cpu:.0f}x real time per core (goal >= 50x); completion {r.outcome.completion}")


def main() -> None:
    """Run both benchmarks."""
    ap = argparse.ArgumentParser()
    ap.add_argument("--samples", type=int, default=6000)
    ap.add_argument("--batch", type=int, default=500)
    ap.add_argument("--floor", type=int, default=200)
    a = ap.parse_args()
    bench_pdms(a.samples, a.batch, a.floor)
    bench_replay()


if __name__ == "__main__":
    main()
