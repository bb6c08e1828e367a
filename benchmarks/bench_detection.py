"""Benchmark: nuscenes-devkit ``DetectionEval.main`` vs ``hipad-eval --metrics detection``, whole processes.

    python benchmarks/bench_detection.py [--scenes 50] [--boxes 300] [--repeat 3]

Synthesises v1.0-trainval-format tables whose ``val`` split holds 1000 samples (25 val scenes x 40), converts
the val scenes, writes a submission with about ``--boxes`` predictions per sample (GT with noise plus seeded
false positives), then times both evaluators end to end (process start, loading, evaluation) on the same files,
``--repeat`` times each, alternating, and prints every run, the ratio of the medians and both mAP / NDS (which
must agree).
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _measure import measure
from nuscenes_reference_check import REPO, ensure_venv

DEVKIT = ("import sys, json; from nuscenes.nuscenes import NuScenes; "
          "from nuscenes.eval.detection.config import config_factory; "
          "from nuscenes.eval.detection.evaluate import DetectionEval; "
          "nusc = NuScenes('v1.0-trainval', sys.argv[1], verbose=False); "
          "ev = DetectionEval(nusc, config_factory('detection_cvpr_2019'), sys.argv[2], 'val', sys.argv[3], "
          "verbose=False); m = ev.main(plot_examples=0, render_curves=False); "
          "print(json.dumps({'mAP': m['mean_ap'], 'NDS': m['nd_score']}))")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenes", type=int, default=50)
    ap.add_argument("--boxes", type=int, default=300)
    ap.add_argument("--venv", type=Path, default=REPO / ".venv-devkit")
    ap.add_argument("--repeat", type=int, default=3, help="runs of each evaluator; the medians are compared")
    ap.add_argument("--keep", type=Path, default=None, help="keep the data, cache and submission here")
    args = ap.parse_args()
    python = ensure_venv(args.venv)
    hd = [sys.executable, "-m", "hipad_data.cli.data_app"]
    with tempfile.TemporaryDirectory() as t:
        tmp = args.keep or Path(t)
        tmp.mkdir(parents=True, exist_ok=True)
        data, cache = tmp / "data", tmp / "cache"
        subprocess.run([*hd, "synth", "nuscenes", "--out", str(data), "--version", "v1.0-trainval", "--scenes",
                        str(args.scenes), "--samples-per-scene", "40", "--seed", "5"], check=True, capture_output=True)
        subprocess.run([*hd, "convert", "nuscenes", "--dataroot", str(data), "--version", "v1.0-trainval", "--split",
                        "val", "--out", str(cache), "--workers", "2"], check=True, capture_output=True)
        noisy = tmp / "noisy.json"
        subprocess.run([*hd, "baseline", "--kind", "gt-noise", "--cache", str(cache), "--out", str(noisy)],
                       check=True, capture_output=True)
        doc = json.loads(noisy.read_text())
        rng = np.random.default_rng(0)
        classes = ["car", "truck", "bus", "trailer", "construction_vehicle", "pedestrian", "motorcycle", "bicycle",
                   "traffic_cone", "barrier"]
        results = {}
        for token, entry in doc["results"].items():
            boxes = entry["boxes"]
            ref = boxes[0]["translation"] if boxes else [0.0, 0.0, 0.0]
            while len(boxes) < args.boxes:
                a, d = rng.uniform(-math.pi, math.pi), rng.uniform(0, 50)
                boxes.append({"sample_token": token, "translation": [ref[0] + d * math.cos(a),
                                                                     ref[1] + d * math.sin(a), ref[2]],
                              "size": [1.9, 4.5, 1.6], "rotation": [1.0, 0.0, 0.0, 0.0], "velocity": [0.0, 0.0],
                              "detection_name": classes[int(rng.integers(0, 10))],
                              "detection_score": float(rng.uniform(0, 0.6)), "attribute_name": ""})
            results[token] = boxes
        sub = tmp / "submission.json"
        sub.write_text(json.dumps({"meta": {"use_camera": True, "use_lidar": False, "use_radar": False,
                                            "use_map": False, "use_external": False}, "results": results}))
        n_samples, n_boxes = len(results), sum(len(v) for v in results.values())
        print(f"{n_samples} samples, {n_boxes} predictions ({n_boxes / n_samples:.0f} per sample)")
        (tmp / "devkit-out").mkdir()
        devs, ours_runs = [], []
        for _ in range(args.repeat):
            dev = measure([str(python), "-c", DEVKIT, str(data), str(sub), str(tmp / "devkit-out")])
            if dev.returncode:
                print(dev.output)
                return 1
            ours = measure([*hd[:1], "-m", "hipad_data.cli.eval_app", "--pred", str(sub), "--cache", str(cache),
                            "--metrics", "detection", "--out", str(tmp / "report.json")])
            if ours.returncode:
                print(ours.output)
                return 1
            devs.append(dev)
            ours_runs.append(ours)
        dm = json.loads(devs[0].output.strip().splitlines()[-1])
        om = json.loads((tmp / "report.json").read_text())["detection"]
    dev_s = statistics.median(m.seconds for m in devs)
    ours_s = statistics.median(m.seconds for m in ours_runs)
    runs = ", ".join(f"{d.seconds:.1f}/{o.seconds:.2f}" for d, o in zip(devs, ours_runs, strict=True))
    print(f"nuscenes-devkit 1.2.0 DetectionEval.main: {dev_s:6.1f} s (median of {args.repeat}), peak "
          f"{max(m.peak_rss_mb for m in devs):6.0f} MB, mAP {dm['mAP']:.6f} NDS {dm['NDS']:.6f}")
    print(f"hipad-eval --metrics detection      : {ours_s:6.2f} s (median of {args.repeat}), peak "
          f"{max(m.peak_rss_mb for m in ours_runs):6.0f} MB, mAP {om['mAP']:.6f} NDS {om['NDS']:.6f}")
    print(f"runs (devkit s / hipad-eval s): {runs}")
    print(f"speed-up: {dev_s / ours_s:.1f}x (per run: "
          f"{', '.join(f'{d.seconds / o.seconds:.1f}x' for d, o in zip(devs, ours_runs, strict=True))}); "
          f"numbers agree: {abs(dm['mAP'] - om['mAP']) < 1e-9 and abs(dm['NDS'] - om['NDS']) < 1e-9}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
