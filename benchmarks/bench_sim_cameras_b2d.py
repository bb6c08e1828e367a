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
from pathlib import Path


def main() -> None:
    """Build the clip, time each case, print ms per tick and the render / floor ratio."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--ticks", type=int, default=20)
    ap.add_argument("--frames", type=int, default=40, help="10 Hz frames of the clip")
    args = ap.parse_args()
    from bench_sim_cameras import measure  # this folder: the same measurement as for nuScenes

    from hipad_data.cache import ClipStore
    from hipad_data.converters import bench2drive
    from hipad_data.converters.driver import run_conversion
    from hipad_data.testing.bench2drive import generate
    from hipad_data.testing.bench2drive_render import renderer_for_clip

    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        specs = generate(root / "data", root / "maps", n_frames=args.frames, seed=5, images=True, n_clips=2)
        run_conversion(bench2drive.convert, bench2drive.list_units(root / "data", maps=root / "maps"),
                       root / "cache", executor="serial")
        store = ClipStore(root / "cache")
        turn = next(s.folder for s in specs if s.spec.kind == "left_turn")
        clip = next(c for c in map(store.read, store.clip_ids()) if c.provenance.scene_name == turn)
        r = renderer_for_clip(clip)
        measure(clip, r, root / "data", args.ticks, "Bench2Drive ", 10.0, stand=r.ground_pose)

if __name__ == "__main__":
    main()
