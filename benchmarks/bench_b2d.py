"""Benchmark: Bench2Drive conversion frames/s against its own read floor (gunzip + orjson, json for NaN).

    python benchmarks/bench_b2d.py [--frames 400] [--repeat 5]

Synthesises 3 clips (no images) and times, in one process and one core, best of ``--repeat``:
  (a) the floor, like for like: reading every anno file as the converter reads it and nothing else: the bytes,
      ``gzip.decompress``, ``orjson.loads``, and ``json.loads`` where orjson refuses the file (the real files
      are written by Python's json, so a NaN theta is the literal NaN; the converter falls back the same way);
  (b) ``bench2drive.convert`` on every clip (reading, conversion to the right-handed world, validation of the Clip);
  (c) the same plus writing the cache (``hipad-data convert``'s work).
Also shown, not used in the ratio: the old floor with ``json.loads`` for every file (a slower parser than the
converter's, which flattered the converter).
"""

from __future__ import annotations

import argparse
import gzip
import json
import sys
import tempfile
import time
from pathlib import Path

import orjson

from hipad_data.cache import ClipStore
from hipad_data.converters import bench2drive
from hipad_data.testing.bench2drive import generate


def read_floor(files: list[Path]) -> int:
    """What the converter's reader does per file, and nothing more; returns how many needed the json fallback."""
    fallback = 0
    for f in files:
        raw = gzip.decompress(f.read_bytes())
        try:
            orjson.loads(raw)
        except orjson.JSONDecodeError:
            json.loads(raw)
            fallback += 1
    return fallback


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=400)
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as t:
        tmp = Path(t)
        generate(tmp / "data", tmp / "maps", n_frames=args.frames, images=False)
        units = bench2drive.list_units(tmp / "data", maps=tmp / "maps")
        files = sorted((tmp / "data").glob("*/anno/*.json.gz"))
        best = {"floor": 1e9, "json_floor": 1e9, "convert": 1e9, "write": 1e9}
        fallback = 0
        for _ in range(args.repeat):
            t0 = time.perf_counter()
            fallback = read_floor(files)
            best["floor"] = min(best["floor"], time.perf_counter() - t0)
            t0 = time.perf_counter()
            for f in files:
                json.loads(gzip.decompress(f.read_bytes()))
            best["json_floor"] = min(best["json_floor"], time.perf_counter() - t0)
            t0 = time.perf_counter()
            clips = [bench2drive.convert(u) for u in units]
            best["convert"] = min(best["convert"], time.perf_counter() - t0)
            store = ClipStore(tmp / "cache", create=True)
            t0 = time.perf_counter()
            store.commit([store.write_clip(bench2drive.convert(u), u.fingerprint) for u in units])
            best["write"] = min(best["write"], time.perf_counter() - t0)
        n = len(files)
        print(f"{len(units)} clips, {n} frames ({fallback} with a NaN, read by json), "
              f"{sum(len(c.agents) for c in clips)} boxes; best of {args.repeat}")
        for key, label in (("floor", "gunzip + orjson (floor)"), ("json_floor", "gunzip + json.loads (old floor)"),
                           ("convert", "convert_clip"), ("write", "convert_clip + write the cache")):
            print(f"{label:32s}: {best[key]:6.3f} s, {n / best[key]:8.0f} frames/s")
        print(f"like for like: conversion runs at {best['floor'] / best['convert'] * 100:.0f}% of its read floor's "
              f"speed ({best['floor'] / best['write'] * 100:.0f}% with writing; against the old json.loads floor: "
              f"{best['json_floor'] / best['convert'] * 100:.0f}%)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
