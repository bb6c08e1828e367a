"""Benchmark: lidar depth targets (``hipad_data.loader.depth_targets.depth_maps``) against the reference's
per-camera algorithm, and the synthetic sweep's ray casting.

    python benchmarks/bench_depth_targets.py [--repeat 20]

Synthesises one nuScenes scene with ``--with-lidar``, converts it, and on one keyframe (6 cameras, 640 x 352,
strides 4 / 8 / 16) times in the same run:
  (a) the peer: SparseDrive's ``MultiScaleDepthMapGenerator`` algorithm as its source states it (per camera:
      project, round, mask, sort far to near, clip, then one fancy-indexed assignment per stride, -1 background),
      re-stated here for timing and for an equality check;
  (b) ``depth_maps`` (all cameras at once, the nearest point per cell chosen by a lexsort);
prints ms per keyframe and the ratio, and checks that both give the same targets (background -1 vs 0 aside).
Then the ray casting of one sweep (``cast_sweep``) in ms.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np

from hipad_data.cache import ClipStore
from hipad_data.converters import nuscenes
from hipad_data.converters.driver import run_conversion
from hipad_data.geometry import matrix_from_pose
from hipad_data.loader import LoaderConfig, build_sample
from hipad_data.loader.depth_targets import DEPTH_STRIDES, depth_maps, read_lidar_points
from hipad_data.testing.nuscenes.generator import LIDAR_ROTATION, SynthConfig, generate
from hipad_data.testing.nuscenes.lidar import cast_sweep


def peer(points_lidar: np.ndarray, lidar2img: np.ndarray, wh: tuple[int, int],
         strides: tuple[int, ...] = DEPTH_STRIDES, max_depth: float = 60.0) -> list[np.ndarray]:
    """SparseDrive's algorithm (transform.py ``MultiScaleDepthMapGenerator.__call__``), restated per camera."""
    w_img, h_img = wh
    pts = points_lidar[:, :3]
    per_stride: list[list[np.ndarray]] = [[] for _ in strides]
    for m in lidar2img:
        p = pts @ m[:3, :3].T + m[:3, 3]
        p[:, :2] /= p[:, 2:3]
        u, v, d = np.round(p[:, 0]).astype(np.int32), np.round(p[:, 1]).astype(np.int32), p[:, 2]
        keep = (v >= 0) & (v < h_img) & (u >= 0) & (u < w_img) & (d >= 0.1)
        u, v, d = u[keep], v[keep], d[keep]
        far_first = np.argsort(d)[::-1]
        u, v, d = u[far_first], v[far_first], np.clip(d[far_first], 0.1, max_depth)
        for j, s in enumerate(strides):
            dm = -np.ones((int(h_img / s), int(w_img / s)), np.float32)
            dm[np.floor(v / s).astype(np.int32), np.floor(u / s).astype(np.int32)] = d
            per_stride[j].append(dm)
    return [np.stack(x) for x in per_stride]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--repeat", type=int, default=20)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        generate(root / "data", SynthConfig(n_scenes=1, samples_per_scene=4, seed=1, with_lidar=True))
        run_conversion(nuscenes.convert, nuscenes.list_units(root / "data", "v1.0-mini"), root / "cache",
                       executor="serial")
        store = ClipStore(root / "cache")
        clip = store.open(store.clip_ids()[0])
        cfg = LoaderConfig(image_root=str(root / "data"), load_images=False)
        sample = build_sample(clip, 2, config=cfg)
        points = read_lidar_points(root / "data" / str(clip.keyframes.extra["lidar_path"][2]))
        assert clip.ego_from_lidar is not None
        ego_from_lidar = np.asarray(clip.ego_from_lidar)
        img_from_ego = sample["image_from_ego"]
        lidar2img = img_from_ego @ ego_from_lidar
        ego = points[:, :3].astype(np.float64) @ ego_from_lidar[:3, :3].T + ego_from_lidar[:3, 3]

        def timed(fn: object) -> float:
            best = np.inf
            for _ in range(args.repeat):
                t = time.perf_counter()
                fn()  # type: ignore[operator]
                best = min(best, time.perf_counter() - t)
            return best * 1e3

        t_peer = timed(lambda: peer(points, lidar2img, cfg.final_wh))
        t_ours = timed(lambda: depth_maps(ego, img_from_ego, cfg.final_wh))
        ref = peer(points, lidar2img, cfg.final_wh)
        ours = depth_maps(ego, img_from_ego, cfg.final_wh)
        same = all(np.allclose(np.where(r < 0, 0, r), o, rtol=1e-5) for r, o in zip(ref, ours, strict=True))
        n_cells = sum(int((o > 0).sum()) for o in ours)
        print(f"{len(points)} points, 6 cameras, {n_cells} target cells over strides {DEPTH_STRIDES}")
        print(f"peer (SparseDrive, per camera)  {t_peer:7.2f} ms / keyframe")
        print(f"depth_maps                      {t_ours:7.2f} ms / keyframe   ratio peer / ours {t_peer / t_ours:.2f}")
        print(f"same targets as the peer: {same}")
        pose = matrix_from_pose(np.array([0.94, 0.0, 1.84]), np.array(LIDAR_ROTATION))
        centers = np.random.default_rng(0).uniform([-40, -40, 0.8], [40, 40, 1.0], (40, 3))
        lwh = np.tile([4.5, 1.9, 1.7], (40, 1))
        t_cast = timed(lambda: cast_sweep(pose, centers, lwh, np.zeros(40)))
        print(f"cast_sweep (11520 rays, 40 boxes) {t_cast:7.2f} ms / sweep")


if __name__ == "__main__":
    main()
