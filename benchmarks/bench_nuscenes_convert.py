"""Benchmark: ``hipad-data convert nuscenes`` vs nuscenes-devkit's ``NuScenes()`` load, same tables.

    python benchmarks/bench_nuscenes_convert.py [--data DIR] [--scenes 850] [--workers 2]

Synthesises tables with v1.0-trainval cardinalities (850 scenes x 40 samples, ~1.2M annotations, ~2.6M
sample_data and ego_pose records with camera and radar sweeps; no images), unless ``--data`` already holds them,
then times the complete conversion (wall time, peak RSS of the process tree, two workers) and the devkit's mere
loading of the same tables in its own virtual environment (see nuscenes_reference_check.py), and prints the
ratios. The goal: the conversion finishes before the devkit has loaded, at no more than half its peak memory.
"""

from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _measure import measure
from nuscenes_reference_check import REPO, ensure_venv


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=Path, default=REPO / "bench-out" / "nuscenes-trainval")
    ap.add_argument("--scenes", type=int, default=850)
    ap.add_argument("--samples", type=int, default=40)
    ap.add_argument("--tracks", type=int, default=50)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--venv", type=Path, default=REPO / ".venv-devkit")
    args = ap.parse_args()
    version = "v1.0-trainval"
    table_root = args.data / version
    if not (table_root / "sample_data.json").exists():
        print(f"synthesising {args.scenes} scenes into {args.data} ...", flush=True)
        subprocess.run([sys.executable, "-m", "hipad_data.cli.data_app", "synth", "nuscenes", "--out", str(args.data),
                        "--version", version, "--scenes", str(args.scenes), "--samples-per-scene", str(args.samples),
                        "--tracks-per-scene", str(args.tracks), "--sensor-sweeps"], check=True)
    counts = {}
    for name in ("scene", "sample", "sample_annotation", "sample_data", "ego_pose"):
        with open(table_root / f"{name}.json", "rb") as f:
            counts[name] = sum(1 for line in f if line.startswith(b"{"))
    size_gb = sum(p.stat().st_size for p in table_root.glob("*.json")) / 1e9
    print("tables: " + ", ".join(f"{k} {v:,}" for k, v in counts.items()) + f" ({size_gb:.2f} GB of JSON)")

    python = ensure_venv(args.venv)
    load = ("import sys; from nuscenes.nuscenes import NuScenes; "
            "NuScenes(sys.argv[1], sys.argv[2], verbose=False)")
    devkit = measure([str(python), "-c", load, version, str(args.data)])
    if devkit.returncode:
        print(devkit.output)
        return 1
    with tempfile.TemporaryDirectory(dir=args.data.parent) as tmp:
        cache = Path(tmp) / "cache"
        ours = measure([sys.executable, "-m", "hipad_data.cli.data_app", "convert", "nuscenes", "--dataroot",
                        str(args.data), "--version", version, "--out", str(cache), "--workers", str(args.workers)])
        if ours.returncode:
            print(ours.output)
            return 1
        n_clips = len(list((cache / "clips").glob("*.arrow")))
        shutil.rmtree(cache)
    print(f"nuscenes-devkit 1.2.0 NuScenes() load : {devkit.seconds:7.1f} s, peak RSS {devkit.peak_rss_mb:8.0f} MB")
    print(f"hipad-data convert nuscenes ({args.workers} workers): {ours.seconds:7.1f} s, peak RSS "
          f"{ours.peak_rss_mb:8.0f} MB, {n_clips} clips")
    print(f"time ratio devkit/ours: {devkit.seconds / ours.seconds:.2f}x; memory ratio ours/devkit: "
          f"{ours.peak_rss_mb / devkit.peak_rss_mb:.2f}")
    print(json.dumps({"devkit_s": devkit.seconds, "devkit_mb": devkit.peak_rss_mb, "ours_s": ours.seconds,
                      "ours_mb": ours.peak_rss_mb, "counts": counts}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
