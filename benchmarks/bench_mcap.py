"""Benchmark: ``convert mcap`` (nuscenes2mcap profile) against reading and decoding the same messages.

    python benchmarks/bench_mcap.py [--samples 3000] [--repeat 3]

Synthesises one long nuScenes-format scene (no images), converts it, exports it with ``export-mcap`` (about
50k messages: /tf ego poses, /markers/annotations SceneUpdates, camera_info) and times, in one process, best of
``--repeat``:
  (a) the floor, like for like: ``make_reader(f, validate_crcs=True).iter_messages(log_time_order=False)``
      (file order and chunk CRC checks, as the converter reads) and protobuf decoding of exactly the messages
      the converter decodes (every /tf and /markers/annotations message, one camera_info per camera; images are
      located, not decoded), with the same ``mcap_protobuf`` decoders, and nothing else;
  (b) ``convert_log`` on the file (reading, decoding, interpolation, collision handling, Clip validation).
Also shown, not used in the ratio: file-order reading without decoding, and the old floor (log-time-order
reading without decoding, which the converter does not do).
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory

from hipad_data.converters import nuscenes
from hipad_data.converters.driver import run_conversion
from hipad_data.converters.mcap import nuscenes2mcap
from hipad_data.export.mcap import export_mcap
from hipad_data.testing.nuscenes.generator import SynthConfig, generate


def decode_floor(log: Path) -> tuple[int, int]:
    """File-order reading plus decoding of what the converter decodes; returns (messages, decoded)."""
    factory = DecoderFactory()
    decoders: dict[int, Any] = {}
    info_seen: set[str] = set()
    n = decoded = 0
    with open(log, "rb") as f:
        for schema, channel, message in make_reader(f, validate_crcs=True).iter_messages(log_time_order=False):
            n += 1
            topic = channel.topic.lower()
            if topic.endswith("/camera_info"):
                if topic in info_seen:
                    continue
                info_seen.add(topic)
            elif topic not in ("/tf", "/markers/annotations"):
                continue
            dec = decoders.get(channel.id)
            if dec is None:
                dec = decoders[channel.id] = factory.decoder_for(channel.message_encoding, schema)
            dec(message.data)
            decoded += 1
    return n, decoded


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--samples", type=int, default=3000)
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as t:
        tmp = Path(t)
        generate(tmp / "data", SynthConfig(n_scenes=1, samples_per_scene=args.samples, seed=3))
        run_conversion(nuscenes.convert, nuscenes.list_units(tmp / "data", "v1.0-mini"), tmp / "cache",
                       executor="serial")
        (log,) = export_mcap(tmp / "cache", tmp / "logs", id_chars=4)
        (unit,) = nuscenes2mcap.list_units([log])
        best = {"floor": 1e9, "file_order": 1e9, "log_time": 1e9, "convert": 1e9}
        n = decoded = 0
        for _ in range(args.repeat):
            t0 = time.perf_counter()
            n, decoded = decode_floor(log)
            best["floor"] = min(best["floor"], time.perf_counter() - t0)
            for key, ordered in (("file_order", False), ("log_time", True)):
                t0 = time.perf_counter()
                with open(log, "rb") as f:
                    sum(1 for _ in make_reader(f, validate_crcs=True).iter_messages(log_time_order=ordered))
                best[key] = min(best[key], time.perf_counter() - t0)
            t0 = time.perf_counter()
            clip = nuscenes2mcap.convert(unit)
            best["convert"] = min(best["convert"], time.perf_counter() - t0)
        print(f"{log.stat().st_size / 1e6:.1f} MB, {n} messages ({decoded} decoded); clip: {clip.n_frames} keyframes, "
              f"{len(clip.ego)} ego poses, {len(clip.agents)} boxes; best of {args.repeat}")
        for key, label in (("floor", "file order + decoding (floor)"), ("file_order", "  file order, no decoding"),
                           ("log_time", "  log-time order, no decoding"), ("convert", "convert_log")):
            print(f"{label:32s}: {best[key]:6.3f} s, {n / best[key]:9.0f} messages/s")
        print(f"like for like: conversion runs at {best['floor'] / best['convert'] * 100:.0f}% of reading and decoding "
              f"the same messages (file-order reading alone: {best['file_order'] / best['convert'] * 100:.0f}%; the "
              f"old log-time-order floor: {best['log_time'] / best['convert'] * 100:.0f}%)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
