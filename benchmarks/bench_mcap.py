"""Benchmark: ``convert mcap`` (nuscenes2mcap profile) against reading and decoding the same messages.

    python benchmarks/bench_mcap.py [--samples 3000] [--repeat 3]

Synthesises one long nuScenes-format scene (no images), converts it, exports it with ``export-mcap`` (about
50k messages: /tf ego poses, /markers/annotations SceneUpdates, camera_info) and times, in one process, best of
``--repeat``:
  (a) the floor, like for like: ``make_reader(f, validate_crcs=True).iter_messages(log_time_order=False)``
      (file order and chunk CRC checks, as the converter reads) and protobuf decoding of exactly the messages
      the converter decodes (every /tf and /markers/annotations message, one camera_info per camera; images are
      located, not decoded), with the same decoders (the converter's ``channel_decoder``: ``mcap_protobuf``'s
      for /tf and camera_info, the lite SceneUpdate decoder of ``scene_update_lite`` for the annotations, which
      leaves each cube serialised: parsing the cubes is the converter's work, timed in (b)), and nothing else;
  (b) ``convert_log`` on the file (reading, decoding, interpolation, collision handling, Clip validation).
Also printed: the median of per-round ratios (each conversion against the better of the floors timed just
before and after it), steadier than the ratio of bests where other work shares the machine. Shown, not used in
the ratios: the same floor with ``mcap_protobuf``'s decoders for every message (the previous floor, before the
converter had the lite decoder), file-order reading without decoding, and the old floor (log-time-order reading
without decoding, which the converter does not do).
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
from hipad_data.converters.mcap.nuscenes2mcap import channel_decoder
from hipad_data.export.mcap import export_mcap
from hipad_data.testing.nuscenes.generator import SynthConfig, generate


def decode_floor(log: Path, lite: bool = True) -> tuple[int, dict[str, int]]:
    """File-order reading plus decoding of what the converter decodes, with its decoders (``lite=False``: every
    message with ``mcap_protobuf``'s, the previous floor); returns (messages, decoded per message type)."""
    factory = DecoderFactory()
    decoders: dict[int, Any] = {}
    decoded: dict[int, int] = {}
    info_seen: set[str] = set()
    n = 0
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
                dec = decoders[channel.id] = (channel_decoder(factory, schema, channel) if lite else
                                              factory.decoder_for(channel.message_encoding, schema))
                decoded[channel.id] = 0
            dec(message.data)
            decoded[channel.id] += 1
    by_type: dict[str, int] = {}
    for ch, count in decoded.items():
        name = type(decoders[ch](b"")).DESCRIPTOR.full_name
        by_type[name] = by_type.get(name, 0) + count
    return n, by_type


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
        best = {"floor": 1e9, "full": 1e9, "file_order": 1e9, "log_time": 1e9, "convert": 1e9}
        n, decoded = 0, {}
        paired = []  # per round: floor / conversion, timed moments apart (under a shared machine's varying load)
        for _ in range(args.repeat):
            t0 = time.perf_counter()
            n, decoded = decode_floor(log)
            floor = time.perf_counter() - t0
            best["floor"] = min(best["floor"], floor)
            t0 = time.perf_counter()
            decode_floor(log, lite=False)
            best["full"] = min(best["full"], time.perf_counter() - t0)
            for key, ordered in (("file_order", False), ("log_time", True)):
                t0 = time.perf_counter()
                with open(log, "rb") as f:
                    sum(1 for _ in make_reader(f, validate_crcs=True).iter_messages(log_time_order=ordered))
                best[key] = min(best[key], time.perf_counter() - t0)
            t0 = time.perf_counter()
            clip = nuscenes2mcap.convert(unit)
            conversion = time.perf_counter() - t0
            best["convert"] = min(best["convert"], conversion)
            t0 = time.perf_counter()
            decode_floor(log)
            paired.append(min(floor, time.perf_counter() - t0) / conversion)  # the floor just before and after
        kinds = ", ".join(f"{count} {name}" for name, count in sorted(decoded.items()))
        print(f"{log.stat().st_size / 1e6:.1f} MB, {n} messages ({sum(decoded.values())} decoded: {kinds}); clip: "
              f"{clip.n_frames} keyframes, {len(clip.ego)} ego poses, {len(clip.agents)} boxes; best of {args.repeat}")
        for key, label in (("floor", "file order + decoding (floor)"), ("full", "  same, all mcap_protobuf"),
                           ("file_order", "  file order, no decoding"), ("log_time", "  log-time order, no decoding"),
                           ("convert", "convert_log")):
            print(f"{label:32s}: {best[key]:6.3f} s, {n / best[key]:9.0f} messages/s")
        pct = {key: best[key] / best["convert"] * 100 for key in best}
        print(f"like for like: conversion runs at {pct['floor']:.1f}% of reading and decoding the same messages with "
              f"the same decoders (with mcap_protobuf's for every message, the previous floor: {pct['full']:.1f}%; "
              f"file-order reading alone: {pct['file_order']:.1f}%; the old log-time-order floor: "
              f"{pct['log_time']:.1f}%)")
        paired.sort()
        print(f"paired rounds (the floor timed just before and after each conversion): median "
              f"{paired[len(paired) // 2] * 100:.1f}%, range {paired[0] * 100:.1f}-{paired[-1] * 100:.1f}%")
    return 0


if __name__ == "__main__":
    sys.exit(main())
