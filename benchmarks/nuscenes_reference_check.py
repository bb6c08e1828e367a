"""Reference check: nuscenes-devkit 1.2.0 loads the synthetic data, evaluates on it, and agrees with the cache.

    python benchmarks/nuscenes_reference_check.py [--venv .venv-devkit] [--scenes 6] [--samples 30]

It creates (once) a separate virtual environment with ``nuscenes-devkit==1.2.0``, ``numpy<2``, ``pandas<3`` and
``motmetrics==1.4.0`` (the devkit pins numpy<2, so it cannot share ours), synthesises a v1.0-mini dataset,
converts it with ``hipad-data convert nuscenes``, then inside the devkit environment:
  - ``NuScenes()`` loads the tables and ``NuScenesMap`` loads every map expansion;
  - for every keyframe it dumps the ego pose of the sample's LIDAR_TOP sample_data, and for every annotation
    the centre, size, yaw and ``box_velocity``; for every lane ``discretize_lane`` at 1 m;
  - ``DetectionEval`` runs on ``mini_val`` with the GT boxes as predictions.
Back here it compares everything with the cache: ego poses, boxes and velocities to 1e-6 with NaN velocities in
the same places, lane centre lines to 1e-6. Exit code 0 when everything agrees.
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
import shapely

REPO = Path(__file__).resolve().parents[1]
DEVKIT_REQUIREMENTS = ["nuscenes-devkit==1.2.0", "numpy<2", "pandas<3", "motmetrics==1.4.0"]

DEVKIT_SIDE = textwrap.dedent('''
    import json, sys
    import numpy as np
    from nuscenes.nuscenes import NuScenes
    from nuscenes.eval.common.utils import quaternion_yaw
    from nuscenes.map_expansion.map_api import NuScenesMap
    from nuscenes.map_expansion.arcline_path_utils import discretize_lane
    from pyquaternion import Quaternion
    import nuscenes

    dataroot, out = sys.argv[1], sys.argv[2]
    nusc = NuScenes("v1.0-mini", dataroot, verbose=False)
    frames, boxes = {}, {}
    for s in nusc.sample:
        sd = nusc.get("sample_data", s["data"]["LIDAR_TOP"])
        pose = nusc.get("ego_pose", sd["ego_pose_token"])
        frames[s["token"]] = pose["translation"] + pose["rotation"]
    for a in nusc.sample_annotation:
        v = nusc.box_velocity(a["token"])[:2]
        yaw = quaternion_yaw(Quaternion(a["rotation"]))
        boxes[a["token"]] = a["translation"] + a["size"] + [yaw] + [None if np.isnan(x) else float(x) for x in v]
    lanes = {}
    for loc in ["singapore-onenorth", "boston-seaport", "singapore-queenstown", "singapore-hollandvillage"]:
        m = NuScenesMap(dataroot, loc)
        for lane in m.lane:
            lanes[lane["token"]] = [list(p[:2]) for p in discretize_lane(m.arcline_path_3[lane["token"]], 1.0)]
    json.dump({"devkit": nuscenes.__version__ if hasattr(nuscenes, "__version__") else "1.2.0",
               "frames": frames, "boxes": boxes, "lanes": lanes, "n_samples": len(nusc.sample)}, open(out, "w"))

    # The devkit evaluates on the data: GT boxes submitted as predictions on mini_val.
    from nuscenes.eval.detection.config import config_factory
    from nuscenes.eval.detection.evaluate import DetectionEval
    from nuscenes.eval.common.loaders import load_gt
    from nuscenes.eval.detection.data_classes import DetectionBox
    import os, tempfile
    gt = load_gt(nusc, "mini_val", DetectionBox, verbose=False)
    results = {tok: [dict(b.serialize(), detection_score=1.0) for b in gt[tok]] for tok in gt.sample_tokens}
    sub = {"meta": {"use_camera": False, "use_lidar": True, "use_radar": False, "use_map": False,
                    "use_external": False}, "results": results}
    d = tempfile.mkdtemp()
    path = os.path.join(d, "sub.json")
    json.dump(sub, open(path, "w"), default=lambda o: o.tolist())
    ev = DetectionEval(nusc, config_factory("detection_cvpr_2019"), path, "mini_val", d, verbose=False)
    metrics, _ = ev.evaluate()
    print(json.dumps({"mAP": metrics.mean_ap, "NDS": metrics.nd_score}))
''')


def ensure_venv(venv: Path) -> Path:
    python = venv / "bin" / "python"
    if not python.exists():
        print(f"creating {venv} with {' '.join(DEVKIT_REQUIREMENTS)} ...", flush=True)
        subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True)
        subprocess.run([str(python), "-m", "pip", "install", "-q", *DEVKIT_REQUIREMENTS], check=True)
    return python


def compare(cache_dir: Path, ref: dict, tol: float = 1e-6) -> list[str]:
    from hipad_data.cache import ClipStore

    problems: list[str] = []
    store = ClipStore(cache_dir)
    n_frames = n_boxes = n_nan = 0
    lanes_seen = 0
    for clip in store:
        for i, token in enumerate(clip.keyframes.token):
            want = np.array(ref["frames"][str(token)])
            got = np.concatenate([clip.keyframes.ego_translation_m[i], clip.keyframes.ego_rotation_wxyz[i]])
            if not np.allclose(got, want, atol=tol, rtol=0):
                problems.append(f"{clip.clip_id} frame {token}: ego pose {got} != devkit {want}")
            n_frames += 1
        a = clip.agents
        for k, token in enumerate(a.token):
            r = ref["boxes"][str(token)]
            center, wlh, yaw, vel = np.array(r[:3]), np.array(r[3:6]), r[6], r[7:9]
            if not np.allclose(a.center_m[k], center, atol=tol, rtol=0):
                problems.append(f"{token}: centre {a.center_m[k]} != {center}")
            if not np.allclose(a.size_m[k], wlh[[1, 0, 2]], atol=tol, rtol=0):
                problems.append(f"{token}: size (l, w, h) {a.size_m[k]} != devkit (w, l, h) {wlh}")
            if abs((a.yaw_rad[k] - yaw + np.pi) % (2 * np.pi) - np.pi) > tol:
                problems.append(f"{token}: yaw {a.yaw_rad[k]} != {yaw}")
            ref_nan = vel[0] is None
            got_nan = bool(np.isnan(a.velocity_mps[k]).any())
            if ref_nan != got_nan:
                problems.append(f"{token}: velocity NaN mismatch (cache {a.velocity_mps[k]}, devkit {vel})")
            elif not ref_nan and not np.allclose(a.velocity_mps[k], vel, atol=tol, rtol=0):
                problems.append(f"{token}: velocity {a.velocity_mps[k]} != {vel}")
            n_boxes += 1
            n_nan += ref_nan
        m = clip.map
        for k in np.nonzero(m.kind == "lane_centerline")[0]:
            lane = str(m.element_id[k]).split("#")[0]
            if "#" in str(m.element_id[k]) or lane not in ref["lanes"]:
                continue
            ours = m.points(int(k))[:, :2]
            theirs = np.array(ref["lanes"][lane])
            # Cropping may cut a lane where it leaves the region, adding one new end point per cut: every point
            # must lie on the devkit's polyline, and all but the cut ends must be devkit vertices.
            on_line = shapely.distance(shapely.points(ours), shapely.LineString(theirs))
            vertex = np.min(np.linalg.norm(ours[:, None] - theirs[None], axis=2), axis=1)
            if on_line.max() > tol or int((vertex > tol).sum()) > 2:
                problems.append(f"lane {lane}: centre line differs from discretize_lane "
                                f"({on_line.max():.3g} m off the line, {int((vertex > tol).sum())} non-vertices)")
            lanes_seen += 1
    total = ref["n_samples"]
    if n_frames != total:
        problems.append(f"cache holds {n_frames} keyframes, devkit {total}")
    if n_boxes != len(ref["boxes"]):
        problems.append(f"cache holds {n_boxes} boxes, devkit {len(ref['boxes'])}")
    print(f"compared {n_frames} keyframe ego poses, {n_boxes} boxes ({n_nan} with NaN velocity), "
          f"{lanes_seen} lane centre lines")
    return problems


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--venv", type=Path, default=REPO / ".venv-devkit")
    ap.add_argument("--scenes", type=int, default=6)
    ap.add_argument("--samples", type=int, default=30)
    args = ap.parse_args()
    python = ensure_venv(args.venv)
    with tempfile.TemporaryDirectory() as tmp:
        data, cache, ref_path = Path(tmp) / "data", Path(tmp) / "cache", Path(tmp) / "ref.json"
        hd = [sys.executable, "-m", "hipad_data.cli.data_app"]
        subprocess.run([*hd, "synth", "nuscenes", "--out", str(data), "--scenes", str(args.scenes),
                        "--samples-per-scene", str(args.samples)], check=True)
        subprocess.run([*hd, "convert", "nuscenes", "--dataroot", str(data), "--version", "v1.0-mini",
                        "--out", str(cache)], check=True)
        script = Path(tmp) / "devkit_side.py"
        script.write_text(DEVKIT_SIDE)
        proc = subprocess.run([str(python), str(script), str(data), str(ref_path)], capture_output=True,
                              text=True)
        if proc.returncode:
            print(proc.stdout, proc.stderr, sep="\n")
            print("reference check: FAILED (the devkit could not load or evaluate the data)")
            return 1
        ev = json.loads(proc.stdout.strip().splitlines()[-1])
        print(f"nuscenes-devkit loaded the data and evaluated GT-as-predictions on mini_val: "
              f"mAP {ev['mAP']:.4f}, NDS {ev['NDS']:.4f}")
        problems = compare(cache, json.loads(ref_path.read_text()))
    for p in problems[:20]:
        print("MISMATCH", p)
    print("reference check:", "FAILED" if problems else "passed")
    return 1 if problems else 0


if __name__ == "__main__":
    raise SystemExit(main())
