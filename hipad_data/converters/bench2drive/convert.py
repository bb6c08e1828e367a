"""Bench2Drive clip folders -> clips: one keyframe per 10 Hz frame, in the right-handed world.

A clip is ``<Scenario>_Town<NN>_Route<id>_Weather<id>/`` with ``anno/%05d.json.gz`` (and camera folders). Per
frame: the ego pose from the ego box's ``world2ego`` (else x / y / compass theta), boxes (``center`` and
``extent`` x 2; static vehicles' orientation from ``world2vehicle``, since their location / rotation are wrong),
walker velocities differentiated from positions (the source's are 0), traffic lights with their state and
``affects_ego``, stop signs, near / far commands with their target points, and the cameras. A NaN theta or a
None speed is repaired from the neighbouring frames and flagged (``theta_repaired``, ``speed_repaired``).
"""

from __future__ import annotations

import functools
import gc
import gzip
import hashlib
import json
import os
import re
import zlib
from collections.abc import Callable
from dataclasses import dataclass
from fnmatch import fnmatch
from itertools import chain, compress, repeat
from pathlib import Path
from typing import Any

import numpy as np
import orjson
from numpy.typing import NDArray

from hipad_data._arrays import strings
from hipad_data.categories import bench2drive_category
from hipad_data.clip import Agents, CameraRig, Clip, EgoTrack, Keyframes, MapElements, Provenance
from hipad_data.converters.bench2drive.carla import (
    BODY_FROM_OPTICAL,
    compass_to_yaw,
    point_to_right_handed,
    to_right_handed,
    ue_rotations,
)
from hipad_data.converters.bench2drive.hd_map import read_hd_map
from hipad_data.converters.nuscenes.convert import centred_difference
from hipad_data.errors import HipadInputError
from hipad_data.geometry import pose_from_matrix, quat_from_matrix, yaw_from_quat
from hipad_data.version import __version__

FRAME_NS = 100_000_000  # 10 Hz
GRAVITY_MPS2 = 9.81  # what CARLA's IMU adds to the accelerometer
_ZERO3 = (0.0, 0.0, 0.0)
_NAN3 = (np.nan, np.nan, np.nan)
FOLDER = re.compile(r"^(?P<scenario>.+)_Town(?P<town>\d+\w*?)_Route(?P<route>\d+)_Weather(?P<weather>\d+)$")
SCENARIO_ALIASES = {"TJunction": "T_Junction", "LaneChange": "SequentialLaneChange"}
CAMERAS = ("CAM_FRONT", "CAM_FRONT_LEFT", "CAM_FRONT_RIGHT", "CAM_BACK", "CAM_BACK_LEFT", "CAM_BACK_RIGHT")
CAMERA_FOLDERS = {c: "rgb_" + c[4:].lower() for c in CAMERAS}
DEFAULT_MAP_MARGIN_M = 60.0


@dataclass(frozen=True)
class ClipUnit:
    clip_dir: str
    root: str
    map_path: str | None
    map_margin_m: float
    clip_id: str
    fingerprint: str


def list_units(root: str | Path, clips: str = "*", maps: str | Path | None = None,
               map_margin_m: float = DEFAULT_MAP_MARGIN_M) -> list[ClipUnit]:
    """One unit per clip folder under ``root`` (matched by ``clips``, a glob on the folder name)."""
    r = Path(root)
    if not r.is_dir():
        raise HipadInputError("no such folder", file=str(r))
    units = []
    for d in sorted(p for p in r.iterdir() if p.is_dir() and (p / "anno").is_dir() and fnmatch(p.name, clips)):
        m = FOLDER.match(d.name)
        if m is None:
            raise HipadInputError("folder name is not <Scenario>_Town<NN>_Route<id>_Weather<id>", file=str(d))
        town = f"Town{m['town']}"
        map_path = Path(maps) / f"{town}_HD_map.npz" if maps else None
        h = hashlib.blake2b(digest_size=16)
        h.update(f"{__version__};{map_margin_m}".encode())
        for f in sorted((d / "anno").glob("*.json.gz")):
            st = f.stat()
            h.update(f"{f.name}:{st.st_size}:{st.st_mtime_ns}".encode())
        if map_path is not None and map_path.is_file():
            st = map_path.stat()
            h.update(f"map:{st.st_size}:{st.st_mtime_ns}".encode())
        units.append(ClipUnit(str(d), str(r), str(map_path) if map_path and map_path.is_file() else None,
                              map_margin_m, f"b2d-{d.name}", h.hexdigest()))
    return units


def _read_frames(clip_dir: Path) -> list[tuple[int, dict[str, Any]]]:
    anno = clip_dir / "anno"  # names sorted as strings: sorting Path objects cost 5 % of a conversion
    files = [anno / name for name in sorted(os.listdir(anno)) if name.endswith(".json.gz")] if anno.is_dir() else []
    if not files:
        raise HipadInputError("no anno/*.json.gz frames", file=str(clip_dir / "anno"))
    out: list[tuple[int, dict[str, Any]]] = []
    for f in files:
        try:
            raw = gzip.decompress(f.read_bytes())
        except (EOFError, OSError, zlib.error) as e:
            raise HipadInputError(f"truncated or corrupt gzip ({e})", file=str(f)) from e
        try:
            frame = orjson.loads(raw)
        except orjson.JSONDecodeError as e:
            try:  # the real files are written by Python's json: a NaN theta is the literal NaN
                frame = json.loads(raw)
            except ValueError:
                raise HipadInputError(f"invalid JSON ({e})", file=str(f)) from e
        if out and isinstance(frame, dict):
            frame.pop("sensors", None)  # only the first frame's calibration is read: free the rest while reading
        try:
            out.append((int(f.name.split(".")[0]), frame))
        except ValueError:
            raise HipadInputError("frame files are numbered %05d.json.gz", file=str(f)) from None
    return out


def _repair(values: list[Any], angle: bool = False) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
    """Replace NaN / None by linear interpolation between the nearest valid neighbours (nearest at the ends)."""
    v = np.array([np.nan if x is None else float(x) for x in values])
    bad = ~np.isfinite(v)
    if bad.all():
        return np.zeros_like(v), bad
    idx = np.arange(len(v))
    good = np.nonzero(~bad)[0]
    base = np.unwrap(v[good]) if angle else v[good]
    v[bad] = np.interp(idx[bad], good, base)
    return v, bad


def _gc_paused(fn: Callable[[ClipUnit], Clip]) -> Callable[[ClipUnit], Clip]:
    """Run ``fn`` with the cyclic garbage collector paused: a clip keeps hundreds of parsed frames (millions of
    acyclic dicts and lists) alive, and the collections their allocation triggers took a third of the time."""

    @functools.wraps(fn)
    def wrapper(u: ClipUnit) -> Clip:
        was_enabled = gc.isenabled()
        gc.disable()
        try:
            return fn(u)
        finally:
            if was_enabled:
                gc.enable()

    return wrapper


@_gc_paused
def convert_clip(u: ClipUnit) -> Clip:
    clip_dir = Path(u.clip_dir)
    m = FOLDER.match(clip_dir.name)
    if m is None:
        raise HipadInputError("bad clip folder name", file=str(clip_dir))
    frames = _read_frames(clip_dir)
    n = len(frames)
    anno = str(clip_dir / "anno")
    t_ns = np.array([i for i, _ in frames], np.int64) * FRAME_NS
    tokens = strings([f"{clip_dir.name}/{i:05d}" for i, _ in frames])

    def get(f: dict[str, Any], key: str, i: int) -> Any:
        if key not in f:
            raise HipadInputError("missing field", file=f"{anno}/{frames[i][0]:05d}.json.gz", record=tokens[i],
                                  field=key)
        return f[key]

    theta, theta_bad = _repair([get(f, "theta", i) for i, (_, f) in enumerate(frames)], angle=True)
    speed, speed_bad = _repair([get(f, "speed", i) for i, (_, f) in enumerate(frames)])
    world_from_ego = np.tile(np.eye(4), (n, 1, 1))
    w2e_rows, w2e = [], []  # converted in one call below
    for i, (_, f) in enumerate(frames):
        boxes = get(f, "bounding_boxes", i)
        ego = boxes[0] if boxes and boxes[0].get("class") == "ego_vehicle" else None
        if ego is not None and "world2ego" in ego:
            w2e_rows.append(i)
            w2e.append(ego["world2ego"])
        else:  # no ego box: x / y and the compass
            yaw = float(compass_to_yaw(theta[i]))
            pose = np.eye(4)
            pose[:2, :2] = [[np.cos(yaw), -np.sin(yaw)], [np.sin(yaw), np.cos(yaw)]]
            pose[:3, 3] = point_to_right_handed(np.array([get(f, "x", i), get(f, "y", i), 0.0], np.float64))
            world_from_ego[i] = np.linalg.inv(to_right_handed(pose))  # stored like world2ego (left-handed)
    if w2e:
        world_from_ego[w2e_rows] = np.array(w2e, np.float64).reshape(len(w2e), 4, 4)
    world_from_ego_lh = np.asarray(np.linalg.inv(world_from_ego), np.float64)
    trans, quat = pose_from_matrix(to_right_handed(world_from_ego_lh))
    # CARLA's speed is the forward speed (the 3-D velocity along the actor's forward axis).
    vel = speed[:, None] * to_right_handed(world_from_ego_lh)[:, :3, 0]
    # The IMU (Bench2Drive mounts it unrotated, 1.4 m behind the ego origin): the accelerometer reads the mount's
    # acceleration plus gravity in the sensor frame; back to the world, gravity removed. The gyroscope is in rad/s,
    # about the left-handed body axes: the right-handed yaw rate is -z.
    imu = np.array([f.get("acceleration", _NAN3) for _, f in frames], np.float64).reshape(n, 3)
    acc = point_to_right_handed(np.einsum("nij,nj->ni", world_from_ego_lh[:, :3, :3], imu)) - [0.0, 0.0, GRAVITY_MPS2]
    yaw_rate = np.array([-float(f.get("angular_velocity", [0, 0, np.nan])[2]) for _, f in frames])
    ego_track = EgoTrack(t_ns, tokens, trans, quat, vel, acc, yaw_rate)

    def target(f: dict[str, Any], key: str) -> list[float]:
        x, y = f.get(f"x_{key}"), f.get(f"y_{key}")
        return [np.nan, np.nan] if x is None or y is None else [float(x), -float(y)]

    extra = {
        "command_near": np.array([int(f.get("command_near", -1)) for _, f in frames], np.int64),
        "command_far": np.array([int(f.get("command_far", -1)) for _, f in frames], np.int64),
        "target_near_xy": np.array([target(f, "command_near") for _, f in frames], np.float64),
        "target_far_xy": np.array([target(f, "command_far") for _, f in frames], np.float64),
        "speed_mps": speed, "speed_repaired": speed_bad, "theta_repaired": theta_bad,
        "throttle": np.array([float(f.get("throttle", np.nan)) for _, f in frames]),
        "steer": np.array([float(f.get("steer", np.nan)) for _, f in frames]),
        "brake": np.array([float(f.get("brake", np.nan)) for _, f in frames]),
    }
    keyframes = Keyframes(t_ns, tokens, trans, quat, extra=extra)
    agents = _agents(frames, t_ns, tokens, anno)
    rig = _cameras(frames, clip_dir, Path(u.root), trans, quat, anno)
    lidar = None
    lid = frames[0][1].get("sensors", {}).get("LIDAR_TOP", {})
    if "lidar2ego" in lid:
        lidar = to_right_handed(np.asarray(lid["lidar2ego"], np.float64))
    map_elements = _map(u, trans)
    scenario = SCENARIO_ALIASES.get(m["scenario"], m["scenario"])
    prov = Provenance("bench2drive", "b2d", clip_dir.name, f"Town{m['town']}", __version__,
                      attributes={"scenario_type": scenario, "route_id": m["route"], "weather_id": m["weather"],
                                  "source_scenario": m["scenario"]})
    return Clip(u.clip_id, prov, keyframes, ego_track, agents, map_elements, rig, lidar)


def _agents(frames: list[tuple[int, dict[str, Any]]], t_ns: NDArray[np.int64], tokens: NDArray[np.str_],
            anno: str) -> Agents:
    # One tuple of raw fields per box, converted to arrays in bulk: a per-box Python conversion was half the
    # conversion time. When the bulk conversion fails, _raise_box_error names the malformed box.
    per_frame = [f.get("bounding_boxes", [])[1:] for _, f in frames]
    all_boxes = [b for boxes in per_frame for b in boxes]
    all_frames = [i for i, boxes in enumerate(per_frame) for _ in boxes]

    def column(key: str, default: Any = None, of: list[dict[str, Any]] | None = None) -> list[Any]:
        return list(map(dict.get, all_boxes if of is None else of, repeat(key), repeat(default)))  # C-level loop

    keep = [c != "ego_vehicle" for c in column("class", "")]
    boxes = all_boxes if all(keep) else list(compress(all_boxes, keep))
    frame_l = all_frames if all(keep) else list(compress(all_frames, keep))
    m = len(boxes)
    if m == 0:
        return Agents.empty()
    ids, classes, type_ids = column("id", "", boxes), column("class", "", boxes), column("type_id", None, boxes)
    centers, rots, exts = column("center", None, boxes), column("rotation", _ZERO3, boxes), column("extent", _ZERO3,
                                                                                                     boxes)
    states, speeds, lidar = column("state", None, boxes), column("speed", None, boxes), column("num_points", -1, boxes)
    lights, affects = column("light_state", "", boxes), column("affects_ego", False, boxes)
    w2vs = column("world2vehicle", None, boxes)
    try:
        center_lh, rot_deg, ext = (_triples(v, m) for v in (centers, rots, exts))
        ext = ext * 2.0
        static = [r for r in range(m) if states[r] == "static" and w2vs[r] is not None]
        w2v = np.array([w2vs[r] for r in static], np.float64).reshape(len(static), 4, 4)
    except (TypeError, ValueError):
        _raise_box_error(frames, tokens, anno)
        raise
    frame = np.array(frame_l, np.int32)
    bid = [str(x) for x in ids]
    track = strings(bid)
    cls_s = [str(c) for c in classes]
    src = [str(t if t is not None else c) for t, c in zip(type_ids, cls_s, strict=True)]
    category = {k: bench2drive_category(*k) for k in set(zip(cls_s, (str(t or "") for t in type_ids), strict=True))}
    state_s = [str(st if st is not None else c) for st, c in zip(states, cls_s, strict=True)]
    tok = tokens.tolist()
    token = [f"{tok[i]}/{b}" for i, b in zip(frame_l, bid, strict=True)]
    cat = [category[(c, str(t or ""))] for c, t in zip(cls_s, type_ids, strict=True)]
    center = point_to_right_handed(center_lh)
    # Orientation: Unreal (pitch, roll, yaw), except static vehicles (their rotation is wrong): world2vehicle.
    rot = ue_rotations(rot_deg)
    if static:
        rot[static] = np.linalg.inv(w2v)[:, :3, :3]
    mirror = np.diag([1.0, -1.0, 1.0])
    quat = quat_from_matrix(mirror @ rot @ mirror)
    yaw = yaw_from_quat(quat)
    cls = np.array(cls_s)
    vel = np.zeros((m, 2))
    speed = np.array([np.nan if s is None else float(s) for s in speeds])
    moving = (cls == "vehicle") & (np.array(state_s) != "static")
    # The forward speed along the box's (pitched) forward axis, seen from above.
    vel[moving] = speed[moving, None] * (mirror @ rot[moving] @ mirror)[:, :2, 0]
    # Walkers report speed 0: differentiate their positions by timestamp, per track.
    for tid in np.unique(track[cls == "walker"]):
        idx = np.nonzero((track == tid) & (cls == "walker"))[0]
        if len(idx) < 2:
            vel[idx] = np.nan
            continue
        t = (t_ns[frame[idx]] * 1e-9).astype(np.float64)
        vel[idx] = centred_difference(center[idx, :2], t)
    return Agents(
        frame_index=frame, track_id=track, token=strings(token), category=strings(cat),
        source_category=strings(src), center_m=center, size_m=np.abs(ext), yaw_rad=yaw,
        rotation_wxyz=quat, velocity_mps=vel, num_lidar_pts=np.array([int(x) for x in lidar], np.int32),
        num_radar_pts=np.full(m, -1, np.int32), attribute=strings([""] * m), visibility=strings([""] * m),
        extra={"state": strings(state_s), "light_state": strings([str(x) for x in lights]),
               "affects_ego": np.array([bool(x) for x in affects], bool)})


def _triples(values: list[Any], m: int) -> NDArray[np.float64]:
    """(m, 3) float64 from m sequences of 3 numbers, flattened in C (faster than np.array on nested lists);
    TypeError / ValueError when one is not 3 numbers."""
    if (np.fromiter(map(len, values), np.int64, m) != 3).any():
        raise ValueError("expected 3 values")
    return np.fromiter(chain.from_iterable(values), np.float64, 3 * m).reshape(m, 3)


def _raise_box_error(frames: list[tuple[int, dict[str, Any]]], tokens: NDArray[np.str_], anno: str) -> None:
    """Raise the error that names the first malformed box (center, rotation, extent, a static world2vehicle)."""
    for i, (num, f) in enumerate(frames):
        file = f"{anno}/{num:05d}.json.gz"
        for b in f.get("bounding_boxes", [])[1:]:
            if b.get("class") == "ego_vehicle":
                continue
            bid = str(b.get("id", ""))
            try:
                box_center = [float(v) for v in b["center"]]
                box_rot = [float(v) for v in b.get("rotation", (0.0, 0.0, 0.0))]
                static = b.get("state") == "static" and "world2vehicle" in b
                w2v = np.asarray(b["world2vehicle"], np.float64) if static else None
                ext = np.asarray(b.get("extent", [0, 0, 0]), np.float64) * 2.0
                if len(box_center) != 3 or len(box_rot) != 3 or ext.shape != (3,):
                    raise ValueError("expected 3 values")
                if w2v is not None and w2v.shape != (4, 4):
                    raise ValueError("world2vehicle is not 4 x 4")
            except (KeyError, TypeError, ValueError) as e:
                raise HipadInputError(f"malformed box ({e!r})", file=file, record=f"{tokens[i]}/{bid}",
                                      field="center/rotation/extent") from e


def _cameras(frames: list[tuple[int, dict[str, Any]]], clip_dir: Path, root: Path, trans: NDArray[np.float64],
             quat: NDArray[np.float64], anno: str) -> CameraRig:
    sensors = frames[0][1].get("sensors", {})
    names = [c for c in CAMERAS if c in sensors]
    n, c = len(frames), len(names)
    k = np.zeros((c, 3, 3))
    ego_from_cam = np.zeros((c, 4, 4))
    size = np.zeros((c, 2), np.int32)
    for j, name in enumerate(names):
        s = sensors[name]
        try:
            k[j] = np.asarray(s["intrinsic"], np.float64)[:3, :3]
            # cam2ego maps the Unreal camera body (x forward, y right, z up) into the left-handed ego frame.
            ego_from_cam[j] = to_right_handed(np.asarray(s["cam2ego"], np.float64)) @ BODY_FROM_OPTICAL
            size[j] = (int(s.get("image_size_x", 0)), int(s.get("image_size_y", 0)))
        except (KeyError, TypeError, ValueError) as e:
            raise HipadInputError(f"malformed camera ({e!r})", file=f"{anno}/{frames[0][0]:05d}.json.gz",
                                  record=name, field="sensors") from e
    paths = np.full((n, c), "", dtype=object)
    valid = np.zeros((n, c), bool)
    rel = clip_dir.relative_to(root)
    for j, name in enumerate(names):
        folder = clip_dir / "camera" / CAMERA_FOLDERS[name]
        present = set(os.listdir(folder)) if folder.is_dir() else set()
        for i, (num, _) in enumerate(frames):
            file = f"{num:05d}.jpg"
            if file in present:
                paths[i, j] = f"{rel}/camera/{CAMERA_FOLDERS[name]}/{file}"
                valid[i, j] = True
    t = np.repeat((np.array([num for num, _ in frames], np.int64) * FRAME_NS)[:, None], c, axis=1)
    return CameraRig(strings(names), k, ego_from_cam, size, paths.astype(str).reshape(n, c), t, valid,
                     np.repeat(trans[:, None], c, axis=1), np.repeat(quat[:, None], c, axis=1))


def _map(u: ClipUnit, trans: NDArray[np.float64]) -> MapElements:
    """The town's HD map, elements kept whole when any point is within the margin of the driven path's box."""
    if u.map_path is None:
        return MapElements.empty()
    full = read_hd_map(u.map_path)
    if len(full) == 0:
        return full
    lo, hi = trans[:, :2].min(axis=0) - u.map_margin_m, trans[:, :2].max(axis=0) + u.map_margin_m
    inside = np.all((full.points_m[:, :2] >= lo) & (full.points_m[:, :2] <= hi), axis=1)
    owner = np.repeat(np.arange(len(full)), np.diff(full.point_offsets))
    keep = np.zeros(len(full), bool)
    keep[owner[inside]] = True
    idx = np.nonzero(keep)[0]
    pts = [full.points(int(e)) for e in idx]
    lens = np.array([len(p) for p in pts], np.int64)
    return MapElements(full.element_id[idx], full.kind[idx], full.subtype[idx], full.is_polygon[idx],
                       np.concatenate([[0], np.cumsum(lens)]).astype(np.int64),
                       np.concatenate(pts) if pts else np.zeros((0, 3)))
