"""Benchmark: Bench2Drive conversion frames/s against the floor, gunzip + ``json.loads`` of the same files.

    python benchmarks/bench_b2d.py [--frames 400]

Synthesises 3 clips (no images) and times, in one process and one core, (a) reading every anno file with
``gzip`` + ``json.loads`` and nothing else, (b) ``convert_clip`` on every clip (reading, conversion to the
right-handed world, validation of the Clip), (c) the same plus writing the cache (``hipad-data convert``'s work).
"""

from __future__ import annotations

import argparse
import gzip
import json
import sys
import tempfile
import time
from pathlib import Path

from hipad_data.cache import ClipStore
from hipad_data.converters.bench2drive.convert import convert_clip, list_units
from hipad_data.testing.bench2drive import generate


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=400)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as t:
        tmp = Path(t)
        generate(tmp / "data", tmp / "maps", n_frames=args.frames, images=False)
        units = list_units(tmp / "data", maps=tmp / "maps")
        files = sorted((tmp / "data").glob("*/anno/*.json.gz"))
        best = {"floor": 1e9, "convert": 1e9, "write": 1e9}
        for _ in range(3):
            t0 = time.perf_counter()
            for f in files:
                json.loads(gzip.decompress(f.read_bytes()))
            best["floor"] = min(best["floor"], time.perf_counter() - t0)
            t0 = time.perf_counter()
            clips = [convert_clip(u) for u in units]
            best["convert"] = min(best["convert"], time.perf_counter() - t0)
            store = ClipStore(tmp / "cache", create=True)
            t0 = time.perf_counter()
            store.commit([store.write_clip(convert_clip(u), u.fingerprint) for u in units])
            best["write"] = min(best["write"], time.perf_counter() - t0)
        n = len(files)
        print(f"{len(units)} clips, {n} frames, {sum(len(c.agents) for c in clips)} boxes")
        for key, label in (("floor", "gunzip + json.loads (floor)"), ("convert", "convert_clip"),
                           ("write", "convert_clip + write the cache")):
            print(f"{label:32s}: {best[key]:6.3f} s, {n / best[key]:8.0f} frames/s")
        print(f"conversion runs at {best['floor'] / best['convert'] * 100:.0f}% of the floor's speed "
              f"({best['floor'] / best['write'] * 100:.0f}% with writing)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
