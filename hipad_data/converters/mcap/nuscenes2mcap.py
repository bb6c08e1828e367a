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

import hashlib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from hipad_data._arrays import strings
from hipad_data.categories import IGNORE, NUSCENES_TO_UNIFIED, UNIFIED_CATEGORIES
from hipad_data.clip import Agents, CameraRig, Clip, EgoTrack, Keyframes, MapElements, Provenance
from hipad_data.converters.nuscenes.convert import centred_difference
from hipad_data.errors import HipadInputError
from hipad_data.geometry import matrix_from_pose, quat_normalize, quat_slerp, yaw_from_quat
from hipad_data.gt.waypoints import interpolate
from hipad_data.version import __version__


@dataclass(frozen=True)
class McapUnit:
    path: str
    clip_id: str
    fingerprint: str


def list_units(paths: list[str | Path]) -> list[McapUnit]:
    units = []
    for p in paths:
        path = Path(p)
        files = sorted(path.glob("*.mcap")) if path.is_dir() else [path]
        for f in files:
            if not f.is_file():
                raise HipadInputError("no such file", file=str(f))
            st = f.stat()
            fp = hashlib.blake2b(f"{__version__};{st.st_size};{st.st_mtime_ns}".encode(), digest_size=16).hexdigest()
            units.append(McapUnit(str(f), "mcap-" + "".join(ch if ch.isalnum() or ch in "._-" else "_"
                                                             for ch in f.stem), fp))
    return units


def _ns(ts: Any) -> int:
    return int(ts.seconds) * 1_000_000_000 + int(ts.nanos)


def _unified(category: str, given: str) -> str:
    if given in UNIFIED_CATEGORIES:
        return given
    return NUSCENES_TO_UNIFIED.get(category, IGNORE)


def _read(path: Path) -> dict[str, list[tuple[str, int, Any]]]:
    from mcap.exceptions import McapError
    from mcap.reader import make_reader
    from mcap_protobuf.decoder import DecoderFactory

    by_kind: dict[str, list[tuple[str, int, Any]]] = {"tf": [], "ann": [], "info": [], "img": []}
    try:
        with open(path, "rb") as f:
            reader = make_reader(f, validate_crcs=True, decoder_factories=[DecoderFactory()])
            for _, channel, message, decoded in reader.iter_decoded_messages(log_time_order=True):
                topic = channel.topic.lower()
                if topic == "/tf":
                    by_kind["tf"].append((channel.topic, message.log_time, decoded))
                elif topic == "/markers/annotations":
                    by_kind["ann"].append((channel.topic, message.log_time, decoded))
                elif topic.endswith("/camera_info"):
                    by_kind["info"].append((channel.topic, message.log_time, decoded))
                elif topic.endswith("/image_rect_compressed"):
                    by_kind["img"].append((channel.topic, message.log_time, decoded))
    except (McapError, OSError, ValueError, EOFError) as e:
        raise HipadInputError(f"unreadable MCAP ({type(e).__name__}: {e})", file=str(path)) from e
    for key, topic in (("tf", "/tf"), ("ann", "/markers/annotations")):
        if not by_kind[key]:
            raise HipadInputError(f"missing topic {topic}", file=str(path), field=topic)
    return by_kind


def convert_log(u: McapUnit) -> Clip:
    path = Path(u.path)
    msgs = _read(path)
    ego_t, ego_p, ego_q, calib = [], [], [], {}
    for _, _, tf in msgs["tf"]:
        parent, child = tf.parent_frame_id.lower(), tf.child_frame_id
        t = [tf.translation.x, tf.translation.y, tf.translation.z]
        q = [tf.rotation.w, tf.rotation.x, tf.rotation.y, tf.rotation.z]
        if parent == "map" and child.lower() == "base_link":
            ego_t.append(_ns(tf.timestamp))
            ego_p.append(t)
            ego_q.append(q)
        elif parent == "base_link":
            calib[child] = matrix_from_pose(np.array(t), np.array(q))
    order = np.argsort(ego_t, kind="stable")
    t_ns = np.asarray(ego_t, np.int64)[order]
    if len(t_ns) > 1 and (np.diff(t_ns) <= 0).any():
        i = int(np.argmax(np.diff(t_ns) <= 0))
        raise HipadInputError("ego poses are not strictly increasing in time", file=str(path),
                              record=str(int(t_ns[i + 1])), field="/tf")
    pos = np.asarray(ego_p, np.float64)[order]
    quat = quat_normalize(np.asarray(ego_q, np.float64)[order])
    ts = (t_ns - t_ns[0]) * 1e-9
    vel = centred_difference(pos, ts)
    ego = EgoTrack(t_ns, strings([f"tf@{t}" for t in t_ns]), pos, quat, vel, centred_difference(vel, ts),
                   centred_difference(np.unwrap(yaw_from_quat(quat)), ts))
    # Keyframes: the annotation messages, each at its own timestamp, with the ego pose interpolated there.
    kf_t = np.array([_ns(m.entities[0].timestamp) if len(m.entities) else lt for _, lt, m in msgs["ann"]], np.int64)
    if len(kf_t) > 1 and (np.diff(kf_t) <= 0).any():
        i = int(np.argmax(np.diff(kf_t) <= 0))
        raise HipadInputError("annotation messages are not strictly increasing in time", file=str(path),
                              record=str(int(kf_t[i + 1])), field="/markers/annotations")
    kf_pos = interpolate(t_ns, pos, kf_t)
    j = np.clip(np.searchsorted(t_ns, kf_t, side="right") - 1, 0, max(len(t_ns) - 2, 0))
    frac = np.clip((kf_t - t_ns[j]) / np.maximum(t_ns[np.minimum(j + 1, len(t_ns) - 1)] - t_ns[j], 1), 0, 1)
    kf_q = quat_slerp(quat[j], quat[np.minimum(j + 1, len(quat) - 1)], frac)
    keyframes = Keyframes(kf_t, strings([f"{path.name}@{t}" for t in kf_t]), kf_pos, kf_q)
    agents = _agents(msgs["ann"], kf_t)
    rig = _cameras(msgs, calib, kf_t, path, t_ns, pos, quat)
    prov = Provenance("mcap", "nuscenes2mcap", path.stem, "", __version__, attributes={"file": str(path)})
    return Clip(u.clip_id, prov, keyframes, ego, agents, MapElements.empty(), rig, None)


def _assign(base: str, centers: list[np.ndarray], t: float, last: dict[str, dict[str, tuple[float, np.ndarray]]],
            counter: dict[str, int]) -> list[str]:
    """Track names for the boxes that share entity id ``base`` in one message: each continues the nearest track
    of that id seen before (optimal assignment, gated at 2 m + 20 m/s x elapsed time) or starts a new one."""
    from scipy.optimize import linear_sum_assignment

    known = last.setdefault(base, {})
    names: list[str | None] = [None] * len(centers)
    if known:
        cand = list(known)
        cost = np.array([[np.linalg.norm(c - known[n][1]) for n in cand] for c in centers])
        gate = np.array([2.0 + 20.0 * (t - known[n][0]) for n in cand])
        rows, cols = linear_sum_assignment(np.where(cost <= gate, cost, 1e9))
        for r, c in zip(rows, cols, strict=True):
            if cost[r, c] <= gate[c]:
                names[r] = cand[c]
    out = []
    for i, nm in enumerate(names):
        if nm is None:
            k = counter.get(base, 0)
            counter[base] = k + 1
            nm = base if k == 0 else f"{base}#{k}"
        known[nm] = (t, centers[i])
        out.append(nm)
    return out


def _agents(ann: list[tuple[str, int, Any]], kf_t: np.ndarray) -> Agents:
    cols: dict[str, list[Any]] = {k: [] for k in ("frame", "track", "token", "cat", "src", "center", "size", "quat")}
    last: dict[str, dict[str, tuple[float, np.ndarray]]] = {}
    counter: dict[str, int] = {}
    for fi, (_, _, upd) in enumerate(ann):
        t = float(kf_t[fi] - kf_t[0]) * 1e-9
        seen: dict[str, list[tuple[Any, np.ndarray, Any]]] = {}
        for ent in upd.entities:
            for cube in ent.cubes:
                c = np.array([cube.pose.position.x, cube.pose.position.y, cube.pose.position.z])
                seen.setdefault(ent.id, []).append((ent, c, cube))
        for base, items in seen.items():
            names = _assign(base, [c for _, c, _ in items], t, last, counter)
            for name, (ent, c, cube) in zip(names, items, strict=True):
                meta = {kv.key: kv.value for kv in ent.metadata}
                q = cube.pose.orientation
                cols["frame"].append(fi)
                cols["track"].append(name)
                cols["token"].append(meta.get("token", ""))
                cols["src"].append(meta.get("category", ""))
                cols["cat"].append(_unified(meta.get("category", ""), meta.get("unified_category", "")))
                cols["center"].append(c)
                cols["size"].append([cube.size.x, cube.size.y, cube.size.z])
                cols["quat"].append([q.w, q.x, q.y, q.z])
    m = len(cols["frame"])
    if m == 0:
        return Agents.empty()
    frame = np.array(cols["frame"], np.int32)
    track = strings(cols["track"])
    center = np.array(cols["center"], np.float64)
    quat = quat_normalize(np.array(cols["quat"], np.float64))
    vel = np.full((m, 2), np.nan)
    for tid in np.unique(track):
        idx = np.nonzero(track == tid)[0]
        if len(idx) > 1:
            vel[idx] = centred_difference(center[idx, :2], (kf_t[frame[idx]] - kf_t[0]) * 1e-9)
    return Agents(frame, track, strings(cols["token"]), strings(cols["cat"]), strings(cols["src"]), center,
                  np.array(cols["size"], np.float64), yaw_from_quat(quat), quat, vel, np.full(m, -1, np.int32),
                  np.full(m, -1, np.int32), strings([""] * m), strings([""] * m))


def _cameras(msgs: dict[str, list[tuple[str, int, Any]]], calib: dict[str, np.ndarray], kf_t: np.ndarray,
             path: Path, t_ns: np.ndarray, pos: np.ndarray, quat: np.ndarray) -> CameraRig:
    infos: dict[str, Any] = {}
    for topic, _, info in msgs["info"]:
        infos.setdefault(topic.rsplit("/", 1)[0].strip("/"), info)
    names = sorted(infos)
    n, c = len(kf_t), len(names)
    k = np.array([np.asarray(infos[nm].K, np.float64).reshape(3, 3) for nm in names]).reshape(c, 3, 3)
    ego_from_cam = np.array([calib.get(infos[nm].frame_id, np.eye(4)) for nm in names]).reshape(c, 4, 4)
    size = np.array([[infos[nm].width, infos[nm].height] for nm in names], np.int32).reshape(c, 2)
    images: dict[str, list[int]] = {}
    for topic, lt, _ in msgs["img"]:
        images.setdefault(topic.rsplit("/", 2)[-2] if topic.count("/") >= 2 else topic, []).append(lt)
    paths = np.full((n, c), "", dtype=object)
    stamps = np.zeros((n, c), np.int64)
    valid = np.zeros((n, c), bool)
    for j, nm in enumerate(names):
        times = np.array(sorted(images.get(nm, [])), np.int64)
        if not len(times):
            continue
        idx = np.clip(np.searchsorted(times, kf_t), 1, len(times) - 1) if len(times) > 1 else np.zeros(n, int)
        nearest = np.where(np.abs(times[idx - 1] - kf_t) <= np.abs(times[idx] - kf_t), idx - 1, idx) \
            if len(times) > 1 else idx
        for i in range(n):
            stamps[i, j] = times[nearest[i]]
            paths[i, j] = f"{path}#/{nm}/image_rect_compressed@{stamps[i, j]}"
            valid[i, j] = True
    img_pos = interpolate(t_ns, pos, stamps.reshape(-1)).reshape(n, c, 3) if c else np.zeros((n, 0, 3))
    jj = np.clip(np.searchsorted(t_ns, stamps.reshape(-1), side="right") - 1, 0, max(len(t_ns) - 2, 0))
    fr = np.clip((stamps.reshape(-1) - t_ns[jj]) / np.maximum(t_ns[np.minimum(jj + 1, len(t_ns) - 1)] - t_ns[jj], 1),
                 0, 1)
    img_q = quat_slerp(quat[jj], quat[np.minimum(jj + 1, len(quat) - 1)], fr).reshape(n, c, 4) if c else \
        np.zeros((n, 0, 4))
    return CameraRig(strings(names), k, ego_from_cam, size, paths.astype(str).reshape(n, c), stamps, valid, img_pos,
                     img_q)
