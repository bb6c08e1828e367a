"""Per-tick cost of re-rendering the six synthetic Bench2Drive cameras in the log-replay loop (issue 17 item 5).

On one synthetic Bench2Drive left-turn clip (TJunction; six 1600 x 900 cameras as the generator writes them, its
tracks plus the parked car, a traffic light and a stop sign, on a 5 % slope) converted to a cache:

- render: :class:`B2DCameraRenderer.render` of the six cameras at a pose 1 m left of the logged one put on the
  ground (``ground_pose``), per tick;
- floor: decoding the six logged JPEGs of a frame (``cv2.imdecode``, what reading the log's images costs a
  camera-based planner per frame, no augmentation);
- routes: ``run_route`` with the camera-based constant-velocity test planner, cameras from the log (pose gate off),
  re-rendered every 20 Hz tick, and at 10 Hz (``--camera-hz 10``, Bench2Drive's camera rate).

    .venv/bin/python benchmarks/bench_sim_cameras_b2d.py [--ticks 20] [--frames 40]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np


def main() -> None:
    """Build the clip, time each case, print ms per tick and the render / floor ratio."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--ticks", type=int, default=20)
    ap.add_argument("--frames", type=int, default=40, help="10 Hz frames of the clip")
    args = ap.parse_args()
    import cv2

    from hipad_data.cache import ClipStore
    from hipad_data.converters import bench2drive
    from hipad_data.converters.driver import run_conversion
    from hipad_data.geometry import matrix_from_pose
    from hipad_data.sim.log_replay import SimConfig, run_route
    from hipad_data.testing.bench2drive import generate
    from hipad_data.testing.bench2drive_render import renderer_for_clip
    from hipad_data.testing.camera_planner import CameraConstantVelocity

    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        specs = generate(root / "data", root / "maps", n_frames=args.frames, seed=5, images=True, n_clips=2)
        run_conversion(bench2drive.convert, bench2drive.list_units(root / "data", maps=root / "maps"),
                       root / "cache", executor="serial")
        store = ClipStore(root / "cache")
        turn = next(s.folder for s in specs if s.spec.kind == "left_turn")
        clip = next(c for c in map(store.read, store.clip_ids()) if c.provenance.scene_name == turn)
        r = renderer_for_clip(clip)
        t0 = int(clip.ego.timestamp_ns[0])
        ego = clip.ego
        shift = matrix_from_pose(np.array([0.0, 1.0, 0.0]), np.array([1.0, 0.0, 0.0, 0.0]))
        idx = np.linspace(0, len(ego.timestamp_ns) - 1, args.ticks).astype(int)
        poses = [r.ground_pose(matrix_from_pose(ego.translation_m[i], ego.rotation_wxyz[i]) @ shift) for i in idx]
        times = [(int(ego.timestamp_ns[i]) - t0) * 1e-9 for i in idx]
        r.render(times[0], np.broadcast_to(poses[0], (6, 4, 4)))  # warm-up
        c0, p0 = time.perf_counter(), time.process_time()
        for t, p in zip(times, poses, strict=True):
            r.render(t, np.broadcast_to(p, (6, 4, 4)))
        render_ms = (time.perf_counter() - c0) / len(times) * 1e3
        render_cpu = (time.process_time() - p0) / len(times) * 1e3
        files = [[(root / "data" / p).read_bytes() for p in row] for row in clip.cameras.image_path]
        c0, p0 = time.perf_counter(), time.process_time()
        n = 0
        for _ in range(max(1, args.ticks // len(files))):
            for row in files:
                for b in row:
                    cv2.imdecode(np.frombuffer(b, np.uint8), cv2.IMREAD_COLOR)
                n += 1
        floor_ms = (time.perf_counter() - c0) / n * 1e3
        floor_cpu = (time.process_time() - p0) / n * 1e3
        w, h = r.image_size
        print(f"Bench2Drive six cameras {w} x {h}: render {render_ms:.1f} ms wall / {render_cpu:.1f} ms CPU per tick; "
              f"JPEG-decode floor {floor_ms:.1f} ms wall / {floor_cpu:.1f} ms CPU per frame; render / floor "
              f"{render_ms / floor_ms:.2f}x wall, {render_cpu / floor_cpu:.2f}x CPU")
        for label, cfg, rend in (("log images (gate off)", SimConfig(pose_gate=None), None),
                                 ("render every 20 Hz tick", SimConfig(), r),
                                 ("render at 10 Hz", SimConfig(camera_hz=10.0), r)):
            c0, p0 = time.perf_counter(), time.process_time()
            out = run_route(clip, CameraConstantVelocity(), cfg, rend)
            wall, cpu = time.perf_counter() - c0, time.process_time() - p0
            ticks = round(out.outcome.duration_game_s / 0.05)
            print(f"route {label:24s}: {ticks} ticks, {out.camera_renders:3d} renders, {wall * 1e3 / ticks:6.1f} ms "
                  f"wall / {cpu * 1e3 / ticks:6.1f} ms CPU per tick, {out.outcome.duration_game_s / cpu:6.2f}x real "
                  "time per core")


if __name__ == "__main__":
    main()
