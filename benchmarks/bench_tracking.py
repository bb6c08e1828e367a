"""Benchmark: nuscenes-devkit ``TrackingEval`` vs ``hipad-eval --metrics tracking``, whole processes.

    python benchmarks/bench_tracking.py [--scenes 50] [--repeat 1] [--venv /work/devkit-venv]

Synthesises v1.0-trainval-format tables whose ``val`` split holds 1000 samples (25 val scenes x 40, 30 tracks
per scene), converts the val scenes, writes the ``gt-noise`` baseline as a plain nuScenes tracking submission
(identity switches, misses, one-frame false tracks; detection fields removed), then times both evaluators end
to end (process start, loading, evaluation) on the same files, ``--repeat`` times each, alternating, and prints
every run, the ratio of the medians and the numbers of both (every one of the 136 must agree to 1e-9).
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _measure import measure
from nuscenes_reference_check import REPO, ensure_venv
from tracking_reference_check import META, compare, devkit_flat, ours_flat

DEVKIT = ("import sys, json; from nuscenes.eval.common.config import config_factory; "
          "from nuscenes.eval.tracking.evaluate import TrackingEval; "
          "ev = TrackingEval(config_factory('tracking_nips_2019'), sys.argv[2], 'val', sys.argv[3], 'v1.0-trainval', "
          "sys.argv[1], verbose=False); m, _ = ev.evaluate(); "
          "open(sys.argv[3] + '/metrics.json', 'w').write(json.dumps(m.serialize()))")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenes", type=int, default=50)
    ap.add_argument("--venv", type=Path, default=REPO / ".venv-devkit")
    ap.add_argument("--repeat", type=int, default=1, help="runs of each evaluator; the medians are compared")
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
        keep = ("sample_token", "translation", "size", "rotation", "velocity", "tracking_id", "tracking_name",
                "tracking_score")
        results = {tok: [{k: b[k] for k in keep} for b in v["boxes"] if "tracking_id" in b]
                   for tok, v in doc["results"].items()}
        sub = tmp / "submission.json"
        sub.write_text(json.dumps({"meta": META, "results": results}))
        n_samples, n_boxes = len(results), sum(len(v) for v in results.values())
        print(f"{n_samples} samples, {n_boxes} tracked boxes ({n_boxes / n_samples:.0f} per sample)")
        (tmp / "devkit-out").mkdir(exist_ok=True)
        devs, ours_runs = [], []
        for _ in range(args.repeat):
            dev = measure([str(python), "-c", DEVKIT, str(data), str(sub), str(tmp / "devkit-out")])
            if dev.returncode:
                print(dev.output)
                return 1
            ours = measure([*hd[:1], "-m", "hipad_data.cli.eval_app", "--pred", str(sub), "--cache", str(cache),
                            "--metrics", "tracking", "--out", str(tmp / "report.json")])
            if ours.returncode:
                print(ours.output)
                return 1
            devs.append(dev)
            ours_runs.append(ours)
        want = devkit_flat(json.loads((tmp / "devkit-out" / "metrics.json").read_text()))
        report = json.loads((tmp / "report.json").read_text())["tracking"]
        got = ours_flat({**{k: (float("nan") if v is None else v) for k, v in report.items() if k != "per_class"},
                         "per_class": {c: {k: float("nan") if v is None else v for k, v in row.items()}
                                       for c, row in report["per_class"].items()}})
        bad = compare(want, got)
    dev_s = statistics.median(m.seconds for m in devs)
    ours_s = statistics.median(m.seconds for m in ours_runs)
    runs = ", ".join(f"{d.seconds:.1f}/{o.seconds:.2f}" for d, o in zip(devs, ours_runs, strict=True))
    print(f"nuscenes-devkit 1.2.0 TrackingEval: {dev_s:6.1f} s (median of {args.repeat}), peak "
          f"{max(m.peak_rss_mb for m in devs):6.0f} MB, AMOTA {want['amota']:.6f} AMOTP {want['amotp']:.6f} "
          f"MOTA {want['mota']:.6f} IDS {want['ids']:.0f}")
    print(f"hipad-eval --metrics tracking     : {ours_s:6.2f} s (median of {args.repeat}), peak "
          f"{max(m.peak_rss_mb for m in ours_runs):6.0f} MB, AMOTA {got['amota']:.6f} AMOTP {got['amotp']:.6f} "
          f"MOTA {got['mota']:.6f} IDS {got['ids']:.0f}")
    print(f"runs (devkit s / hipad-eval s): {runs}")
    print(f"speed-up: {dev_s / ours_s:.1f}x; numbers agree ({len(want)} to 1e-9): {not bad}")
    for b in bad[:10]:
        print("   ", b)
    return 0 if not bad else 1


if __name__ == "__main__":
    raise SystemExit(main())
