"""``--extract-images DIR``: write the image messages a clip references as JPEG files and point the clip at them.

A clip converted from a log references its images as ``<file>#<topic>@<log time ns>``; extraction writes each
referenced message's bytes (the compressed image as recorded) to ``DIR/<clip_id>/<camera>/<ns>.jpg``,
atomically, and replaces the reference by that path.
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

from hipad_data.cache.store import TMP_MARKER
from hipad_data.clip import Clip
from hipad_data.errors import HipadInputError


def parse_ref(ref: str) -> tuple[str, str, int]:
    """``<file>#<topic>@<ns>`` -> (file, topic, ns)."""
    file, _, rest = ref.rpartition("#")
    topic, _, ns = rest.rpartition("@")
    return file, topic, int(ns)


def _protobuf_images(path: Path, wanted: set[tuple[str, int]]) -> Iterator[tuple[str, int, bytes]]:
    from mcap.reader import make_reader
    from mcap_protobuf.decoder import DecoderFactory

    topics = sorted({t for t, _ in wanted})
    with open(path, "rb") as f:
        for _, ch, msg, dec in make_reader(f, decoder_factories=[DecoderFactory()]).iter_decoded_messages(
                topics=topics, log_time_order=False):
            if (ch.topic, msg.log_time) in wanted:
                yield ch.topic, msg.log_time, bytes(dec.data)


def _ros_images(path: Path, wanted: set[tuple[str, int]]) -> Iterator[tuple[str, int, bytes]]:
    from rosbags.highlevel import AnyReader

    from hipad_data.converters.mcap.ros import typestore

    topics = {t for t, _ in wanted}
    with AnyReader([path], default_typestore=typestore(path.suffix == ".bag")) as reader:
        conns = [c for c in reader.connections if c.topic in topics]
        for conn, t, raw in reader.messages(connections=conns):
            if (conn.topic, t) in wanted:
                msg: Any = reader.deserialize(raw, conn.msgtype)
                yield conn.topic, t, np.asarray(msg.data, np.uint8).tobytes()


def extract_images(clip: Clip, out_dir: str | Path, kind: str) -> Clip:
    """``kind``: ``protobuf`` (nuscenes2mcap logs) or ``ros``."""
    rig = clip.cameras
    refs = np.asarray(rig.image_path)
    wanted: dict[tuple[str, int], list[tuple[int, int]]] = {}
    log = ""
    for (i, c), ref in np.ndenumerate(refs):
        if rig.image_valid[i, c] and "#" in str(ref):
            log, topic, ns = parse_ref(str(ref))
            wanted.setdefault((topic, ns), []).append((i, c))
    if not wanted:
        return clip
    target = Path(out_dir) / clip.clip_id
    new = refs.astype(object)
    read = _protobuf_images if kind == "protobuf" else _ros_images
    done = set()
    for topic, ns, data in read(Path(log), set(wanted)):
        if (topic, ns) in done:
            continue
        i, c = wanted[(topic, ns)][0]
        dest = target / str(rig.name[c]) / f"{ns}.jpg"
        dest.parent.mkdir(parents=True, exist_ok=True)
        tmp = dest.with_name(f".{dest.name}{TMP_MARKER}{os.getpid()}")
        tmp.write_bytes(data)
        os.replace(tmp, dest)
        for i, c in wanted[(topic, ns)]:
            new[i, c] = str(dest)
        done.add((topic, ns))
    if len(done) != len(wanted):
        topic, ns = next(k for k in wanted if k not in done)
        raise HipadInputError("referenced image message not found", file=log, record=str(ns), field=topic)
    return dataclasses.replace(clip, cameras=dataclasses.replace(rig, image_path=new.astype(str)))
