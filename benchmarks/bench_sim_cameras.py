"""Per-tick cost of re-rendering the six synthetic cameras in the log-replay loop (issue 17 item 5).

On one synthetic nuScenes left-turn clip (1600 x 900, six cameras, 12 tracks) converted to a cache:

- render: :class:`SyntheticCameraRenderer.render` of the six cameras at a pose 1 m left of the logged one, per tick;
- floor: decoding the six logged JPEGs of a keyframe (``cv2.imdecode``, what reading the log's images costs a
  camera-based planner per frame, no augmentation);
- routes: ``run_route`` with the camera-based constant-velocity test planner, cameras from the log (pose gate
  off), re-rendered every 20 Hz tick, and re-rendered at 12 Hz (``--camera-hz 12``, nuScenes' camera rate).

    .venv/bin/python benchmarks/bench_sim_cameras.py [--ticks 20]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np


def main() -> None:
    """Build the clip, time each case, print ms per tick and the render / floor ratio."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--ticks", type=int, default=20)
    args = ap.parse_args()
    from hipad_data.testing.nuscenes.sim_render import renderer_for_clip

    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        clip = left_turn_clip(root)
        r = renderer_for_clip(clip)
        measure(clip, r, root / "data", args.ticks, "", 12.0)


def left_turn_clip(root: Path) -> Any:
    """The left-turn clip of a synthetic nuScenes set (2 scenes x 10 keyframes, 12 tracks, 1600 x 900 JPEGs, seed
    3) written to ``root / "data"`` and converted to ``root / "cache"``; the clip these benchmarks drive."""
    from hipad_data.cache import ClipStore
    from hipad_data.converters import nuscenes
    from hipad_data.converters.driver import run_conversion
    from hipad_data.testing.nuscenes.generator import SynthConfig, generate

    specs = generate(root / "data", SynthConfig(n_scenes=2, samples_per_scene=10, seed=3, tracks_per_scene=12,
                                                with_images=True))
    run_conversion(nuscenes.convert, nuscenes.list_units(root / "data", "v1.0-mini"), root / "cache",
                   executor="serial")
    store = ClipStore(root / "cache")
    turn = next(s.name for s in specs if s.kind == "left_turn")
    return next(c for c in map(store.read, store.clip_ids()) if c.provenance.scene_name == turn)

def measure(clip: Any, r: Any, data_root: Path, ticks: int, label: str, low_hz: float,
            stand: Callable[[np.ndarray], np.ndarray] = lambda m: m) -> None:
    """Print the render cost of renderer ``r`` per tick against the decode floor of the clip's logged JPEGs (under
    ``data_root``), then the three routes (log images, render every tick, render at ``low_hz``). ``stand``: maps a
    flat pose (4, 4) to the one the renderer draws from (a sloped ground's ``ground_pose``)."""
    import cv2

    from hipad_data.geometry import matrix_from_pose
    from hipad_data.sim.log_replay import SimConfig, run_route
    from hipad_data.testing.camera_planner import CameraConstantVelocity

    t0 = int(clip.ego.timestamp_ns[0])
    ego = clip.ego
    shift = matrix_from_pose(np.array([0.0, 1.0, 0.0]), np.array([1.0, 0.0, 0.0, 0.0]))
    idx = np.linspace(0, len(ego.timestamp_ns) - 1, ticks).astype(int)
    poses = [stand(matrix_from_pose(ego.translation_m[i], ego.rotation_wxyz[i]) @ shift) for i in idx]
    times = [(int(ego.timestamp_ns[i]) - t0) * 1e-9 for i in idx]
    r.render(times[0], np.broadcast_to(poses[0], (6, 4, 4)))  # warm-up
    c0, p0 = time.perf_counter(), time.process_time()
    for t, p in zip(times, poses, strict=True):
        r.render(t, np.broadcast_to(p, (6, 4, 4)))
    render_ms = (time.perf_counter() - c0) / len(times) * 1e3
    render_cpu = (time.process_time() - p0) / len(times) * 1e3
    files = [[(data_root / p).read_bytes() for p in row] for row in clip.cameras.image_path]
    c0, p0 = time.perf_counter(), time.process_time()
    n = 0
    for _ in range(max(1, ticks // len(files))):
        for row in files:
            for b in row:
                cv2.imdecode(np.frombuffer(b, np.uint8), cv2.IMREAD_COLOR)
            n += 1
    floor_ms = (time.perf_counter() - c0) / n * 1e3
    floor_cpu = (time.process_time() - p0) / n * 1e3
    w, h = r.image_size
    print(f"{label}six cameras {w} x {h}: render {render_ms:.1f} ms wall / {render_cpu:.1f} ms CPU per tick; "
          f"JPEG-decode floor {floor_ms:.1f} ms wall / {floor_cpu:.1f} ms CPU per frame; render / floor "
          f"{render_ms / floor_ms:.2f}x wall, {render_cpu / floor_cpu:.2f}x CPU")
    for name, cfg, rend in (("log images (gate off)", SimConfig(pose_gate=None), None),
                            ("render every 20 Hz tick", SimConfig(), r),
                            (f"render at {low_hz:g} Hz", SimConfig(camera_hz=low_hz), r)):
        c0, p0 = time.perf_counter(), time.process_time()
        out = run_route(clip, CameraConstantVelocity(), cfg, rend)
        wall, cpu = time.perf_counter() - c0, time.process_time() - p0
        n_ticks = round(out.outcome.duration_game_s / 0.05)
        print(f"route {name:24s}: {n_ticks} ticks, {out.camera_renders:3d} renders, {wall * 1e3 / n_ticks:6.1f} ms "
              f"wall / {cpu * 1e3 / n_ticks:6.1f} ms CPU per tick, {out.outcome.duration_game_s / cpu:6.2f}x real "
              "time per core")

if __name__ == "__main__":
    main()
