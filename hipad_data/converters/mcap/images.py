"""``--extract-images DIR``: the image messages a clip references, as JPEG files, and the clip pointing at them.

A clip converted from a log references its images as ``<file>#<topic>@<log time ns>``. With extraction the
converter (still pure) replaces each reference by ``DIR/<clip_id>/<camera>/<ns>.jpg`` and returns an
:class:`ImageExtraction` beside the clip; the conversion driver writes each referenced message's bytes (the
compressed image as recorded) there, atomically, only after the conversion succeeded and before the clip file
(``converters.side_files``), so a clip that fails leaves no image behind.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from hipad_data.clip import Clip
from hipad_data.converters.side_files import Converted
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


@dataclass(frozen=True)
class ImageExtraction:
    """The images one clip references, to be read from ``log`` and written to their final paths (``SideFiles``).

    ``wanted``: ((topic, log time ns), destination) pairs; ``folder``: ``DIR/<clip_id>``, this clip's own."""

    log: str
    kind: str  # protobuf | ros
    folder: Path
    wanted: tuple[tuple[tuple[str, int], Path], ...]

    def files(self) -> Iterator[tuple[Path, bytes]]:
        """Yield ``(destination path, encoded image bytes)`` for every wanted image, read in one pass over the log;
        an image that is absent from the log is a :class:`HipadInputError` naming the log, topic and time."""
        dest = dict(self.wanted)
        read = _protobuf_images if self.kind == "protobuf" else _ros_images
        done: set[tuple[str, int]] = set()
        try:
            for topic, ns, data in read(Path(self.log), set(dest)):
                if (topic, ns) not in done:
                    done.add((topic, ns))
                    yield dest[(topic, ns)], data
        except HipadInputError:
            raise
        except Exception as e:  # the readers raise their own types (protobuf DecodeError, McapError, rosbags')
            raise HipadInputError(f"unreadable image message ({type(e).__name__}: {e})", file=self.log) from e
        if len(done) != len(dest):
            topic, ns = next(k for k in dest if k not in done)
            raise HipadInputError("referenced image message not found", file=self.log, record=str(ns), field=topic)


def plan_image_extraction(clip: Clip, out_dir: str | Path, kind: str) -> Clip | Converted:
    """``kind``: ``protobuf`` (nuscenes2mcap logs) or ``ros``. Pure: returns the clip pointing at
    ``out_dir/<clip_id>/<camera>/<ns>.jpg`` and the extraction that the driver runs after the conversion
    succeeded (the clip unchanged when it references no image in a log)."""
    rig = clip.cameras
    refs = np.asarray(rig.image_path)
    wanted: dict[tuple[str, int], Path] = {}
    target = Path(out_dir) / clip.clip_id
    new = refs.astype(object)
    log = ""
    for (i, c), ref in np.ndenumerate(refs):
        if rig.image_valid[i, c] and "#" in str(ref):
            log, topic, ns = parse_ref(str(ref))
            # The first camera that references a message names its folder (one message, one file).
            dest = wanted.setdefault((topic, ns), target / str(rig.name[c]) / f"{ns}.jpg")
            new[i, c] = str(dest)
    if not wanted:
        return clip
    out = dataclasses.replace(clip, cameras=dataclasses.replace(rig, image_path=new.astype(str)))
    return Converted(out, ImageExtraction(log, kind, target, tuple(wanted.items())))
