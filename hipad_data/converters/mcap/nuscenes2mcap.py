"""MCAP logs in the layout of foxglove's nuScenes converter (foxglove protobuf) -> clips.

Ego poses from ``/tf`` map -> base_link; boxes from ``/markers/annotations`` SceneUpdate cubes (frame map, size
l, w, h), categories from the entities' ``category`` metadata; one keyframe per annotation message, its ego pose
interpolated at the message's own timestamp; velocities by centred differences (the log has none); cameras from
``/<CAM>/camera_info`` and the base_link -> camera transforms on ``/tf``, images recorded as
``<file>#<topic>@<log time>`` (the nearest image message in time). Topics match case-insensitively (older files
use ``/CAM_FRONT/...``). Entity ids that repeat within one message (the converter keeps 4 hex characters of the
instance token) are disambiguated by continuity with the previous frame's boxes.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from hipad_data._arrays import strings
from hipad_data.categories import IGNORE, NUSCENES_TO_UNIFIED, UNIFIED_CATEGORIES
from hipad_data.clip import Agents, CameraRig, Clip, Keyframes, MapElements, Provenance
from hipad_data.converters.gc_pause import gc_paused
from hipad_data.converters.mcap.images import plan_image_extraction
from hipad_data.converters.mcap.timeline import camera_rig, ego_track, poses_at, track_velocities
from hipad_data.converters.mcap.units import files_fingerprint, log_clip_id
from hipad_data.converters.side_files import Converted
from hipad_data.errors import HipadInputError
from hipad_data.geometry import matrix_from_pose, quat_normalize, yaw_from_quat
from hipad_data.version import __version__


@dataclass(frozen=True)
class McapUnit:
    path: str
    clip_id: str
    fingerprint: str
    extract_images: str = ""  # folder for JPEGs ('' = keep the images in the log)


def list_units(paths: list[str | Path], extract_images: str | Path = "") -> list[McapUnit]:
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


def _read(path: Path) -> dict[str, list[tuple[str, int, Any]]]:
    """The messages the profile uses, by kind, each list in log-time order (file order within a tie).

    Only what is needed is decoded: every /tf and annotation message, the first camera_info of each camera;
    images are only located (topic and log time)."""
    from mcap.exceptions import McapError
    from mcap.reader import make_reader
    from mcap_protobuf.decoder import DecoderFactory

    by_kind: dict[str, list[tuple[str, int, Any]]] = {"tf": [], "ann": [], "info": [], "img": []}
    factory = DecoderFactory()
    decoders: dict[int, Any] = {}
    first_info: dict[str, tuple[int, Any, bytes]] = {}
    try:
        with open(path, "rb") as f:
            reader = make_reader(f, validate_crcs=True)
            kinds: dict[int, str | None] = {}  # per channel: the topic's kind, worked out once
            for schema, channel, message in reader.iter_messages(log_time_order=False):
                kind = kinds.get(channel.id, "")
                if kind == "":
                    kind = kinds[channel.id] = _kind(channel.topic)
                if kind is None:
                    continue
                if kind == "img":
                    by_kind["img"].append((channel.topic, message.log_time, None))
                    continue
                dec = decoders.get(channel.id)
                if dec is None:
                    dec = decoders[channel.id] = factory.decoder_for(channel.message_encoding, schema)
                    if dec is None:
                        raise HipadInputError(f"not a protobuf channel (encoding {channel.message_encoding!r})",
                                              file=str(path), field=channel.topic)
                if kind == "info":
                    old = first_info.get(channel.topic)
                    if old is None or message.log_time < old[0]:
                        first_info[channel.topic] = (message.log_time, dec, message.data)
                    continue
                by_kind[kind].append((channel.topic, message.log_time, dec(message.data)))
            for topic, (lt, dec, data) in first_info.items():
                by_kind["info"].append((topic, lt, dec(data)))
    except (McapError, OSError, ValueError, EOFError) as e:
        raise HipadInputError(f"unreadable MCAP ({type(e).__name__}: {e})", file=str(path)) from e
    for key, topic in (("tf", "/tf"), ("ann", "/markers/annotations")):
        if not by_kind[key]:
            raise HipadInputError(f"missing topic {topic}", file=str(path), field=topic)
    for msgs in by_kind.values():
        msgs.sort(key=lambda m: m[1])  # stable: file order within equal log times
    return by_kind


@gc_paused
def convert_log(u: McapUnit) -> Clip | Converted:
    path = Path(u.path)
    msgs = _read(path)
    ego_t: list[int] = []
    ego_pose: list[tuple[float, ...]] = []
    calib: dict[str, np.ndarray] = {}
    link: dict[tuple[str, str], str] = {}  # (parent, child) -> "ego" | "camera" | ""
    for _, _, tf in msgs["tf"]:
        pair = (tf.parent_frame_id, tf.child_frame_id)
        kind = link.get(pair)
        if kind is None:
            low = (pair[0].lower(), pair[1].lower())
            kind = link[pair] = "ego" if low == ("map", "base_link") else "camera" if low[0] == "base_link" else ""
        if not kind:
            continue
        tr, r, ts = tf.translation, tf.rotation, tf.timestamp
        if kind == "ego":
            ego_t.append(ts.seconds * 1_000_000_000 + ts.nanos)
            ego_pose.append((tr.x, tr.y, tr.z, r.w, r.x, r.y, r.z))
        else:
            calib[pair[1]] = matrix_from_pose(np.array([tr.x, tr.y, tr.z]), np.array([r.w, r.x, r.y, r.z]))
    if not ego_t:
        raise HipadInputError("no map -> base_link transform", file=str(path), field="/tf")
    order = np.argsort(ego_t, kind="stable")
    t_ns = np.asarray(ego_t, np.int64)[order]
    if len(t_ns) > 1 and (np.diff(t_ns) <= 0).any():
        i = int(np.argmax(np.diff(t_ns) <= 0))
        raise HipadInputError("ego poses are not strictly increasing in time", file=str(path),
                              record=str(int(t_ns[i + 1])), field="/tf")
    pose = np.asarray(ego_pose, np.float64)[order]
    pos = np.ascontiguousarray(pose[:, :3])
    quat = quat_normalize(pose[:, 3:])
    ego = ego_track(t_ns, pos, quat, "tf")
    # Keyframes: the annotation messages, each at its own timestamp, with the ego pose interpolated there.
    kf_t = np.array([_ns(m.entities[0].timestamp) if len(m.entities) else lt for _, lt, m in msgs["ann"]], np.int64)
    if len(kf_t) > 1 and (np.diff(kf_t) <= 0).any():
        i = int(np.argmax(np.diff(kf_t) <= 0))
        raise HipadInputError("annotation messages are not strictly increasing in time", file=str(path),
                              record=str(int(kf_t[i + 1])), field="/markers/annotations")
    kf_pos, kf_q = poses_at(t_ns, pos, quat, kf_t)
    keyframes = Keyframes(kf_t, strings([f"{path.name}@{t}" for t in kf_t]), kf_pos, kf_q)
    agents = _agents(msgs["ann"], kf_t)
    rig = _cameras(msgs, calib, kf_t, path, t_ns, pos, quat)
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


def _track_names(ids: np.ndarray, frame: np.ndarray, center: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Track id per box. An entity id seen at most once per message, each step within the gate, is one track;
    the ids that repeat (or jump) are resolved message by message with ``_assign``."""
    names = ids.astype(object)
    uniq, inv = np.unique(ids, return_inverse=True)
    order = np.argsort(inv, kind="stable")  # rows grouped by id, in message order within a group
    bounds = np.searchsorted(inv[order], np.arange(len(uniq) + 1))
    for g in range(len(uniq)):
        idx = order[bounds[g]:bounds[g + 1]]
        f, c = frame[idx], center[idx]
        step = np.linalg.norm(np.diff(c, axis=0), axis=1)
        if (np.diff(f) > 0).all() and (step <= 2.0 + 20.0 * np.diff(t[f])).all():
            continue
        base = str(uniq[g])
        last: dict[str, dict[str, tuple[float, Center]]] = {}
        counter: dict[str, int] = {}
        for fi in np.unique(f):
            rows = idx[f == fi]
            got = _assign(base, [tuple(x) for x in center[rows].tolist()], float(t[fi]), last, counter)
            names[rows] = got
    return strings(names.tolist())


def _agents(ann: list[tuple[str, int, Any]], kf_t: np.ndarray) -> Agents:
    frames: list[int] = []
    ids: list[str] = []
    tokens: list[str] = []
    cats: list[tuple[str, str]] = []
    nums: list[tuple[float, ...]] = []
    add_frame, add_id, add_token, add_cat, add_num = frames.append, ids.append, tokens.append, cats.append, nums.append
    for fi, (_, _, upd) in enumerate(ann):
        for ent in upd.entities:
            meta = {kv.key: kv.value for kv in ent.metadata}
            key = (meta.get("category", ""), meta.get("unified_category", ""))
            eid, token = ent.id, meta.get("token", "")
            for cube in ent.cubes:
                pose, size = cube.pose, cube.size
                p, q = pose.position, pose.orientation
                add_frame(fi)
                add_id(eid)
                add_token(token)
                add_cat(key)
                add_num((p.x, p.y, p.z, size.x, size.y, size.z, q.w, q.x, q.y, q.z))
    m = len(frames)
    if m == 0:
        return Agents.empty()
    frame = np.array(frames, np.int32)
    arr = np.array(nums, np.float64)
    center, quat = arr[:, :3], quat_normalize(arr[:, 6:])
    t = (kf_t - kf_t[0]) * 1e-9
    track = _track_names(strings(ids), frame, center, t)
    unified = {k: _unified(*k) for k in set(cats)}
    vel = track_velocities(track, frame, center, t)
    return Agents(frame, track, strings(tokens), strings([unified[k] for k in cats]), strings([k[0] for k in cats]),
                  np.ascontiguousarray(center), np.ascontiguousarray(arr[:, 3:6]), yaw_from_quat(quat), quat, vel,
                  np.full(m, -1, np.int32), np.full(m, -1, np.int32), strings([""] * m), strings([""] * m))


def _cameras(msgs: dict[str, list[tuple[str, int, Any]]], calib: dict[str, np.ndarray], kf_t: np.ndarray,
             path: Path, t_ns: np.ndarray, pos: np.ndarray, quat: np.ndarray) -> CameraRig:
    infos: dict[str, Any] = {}
    for topic, _, info in msgs["info"]:
        infos.setdefault(topic.rsplit("/", 1)[0].strip("/"), info)
    names = sorted(infos)
    c = len(names)
    k = np.array([np.asarray(infos[nm].K, np.float64).reshape(3, 3) for nm in names]).reshape(c, 3, 3)
    ego_from_cam = np.array([calib.get(infos[nm].frame_id, np.eye(4)) for nm in names]).reshape(c, 4, 4)
    size = np.array([[infos[nm].width, infos[nm].height] for nm in names], np.int32).reshape(c, 2)
    images: dict[str, list[tuple[int, str]]] = {}
    for topic, lt, _ in msgs["img"]:
        name = topic.rsplit("/", 2)[-2] if topic.count("/") >= 2 else topic
        images.setdefault(name, []).append((lt, f"{path}#{topic}@{lt}"))
    return camera_rig(names, k, ego_from_cam, size, images, kf_t, t_ns, pos, quat)
