"""``hipad-data synth nuscenes``: write a synthetic dataset in the real nuScenes layout.

Writes ``<out>/<version>/`` with all 13 tables and ``splits.json`` (custom splits), ``<out>/maps/<token>.png``
(map masks), ``<out>/maps/expansion/<location>.json`` (map expansion v1.3) for the four maps, and
``<out>/can_bus/<scene>_pose.json`` / ``_steeranglefeedback.json`` for most scenes. Scene names are official
ones, so the devkit's official splits (``mini_val``, ``val``, ...) select them. ``nuscenes-devkit`` 1.2.0 loads
the result and evaluates on it (checked by ``benchmarks/nuscenes_reference_check.py``).
"""

from __future__ import annotations

import json
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import orjson

from hipad_data.geometry import matrix_from_pose, quat_from_matrix, quat_from_yaw
from hipad_data.testing.nuscenes.constants import (
    ATTRIBUTES,
    CAMERA_MOUNTS,
    CAMERA_OFFSET_US,
    CAMERAS,
    CATEGORIES,
    IMAGE_SIZE,
    LIDAR_MOUNT,
    LOCATIONS,
    RADAR_MOUNTS,
    RADARS,
    VISIBILITY,
)
from hipad_data.testing.nuscenes.map_writer import write_map_expansion, write_png
from hipad_data.testing.nuscenes.scenes import SceneSpec, make_scene

_SPLITS_FILE = Path(__file__).resolve().parents[2] / "converters" / "nuscenes" / "official_splits.json"
T0_US = 1_532_402_927_647_951
#: The real LIDAR_TOP mounting rotation (w, x, y, z): a -90 degree yaw with a slight tilt.
LIDAR_ROTATION = (0.7077955119163518, -0.006492242056004365, 0.010646214713995808, -0.7063073142877817)


@dataclass(frozen=True)
class SynthConfig:
    """What to synthesise: the table version, scene and sample counts, seed, tracks per scene, images, sensor
    sweeps, CAN bus files and (``with_lidar``) the LIDAR_TOP keyframe point clouds (see ``lidar.py``)."""

    version: str = "v1.0-mini"
    n_scenes: int = 4
    samples_per_scene: int = 40
    seed: int = 0
    tracks_per_scene: int = 30
    with_images: bool = False
    sensor_sweeps: bool = False  # camera (12 Hz) and radar (13 Hz) sweeps, for real table cardinalities
    can_bus: bool = True
    with_lidar: bool = False


class _Tokens:
    """Seeded 32-hex tokens, drawn in blocks (millions are needed at v1.0-trainval scale)."""

    def __init__(self, rng: np.random.Generator) -> None:
        self._rng = rng
        self._buf: list[str] = []

    def __call__(self) -> str:
        if not self._buf:
            raw = self._rng.bytes(16 * 4096).hex()
            self._buf = [raw[i:i + 32] for i in range(0, len(raw), 32)][::-1]
        return self._buf.pop()


def scene_names(version: str, n: int) -> list[str]:
    """Official scene names for the version, interleaving the two splits so that small sets hold both."""
    splits = json.loads(_SPLITS_FILE.read_text())
    pairs = {"v1.0-mini": ("mini_val", "mini_train"), "v1.0-trainval": ("val", "train"),
             "v1.0-test": ("test", "test")}
    if version not in pairs:
        raise ValueError(f"unknown version {version!r}; choose v1.0-mini, v1.0-trainval or v1.0-test")
    a, b = (splits[k] for k in pairs[version])
    names: list[str] = []
    for i in range(max(len(a), len(b))):
        names += [x for x in (a[i] if i < len(a) else None, b[i] if i < len(b) and a is not b else None) if x]
    if n > len(names):
        raise ValueError(f"{version} has only {len(names)} scenes")
    return names[:n]


def write_table(path: Path, records: Iterable[dict[str, Any]]) -> None:
    """A JSON array with one record per line (the devkit reads it with ``json.load``)."""
    with open(path, "wb") as f:
        f.write(b"[\n")
        first = True
        for r in records:
            if not first:
                f.write(b",\n")
            f.write(orjson.dumps(r, option=orjson.OPT_SERIALIZE_NUMPY))
            first = False
        f.write(b"\n]\n")


def _pose(xyz: Iterable[float], q: Iterable[float]) -> dict[str, list[float]]:
    return {"translation": [float(v) for v in xyz], "rotation": [float(v) for v in q]}


def _camera_rotation(yaw: float) -> list[float]:
    base = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])  # optical (x right, y down, z fwd)
    rz = np.array([[np.cos(yaw), -np.sin(yaw), 0.0], [np.sin(yaw), np.cos(yaw), 0.0], [0.0, 0.0, 1.0]])
    return [float(v) for v in quat_from_matrix(rz @ base)]


def camera_intrinsic(channel: str) -> list[list[float]]:
    """The 3 x 3 pinhole intrinsics (pixels) of a synthetic camera: nuScenes-like, CAM_BACK wider."""
    f = 800.0 if channel == "CAM_BACK" else 1266.4
    return [[f, 0.0, 816.27], [0.0, f, 491.51], [0.0, 0.0, 1.0]]


def generate(out: str | Path, cfg: SynthConfig) -> list[SceneSpec]:
    """Write the dataset; return the scene specifications (the generator's ground truth)."""
    out = Path(out)
    rng = np.random.default_rng(cfg.seed)
    tok = _Tokens(np.random.default_rng(cfg.seed + 1_000_003))
    root = out / cfg.version
    root.mkdir(parents=True, exist_ok=True)
    (out / "maps" / "expansion").mkdir(parents=True, exist_ok=True)

    categories = [{"token": tok(), "name": n, "description": f"synthetic {n}"} for n in CATEGORIES]
    cat_token = {c["name"]: c["token"] for c in categories}
    attributes = [{"token": tok(), "name": n, "description": n} for n in ATTRIBUTES]
    attr_token = {a["name"]: a["token"] for a in attributes}
    visibility = [{"token": t, "level": lv, "description": f"visibility of whole object is {lv}"}
                  for t, lv in VISIBILITY]
    sensors = [{"token": tok(), "channel": ch, "modality": m} for ch, m in
               [(c, "camera") for c in CAMERAS] + [("LIDAR_TOP", "lidar")] + [(r, "radar") for r in RADARS]]
    sensor_token = {s["channel"]: s["token"] for s in sensors}

    names = scene_names(cfg.version, cfg.n_scenes)
    shots: dict[int, list[Any]] = {}
    scenes: list[SceneSpec] = []
    per_location: dict[str, int] = {}
    for i, name in enumerate(names):
        loc = LOCATIONS[i % len(LOCATIONS)]
        j = per_location.get(loc, 0)
        per_location[loc] = j + 1
        origin = (400.0 + 700.0 * (j % 4), 400.0 + 700.0 * (j // 4))
        scenes.append(make_scene(i, name, loc, cfg.samples_per_scene, cfg.tracks_per_scene, rng, origin,
                                 T0_US + i * 60_000_000, cfg.can_bus and i % 5 != 1))

    logs: list[dict[str, Any]] = []
    cal_sensors: list[dict[str, Any]] = []
    scene_recs: list[dict[str, Any]] = []
    samples: list[dict[str, Any]] = []
    sample_data: list[dict[str, Any]] = []
    ego_poses: list[dict[str, Any]] = []
    anns: list[dict[str, Any]] = []
    instances: list[dict[str, Any]] = []
    for spec in scenes:
        log_token = tok()
        date = "2018-07-24"
        logfile = f"n015-{date}-11-22-45+0800"
        logs.append({"token": log_token, "logfile": logfile, "vehicle": "n015", "date_captured": date,
                     "location": spec.location})
        calib: dict[str, str] = {}
        for ch in CAMERAS:
            t, yaw = CAMERA_MOUNTS[ch]
            calib[ch] = tok()
            cal_sensors.append({"token": calib[ch], "sensor_token": sensor_token[ch],
                                **_pose(t, _camera_rotation(yaw)), "camera_intrinsic": camera_intrinsic(ch)})
        calib["LIDAR_TOP"] = tok()
        cal_sensors.append({"token": calib["LIDAR_TOP"], "sensor_token": sensor_token["LIDAR_TOP"],
                            **_pose(LIDAR_MOUNT[0], LIDAR_ROTATION), "camera_intrinsic": []})
        for ch in RADARS:
            t, yaw = RADAR_MOUNTS[ch]
            calib[ch] = tok()
            cal_sensors.append({"token": calib[ch], "sensor_token": sensor_token[ch],
                                **_pose(t, quat_from_yaw(yaw)), "camera_intrinsic": []})
        scene_token = tok()
        s_tokens = [tok() for _ in spec.sample_us]
        for k, ts in enumerate(spec.sample_us):
            samples.append({"token": s_tokens[k], "timestamp": int(ts), "prev": s_tokens[k - 1] if k else "",
                            "next": s_tokens[k + 1] if k + 1 < len(s_tokens) else "", "scene_token": scene_token})
        scene_recs.append({"token": scene_token, "log_token": log_token, "nbr_samples": len(s_tokens),
                           "first_sample_token": s_tokens[0], "last_sample_token": s_tokens[-1], "name": spec.name,
                           "description": f"synthetic {spec.kind.replace('_', ' ')}, {spec.location}"})
        first_sd = len(sample_data)
        _sensor_data(spec, cfg, s_tokens, calib, logfile, tok, rng, sample_data, ego_poses)
        if cfg.with_images:
            cams = [c for c in cal_sensors[-12:] if c["camera_intrinsic"]]
            shots[spec.index] = _camera_shots(sample_data[first_sd:], s_tokens, cams)
        _annotations(spec, s_tokens, cat_token, attr_token, tok, anns, instances)
        if cfg.with_lidar:
            _write_lidar(out, spec, [r for r in sample_data[first_sd:] if r["is_key_frame"]
                                     and r["calibrated_sensor_token"] == calib["LIDAR_TOP"]])
        if spec.has_can_bus:
            _write_can_bus(out / "can_bus", spec)

    maps = []
    for loc in LOCATIONS:
        map_token = tok()
        write_png(out / "maps" / f"{map_token}.png", 200, 200)
        maps.append({"token": map_token, "log_tokens": [lg["token"] for lg in logs if lg["location"] == loc],
                     "category": "semantic_prior", "filename": f"maps/{map_token}.png"})
        write_map_expansion(out / "maps" / "expansion" / f"{loc}.json", [s for s in scenes if s.location == loc],
                            tok)
    tables: dict[str, Iterable[dict[str, Any]]] = {
        "category": categories, "attribute": attributes, "visibility": visibility, "sensor": sensors,
        "calibrated_sensor": cal_sensors, "log": logs, "scene": scene_recs, "sample": samples,
        "sample_data": sample_data, "ego_pose": ego_poses, "sample_annotation": anns, "instance": instances,
        "map": maps,
    }
    for name, records in tables.items():
        write_table(root / f"{name}.json", records)
    half = max(1, len(scenes) // 2)
    (root / "splits.json").write_text(json.dumps(
        {"synth_train": [s.name for s in scenes[half:]], "synth_val": [s.name for s in scenes[:half]]}, indent=1))
    if cfg.with_images:
        from hipad_data.testing.nuscenes.render import render_images

        render_images(out, scenes, shots)
    return scenes


def _camera_shots(records: list[dict[str, Any]], s_tokens: list[str], cams: list[dict[str, Any]]) -> list[Any]:
    """The keyframe camera images of one scene, with their calibration, for the renderer."""
    from hipad_data.testing.nuscenes.render import CameraShot

    by_token = {c["token"]: c for c in cams}
    index = {t: i for i, t in enumerate(s_tokens)}
    shots = []
    for r in records:
        cal = by_token.get(r["calibrated_sensor_token"])
        if cal is None or not r["is_key_frame"]:
            continue
        shots.append(CameraShot(Path(r["filename"]), int(r["timestamp"]), index[r["sample_token"]],
                                matrix_from_pose(np.array(cal["translation"]), np.array(cal["rotation"])),
                                np.array(cal["camera_intrinsic"], dtype=np.float64)))
    return shots


def _sensor_data(spec: SceneSpec, cfg: SynthConfig, s_tokens: list[str], calib: dict[str, str], logfile: str,
                 tok: _Tokens, rng: np.random.Generator, sample_data: list[dict[str, Any]],
                 ego_poses: list[dict[str, Any]]) -> None:
    """One sample_data + ego_pose per LIDAR_TOP sweep (20 Hz), per camera and radar keyframe (and sweeps)."""
    sample_of = np.searchsorted(spec.sample_us, spec.sweep_us)  # sweeps belong to the next keyframe
    streams: list[tuple[str, str, np.ndarray, np.ndarray, np.ndarray]] = []
    key = np.isin(spec.sweep_us, spec.sample_us)
    streams.append(("LIDAR_TOP", "pcd", spec.sweep_us, key, np.minimum(sample_of, len(s_tokens) - 1)))
    n = len(spec.sample_us)
    for ch in (*CAMERAS, *RADARS):
        is_cam = ch.startswith("CAM")
        offset = CAMERA_OFFSET_US.get(ch, 20_000)
        key_us = spec.sample_us + offset + rng.integers(-2_000, 2_000, n)
        if cfg.sensor_sweeps:
            period = 83_333 if is_cam else 76_923  # 12 Hz cameras, 13 Hz radars
            sweeps = np.arange(key_us[0], key_us[-1], period, dtype=np.int64) + rng.integers(-800, 800)
            sweeps = sweeps[np.min(np.abs(sweeps[:, None] - key_us[None, :]), axis=1) > 20_000]
            t_all = np.sort(np.concatenate([key_us, sweeps]))
        else:
            t_all = key_us
        is_key = np.isin(t_all, key_us)
        owner = np.minimum(np.searchsorted(key_us, t_all), n - 1)
        streams.append((ch, "jpg" if is_cam else "pcd", t_all, is_key, owner))
    for ch, fmt, t_all, is_key, owner in streams:
        sd_tokens = [tok() for _ in t_all]
        ep_tokens = [tok() for _ in t_all]
        xy, heading = spec.motion.pose(spec.t_s(t_all))
        quats = quat_from_yaw(heading)
        ext = {"jpg": "jpg", "pcd": "pcd.bin" if ch == "LIDAR_TOP" else "pcd"}[fmt]
        w, h = IMAGE_SIZE if fmt == "jpg" else (0, 0)
        for i, ts in enumerate(t_all):
            folder = "samples" if is_key[i] else "sweeps"
            ego_poses.append({"token": ep_tokens[i], "timestamp": int(ts),
                              "rotation": [float(v) for v in quats[i]],
                              "translation": [float(xy[i, 0]), float(xy[i, 1]), 0.0]})
            sample_data.append({
                "token": sd_tokens[i], "sample_token": s_tokens[int(owner[i])], "ego_pose_token": ep_tokens[i],
                "calibrated_sensor_token": calib[ch], "timestamp": int(ts), "fileformat": fmt,
                "is_key_frame": bool(is_key[i]), "height": h, "width": w,
                "filename": f"{folder}/{ch}/{logfile}__{ch}__{int(ts)}.{ext}",
                "prev": sd_tokens[i - 1] if i else "", "next": sd_tokens[i + 1] if i + 1 < len(t_all) else ""})


def _write_lidar(out: Path, spec: SceneSpec, records: list[dict[str, Any]]) -> None:
    """The ``.pcd.bin`` file of every LIDAR_TOP keyframe record: rays cast from the sensor's pose at the record's
    time against the ground and the boxes annotated at its sample (where the annotations put them)."""
    from hipad_data.testing.nuscenes.lidar import cast_sweep, write_pcd_bin

    ego_from_lidar = matrix_from_pose(np.array(LIDAR_MOUNT[0]), np.array(LIDAR_ROTATION))
    sample_of = {int(t): k for k, t in enumerate(spec.sample_us)}
    for r in records:
        ts = int(r["timestamp"])
        k = sample_of[ts]  # LIDAR_TOP keyframes are the samples' timestamps
        xy, heading = spec.motion.pose(spec.t_s(np.array([ts])))
        world_from_ego = matrix_from_pose(np.array([xy[0, 0], xy[0, 1], 0.0]), quat_from_yaw(heading[0]))
        tracks = [tr for tr in spec.tracks if k in tr.samples]
        t_s = spec.t_s(np.array([ts]))
        centers = np.array([tr.position(t_s)[0] for tr in tracks]).reshape(-1, 3)
        lwh = np.array([(tr.size_wlh[1], tr.size_wlh[0], tr.size_wlh[2]) for tr in tracks]).reshape(-1, 3)
        yaws = np.array([tr.yaw_rad for tr in tracks])
        write_pcd_bin(out / r["filename"], cast_sweep(world_from_ego @ ego_from_lidar, centers, lwh, yaws))


def _annotations(spec: SceneSpec, s_tokens: list[str], cat_token: dict[str, str], attr_token: dict[str, str],
                 tok: _Tokens, anns: list[dict[str, Any]], instances: list[dict[str, Any]]) -> None:
    for tr in spec.tracks:
        inst_token = tok()
        a_tokens = [tok() for _ in tr.samples]
        pos = tr.position(spec.t_s(spec.sample_us[tr.samples]))
        q = [float(v) for v in quat_from_yaw(tr.yaw_rad)]
        for j, k in enumerate(tr.samples):
            anns.append({
                "token": a_tokens[j], "sample_token": s_tokens[k], "instance_token": inst_token,
                "visibility_token": tr.visibility[j],
                "attribute_tokens": [attr_token[tr.attribute[j]]] if tr.attribute[j] else [],
                "translation": [float(v) for v in pos[j]], "size": [float(v) for v in tr.size_wlh], "rotation": q,
                "prev": a_tokens[j - 1] if j else "", "next": a_tokens[j + 1] if j + 1 < len(a_tokens) else "",
                "num_lidar_pts": tr.num_lidar_pts[j], "num_radar_pts": tr.num_radar_pts[j]})
        instances.append({"token": inst_token, "category_token": cat_token[tr.category],
                          "nbr_annotations": len(a_tokens), "first_annotation_token": a_tokens[0],
                          "last_annotation_token": a_tokens[-1]})


def _write_can_bus(folder: Path, spec: SceneSpec) -> None:
    """The CAN-bus expansion's 50 Hz pose messages (ego-frame vel/accel/rotation rate) and steering feedback."""
    folder.mkdir(parents=True, exist_ok=True)
    t_us = np.arange(spec.t0_us - 500_000, spec.sample_us[-1] + 500_000, 20_000, dtype=np.int64)
    t = spec.t_s(t_us)
    xy, heading = spec.motion.pose(t)
    v = spec.motion.speed(t)
    dv = spec.motion.speed_rate(t)
    s = spec.motion.arc_length(t)
    kappa = spec.motion.curvature_at_s(s)
    q = quat_from_yaw(heading)
    pose = [{"utime": int(u), "pos": [float(xy[i, 0]), float(xy[i, 1]), 0.0], "orientation": [float(c) for c in q[i]],
             "vel": [float(v[i]), 0.0, 0.0], "accel": [float(dv[i]), float(v[i] ** 2 * kappa[i]), 9.81],
             "rotation_rate": [0.0, 0.0, float(v[i] * kappa[i])]} for i, u in enumerate(t_us)]
    (folder / f"{spec.name}_pose.json").write_bytes(orjson.dumps(pose))
    steer = [{"utime": int(u), "value": float(np.arctan(2.588 * kappa[i]) * 15.0)} for i, u in enumerate(t_us)]
    (folder / f"{spec.name}_steeranglefeedback.json").write_bytes(orjson.dumps(steer))
