"""Bench2Drive clip folders -> clips: one keyframe per 10 Hz frame, in the right-handed world.

A clip is ``<Scenario>_Town<NN>_Route<id>_Weather<id>/`` with ``anno/%05d.json.gz`` (and camera folders). Per
frame: the ego pose from the ego box's ``world2ego`` (else x / y / compass theta), boxes (``center`` and
``extent`` x 2; static vehicles' orientation from ``world2vehicle``, since their location / rotation are wrong),
walker velocities differentiated from positions (the source's are 0), traffic lights with their state and
``affects_ego``, stop signs, near / far commands with their target points, and the cameras. A NaN theta or a
None speed is repaired from the neighbouring frames and flagged (``theta_repaired``, ``speed_repaired``).

Every field is read with its type (:mod:`.fields`: a wrong one names the frame file, the frame and the field). For
speed, the frames' numeric fields, the ego's ``world2ego`` and the boxes (:mod:`.boxes`) are first read in bulk,
accepted only when every value has its plain JSON type (:mod:`.plain`); otherwise they are read again field by
field through :class:`Fields`, in the same order as always, so the error is the same and good values convert the
same.
"""

from __future__ import annotations

import gzip
import hashlib
import json
import os
import re
import zlib
from dataclasses import dataclass
from fnmatch import fnmatch
from itertools import chain
from pathlib import Path
from typing import Any

import numpy as np
import orjson
from numpy.typing import NDArray

from hipad_data._arrays import strings
from hipad_data.categories import SCENARIO_ALIASES, bench2drive_category
from hipad_data.clip import Agents, CameraRig, Clip, EgoTrack, Keyframes, MapElements, Provenance
from hipad_data.converters.bench2drive.boxes import BoxColumns, read_boxes
from hipad_data.converters.bench2drive.carla import (
    BODY_FROM_OPTICAL,
    compass_to_yaw,
    point_to_right_handed,
    to_right_handed,
    ue_rotations,
)
from hipad_data.converters.bench2drive.fields import Fields
from hipad_data.converters.bench2drive.hd_map import read_hd_map
from hipad_data.converters.bench2drive.plain import ABSENT, column, only, plain_matrices, plain_numbers, plain_triples
from hipad_data.converters.gc_pause import gc_paused
from hipad_data.errors import HipadInputError
from hipad_data.geometry import pose_from_matrix, quat_from_matrix, yaw_from_quat
from hipad_data.kinematics import centred_difference
from hipad_data.version import __version__

FRAME_NS = 100_000_000  # 10 Hz
GRAVITY_MPS2 = 9.81  # what CARLA's IMU adds to the accelerometer
_NAN3 = (np.nan, np.nan, np.nan)
_GYRO_DEFAULT = (0.0, 0.0, np.nan)
FOLDER = re.compile(r"^(?P<scenario>.+)_Town(?P<town>\d+\w*?)_Route(?P<route>\d+)_Weather(?P<weather>\d+)$")
CAMERAS = ("CAM_FRONT", "CAM_FRONT_LEFT", "CAM_FRONT_RIGHT", "CAM_BACK", "CAM_BACK_LEFT", "CAM_BACK_RIGHT")
CAMERA_FOLDERS = {c: "rgb_" + c[4:].lower() for c in CAMERAS}
DEFAULT_MAP_MARGIN_M = 60.0
#: A file in a clip folder written by hipad-data's own generator (``hipad-data synth bench2drive``), never by
#: Bench2Drive: ``{"generator": NAME}``; the clip's ``provenance.attributes["synthetic_generator"]`` records NAME
#: (what ``hipad-sim run --cameras render`` requires: it re-draws only the generator's own scenes).
SYNTHETIC_MARKER = "hipad_synthetic.json"


@dataclass(frozen=True)
class ClipUnit:
    """One clip folder to convert: its path, the dataset root (image paths are relative to it), its HD map."""

    clip_dir: str
    root: str
    map_path: str | None
    map_margin_m: float
    clip_id: str
    fingerprint: str

    @property
    def source(self) -> str:
        """What error messages name as the clip's input: its folder."""
        return self.clip_dir


def list_units(root: str | Path, clips: str = "*", maps: str | Path | None = None,
               map_margin_m: float = DEFAULT_MAP_MARGIN_M) -> list[ClipUnit]:
    """One unit per clip folder under ``root`` (matched by ``clips``, a glob on the folder name).

    ``maps``: the folder of ``Town<NN>_HD_map.npz`` files (None: convert without maps); ``map_margin_m``: keep map
    elements within this distance (metres) of the driven path. A folder name must read
    ``<Scenario>_Town<NN>_Route<id>_Weather<id>``.
    """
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
        if map_path is not None and not map_path.is_file():  # a wrong --maps must not silently drop every map
            raise HipadInputError(f"no {map_path.name} for {d.name} (leave out --maps to convert without maps)",
                                  file=str(map_path), field="--maps")
        h = hashlib.blake2b(digest_size=16)
        h.update(f"{__version__};{map_margin_m}".encode())
        for f in sorted((d / "anno").glob("*.json.gz")):
            st = f.stat()
            h.update(f"{f.name}:{st.st_size}:{st.st_mtime_ns}".encode())
        if (d / SYNTHETIC_MARKER).is_file():
            st = (d / SYNTHETIC_MARKER).stat()
            h.update(f"synthetic:{st.st_size}:{st.st_mtime_ns}".encode())
        if map_path is not None and map_path.is_file():
            st = map_path.stat()
            h.update(f"map:{st.st_size}:{st.st_mtime_ns}".encode())
        units.append(ClipUnit(str(d), str(r), str(map_path) if map_path and map_path.is_file() else None,
                              map_margin_m, f"b2d-{d.name}", h.hexdigest()))
    return units


def _read_frames(clip_dir: Path) -> list[tuple[int, dict[str, Any]]]:
    anno = clip_dir / "anno"  # names sorted and joined as strings: Path objects per file cost 5 % of a conversion
    names = sorted(n for n in os.listdir(anno) if n.endswith(".json.gz")) if anno.is_dir() else []
    if not names:
        raise HipadInputError("no anno/*.json.gz frames", file=str(anno))
    folder = str(anno)
    out: list[tuple[int, dict[str, Any]]] = []
    for name in names:
        f = os.path.join(folder, name)
        try:
            with open(f, "rb") as fh:
                raw = gzip.decompress(fh.read())
        except (EOFError, OSError, zlib.error) as e:
            raise HipadInputError(f"truncated or corrupt gzip ({e})", file=f) from e
        try:
            frame = orjson.loads(raw)
        except orjson.JSONDecodeError as e:
            try:  # the real files are written by Python's json: a NaN theta is the literal NaN
                frame = json.loads(raw)
            except ValueError:
                raise HipadInputError(f"invalid JSON ({e})", file=f) from e
        if out and isinstance(frame, dict):
            frame.pop("sensors", None)  # only the first frame's calibration is read: free the rest while reading
        try:
            out.append((int(name.split(".")[0]), frame))
        except ValueError:
            raise HipadInputError("frame files are numbered %05d.json.gz", file=f) from None
    return out


def _repair(values: list[float] | NDArray[np.float64],
            angle: bool = False) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
    """Replace NaN (a None read as NaN) by linear interpolation between the nearest valid neighbours (nearest at
    the ends)."""
    v = np.array(values, np.float64)
    bad = ~np.isfinite(v)
    if bad.all():
        return np.zeros_like(v), bad
    idx = np.arange(len(v))
    good = np.nonzero(~bad)[0]
    base = np.unwrap(v[good]) if angle else v[good]
    v[bad] = np.interp(idx[bad], good, base)
    return v, bad


@gc_paused
def convert(u: ClipUnit) -> Clip:
    """One Bench2Drive clip folder (a unit of :func:`list_units`) -> its clip; pure.

    One keyframe per 10 Hz annotation frame (timestamps ``frame * 0.1 s``, ns), the ego track at the same
    frames. CARLA's left-handed world becomes right-handed (y -> -y, yaw -> -yaw, degrees -> radians, half
    extents -> full sizes, metres). Ego velocity and acceleration by centred differences (m/s, m/s^2); boxes
    (world centres, sizes, yaw; velocities from the annotation, else differenced along the track); the six
    cameras (intrinsics in pixels, ego_from_camera); the HD map cropped to the driven area plus
    ``map_margin_m`` when the unit names one; ``command_near`` and the other controls as keyframe extras.
    """
    clip_dir = Path(u.clip_dir)
    m = FOLDER.match(clip_dir.name)
    if m is None:
        raise HipadInputError("bad clip folder name", file=str(clip_dir))
    frames = _read_frames(clip_dir)
    n = len(frames)
    anno = str(clip_dir / "anno")
    t_ns = np.array([i for i, _ in frames], np.int64) * FRAME_NS
    tokens = strings([f"{clip_dir.name}/{i:05d}" for i, _ in frames])
    # Every field is read through Fields (a wrong type names the frame file, the frame and the field), unless
    # every frame's value is of its plain type: then in bulk, with the same values (see plain.py).
    docs = [f for _, f in frames]
    fs = [Fields(f, f"{anno}/{num:05d}.json.gz", str(tokens[i])) for i, (num, f) in enumerate(frames)]
    p = _plain_frame_fields(docs)

    theta, theta_bad = _repair(p["theta"] if p else [f.number("theta", none_ok=True) for f in fs], angle=True)
    speed, speed_bad = _repair(p["speed"] if p else [f.number("speed", none_ok=True) for f in fs])
    world_from_ego = np.tile(np.eye(4), (n, 1, 1))
    # The ego boxes' world2ego stacked in one call when every one is plain and finite (reading each through
    # Fields was a sixth of the conversion); else each frame is read through Fields, in frame order as always,
    # which raises the error that names the bad field.
    w2e_rows, w2e = _plain_world2ego(docs)
    if w2e is not None:
        world_from_ego[w2e_rows] = w2e
    has_w2e = set(w2e_rows)
    for i, f in enumerate(fs):
        if w2e is None:
            ego = _ego_box(f)
            if ego is not None and ego.has("world2ego"):
                world_from_ego[i] = ego.matrix("world2ego")
                continue
        elif i in has_w2e:
            continue
        # no ego box: x / y and the compass
        yaw = float(compass_to_yaw(theta[i]))
        pose = np.eye(4)
        pose[:2, :2] = [[np.cos(yaw), -np.sin(yaw)], [np.sin(yaw), np.cos(yaw)]]
        pose[:3, 3] = point_to_right_handed(np.array([f.number("x"), f.number("y"), 0.0], np.float64))
        world_from_ego[i] = np.linalg.inv(to_right_handed(pose))  # stored like world2ego (left-handed)
    world_from_ego_lh = np.asarray(np.linalg.inv(world_from_ego), np.float64)
    trans, quat = pose_from_matrix(to_right_handed(world_from_ego_lh))
    # CARLA's speed is the forward speed (the 3-D velocity along the actor's forward axis).
    vel = speed[:, None] * to_right_handed(world_from_ego_lh)[:, :3, 0]
    # The IMU (Bench2Drive mounts it unrotated, 1.4 m behind the ego origin): the accelerometer reads the mount's
    # acceleration plus gravity in the sensor frame; back to the world, gravity removed. The gyroscope is in rad/s,
    # about the left-handed body axes: the right-handed yaw rate is -z.
    imu = p["acceleration"] if p else np.array([f.numbers("acceleration", 3, _NAN3) for f in fs]).reshape(n, 3)
    acc = point_to_right_handed(np.einsum("nij,nj->ni", world_from_ego_lh[:, :3, :3], imu)) - [0.0, 0.0, GRAVITY_MPS2]
    gyro = p["angular_velocity"] if p else np.array([f.numbers("angular_velocity", 3, _GYRO_DEFAULT) for f in fs])
    yaw_rate = -gyro.reshape(n, 3)[:, 2]
    ego_track = EgoTrack(t_ns, tokens, trans, quat, vel, acc, yaw_rate)

    def target(f: Fields, key: str) -> list[float]:
        x, y = f.optional_number(f"x_{key}"), f.optional_number(f"y_{key}")
        return [np.nan, np.nan] if x is None or y is None else [x, -y]

    read = p if p else {
        "command_near": np.array([f.integer("command_near", -1) for f in fs], np.int64),
        "command_far": np.array([f.integer("command_far", -1) for f in fs], np.int64),
        "target_near_xy": np.array([target(f, "command_near") for f in fs], np.float64).reshape(n, 2),
        "target_far_xy": np.array([target(f, "command_far") for f in fs], np.float64).reshape(n, 2),
        "throttle": np.array([f.number("throttle", np.nan, none_ok=True) for f in fs]),
        "steer": np.array([f.number("steer", np.nan, none_ok=True) for f in fs]),
        "brake": np.array([f.number("brake", np.nan, none_ok=True) for f in fs]),
    }
    extra = {k: read[k] for k in _EXTRA[:4]} | {"speed_mps": speed, "speed_repaired": speed_bad,
                                                "theta_repaired": theta_bad} | {k: read[k] for k in _EXTRA[4:]}
    keyframes = Keyframes(t_ns, tokens, trans, quat, extra=extra)
    agents = _agents(read_boxes(docs, fs), t_ns, tokens)
    sensors = fs[0].child(fs[0].get("sensors", {}), "sensors")
    rig = _cameras([num for num, _ in frames], sensors, clip_dir, Path(u.root), trans, quat)
    lidar = None
    if sensors.has("LIDAR_TOP"):
        lid = sensors.child(sensors.get("LIDAR_TOP"), "LIDAR_TOP")
        if lid.has("lidar2ego"):
            lidar = to_right_handed(lid.matrix("lidar2ego"))
    map_elements = _map(u, trans)
    scenario = SCENARIO_ALIASES.get(m["scenario"], m["scenario"])
    attributes = {"scenario_type": scenario, "route_id": m["route"], "weather_id": m["weather"],
                  "source_scenario": m["scenario"]}
    generator = _synthetic_generator(clip_dir / SYNTHETIC_MARKER)
    if generator is not None:
        attributes["synthetic_generator"] = generator
    prov = Provenance("bench2drive", "b2d", clip_dir.name, f"Town{m['town']}", __version__, attributes=attributes)
    return Clip(u.clip_id, prov, keyframes, ego_track, agents, map_elements, rig, lidar)


def _synthetic_generator(marker: Path) -> str | None:
    """The ``generator`` named by a clip folder's :data:`SYNTHETIC_MARKER` (None without one)."""
    if not marker.is_file():
        return None
    try:
        doc = json.loads(marker.read_bytes())
    except (OSError, ValueError) as e:
        raise HipadInputError(f"unreadable synthetic-clip marker ({e})", file=str(marker)) from e
    name = doc.get("generator") if isinstance(doc, dict) else None
    if not isinstance(name, str) or not name:
        raise HipadInputError("expected a non-empty string", file=str(marker), field="generator")
    return name


_EXTRA = ("command_near", "command_far", "target_near_xy", "target_far_xy", "throttle", "steer", "brake")


def _plain_frame_fields(frames: list[dict[str, Any]]) -> dict[str, NDArray[Any]] | None:
    """The frames' numeric fields in bulk (``theta``, ``speed``, the IMU's and the ``_EXTRA`` keyframe columns),
    with the values :class:`Fields` reads, when every value has its plain type; else None (then ``Fields`` reads
    them, naming the first bad value, or converting a good one of another type, such as a command of 2.0)."""
    out: dict[str, NDArray[Any]] = {}
    for key, default in (("theta", ABSENT), ("speed", ABSENT), ("throttle", np.nan), ("steer", np.nan),
                         ("brake", np.nan)):
        v = plain_numbers(column(frames, key, default))
        if v is None:
            return None
        out[key] = v
    for key, default3 in (("acceleration", _NAN3), ("angular_velocity", _GYRO_DEFAULT)):
        v = plain_triples(column(frames, key, default3))
        if v is None:
            return None
        out[key] = v
    for cmd in ("command_near", "command_far"):
        c, x, y = column(frames, cmd, -1), column(frames, f"x_{cmd}", None), column(frames, f"y_{cmd}", None)
        tx, ty = plain_numbers(x), plain_numbers(y)
        if not only(c, int) or tx is None or ty is None:
            return None
        out[cmd] = np.array(c, np.int64).reshape(len(frames))
        target = np.stack([tx, -ty], 1)
        target[[a is None or b is None for a, b in zip(x, y, strict=True)]] = np.nan  # a null x or y: no target
        out[f"target_{cmd[8:]}_xy"] = target
    return out


def _ego_box(f: Fields) -> Fields | None:
    """The frame's ego box (box 0 of class ego_vehicle), if any; ``bounding_boxes`` must be a list of objects."""
    boxes = [b.doc for b in f.objects("bounding_boxes")]
    return f.child(boxes[0], "bounding_boxes[0]") if boxes and boxes[0].get("class") == "ego_vehicle" else None


def _plain_world2ego(frames: list[dict[str, Any]]) -> tuple[list[int], NDArray[np.float64] | None]:
    """The frames whose ego box has a world2ego, and those matrices (k, 4, 4); None when any frame's boxes are not
    a list of objects or any of the matrices is not plain and finite (then :func:`_ego_box` and
    :meth:`Fields.matrix` name the bad field)."""
    per_frame: list[Any] = [f.get("bounding_boxes") for f in frames]
    if not (only(per_frame, list) and only(chain.from_iterable(per_frame), dict)):
        return [], None
    rows = [i for i, b in enumerate(per_frame) if b and b[0].get("class") == "ego_vehicle" and "world2ego" in b[0]]
    return rows, plain_matrices([per_frame[i][0]["world2ego"] for i in rows])


def _agents(b: BoxColumns, t_ns: NDArray[np.int64], tokens: NDArray[np.str_]) -> Agents:
    """The boxes, converted in bulk (a per-box conversion was half the conversion time)."""
    m = len(b.frame)
    if m == 0:
        return Agents.empty()
    frame = np.array(b.frame, np.int32)
    track = strings(b.track)
    tok = tokens.tolist()
    token = [f"{tok[i]}/{t}" for i, t in zip(b.frame, b.track, strict=True)]
    category = {k: bench2drive_category(*k) for k in set(zip(b.cls, b.type_id, strict=True))}
    cat = [category[k] for k in zip(b.cls, b.type_id, strict=True)]
    center = point_to_right_handed(b.center)
    # Orientation: Unreal (pitch, roll, yaw), except static vehicles (their rotation is wrong): world2vehicle.
    rot = ue_rotations(b.rotation_deg)
    if b.static:
        rot[b.static] = np.linalg.inv(b.world2vehicle)[:, :3, :3]
    mirror = np.diag([1.0, -1.0, 1.0])
    rot_rh = mirror @ rot @ mirror
    quat = quat_from_matrix(rot_rh)
    yaw = yaw_from_quat(quat)
    classes = np.array(b.cls)
    vel = np.zeros((m, 2))
    moving = (classes == "vehicle") & (np.array(b.state) != "static")
    # The forward speed along the box's (pitched) forward axis, seen from above.
    vel[moving] = b.speed[moving, None] * rot_rh[moving, :2, 0]
    # Walkers report speed 0: differentiate their positions by timestamp, per track.
    for tid in np.unique(track[classes == "walker"]):
        idx = np.nonzero((track == tid) & (classes == "walker"))[0]
        if len(idx) < 2:
            vel[idx] = np.nan
            continue
        t = (t_ns[frame[idx]] * 1e-9).astype(np.float64)
        vel[idx] = centred_difference(center[idx, :2], t)
    return Agents(
        frame_index=frame, track_id=track, token=strings(token), category=strings(cat),
        source_category=strings(b.source), center_m=center, size_m=np.abs(b.extent * 2.0), yaw_rad=yaw,
        rotation_wxyz=quat, velocity_mps=vel, num_lidar_pts=np.array(b.num_points, np.int32),
        num_radar_pts=np.full(m, -1, np.int32), attribute=strings([""] * m), visibility=strings([""] * m),
        extra={"state": strings(b.state), "light_state": strings(b.light_state),
               "affects_ego": np.array(b.affects_ego, bool)})


def _cameras(nums: list[int], sensors: Fields, clip_dir: Path, root: Path, trans: NDArray[np.float64],
             quat: NDArray[np.float64]) -> CameraRig:
    """The cameras of the first frame's ``sensors`` (the calibration does not change within a clip) and their
    images for the frames numbered ``nums``."""
    names = [c for c in CAMERAS if sensors.has(c)]
    n, c = len(nums), len(names)
    k = np.zeros((c, 3, 3))
    ego_from_cam = np.zeros((c, 4, 4))
    size = np.zeros((c, 2), np.int32)
    for j, name in enumerate(names):
        s = sensors.child(sensors.get(name), name)
        k[j] = s.matrix("intrinsic", (3, 3), corner=True)
        # cam2ego maps the Unreal camera body (x forward, y right, z up) into the left-handed ego frame.
        ego_from_cam[j] = to_right_handed(s.matrix("cam2ego")) @ BODY_FROM_OPTICAL
        size[j] = (s.integer("image_size_x", 0), s.integer("image_size_y", 0))
    paths = np.full((n, c), "", dtype=object)
    valid = np.zeros((n, c), bool)
    rel = clip_dir.relative_to(root)
    for j, name in enumerate(names):
        folder = clip_dir / "camera" / CAMERA_FOLDERS[name]
        present = set(os.listdir(folder)) if folder.is_dir() else set()
        for i, num in enumerate(nums):
            file = f"{num:05d}.jpg"
            if file in present:
                paths[i, j] = f"{rel}/camera/{CAMERA_FOLDERS[name]}/{file}"
                valid[i, j] = True
    t = np.repeat((np.array(nums, np.int64) * FRAME_NS)[:, None], c, axis=1)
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
