"""MCAP logs in the layout of foxglove's nuScenes converter (foxglove protobuf) -> clips.

Ego poses from ``/tf`` map -> base_link; boxes from ``/markers/annotations`` SceneUpdate cubes (frame map, size
l, w, h), categories from the entities' ``category`` metadata; one keyframe per annotation message, its ego pose
interpolated at the message's own timestamp; velocities by centred differences (the log has none); cameras from
``/<CAM>/camera_info`` and the base_link -> camera transforms on ``/tf``, images recorded as
``<file>#<topic>@<log time>`` (the nearest image message in time). Topics match case-insensitively (older files
use ``/CAM_FRONT/...``). Entity ids that repeat within one message (the converter keeps 4 hex characters of the
instance token) are disambiguated by continuity with the previous frame's boxes.

The log is read once, in file order: each /tf and annotation message is decoded and the fields used are taken
from it at once (the decoded messages are not kept); what was collected is then put in log-time order (file
order within a tie), so the result is that of reading the messages in log-time order. Annotation channels whose
schema is foxglove.SceneUpdate are decoded with a lite schema that leaves each cube serialised; the cubes'
numbers are then read in bulk (``scene_update_lite``), bit for bit as protobuf reads them.
"""

from __future__ import annotations

import math
from array import array
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from hipad_data._arrays import strings
from hipad_data.categories import IGNORE, NUSCENES_TO_UNIFIED, UNIFIED_CATEGORIES
from hipad_data.clip import Agents, CameraRig, Clip, Keyframes, MapElements, Provenance
from hipad_data.converters.gc_pause import gc_paused
from hipad_data.converters.mcap.images import plan_image_extraction
from hipad_data.converters.mcap.scene_update_lite import CubeDecodeError, LiteDecoder, cube_numbers, lite_decoder
from hipad_data.converters.mcap.timeline import camera_rig, ego_track, group_order, track_velocities
from hipad_data.converters.mcap.units import files_fingerprint, log_clip_id
from hipad_data.converters.side_files import Converted
from hipad_data.errors import HipadInputError
from hipad_data.geometry import matrix_from_pose, quat_normalize, yaw_from_quat
from hipad_data.kinematics import poses_at
from hipad_data.version import __version__


@dataclass(frozen=True)
class McapUnit:
    """One nuscenes2mcap log to convert."""

    path: str
    clip_id: str
    fingerprint: str
    extract_images: str = ""  # folder for JPEGs ('' = keep the images in the log)


def list_units(paths: list[str | Path], extract_images: str | Path = "") -> list[McapUnit]:
    """One unit per ``.mcap`` file in ``paths`` (files, or folders of them); ``extract_images``: a folder for the
    images as JPEGs ('' keeps them in the log, referenced as ``file#topic@time``)."""
    units = []
    for p in paths:
        path = Path(p)
        files = sorted(path.glob("*.mcap")) if path.is_dir() else [path]
        for f in files:
            if not f.is_file():
                raise HipadInputError("no such file", file=str(f))
            units.append(McapUnit(str(f), log_clip_id("mcap", f.stem), files_fingerprint([f], extract_images),
                                  str(extract_images or "")))
    return units


def _ns(ts: Any) -> int:
    return int(ts.seconds) * 1_000_000_000 + int(ts.nanos)


def _unified(category: str, given: str) -> str:
    if given in UNIFIED_CATEGORIES:
        return given
    return NUSCENES_TO_UNIFIED.get(category, IGNORE)


def _kind(topic: str) -> str | None:
    t = topic.lower()
    if t == "/tf":
        return "tf"
    if t == "/markers/annotations":
        return "ann"
    if t.endswith("/camera_info"):
        return "info"
    if t.endswith("/image_rect_compressed"):
        return "img"
    return None


_META_KEYS = ("category", "unified_category", "token")


def _meta(entity_id: str, metadata: Any) -> tuple[tuple[str, str, str], str]:
    """((entity id, category, unified_category), token) of an entity ('' where absent; the last of a repeated
    key wins, as in a dict)."""
    category = unified = token = ""
    for kv in metadata:
        key = kv.key
        if key == "category":
            category = kv.value
        elif key == "unified_category":
            unified = kv.value
        elif key == "token":
            token = kv.value
    return (entity_id, category, unified), token


class _Log:
    """What one pass over the log collects, in file order (``convert`` puts it in log-time order).

    The fields are taken from each message as soon as it is decoded: the decoded messages are not kept, which
    saves holding tens of thousands of them (and walking them again, cold, afterwards). Per box only a few
    appends: (entity id, category) keys are interned to integers, numbers go to one flat float buffer."""

    def __init__(self) -> None:
        self.ego_lt: list[int] = []  # per map -> base_link transform: log time, header stamp (ns), pose
        self.ego_t: list[int] = []
        self.ego_pose: list[float] = []  # x, y, z, qw, qx, qy, qz per pose, flat
        self.link: dict[tuple[str, str], str] = {}  # (parent, child) -> "ego" | "camera" | ""
        self.calib: dict[str, tuple[int, tuple[float, ...]]] = {}  # camera frame -> (log time, pose), latest
        self.ann_lt: list[int] = []  # per annotation message: log time, keyframe stamp, number of boxes
        self.ann_t: list[int] = []
        self.ann_n: list[int] = []
        self.key_code: dict[tuple[str, str, str], int] = {}  # (entity id, category, unified_category) -> code
        self.box_key: list[int] = []  # per box: key code, token, numbers
        self.box_token: list[str] = []
        self.box_num = array("d")  # x, y, z, l, w, h, qw, qx, qy, qz per box, flat (full decoding)
        self.box_cube: list[bytes] = []  # per box: its serialised cube (lite decoding, parsed in bulk afterwards)
        self.ann_channel: list[int] = []  # per annotation message: its channel
        self.lite: dict[int, tuple[str, LiteDecoder]] = {}  # channel -> (topic, lite decoder), lite ones only
        self.boxes = np.zeros((0, 10))  # x, y, z, l, w, h, qw, qx, qy, qz per box, in message order (finish)
        self.info: list[tuple[str, int, Any]] = []  # (topic, log time, decoded): the first camera_info of each
        self.img: list[tuple[str, int]] = []  # (topic, log time) of each image

    def tf_link(self, parent: str, child: str) -> str:
        kind = self.link.get((parent, child))
        if kind is None:
            low = (parent.lower(), child.lower())
            kind = self.link[parent, child] = ("ego" if low == ("map", "base_link") else
                                               "camera" if low[0] == "base_link" else "")
        return kind

    def annotations(self, upd: Any, log_time: int, channel: int, lite: bool) -> None:
        """One SceneUpdate's boxes: ``lite``, a lite one (cubes serialised: kept for ``finish``), else a full
        one (the numbers taken from the cube objects)."""
        ents = upd.entities
        self.ann_t.append(_ns(ents[0].timestamp) if len(ents) else log_time)  # the keyframe's stamp
        self.ann_lt.append(log_time)
        self.ann_channel.append(channel)
        key_code, keys, tokens, box_cube = self.key_code, self.box_key, self.box_token, self.box_cube
        nums: list[float] = []  # this message's numbers: list += tuple is the cheapest way to collect them
        add_key, add_token, add_cube = keys.append, tokens.append, box_cube.append
        n_boxes = 0
        for ent in ents:
            cubes = ent.cubes
            n = len(cubes)
            if not n:
                continue
            md = ent.metadata
            if len(md) == 3:  # in the layout's own order, read without a loop
                m0, m1, m2 = md
                if (m0.key, m1.key, m2.key) == _META_KEYS:
                    key, token = (ent.id, m0.value, m1.value), m2.value
                else:
                    key, token = _meta(ent.id, md)
            else:
                key, token = _meta(ent.id, md)
            k = key_code.get(key)
            if k is None:
                k = key_code[key] = len(key_code)
            if lite:  # the serialised cubes (one: indexing is cheaper than extending)
                if n == 1:
                    add_cube(cubes[0])
                else:
                    box_cube += cubes
            else:
                for cube in cubes:
                    pose, size = cube.pose, cube.size
                    p, q = pose.position, pose.orientation
                    nums += (p.x, p.y, p.z, size.x, size.y, size.z, q.w, q.x, q.y, q.z)
            if n == 1:
                add_key(k)
                add_token(token)
            else:
                keys += [k] * n
                tokens += [token] * n
            n_boxes += n
        self.ann_n.append(n_boxes)
        if nums:
            self.box_num.fromlist(nums)  # compact: 8 bytes a number, not a float object

    def finish(self, path: Path) -> None:
        """``boxes``: the numbers of every box in message order, the lite channels' cubes parsed in bulk."""
        full = np.frombuffer(self.box_num, np.float64).reshape(-1, 10)
        if not self.lite:
            self.boxes = full
            return
        box_channel = np.repeat(np.asarray(self.ann_channel, np.int64), np.asarray(self.ann_n, np.intp))
        is_lite = np.isin(box_channel, list(self.lite))
        boxes = np.empty((len(box_channel), 10), np.float64)
        boxes[~is_lite] = full
        lite_rows = np.flatnonzero(is_lite)  # the boxes of box_cube, in its order
        for ch, (topic, dec) in self.lite.items():
            mine = np.flatnonzero(box_channel[lite_rows] == ch)  # this channel's cubes, within box_cube
            cubes = self.box_cube if len(mine) == len(lite_rows) else [self.box_cube[i] for i in mine.tolist()]
            try:
                boxes[lite_rows[mine]] = cube_numbers(cubes, dec.cube_class)
            except CubeDecodeError as e:  # name the message holding the cube, as for any undecodable payload
                box = int(lite_rows[mine[e.index]])
                msg = int(np.searchsorted(np.cumsum(self.ann_n), box, side="right"))
                raise _undecodable(path, topic, self.ann_lt[msg], e.reason) from e
        self.boxes = boxes


def _undecodable(path: Path, topic: str, log_time: int, reason: str) -> HipadInputError:
    return HipadInputError(f"undecodable protobuf message ({reason})", file=str(path), record=f"{topic}@{log_time}",
                           field=topic)


def channel_decoder(factory: Any, schema: Any, channel: Any) -> Callable[[bytes], Any] | None:
    """The decoder the converter uses for a channel's messages: the lite one for annotations in foxglove's
    SceneUpdate schema (``scene_update_lite``), else ``mcap_protobuf``'s (None: not a protobuf channel)."""
    lite = _lite(factory, schema, channel)
    return lite.decode if lite is not None else factory.decoder_for(channel.message_encoding, schema)


def _lite(factory: Any, schema: Any, channel: Any) -> LiteDecoder | None:
    if _kind(channel.topic) != "ann" or schema is None:
        return None
    full = factory.decoder_for(channel.message_encoding, schema)
    return lite_decoder(full, schema.name) if full is not None else None


def _route(factory: Any, schema: Any, channel: Any, path: Path, log: _Log) -> tuple[str | None, Any]:
    """A channel's kind ("lite" for annotations decoded by the lite decoder) and, for the kinds that are decoded,
    its decoder."""
    kind = _kind(channel.topic)
    if kind is None or kind == "img":
        return kind, None
    lite = _lite(factory, schema, channel)
    if lite is not None:
        log.lite[channel.id] = (channel.topic, lite)
        return "lite", lite.decode
    dec = factory.decoder_for(channel.message_encoding, schema)
    if dec is None:
        raise HipadInputError(f"not a protobuf channel (encoding {channel.message_encoding!r})", file=str(path),
                              field=channel.topic)
    return kind, dec


def _read(path: Path) -> _Log:
    """One pass over the log in file order: every /tf and annotation message decoded and its fields taken, the
    first camera_info of each camera kept (decoded later), images only located (topic and log time)."""
    from google.protobuf.message import DecodeError
    from mcap.exceptions import McapError
    from mcap.reader import make_reader
    from mcap_protobuf.decoder import DecoderFactory

    log = _Log()
    factory = DecoderFactory()
    routes: dict[int, tuple[str | None, Any]] = {}  # per channel: the topic's kind and decoder, worked out once
    add_lt, add_t, ego_pose, calib = log.ego_lt.append, log.ego_t.append, log.ego_pose, log.calib
    n_tf = 0
    first_info: dict[str, tuple[int, Any, bytes]] = {}  # camera_info topic -> its first message
    channel = message = None  # the message being read, named by a decoding error
    try:
        with open(path, "rb") as f:
            reader = make_reader(f, validate_crcs=True)
            for schema, channel, message in reader.iter_messages(log_time_order=False):
                route = routes.get(channel.id)
                if route is None:
                    route = routes[channel.id] = _route(factory, schema, channel, path, log)
                kind, dec = route
                if kind == "tf":
                    n_tf += 1
                    tf = dec(message.data)
                    parent, child = tf.parent_frame_id, tf.child_frame_id
                    link = "ego" if parent == "map" and child == "base_link" else log.tf_link(parent, child)
                    if not link:
                        continue
                    tr, r = tf.translation, tf.rotation
                    if link == "ego":
                        ts = tf.timestamp
                        add_lt(message.log_time)
                        add_t(ts.seconds * 1_000_000_000 + ts.nanos)
                        ego_pose += (tr.x, tr.y, tr.z, r.w, r.x, r.y, r.z)
                    else:  # the latest in log time (file order within a tie) wins
                        old = calib.get(child)
                        if old is None or message.log_time >= old[0]:
                            calib[child] = (message.log_time, (tr.x, tr.y, tr.z, r.w, r.x, r.y, r.z))
                elif kind == "lite":
                    log.annotations(dec(message.data), message.log_time, channel.id, True)
                elif kind == "ann":
                    log.annotations(dec(message.data), message.log_time, channel.id, False)
                elif kind == "info":  # the first in log time (file order within a tie), decoded later
                    old_info = first_info.get(channel.topic)
                    if old_info is None or message.log_time < old_info[0]:
                        first_info[channel.topic] = (message.log_time, dec, message.data)
                elif kind == "img":
                    log.img.append((channel.topic, message.log_time))
            log.info = [(topic, lt, dec(data)) for topic, (lt, dec, data) in first_info.items()]
    except DecodeError as e:  # a payload that is not the protobuf message its channel's schema says
        if channel is None or message is None:
            raise HipadInputError(f"undecodable protobuf message ({e})", file=str(path)) from e
        raise _undecodable(path, channel.topic, message.log_time, str(e)) from e
    except (McapError, OSError, ValueError, EOFError) as e:
        raise HipadInputError(f"unreadable MCAP ({type(e).__name__}: {e})", file=str(path)) from e
    for n, topic in ((n_tf, "/tf"), (len(log.ann_lt), "/markers/annotations")):
        if not n:
            raise HipadInputError(f"missing topic {topic}", file=str(path), field=topic)
    log.finish(path)
    return log


def _log_time_order(log_time: list[int]) -> np.ndarray | None:
    """Stable order by log time (file order within a tie), or None where the file is in that order already."""
    lt = np.asarray(log_time, np.int64)
    if len(lt) < 2 or (np.diff(lt) >= 0).all():
        return None
    return np.argsort(lt, kind="stable")


@gc_paused
def convert(u: McapUnit) -> Clip | Converted:
    """One foxglove nuscenes2mcap log -> its clip (with the images to extract, if the unit asks); pure.

    Ego track: the ``/tf`` map -> base_link poses (world frame ``map``: metres, quaternion w, x, y, z),
    velocities by centred differences (m/s). One keyframe per ``/markers/annotations`` message, at its log time
    (ns), the ego pose interpolated there by timestamp; boxes: world centres, sizes (l, w, h) in metres,
    velocities by centred differences along each track (m/s). Cameras from ``camera_info`` and the
    base_link -> camera transforms. See the module docstring for the entity-id quirk.
    """
    path = Path(u.path)
    log = _read(path)
    if not log.ego_t:
        raise HipadInputError("no map -> base_link transform", file=str(path), field="/tf")
    ego_t = np.asarray(log.ego_t, np.int64)
    pose = np.fromiter(log.ego_pose, np.float64, len(log.ego_pose)).reshape(-1, 7)
    by_lt = _log_time_order(log.ego_lt)
    if by_lt is not None:
        ego_t, pose = ego_t[by_lt], pose[by_lt]
    if len(ego_t) > 1 and not (np.diff(ego_t) > 0).all():  # put them in time order, then check
        order = np.argsort(ego_t, kind="stable")
        ego_t, pose = ego_t[order], pose[order]
        if (np.diff(ego_t) <= 0).any():
            i = int(np.argmax(np.diff(ego_t) <= 0))
            raise HipadInputError("ego poses are not strictly increasing in time", file=str(path),
                                  record=str(int(ego_t[i + 1])), field="/tf")
    t_ns = ego_t
    pos = np.ascontiguousarray(pose[:, :3])
    quat = quat_normalize(pose[:, 3:])
    ego = ego_track(t_ns, pos, quat, "tf")
    # Keyframes: the annotation messages in log-time order, each at its own timestamp (its first entity's), with
    # the ego pose interpolated there.
    msg_order = _log_time_order(log.ann_lt)
    kf_t = np.asarray(log.ann_t, np.int64)
    if msg_order is not None:
        kf_t = kf_t[msg_order]
    if len(kf_t) > 1 and (np.diff(kf_t) <= 0).any():
        i = int(np.argmax(np.diff(kf_t) <= 0))
        raise HipadInputError("annotation messages are not strictly increasing in time", file=str(path),
                              record=str(int(kf_t[i + 1])), field="/markers/annotations")
    kf_pos, kf_q = poses_at(t_ns, pos, quat, kf_t)
    keyframes = Keyframes(kf_t, strings([f"{path.name}@{t}" for t in kf_t.tolist()]), kf_pos, kf_q)
    agents = _agents(log, msg_order, kf_t)
    calib = {child: matrix_from_pose(np.array(p[:3]), np.array(p[3:])) for child, (_, p) in log.calib.items()}
    rig = _cameras(log, calib, kf_t, path, t_ns, pos, quat)
    prov = Provenance("mcap", "nuscenes2mcap", path.stem, "", __version__, attributes={"file": str(path)})
    clip = Clip(u.clip_id, prov, keyframes, ego, agents, MapElements.empty(), rig, None)
    return plan_image_extraction(clip, u.extract_images, "protobuf") if u.extract_images else clip


Center = tuple[float, float, float]


def _assign(base: str, centers: list[Center], t: float, last: dict[str, dict[str, tuple[float, Center]]],
            counter: dict[str, int]) -> list[str]:
    """Track names for the boxes that share entity id ``base`` in one message: each continues the nearest track
    of that id seen before (optimal assignment, gated at 2 m + 20 m/s x elapsed time) or starts a new one."""
    known = last.setdefault(base, {})
    names: list[str | None] = [None] * len(centers)
    if len(known) == 1 and len(centers) == 1:  # the common case: a unique id continuing its track
        ((nm, (t0, c0)),) = known.items()
        if math.dist(centers[0], c0) <= 2.0 + 20.0 * (t - t0):
            names[0] = nm
    elif known:
        from scipy.optimize import linear_sum_assignment

        cand = list(known)
        cost = np.array([[math.dist(c, known[n][1]) for n in cand] for c in centers])
        gate = np.array([2.0 + 20.0 * (t - known[n][0]) for n in cand])
        rows, cols = linear_sum_assignment(np.where(cost <= gate, cost, 1e9))
        for r, c in zip(rows, cols, strict=True):
            if cost[r, c] <= gate[c]:
                names[r] = cand[c]
    out = []
    for i, name in enumerate(names):
        if name is None:
            k = counter.get(base, 0)
            counter[base] = k + 1
            name = base if k == 0 else f"{base}#{k}"
        known[name] = (t, centers[i])
        out.append(name)
    return out


def _resolve(base: str, rows: np.ndarray, frame: np.ndarray, center: np.ndarray, t: np.ndarray) -> list[str]:
    """Track names for the rows of entity id ``base`` (in message order), message by message with ``_assign``."""
    last: dict[str, dict[str, tuple[float, Center]]] = {}
    counter: dict[str, int] = {}
    f = frame[rows]
    names: list[str] = []
    for chunk in np.split(rows, np.flatnonzero(np.diff(f)) + 1):  # one message each (rows are in message order)
        names += _assign(base, [tuple(x) for x in center[chunk].tolist()], float(t[frame[chunk[0]]]), last, counter)
    return names


def _track_names(ids: list[str], code: np.ndarray, frame: np.ndarray, center: np.ndarray,
                 t: np.ndarray) -> tuple[list[str], np.ndarray]:
    """Track per box, as (names, index per box into names). ``code`` indexes ``ids`` (distinct entity ids).

    An entity id seen at most once per message, each step within the gate (2 m + 20 m/s x elapsed time), is one
    track named after the id; the ids that repeat in a message (or jump) are resolved message by message with
    ``_assign``. The check is one pass over all boxes grouped by id; only the ids that need it are looped over."""
    order = group_order(code, len(ids))  # rows grouped by id, in message order within a group
    c, f = code[order], frame[order]
    same = c[1:] == c[:-1]
    step = np.linalg.norm(np.diff(center[order], axis=0), axis=1)
    ok = (np.diff(f) > 0) & (step <= 2.0 + 20.0 * np.diff(t[f]))
    bad = np.unique(c[1:][same & ~ok])
    if not len(bad):
        return ids, code
    names = list(ids)
    index = {nm: i for i, nm in enumerate(names)}
    track = code.copy()
    bounds = np.searchsorted(c, np.stack([bad, bad + 1]))
    for g, lo, hi in zip(bad.tolist(), bounds[0].tolist(), bounds[1].tolist(), strict=True):
        rows = order[lo:hi]
        got = _resolve(ids[g], rows, frame, center, t)
        for r, nm in zip(rows.tolist(), got, strict=True):
            k = index.get(nm)
            if k is None:
                k = index[nm] = len(names)
                names.append(nm)
            track[r] = k
    return names, track


def _agents(log: _Log, msg_order: np.ndarray | None, kf_t: np.ndarray) -> Agents:
    counts = np.asarray(log.ann_n, np.intp)
    m = int(counts.sum())
    if m == 0:
        return Agents.empty()
    frame = np.repeat(np.arange(len(counts), dtype=np.int32), counts if msg_order is None else counts[msg_order])
    # Entity id and category of each interned key, then of each box.
    id_code: dict[str, int] = {}
    cat_code: dict[tuple[str, str], int] = {}  # (category, unified_category) -> code
    key_id = np.array([id_code.setdefault(key[0], len(id_code)) for key in log.key_code], np.intp)
    key_cat = np.array([cat_code.setdefault(key[1:], len(cat_code)) for key in log.key_code], np.intp)
    box_key = np.asarray(log.box_key, np.intp)
    code, cat = key_id[box_key], key_cat[box_key]
    arr = log.boxes
    tokens = strings(log.box_token)
    if msg_order is not None:  # the boxes of each message, the messages in log-time order
        start = np.cumsum(counts) - counts
        n = counts[msg_order]
        rows = np.repeat(start[msg_order] - (np.cumsum(n) - n), n) + np.arange(m)
        code, cat, arr, tokens = code[rows], cat[rows], arr[rows], tokens[rows]
    center, quat = arr[:, :3], quat_normalize(arr[:, 6:])
    t = (kf_t - kf_t[0]) * 1e-9
    ids = list(id_code)
    if any(i.endswith("\0") for i in ids):  # numpy strings drop trailing NULs: ids equal after that are one id
        merged: dict[str, int] = {}
        code = np.array([merged.setdefault(i.rstrip("\0"), len(merged)) for i in ids], np.intp)[code]
        ids = list(merged)
    names, track = _track_names(ids, code, frame, center, t)
    vel = track_velocities(track, frame, center, t)
    keys = list(cat_code)
    empty = np.zeros(m, "<U1")
    return Agents(frame, strings(names)[track], tokens, strings([_unified(*key) for key in keys])[cat],
                  strings([key[0] for key in keys])[cat], np.ascontiguousarray(center),
                  np.ascontiguousarray(arr[:, 3:6]), yaw_from_quat(quat), quat, vel, np.full(m, -1, np.int32),
                  np.full(m, -1, np.int32), empty, empty.copy())


def _cameras(log: _Log, calib: dict[str, np.ndarray], kf_t: np.ndarray, path: Path, t_ns: np.ndarray,
             pos: np.ndarray, quat: np.ndarray) -> CameraRig:
    infos: dict[str, Any] = {}
    for topic, _, info in sorted(log.info, key=lambda m: m[1]):  # the earliest of a camera name wins
        infos.setdefault(topic.rsplit("/", 1)[0].strip("/"), info)
    names = sorted(infos)
    c = len(names)
    k = np.array([np.asarray(infos[nm].K, np.float64).reshape(3, 3) for nm in names]).reshape(c, 3, 3)
    ego_from_cam = np.array([calib.get(infos[nm].frame_id, np.eye(4)) for nm in names]).reshape(c, 4, 4)
    size = np.array([[infos[nm].width, infos[nm].height] for nm in names], np.int32).reshape(c, 2)
    images: dict[str, list[tuple[int, str]]] = {}
    for topic, lt in log.img:
        name = topic.rsplit("/", 2)[-2] if topic.count("/") >= 2 else topic
        images.setdefault(name, []).append((lt, f"{path}#{topic}@{lt}"))
    return camera_rig(names, k, ego_from_cam, size, images, kf_t, t_ns, pos, quat)
