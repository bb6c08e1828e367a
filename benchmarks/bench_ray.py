"""Benchmark: ``convert nuscenes`` (v1.0-trainval size) on the process pool vs on Ray, same 2 CPUs, one run.

    python benchmarks/bench_ray.py [--data DIR] [--workers 2] [--repeat 1]

Uses (or synthesises, as bench_nuscenes_convert.py does) the 850-scene v1.0-trainval tables in ``bench-out/`` and
times the complete CLI command three ways, each ``--repeat`` times, interleaved:

- ``process``: ``--workers 2`` (the process pool, the peer);
- ``ray (cluster)``: ``--executor ray --ray-address ADDR`` on a running two-CPU Ray (started once by this script,
  as ``ray start`` does on a cluster's head; the command connects, checks the shared storage, runs the units);
- ``ray (local)``: ``--executor ray --workers 2`` without an address (the command starts Ray, then stops it).

Prints each wall time (the whole command: reading the 2.5 GB of tables in the driver, then the units), the
conversion phase alone (the driver's own "(N s)": executor start, shared-storage check, units, index), peak RSS
of the process tree, and Ray's overhead over the process pool on the best of each (goal: at most 15 %), and
checks that the caches are byte-identical.
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import re
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _measure import Measurement, measure

REPO = Path(__file__).resolve().parents[1]


def _files(cache: Path) -> tuple[dict[str, bytes], object]:
    from hipad_data.cache import ClipStore

    return {p.name: p.read_bytes() for p in sorted((cache / "clips").iterdir())}, ClipStore(cache).rows()


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=Path, default=REPO / "bench-out" / "nuscenes-trainval")
    ap.add_argument("--scenes", type=int, default=850)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--repeat", type=int, default=1)
    args = ap.parse_args()
    version = "v1.0-trainval"
    if not (args.data / version / "sample_data.json").exists():
        print(f"synthesising {args.scenes} scenes into {args.data} ...", flush=True)
        subprocess.run([sys.executable, "-m", "hipad_data.cli.data_app", "synth", "nuscenes", "--out", str(args.data),
                        "--version", version, "--scenes", str(args.scenes), "--samples-per-scene", "40",
                        "--tracks-per-scene", "50", "--sensor-sweeps"], check=True)
    import ray
    from ray.cluster_utils import Cluster

    os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
    cluster = Cluster(initialize_head=True, head_node_args={"num_cpus": args.workers, "include_dashboard": False})
    env = {"RAY_USAGE_STATS_ENABLED": "0"}
    base = [sys.executable, "-m", "hipad_data.cli.data_app", "convert", "nuscenes", "--dataroot", str(args.data),
            "--version", version, "--workers", str(args.workers)]
    runs = {"process": [], "ray (cluster)": ["--executor", "ray", "--ray-address", cluster.address],
            "ray (local)": ["--executor", "ray"]}
    times: dict[str, list[Measurement]] = {k: [] for k in runs}
    phase: dict[str, list[float]] = {k: [] for k in runs}
    try:
        with tempfile.TemporaryDirectory(dir=args.data.parent) as tmp:
            reference: tuple[dict[str, bytes], object] | None = None
            for rep in range(args.repeat):
                for name, extra in runs.items():
                    cache = Path(tmp) / f"cache-{rep}-{name.split()[0]}{len(extra)}"
                    m = measure([*base, "--out", str(cache), *extra], env=env)
                    if m.returncode:
                        print(m.output)
                        return 1
                    print(f"  {name:14s} run {rep + 1}: {m.seconds:6.1f} s, peak RSS {m.peak_rss_mb:6.0f} MB "
                          f"({m.output.strip().splitlines()[-1]})", flush=True)
                    times[name].append(m)
                    phase[name].append(float(re.findall(r"\(([0-9.]+) s\)", m.output)[-1]))
                    files = _files(cache)
                    if reference is None:
                        reference = files
                    elif files != reference:
                        print(f"{name}: the cache differs from the first run's")
                        return 1
                    shutil.rmtree(cache)
    finally:
        ray.shutdown()
        logging.getLogger("ray").setLevel(logging.ERROR)
        cluster.shutdown()
    best = {k: min(m.seconds for m in v) for k, v in times.items()}
    best_phase = {k: min(v) for k, v in phase.items()}
    print(f"{'executor':16s} {'command':>9s} {'overhead':>9s} {'convert':>9s} {'overhead':>9s} {'peak RSS':>9s}")
    for name, ms in times.items():
        over = 100 * (best[name] / best["process"] - 1)
        over_phase = 100 * (best_phase[name] / best_phase["process"] - 1)
        print(f"{name:16s} {best[name]:7.1f} s {over:+8.1f} % {best_phase[name]:7.1f} s {over_phase:+8.1f} % "
              f"{max(m.peak_rss_mb for m in ms):6.0f} MB")
    print(f"caches identical: {len(reference[0]) if reference else 0} byte-identical clip files, equal index rows")
    print(json.dumps({"command_s": {k: [round(m.seconds, 2) for m in v] for k, v in times.items()},
                      "units_s": phase}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
