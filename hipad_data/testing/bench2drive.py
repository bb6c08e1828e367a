"""``hipad-data synth bench2drive``: clips in Bench2Drive's real layout, in CARLA's left-handed world.

Writes ``<root>/<Scenario>_Town<NN>_Route<id>_Weather<id>/anno/%05d.json.gz`` at 10 Hz (written by Python's json,
so a NaN theta is the literal ``NaN`` as in the real files), ``camera/rgb_*/%05d.jpg`` rendered with the
calibration (``--no-images`` to skip), and ``<maps>/Town<NN>_HD_map.npz``. The ego follows the analytic motion
of the nuScenes generator; boxes are its tracks mapped to CARLA blueprints, plus a static (parked) vehicle with
a wrong ``location`` / ``rotation`` (as in the real data), a traffic light and a stop sign. One frame has a NaN
theta and one a None speed. Scenario names include TJunction and LaneChange (the route XML says T_Junction and
SequentialLaneChange).
"""

from __future__ import annotations

import gzip
import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from hipad_data.converters.bench2drive.carla import BODY_FROM_OPTICAL, to_right_handed, ue_matrix
from hipad_data.testing.nuscenes.motion import make_motion
from hipad_data.testing.nuscenes.scenes import SceneSpec, Track, _make_tracks

CAMERA_MOUNTS = {"CAM_FRONT": (0.80, 0.0, 1.60, 0.0), "CAM_FRONT_LEFT": (0.27, -0.55, 1.60, -55.0),
                 "CAM_FRONT_RIGHT": (0.27, 0.55, 1.60, 55.0), "CAM_BACK": (-2.0, 0.0, 1.60, 180.0),
                 "CAM_BACK_LEFT": (-0.32, -0.55, 1.60, -110.0), "CAM_BACK_RIGHT": (-0.32, 0.55, 1.60, 110.0)}
FOLDERS = {c: "rgb_" + c[4:].lower() for c in CAMERA_MOUNTS}
W, H, FOV = 1600, 900, 70.0
BLUEPRINTS = {"vehicle.car": ("vehicle", "vehicle.lincoln.mkz_2020"),
              "vehicle.truck": ("vehicle", "vehicle.carlamotors.carlacola"),
              "vehicle.bus.rigid": ("vehicle", "vehicle.mitsubishi.fusorosa"),
              "vehicle.bicycle": ("vehicle", "vehicle.diamondback.century"),
              "vehicle.motorcycle": ("vehicle", "vehicle.yamaha.yzf"),
              "human.pedestrian.adult": ("walker", "walker.pedestrian.0001"),
              "human.pedestrian.child": ("walker", "walker.pedestrian.0010"),
              "movable_object.trafficcone": ("static", "static.prop.trafficcone01"),
              "movable_object.barrier": ("static", "static.prop.warningconstruction")}
PARKED = "/Game/Carla/Static/Car/4Wheeled/ParkedVehicles/Lincoln/SM_LincolnParked.SM_LincolnParked"
CLIPS = (("ParkingCutIn", "12", "1711", "0", "straight"), ("TJunction", "05", "2401", "3", "left_turn"),
         ("LaneChange", "06", "3102", "1", "stop_and_go"))


@dataclass
class B2DClipSpec:
    folder: str
    town: str
    spec: SceneSpec  # the analytic truth (right-handed)
    boxes: list[tuple[Track, str, str]]  # track, CARLA class, type_id
    parked_xy_yaw: tuple[float, float, float]
    nan_theta_frame: int
    none_speed_frame: int


def intrinsic() -> list[list[float]]:
    f = W / (2.0 * math.tan(math.radians(FOV) / 2))
    return [[f, 0.0, W / 2], [0.0, f, H / 2], [0.0, 0.0, 1.0]]


def _lh(xyz: np.ndarray) -> list[float]:
    return [float(xyz[0]), -float(xyz[1]), float(xyz[2]) if len(xyz) > 2 else 0.0]


def _ego_matrix_lh(x: float, y: float, yaw_rh: float) -> np.ndarray:
    return ue_matrix([x, -y, 0.0], [0.0, 0.0, -math.degrees(yaw_rh)])


def generate(root: str | Path, maps: str | Path, n_frames: int = 30, seed: int = 0, images: bool = True,
             n_clips: int = 3) -> list[B2DClipSpec]:
    root, maps = Path(root), Path(maps)
    root.mkdir(parents=True, exist_ok=True)
    maps.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(seed)
    out = []
    for c, (scenario, town, route, weather, kind) in enumerate(CLIPS[:n_clips]):
        folder = f"{scenario}_Town{town}_Route{route}_Weather{weather}"
        duration = (n_frames - 1) * 0.1
        motion = make_motion(kind, duration, (100.0 + 300 * c, 50.0), float(rng.uniform(-math.pi, math.pi)))
        frame_us = np.arange(n_frames, dtype=np.int64) * 100_000
        tracks = [t for t in _make_tracks(motion, n_frames, 20, duration, rng, c) if t.category in BLUEPRINTS]
        spec = SceneSpec(c, folder, kind, f"Town{town}", motion, 0, frame_us, frame_us, tracks, False)
        boxes = [(t, *BLUEPRINTS[t.category]) for t in tracks]
        xy0, h0 = motion.pose_at_s(np.array([15.0]))
        normal = np.array([-math.sin(h0[0]), math.cos(h0[0])])
        parked = (float(xy0[0, 0] - 3.6 * normal[0]), float(xy0[0, 1] - 3.6 * normal[1]), float(h0[0]))
        cs = B2DClipSpec(folder, f"Town{town}", spec, boxes, parked, 5, 8)
        _write_clip(root / folder, cs, n_frames, images)
        _write_hd_map(maps / f"Town{town}_HD_map.npz", cs)
        out.append(cs)
    return out


def _sensors(world_from_ego_lh: np.ndarray) -> dict[str, Any]:
    sensors: dict[str, Any] = {}
    for name, (x, y, z, yaw) in CAMERA_MOUNTS.items():
        cam2ego = ue_matrix([x, y, z], [0.0, 0.0, yaw])
        sensors[name] = {"location": [x, y, z], "rotation": [0.0, 0.0, yaw], "intrinsic": intrinsic(),
                         "world2cam": np.linalg.inv(world_from_ego_lh @ cam2ego).tolist(), "cam2ego": cam2ego.tolist(),
                         "fov": FOV, "image_size_x": W, "image_size_y": H}
    lidar2ego = ue_matrix([0.0, 0.0, 2.5], [0.0, 0.0, 0.0])
    sensors["LIDAR_TOP"] = {"world2lidar": np.linalg.inv(world_from_ego_lh @ lidar2ego).tolist(),
                            "lidar2ego": lidar2ego.tolist()}
    return sensors


def _write_clip(clip_dir: Path, cs: B2DClipSpec, n: int, images: bool) -> None:
    (clip_dir / "anno").mkdir(parents=True, exist_ok=True)
    motion = cs.spec.motion
    t = np.arange(n, dtype=np.float64) * 0.1
    xy, yaw = motion.pose(t)
    speed = motion.speed(t)
    s = motion.arc_length(t)
    kappa = motion.curvature_at_s(s)
    dv = np.gradient(speed, t) if n > 1 else np.zeros(n)
    for i in range(n):
        h = float(yaw[i])
        m_lh = _ego_matrix_lh(float(xy[i, 0]), float(xy[i, 1]), h)
        a_rh = dv[i] * np.array([math.cos(h), math.sin(h)]) + speed[i] ** 2 * kappa[i] * np.array(
            [-math.sin(h), math.cos(h)])
        ahead = motion.pose_at_s(np.array([s[i] + 20.0]))[0][0]
        far = motion.pose_at_s(np.array([s[i] + 60.0]))[0][0]
        theta = (math.pi / 2 - h) % (2 * math.pi)
        boxes: list[dict[str, Any]] = [{
            "class": "ego_vehicle", "id": "1000", "type_id": "vehicle.lincoln.mkz_2020",
            "location": _lh(np.array([xy[i, 0], xy[i, 1], 0.0])), "rotation": [0.0, 0.0, -math.degrees(h)],
            "center": _lh(np.array([xy[i, 0], xy[i, 1], 0.76])), "extent": [2.45, 1.07, 0.76],
            "speed": float(speed[i]), "world2ego": np.linalg.inv(m_lh).tolist()}]
        for k, (tr, cls, type_id) in enumerate(cs.boxes):
            if i not in tr.samples:
                continue
            p = tr.position(np.array([t[i]]))[0]
            w, length, hgt = tr.size_wlh
            box: dict[str, Any] = {"class": cls, "id": str(2000 + k), "type_id": type_id,
                                   "location": _lh(np.array([p[0], p[1], p[2] - hgt / 2])),
                                   "rotation": [0.0, 0.0, -math.degrees(tr.yaw_rad)], "center": _lh(p),
                                   "extent": [length / 2, w / 2, hgt / 2],
                                   "num_points": int(tr.num_lidar_pts[tr.samples.index(i)])}
            if cls == "vehicle":
                box.update(state="dynamic", speed=float(np.linalg.norm(tr.velocity_xy)), light_state="NONE")
            elif cls == "walker":
                box.update(speed=0.0)  # CARLA reports 0 for walkers
            boxes.append(box)
        px, py, pyaw = cs.parked_xy_yaw
        boxes.append({"class": "vehicle", "state": "static", "id": "3000", "type_id": PARKED,
                      "location": [0.0, 0.0, 0.0], "rotation": [0.0, 0.0, 0.0],  # wrong, as in the real data
                      "center": [px, -py, 0.75], "extent": [2.4, 1.0, 0.75], "num_points": 120,
                      "world2vehicle": np.linalg.inv(ue_matrix([px, -py, 0.75], [0, 0, -math.degrees(pyaw)])).tolist()})
        light = motion.pose_at_s(np.array([25.0]))[0][0]
        boxes.append({"class": "traffic_light", "id": "4000", "type_id": "traffic.traffic_light", "state": "Red",
                      "affects_ego": True, "center": _lh(np.array([light[0], light[1], 3.0])),
                      "rotation": [0.0, 0.0, -math.degrees(h)], "extent": [0.3, 0.3, 1.0]})
        boxes.append({"class": "traffic_sign", "id": "5000", "type_id": "traffic.stop",
                      "center": _lh(np.array([light[0] + 2, light[1] + 2, 1.5])),
                      "rotation": [0.0, 0.0, 0.0], "extent": [0.1, 0.4, 1.0]})
        frame = {"x": float(xy[i, 0]), "y": -float(xy[i, 1]),
                 "theta": float("nan") if i == cs.nan_theta_frame else theta,
                 "speed": None if i == cs.none_speed_frame else float(speed[i]),
                 "throttle": 0.5, "steer": 0.0, "brake": 0.0, "reverse": False,
                 "acceleration": [float(a_rh[0]), -float(a_rh[1]), 0.0],
                 "angular_velocity": [0.0, 0.0, -math.degrees(float(speed[i] * kappa[i]))],
                 "command_near": 4, "x_command_near": float(ahead[0]), "y_command_near": -float(ahead[1]),
                 "command_far": 1 if cs.spec.kind == "left_turn" else 4, "x_command_far": float(far[0]),
                 "y_command_far": -float(far[1]), "x_target": float(far[0]), "y_target": -float(far[1]),
                 "next_command": 4, "should_brake": 0, "only_ap_brake": 0, "weather": {"cloudiness": 10.0},
                 "sensors": _sensors(m_lh), "bounding_boxes": boxes}
        (clip_dir / "anno" / f"{i:05d}.json.gz").write_bytes(gzip.compress(json.dumps(frame).encode()))
    if images:
        _render(clip_dir, cs, n)


def _render(clip_dir: Path, cs: B2DClipSpec, n: int) -> None:
    import cv2

    from hipad_data.testing.nuscenes.render import CameraShot, render_shot

    for name, (x, y, z, yaw) in CAMERA_MOUNTS.items():
        ego_from_cam = to_right_handed(ue_matrix([x, y, z], [0.0, 0.0, yaw])) @ BODY_FROM_OPTICAL
        folder = clip_dir / "camera" / FOLDERS[name]
        folder.mkdir(parents=True, exist_ok=True)
        for i in range(n):
            shot = CameraShot(folder / f"{i:05d}.jpg", int(cs.spec.sample_us[i]), i, ego_from_cam,
                              np.array(intrinsic()))
            img = render_shot(cs.spec, shot)
            cv2.imwrite(str(shot.path), img, [cv2.IMWRITE_JPEG_QUALITY, 85])


def _write_hd_map(path: Path, cs: B2DClipSpec) -> None:
    motion = cs.spec.motion
    s = np.arange(-40.0, motion.path_length_m * 0.3 + 80.0, 2.0)
    xy, h = motion.pose_at_s(s)
    normal = np.stack([-np.sin(h), np.cos(h)], -1)
    lanes: dict[str, Any] = {}
    for k, (d, kind) in enumerate(((-1.75, "Solid"), (0.0, "Center"), (1.75, "Broken"), (5.25, "SolidSolid"))):
        pts = xy + d * normal
        lanes.setdefault("10", {})[str(-k - 1)] = [{
            "Points": [((float(p[0]), -float(p[1]), 0.0), (0.0, 0.0, -math.degrees(float(a))), False)
                       for p, a in zip(pts, h, strict=True)], "Type": kind, "Color": "White", "Topology": []}]
    light = motion.pose_at_s(np.array([25.0]))[0][0]
    tv = np.array([[light[0] + dx, -(light[1] + dy), 0.0] for dx, dy in ((-1, -1), (1, -1), (1, 1), (-1, 1))])
    doc = {**lanes, "Trigger_Volumes": [{"Points": tv, "Type": "StopSign",
                                         "ParentActor_Location": (float(light[0]), -float(light[1]), 0.0)}]}
    np.savez(path, arr=np.array(doc, dtype=object))
