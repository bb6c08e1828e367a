"""Reference check: nuscenes-devkit 1.2.0 reads the synthetic LIDAR_TOP files and projects them as the loader does.

    python benchmarks/nuscenes_lidar_reference_check.py [--venv .venv-devkit] [--scenes 2] [--samples 4] \\
        [--precision float64|float32]

Uses the devkit environment of ``nuscenes_reference_check.py`` (created there). Synthesises a v1.0-mini set with
``--with-lidar --with-images``, converts it, then inside the devkit environment, for every keyframe:
  - ``LidarPointCloud.from_file`` reads the ``.pcd.bin``; its points go to the global frame with the devkit's
    calibrated_sensor and ego_pose (ground points must lie at z = 0, box points inside ``get_boxes`` boxes);
  - ``NuScenesExplorer.map_pointcloud_to_image`` projects them into each camera (through the ego pose at the
    image's timestamp; min_dist 1 m; pixels strictly inside a 1 px border).
Back here the loader's chain (``ego_from_lidar``, then ``image_from_ego`` of a sample at full resolution, no
augmentation) must give the same points, pixels and depths (to 1e-6 with ``--precision float64``; see TOLERANCE).
Exit code 0 when so.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import textwrap
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
#: As the devkit runs: it moves the points through the global frame in float32 (``LidarPointCloud.translate`` adds in
#: place to its float32 array), and the synthetic scenes lie 400 .. 2500 m from the origin, where a float32 step is
#: 3e-5 .. 2.4e-4 m: a few such steps, seen from 1 m away through f = 1266 px, reach a few 0.01 px. With the points
#: promoted to float64 first (``--precision float64``) the same algorithm must agree to 1e-6.
TOLERANCE = {"float32": (0.2, 2e-3), "float64": (1e-6, 1e-6)}

DEVKIT_SIDE = textwrap.dedent('''
    import json, os, sys
    import numpy as np
    from nuscenes.nuscenes import NuScenes, NuScenesExplorer
    from nuscenes.utils.data_classes import LidarPointCloud
    from nuscenes.utils.geometry_utils import points_in_box
    from pyquaternion import Quaternion

    if sys.argv[3] == "float64":  # the devkit's algorithm, with the file's points promoted to float64 first
        _read = LidarPointCloud.from_file
        LidarPointCloud.from_file = classmethod(lambda cls, f: cls(_read(f).points.astype(np.float64)))
    nusc = NuScenes("v1.0-mini", sys.argv[1], verbose=False)
    explorer = NuScenesExplorer(nusc)
    out = {"samples": [], "ground_z_max": 0.0, "box_points": 0, "box_points_inside": 0}
    for s in nusc.sample:
        sd = nusc.get("sample_data", s["data"]["LIDAR_TOP"])
        raw = np.fromfile(os.path.join(nusc.dataroot, sd["filename"]), dtype=np.float32).reshape(-1, 5)
        pc = LidarPointCloud.from_file(os.path.join(nusc.dataroot, sd["filename"]))
        cs = nusc.get("calibrated_sensor", sd["calibrated_sensor_token"])
        ep = nusc.get("ego_pose", sd["ego_pose_token"])
        pc.rotate(Quaternion(cs["rotation"]).rotation_matrix)
        pc.translate(np.array(cs["translation"]))
        pc.rotate(Quaternion(ep["rotation"]).rotation_matrix)
        pc.translate(np.array(ep["translation"]))
        ground = raw[:, 3] < 50
        out["ground_z_max"] = max(out["ground_z_max"], float(np.abs(pc.points[2, ground]).max()))
        inside = np.zeros(pc.points.shape[1], bool)
        for b in nusc.get_boxes(sd["token"]):
            b.wlh = b.wlh + 1e-3
            inside |= points_in_box(b, pc.points[:3])
        out["box_points"] += int((~ground).sum())
        out["box_points_inside"] += int(inside[~ground].sum())
        cams = {}
        for ch in ("CAM_FRONT", "CAM_FRONT_RIGHT", "CAM_FRONT_LEFT", "CAM_BACK", "CAM_BACK_LEFT", "CAM_BACK_RIGHT"):
            pts, depth, _ = explorer.map_pointcloud_to_image(s["data"]["LIDAR_TOP"], s["data"][ch])
            cams[ch] = {"uv": pts[:2].T.tolist(), "depth": depth.tolist()}
        out["samples"].append({"token": s["token"], "n_points": int(raw.shape[0]), "cams": cams})
    json.dump(out, open(sys.argv[2], "w"))
''')


def compare(data: Path, cache: Path, ref: dict, tol: tuple[float, float]) -> list[str]:
    """The loader's projection of the same points against the devkit's, per sample and camera."""
    from hipad_data.cache import ClipStore
    from hipad_data.loader import LoaderConfig, build_sample
    from hipad_data.loader.depth_targets import project_points, read_lidar_points

    problems = []
    if ref["ground_z_max"] > 1e-5:
        problems.append(f"ground points off z = 0 by {ref['ground_z_max']}")
    if ref["box_points_inside"] != ref["box_points"]:
        problems.append(f"{ref['box_points'] - ref['box_points_inside']} box points outside the devkit's boxes")
    by_token = {s["token"]: s for s in ref["samples"]}
    cfg = LoaderConfig(final_wh=(1600, 900), test_resize=1.0, test_crop=(0, 0, 1600, 900), load_images=False,
                       image_root=str(data))
    store = ClipStore(cache)
    n = 0
    worst = np.zeros(2)
    for cid in store.clip_ids():
        clip = store.open(cid)
        for k in range(clip.n_frames):
            want = by_token[str(clip.keyframes.token[k])]
            sample = build_sample(clip, k, config=cfg)
            pts = read_lidar_points(data / str(clip.keyframes.extra["lidar_path"][k]))
            m = np.asarray(clip.ego_from_lidar)
            ego = pts[:, :3].astype(np.float64) @ m[:3, :3].T + m[:3, 3]
            u, v, d = project_points(ego, sample["image_from_ego"])
            for c, name in enumerate(clip.cameras.name):
                keep = (d[c] > 1.0) & (u[c] > 1) & (u[c] < 1599) & (v[c] > 1) & (v[c] < 899)  # the devkit's rule
                ours = np.stack([u[c][keep], v[c][keep], d[c][keep]], axis=1)
                dk = want["cams"][str(name)]
                theirs = np.concatenate([np.asarray(dk["uv"]).reshape(-1, 2), np.asarray(dk["depth"])[:, None]], 1)
                if ours.shape != theirs.shape:
                    problems.append(f"{cid} frame {k} {name}: {len(ours)} vs the devkit's {len(theirs)} points")
                    continue
                err = np.abs(ours - theirs).max(axis=0) if len(ours) else np.zeros(3)
                worst[:] = np.maximum(worst, [err[:2].max(), err[2]])
                if err[:2].max() > tol[0] or err[2] > tol[1]:
                    problems.append(f"{cid} frame {k} {name}: pixel error {err[:2].max():.3g}, depth {err[2]:.3g}")
                n += len(ours)
    print(f"{n} projected points compared with the devkit's map_pointcloud_to_image: max error {worst[0]:.3g} px, "
          f"{worst[1]:.3g} m")
    return problems


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--venv", type=Path, default=REPO / ".venv-devkit")
    ap.add_argument("--scenes", type=int, default=2)
    ap.add_argument("--samples", type=int, default=4)
    ap.add_argument("--precision", choices=("float32", "float64"), default="float64",
                    help="the devkit as it runs (float32 points) or with the points promoted to float64")
    args = ap.parse_args()
    python = args.venv / "bin" / "python"
    if not python.exists():
        print(f"no devkit environment at {args.venv}: run benchmarks/nuscenes_reference_check.py first")
        return 2
    with tempfile.TemporaryDirectory() as tmp:
        data, cache = Path(tmp) / "data", Path(tmp) / "cache"
        hd = [sys.executable, "-m", "hipad_data.cli.data_app"]
        subprocess.run([*hd, "synth", "nuscenes", "--out", str(data), "--scenes", str(args.scenes),
                        "--samples-per-scene", str(args.samples), "--with-lidar", "--with-images"], check=True)
        subprocess.run([*hd, "convert", "nuscenes", "--dataroot", str(data), "--version", "v1.0-mini",
                        "--out", str(cache)], check=True)
        script, ref_path = Path(tmp) / "devkit_side.py", Path(tmp) / "ref.json"
        script.write_text(DEVKIT_SIDE)
        proc = subprocess.run([str(python), str(script), str(data), str(ref_path), args.precision],
                              capture_output=True, text=True)
        if proc.returncode:
            print(proc.stderr)
            return 1
        ref = json.loads(ref_path.read_text())
        print(f"devkit: {len(ref['samples'])} sweeps read, ground |z| <= {ref['ground_z_max']:.2g} m, "
              f"{ref['box_points_inside']} / {ref['box_points']} box points inside its boxes")
        problems = compare(data, cache, ref, TOLERANCE[args.precision])
    for p in problems[:20]:
        print("MISMATCH", p)
    print("OK: the devkit reads and projects the lidar files as the loader does" if not problems
          else f"{len(problems)} mismatches")
    return 1 if problems else 0


if __name__ == "__main__":
    raise SystemExit(main())
