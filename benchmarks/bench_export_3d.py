"""Benchmark: ``export-3d`` (one keyframe as a GLB) against trimesh's own GLB writer and a straightforward build.

    python benchmarks/bench_export_3d.py [--boxes 400] [--lines 1000] [--polygons 100] [--repeat 5]

One made-up keyframe (``hipad_data.testing.clips.make_clip``) with ``--boxes`` agent boxes and a map of
``--lines`` polylines (20 points each) and ``--polygons`` ped-crossing polygons (8 points), four GT plans of six
points. Times, in one process, best of ``--repeat``:
  (a) ``keyframe_scene`` + ``glb_bytes``: the whole export (frame change, one node per box, layers, triangulation,
      serialisation);
  (b) the floor: ``scene.export(file_type="glb")`` of the scene (a) built, i.e. trimesh serialising exactly the same
      nodes and geometry, nothing else;
  (c) the straightforward build a user would write with trimesh's documented calls, on the same keyframe: per box
      ``trimesh.creation.box(extents=size, transform=ego_from_box)`` added as its own geometry, per map element a
      ``trimesh.load_path`` of its points, per polygon ``trimesh.creation.extrude_polygon``-free flat mesh from the
      same constrained Delaunay triangles, then ``scene.export``. It bakes every box into float32 vertices (so its
      centres are only float32-exact) and writes one mesh per box instead of one per colour.
Printed: each time, (a) / (b) (the cost above serialisation) and (c) / (a).
"""

from __future__ import annotations

import argparse
import dataclasses
import time
from collections.abc import Callable
from typing import Any

import numpy as np
import shapely
import trimesh

from hipad_data._arrays import strings
from hipad_data.clip import Clip, MapElements
from hipad_data.export.gltf import ego_from_world, glb_bytes, keyframe_scene
from hipad_data.geometry import matrix_from_pose, transform_points
from hipad_data.testing.clips import make_clip


def _clip(n_boxes: int, n_lines: int, n_polys: int) -> Clip:
    clip = make_clip(0, n_frames=3, agents_per_frame=n_boxes)
    rng = np.random.default_rng(0)
    k = clip.keyframes
    centre = k.ego_translation_m[1]
    pts, offs, kinds, poly = [], [0], [], []
    for i in range(n_lines + n_polys):
        is_poly = i >= n_lines
        n = 8 if is_poly else 20
        if is_poly:
            ang = np.sort(rng.uniform(0, 2 * np.pi, n))
            xy = rng.uniform(-60, 60, 2) + np.column_stack([np.cos(ang), np.sin(ang)]) * rng.uniform(2, 5)
        else:
            xy = rng.uniform(-60, 60, 2) + np.cumsum(rng.normal(0, 1, (n, 2)) + np.array([1.0, 0.0]), axis=0)
        pts.append(np.column_stack([xy + centre[:2], np.full(n, centre[2])]))
        offs.append(offs[-1] + n)
        kinds.append("ped_crossing" if is_poly else ("lane_divider", "road_boundary", "lane_centerline")[i % 3])
        poly.append(is_poly)
    mp = MapElements(strings([f"e{i}" for i in range(len(kinds))]), strings(kinds), strings([""] * len(kinds)),
                     np.array(poly), np.array(offs, np.int64), np.concatenate(pts))
    return dataclasses.replace(clip, map=mp)


def _plans() -> dict[str, np.ndarray]:
    t = np.arange(1, 7, dtype=float)[:, None]
    return {f"gt/{n}": np.column_stack([t[:, 0] * s, 0.05 * t[:, 0] ** 2]) for n, s in
            (("temporal_2hz", 2.5), ("temporal_5hz", 1.0), ("spatial_2m", 2.0), ("spatial_5m", 5.0))}


def _straightforward(clip: Clip, frame: int, plans: dict[str, np.ndarray]) -> bytes:
    e_from_w = ego_from_world(clip, frame)
    scene = trimesh.Scene()
    a, sl = clip.agents, clip.agents_at(frame)
    for r in range(sl.start, sl.stop):
        m = e_from_w @ matrix_from_pose(a.center_m[r], a.rotation_wxyz[r])
        scene.add_geometry(trimesh.creation.box(extents=a.size_m[r], transform=m),
                           node_name=f"{a.category[r]}/{a.track_id[r]}")
    mp = clip.map
    pts = transform_points(e_from_w, mp.points_m)
    for k in range(len(mp)):
        p = pts[mp.point_offsets[k]:mp.point_offsets[k + 1]]
        if mp.is_polygon[k]:
            tris = shapely.get_parts(shapely.constrained_delaunay_triangles(shapely.Polygon(p[:, :2])))
            v = np.concatenate([np.column_stack([np.asarray(t.exterior.coords)[:3], np.full(3, p[:, 2].mean())])
                                for t in tris])
            scene.add_geometry(trimesh.Trimesh(v, np.arange(len(v)).reshape(-1, 3), process=False),
                               node_name=f"map/{mp.element_id[k]}")
        else:
            scene.add_geometry(trimesh.load_path(p), node_name=f"map/{mp.element_id[k]}")
    for key, xy in plans.items():
        p = np.column_stack([xy, np.zeros(len(xy))])
        scene.add_geometry(trimesh.load_path(np.concatenate([np.zeros((1, 3)), p])), node_name=f"plan/{key}")
    return bytes(scene.export(file_type="glb"))  # type: ignore[no-untyped-call]


def _best(fn: Callable[[], Any], repeat: int) -> float:
    best = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def main() -> None:
    """Command line: see the module docstring."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--boxes", type=int, default=400)
    ap.add_argument("--lines", type=int, default=1000)
    ap.add_argument("--polygons", type=int, default=100)
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args()
    clip, plans = _clip(args.boxes, args.lines, args.polygons), _plans()
    scene = keyframe_scene(clip, 1, plans)
    ours = _best(lambda: glb_bytes(keyframe_scene(clip, 1, plans)), args.repeat)
    floor = _best(lambda: scene.export(file_type="glb"), args.repeat)
    plain = _best(lambda: _straightforward(clip, 1, plans), args.repeat)
    size, plain_size = len(glb_bytes(scene)), len(_straightforward(clip, 1, plans))
    print(f"keyframe: {args.boxes} boxes, {args.lines} polylines x 20 points, {args.polygons} polygons, 4 plans; "
          f"trimesh {trimesh.__version__}; best of {args.repeat}")
    print(f"(a) export-3d (build + GLB):              {ours * 1e3:8.1f} ms  ({size / 1e6:.2f} MB)")
    print(f"(b) floor: trimesh GLB writer, same scene: {floor * 1e3:8.1f} ms")
    print(f"(c) straightforward trimesh build + GLB:  {plain * 1e3:8.1f} ms  ({plain_size / 1e6:.2f} MB)")
    print(f"(a) / (b) = {ours / floor:.2f}   (c) / (a) = {plain / ours:.2f}")


if __name__ == "__main__":
    main()
