"""Benchmark: ``convert mcap`` (nuscenes2mcap profile) against raw ``mcap`` ``iter_messages`` on the same log.

    python benchmarks/bench_mcap.py [--samples 3000]

Synthesises one long nuScenes-format scene (no images), converts it, exports it with ``export-mcap`` (about
50k messages: /tf ego poses, /markers/annotations SceneUpdates, camera_info) and times, in one process, (a)
``make_reader(f).iter_messages()`` touching every message and nothing else (the floor; also shown with
``log_time_order=False``, which the converter uses before sorting the few lists it keeps), (b) ``convert_log`` on
the file (reading, protobuf decoding of what it needs, interpolation, collision handling, Clip validation).
Best of 3.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

from mcap.reader import make_reader

from hipad_data.converters.driver import run_conversion
from hipad_data.converters.mcap.export import export_mcap
from hipad_data.converters.mcap.nuscenes2mcap import convert_log, list_units
from hipad_data.converters.nuscenes import convert_scene, plan_units
from hipad_data.testing.nuscenes.generator import SynthConfig, generate


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--samples", type=int, default=3000)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as t:
        tmp = Path(t)
        generate(tmp / "data", SynthConfig(n_scenes=1, samples_per_scene=args.samples, seed=3))
        run_conversion(convert_scene, plan_units(tmp / "data", "v1.0-mini"), tmp / "cache", executor="serial")
        (log,) = export_mcap(tmp / "cache", tmp / "logs", id_chars=4)
        (unit,) = list_units([log])
        best = {"floor": 1e9, "file_order": 1e9, "convert": 1e9}
        n = 0
        for _ in range(3):
            t0 = time.perf_counter()
            with open(log, "rb") as f:
                n = sum(1 for _ in make_reader(f).iter_messages())
            best["floor"] = min(best["floor"], time.perf_counter() - t0)
            t0 = time.perf_counter()
            with open(log, "rb") as f:
                sum(1 for _ in make_reader(f).iter_messages(log_time_order=False))
            best["file_order"] = min(best["file_order"], time.perf_counter() - t0)
            t0 = time.perf_counter()
            clip = convert_log(unit)
            best["convert"] = min(best["convert"], time.perf_counter() - t0)
        print(f"{log.stat().st_size / 1e6:.1f} MB, {n} messages; clip: {clip.n_frames} keyframes, "
              f"{len(clip.ego)} ego poses, {len(clip.agents)} boxes")
        for key, label in (("floor", "mcap iter_messages (floor)"), ("file_order", "  with log_time_order=False"),
                           ("convert", "convert_log")):
            print(f"{label:28s}: {best[key]:6.3f} s, {n / best[key]:9.0f} messages/s")
        print(f"conversion runs at {best['floor'] / best['convert'] * 100:.0f}% of raw iter_messages throughput "
              f"(default log-time order; {best['file_order'] / best['convert'] * 100:.0f}% of file-order reading)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
