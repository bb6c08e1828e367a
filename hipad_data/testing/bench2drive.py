"""``hipad-data synth bench2drive``: clips in Bench2Drive's real layout, in CARLA's left-handed world.

Writes ``<root>/<Scenario>_Town<NN>_Route<id>_Weather<id>/anno/%05d.json.gz`` at 10 Hz (written by Python's json,
so a NaN theta is the literal ``NaN`` as in the real files), ``camera/rgb_*/%05d.jpg`` rendered with the
calibration (``--no-images`` to skip), and ``<maps>/Town<NN>_HD_map.npz``. The ego follows the analytic motion
of the nuScenes generator on a tilted ground plane (so that it pitches and rolls, more so in the turns); boxes are
its tracks mapped to CARLA blueprints, standing on the same plane (so each has its own pitch and roll), plus a
static (parked) vehicle with a wrong ``location`` / ``rotation`` (as in the real data), a traffic light and a stop
sign. Cameras and the lidar are mounted with pitch (and some roll). The IMU fields are what CARLA's IMU reports:
acceleration at its mount (1.4 m behind the ego origin) in its own frame with gravity, angular velocity in rad/s.
One frame has a NaN theta and one a None speed. Scenario names include TJunction and LaneChange (the route XML
says T_Junction and SequentialLaneChange).

CARLA's conventions come from :mod:`hipad_data.testing.carla_world` (written from CARLA's documentation, not
from the converter); the truth (:class:`B2DClipSpec`) is right-handed (x forward, y left, z up) and built from
geometry.
"""

from __future__ import annotations

import gzip
import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from hipad_data.testing.carla_world import (
    GRAVITY_MPS2,
    actor_matrix,
    attitude_on_plane,
    carla_angles,
    mirror_y,
    optical_axes_in_body_rh,
)
from hipad_data.testing.nuscenes.motion import make_motion
from hipad_data.testing.nuscenes.scenes import SceneSpec, Track, _make_tracks

F64 = NDArray[np.float64]
#: Left-handed ego frame: x, y (right), z in metres; pitch, yaw, roll in degrees. The real rig's positions and yaws
#: (Bench2Drive ``data_collect.py``); the pitch and roll are synthetic, so that a wrong rotation order or sign fails.
CAMERA_MOUNTS = {"CAM_FRONT": (0.80, 0.0, 1.60, -5.0, 0.0, 0.0),
                 "CAM_FRONT_LEFT": (0.27, -0.55, 1.60, -3.0, -55.0, 0.0),
                 "CAM_FRONT_RIGHT": (0.27, 0.55, 1.60, -3.0, 55.0, 2.0),
                 "CAM_BACK": (-2.0, 0.0, 1.60, -4.0, 180.0, 0.0),
                 "CAM_BACK_LEFT": (-0.32, -0.55, 1.60, -2.0, -110.0, -1.5),
                 "CAM_BACK_RIGHT": (-0.32, 0.55, 1.60, -2.0, 110.0, 0.0)}
LIDAR_MOUNT = (-0.39, 0.0, 1.84, 0.8, 2.0, -0.6)
IMU_OFFSET_M = -1.4  # the IMU sits 1.4 m behind the ego origin, unrotated (data_collect.py)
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
#: Per clip: the ground's slope (rise per metre) and the direction of steepest ascent relative to the initial
#: heading, so that even the straight clips pitch and roll.
SLOPES = ((0.06, 40.0), (0.05, -120.0), (0.04, 70.0))
EGO_HALF_HEIGHT_M = 0.76
#: The generator's mark in each clip folder (Bench2Drive never writes it): ``{"generator": GENERATOR}``.
SYNTHETIC_MARKER = "hipad_synthetic.json"
GENERATOR = "hipad-data synth bench2drive"


@dataclass
class B2DClipSpec:
    """The analytic truth behind one synthetic Bench2Drive clip: its folder and town, the scene (right-handed),
    the boxes with their CARLA classes, the parked car, the frames with deliberately bad fields, and the ground
    plane."""
    folder: str
    town: str
    spec: SceneSpec  # the analytic truth (right-handed); positions on the ground plane below
    boxes: list[tuple[Track, str, str]]  # track, CARLA class, type_id
    parked_xy_yaw: tuple[float, float, float]
    nan_theta_frame: int
    none_speed_frame: int
    gradient: tuple[float, float]  # the ground plane z = gx (x - x0) + gy (y - y0), right-handed world
    origin_xy: tuple[float, float]

    def ground_z(self, xy: F64) -> F64:
        """Height of the ground plane at world points ``xy`` (..., 2), metres."""
        d = np.asarray(xy, dtype=np.float64)[..., :2] - np.asarray(self.origin_xy)
        return np.asarray(d @ np.asarray(self.gradient))

    def attitude(self, heading_rad: float) -> F64:
        """Right-handed world_from_body rotation of something standing on the ground with this heading."""
        return attitude_on_plane(heading_rad, self.gradient)

    def ego_truth(self, t_s: F64) -> dict[str, F64]:
        """Right-handed truth of the ego origin at times t_s: position, rotation (T, 3, 3), velocity and
        acceleration (world), the IMU's acceleration at its mount (world, no gravity), the yaw rate about the body's
        up axis (rad/s), and the forward speed CARLA reports."""
        return _ego_truth(self, np.asarray(t_s, dtype=np.float64))

    def box_truth(self, track: Track, t_s: F64) -> tuple[F64, F64]:
        """(T, 3) box centres and the (3, 3) right-handed rotation of a track's box."""
        rot = self.attitude(track.yaw_rad)
        xy = track.position(np.asarray(t_s, dtype=np.float64))[:, :2]
        ground = np.concatenate([xy, self.ground_z(xy)[:, None]], axis=1)
        return ground + track.size_wlh[2] / 2 * rot[:, 2], rot

    def camera_truth(self, name: str) -> F64:
        """Right-handed ego_from_optical (4, 4) of a camera: its mount's physical axes, then the optical axes."""
        return _ego_from_sensor_rh(CAMERA_MOUNTS[name]) @ _optical()

    def lidar_truth(self) -> F64:
        """The true ego-from-lidar transform (4, 4) of the synthetic LIDAR_TOP mount, right-handed."""
        return _ego_from_sensor_rh(LIDAR_MOUNT)


def _optical() -> F64:
    m = np.eye(4)
    m[:3, :3] = optical_axes_in_body_rh()
    return m


def _ego_from_sensor_rh(mount: tuple[float, float, float, float, float, float]) -> F64:
    """A mount's left-handed actor matrix read as physical axes (forward, right, up), expressed right-handed."""
    x, y, z, pitch, yaw, roll = mount
    lh = actor_matrix([x, y, z], pitch, yaw, roll)
    m = np.eye(4)
    m[:3, 0], m[:3, 1], m[:3, 2] = mirror_y(lh[:3, 0]), -mirror_y(lh[:3, 1]), mirror_y(lh[:3, 2])
    m[:3, 3] = mirror_y(lh[:3, 3])
    return m


def _turn_rate(cs: B2DClipSpec, t: F64) -> F64:
    """Rotation rate about the body's up axis (the ground normal): heading rate v kappa times d(in-plane angle) /
    d(heading), the latter by a central difference of the analytic attitude."""
    m = cs.spec.motion
    _, h = m.pose(t)
    kappa = m.curvature_at_s(m.arc_length(t))
    out = np.zeros(len(t))
    for i, hh in enumerate(h):
        f0, f1 = cs.attitude(float(hh) - 1e-6)[:, 0], cs.attitude(float(hh) + 1e-6)[:, 0]
        up = cs.attitude(float(hh))[:, 2]
        out[i] = float(np.cross(f0, f1) @ up) / 2e-6
    return np.asarray(out * m.speed(t) * kappa)


def _ego_truth(cs: B2DClipSpec, t: F64) -> dict[str, F64]:
    m = cs.spec.motion
    xy, h = m.pose(t)
    v, dv = m.speed(t), m.speed_rate(t)
    kappa = m.curvature_at_s(m.arc_length(t))
    g = np.asarray(cs.gradient)
    tangent = np.stack([np.cos(h), np.sin(h)], axis=1)
    normal = np.stack([-np.sin(h), np.cos(h)], axis=1)
    vel_h = v[:, None] * tangent
    acc_h = dv[:, None] * tangent + (v * v * kappa)[:, None] * normal
    rot = np.stack([cs.attitude(float(a)) for a in h])
    # On the plane z follows xy linearly, so do the vertical velocity and acceleration.
    vel = np.concatenate([vel_h, (vel_h @ g)[:, None]], axis=1)
    acc = np.concatenate([acc_h, (acc_h @ g)[:, None]], axis=1)
    # The IMU point r = R (offset, 0, 0): a + alpha x r + omega x (omega x r), omega = rate * up.
    rate = _turn_rate(cs, t)
    dt = 1e-4
    rate_dot = (_turn_rate(cs, t + dt) - _turn_rate(cs, t - dt)) / (2 * dt)
    r = IMU_OFFSET_M * rot[:, :, 0]
    up = rot[:, :, 2]
    imu_acc = acc + rate_dot[:, None] * np.cross(up, r) - (rate * rate)[:, None] * r
    pos = np.concatenate([xy, cs.ground_z(xy)[:, None]], axis=1)
    return {"position": pos, "rotation": rot, "velocity": vel, "acceleration": acc, "imu_acceleration": imu_acc,
            "yaw_rate": rate, "speed": np.linalg.norm(vel, axis=1)}


def intrinsic() -> list[list[float]]:
    """The pinhole intrinsic matrix (3, 3) of every synthetic camera (pixels): 1600 × 900 with a 70° horizontal FOV."""
    f = W / (2.0 * math.tan(math.radians(FOV) / 2))
    return [[f, 0.0, W / 2], [0.0, f, H / 2], [0.0, 0.0, 1.0]]


def _lh(xyz: F64) -> list[float]:
    return [float(v) for v in mirror_y(np.asarray(xyz, dtype=np.float64))]


def _pry(rot_rh: F64) -> list[float]:
    """Bench2Drive's ``rotation`` field of a right-handed attitude: [pitch, roll, yaw] in degrees."""
    pitch, yaw, roll = carla_angles(rot_rh)
    return [pitch, roll, yaw]


def _actor_lh(position_rh: F64, rot_rh: F64) -> F64:
    """The actor's ``Transform.get_matrix()`` (left-handed world_from_actor)."""
    return actor_matrix(mirror_y(position_rh), *carla_angles(rot_rh))


def generate(root: str | Path, maps: str | Path, n_frames: int = 30, seed: int = 0, images: bool = True,
             n_clips: int = 3) -> list[B2DClipSpec]:
    """Write ``n_clips`` synthetic Bench2Drive clip folders of ``n_frames`` 10 Hz frames under ``root`` (annotations,
    calibration, optional camera JPEGs) and their towns' HD maps under ``maps``; returns each clip's analytic truth."""
    root, maps = Path(root), Path(maps)
    root.mkdir(parents=True, exist_ok=True)
    maps.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(seed)
    out = []
    for c, (scenario, town, route, weather, kind) in enumerate(CLIPS[:n_clips]):
        folder = f"{scenario}_Town{town}_Route{route}_Weather{weather}"
        duration = (n_frames - 1) * 0.1
        origin = (100.0 + 300 * c, 50.0)
        heading0 = float(rng.uniform(-math.pi, math.pi))
        motion = make_motion(kind, duration, origin, heading0)
        frame_us = np.arange(n_frames, dtype=np.int64) * 100_000
        tracks = [t for t in _make_tracks(motion, n_frames, 20, duration, rng, c, sample_dt_s=0.1)
                  if t.category in BLUEPRINTS]
        spec = SceneSpec(c, folder, kind, f"Town{town}", motion, 0, frame_us, frame_us, tracks, False)
        boxes = [(t, *BLUEPRINTS[t.category]) for t in tracks]
        xy0, h0 = motion.pose_at_s(np.array([15.0]))
        normal = np.array([-math.sin(h0[0]), math.cos(h0[0])])
        parked = (float(xy0[0, 0] - 3.6 * normal[0]), float(xy0[0, 1] - 3.6 * normal[1]), float(h0[0]))
        rise, direction = SLOPES[c]
        up_dir = heading0 + math.radians(direction)
        gradient = (rise * math.cos(up_dir), rise * math.sin(up_dir))
        cs = B2DClipSpec(folder, f"Town{town}", spec, boxes, parked, 5, 8, gradient, origin)
        _write_clip(root / folder, cs, n_frames, images)
        _write_hd_map(maps / f"Town{town}_HD_map.npz", cs)
        out.append(cs)
    return out


def _sensors(world_from_ego_lh: F64) -> dict[str, Any]:
    sensors: dict[str, Any] = {}
    for name, (x, y, z, pitch, yaw, roll) in CAMERA_MOUNTS.items():
        cam2ego = actor_matrix([x, y, z], pitch, yaw, roll)
        world_from_cam = world_from_ego_lh @ cam2ego
        sensors[name] = {"location": world_from_cam[:3, 3].tolist(), "rotation": _world_rotation(world_from_cam),
                         "intrinsic": intrinsic(), "world2cam": np.linalg.inv(world_from_cam).tolist(),
                         "cam2ego": cam2ego.tolist(), "fov": FOV, "image_size_x": W, "image_size_y": H}
    x, y, z, pitch, yaw, roll = LIDAR_MOUNT
    lidar2ego = actor_matrix([x, y, z], pitch, yaw, roll)
    sensors["LIDAR_TOP"] = {"location": (world_from_ego_lh @ lidar2ego)[:3, 3].tolist(),
                            "rotation": _world_rotation(world_from_ego_lh @ lidar2ego),
                            "world2lidar": np.linalg.inv(world_from_ego_lh @ lidar2ego).tolist(),
                            "lidar2ego": lidar2ego.tolist()}
    return sensors


def _world_rotation(m_lh: F64) -> list[float]:
    """[pitch, roll, yaw] of a left-handed actor matrix (its physical axes, read right-handed)."""
    rot_rh = np.stack([mirror_y(m_lh[:3, 0]), -mirror_y(m_lh[:3, 1]), mirror_y(m_lh[:3, 2])], axis=1)
    return _pry(rot_rh)


def _write_clip(clip_dir: Path, cs: B2DClipSpec, n: int, images: bool) -> None:
    (clip_dir / "anno").mkdir(parents=True, exist_ok=True)
    motion = cs.spec.motion
    t = np.arange(n, dtype=np.float64) * 0.1
    ego = cs.ego_truth(t)
    _, yaw = motion.pose(t)
    s = motion.arc_length(t)
    for i in range(n):
        h = float(yaw[i])
        rot = ego["rotation"][i]
        m_lh = _actor_lh(ego["position"][i], rot)
        # CARLA's IMU: the world acceleration of its mount plus gravity, rotated into the sensor (= ego) frame;
        # the gyroscope: the body's angular velocity in rad/s (about the ground normal here). Angular velocity is
        # a pseudo-vector: in the mirrored frame it is -mirror_y(omega).
        imu_acc = m_lh[:3, :3].T @ (mirror_y(ego["imu_acceleration"][i]) + np.array([0.0, 0.0, GRAVITY_MPS2]))
        gyro = -mirror_y(np.array([0.0, 0.0, ego["yaw_rate"][i]]))
        ahead = motion.pose_at_s(np.array([s[i] + 20.0]))[0][0]
        far = motion.pose_at_s(np.array([s[i] + 60.0]))[0][0]
        theta = (math.pi / 2 - h) % (2 * math.pi)  # compass: clockwise from north (world -y in CARLA)
        boxes: list[dict[str, Any]] = [{
            "class": "ego_vehicle", "id": "1000", "type_id": "vehicle.lincoln.mkz_2020",
            "location": _lh(ego["position"][i]), "rotation": _pry(rot),
            "center": _lh(ego["position"][i] + EGO_HALF_HEIGHT_M * rot[:, 2]), "extent": [2.45, 1.07, 0.76],
            "speed": float(ego["speed"][i]), "world2ego": np.linalg.inv(m_lh).tolist()}]
        for k, (tr, cls, type_id) in enumerate(cs.boxes):
            if i not in tr.samples:
                continue
            centre, box_rot = cs.box_truth(tr, t[i:i + 1])
            w, length, hgt = tr.size_wlh
            box: dict[str, Any] = {"class": cls, "id": str(2000 + k), "type_id": type_id,
                                   "location": _lh(centre[0] - hgt / 2 * box_rot[:, 2]), "rotation": _pry(box_rot),
                                   "center": _lh(centre[0]), "extent": [length / 2, w / 2, hgt / 2],
                                   "num_points": int(tr.num_lidar_pts[tr.samples.index(i)])}
            if cls == "vehicle":  # the forward speed: 3-D velocity along the box's forward axis
                v3 = np.array([*tr.velocity_xy, float(tr.velocity_xy @ np.asarray(cs.gradient))])
                box.update(state="dynamic", speed=float(v3 @ box_rot[:, 0]), light_state="NONE")
            elif cls == "walker":
                box.update(speed=0.0)  # CARLA reports 0 for walkers
            boxes.append(box)
        boxes += _fixed_actors(cs)
        frame = {"x": float(ego["position"][i, 0]), "y": -float(ego["position"][i, 1]),
                 "theta": float("nan") if i == cs.nan_theta_frame else theta,
                 "speed": None if i == cs.none_speed_frame else float(ego["speed"][i]),
                 "throttle": 0.5, "steer": 0.0, "brake": 0.0, "reverse": False,
                 "acceleration": imu_acc.tolist(), "angular_velocity": gyro.tolist(),
                 "command_near": 4, "x_command_near": float(ahead[0]), "y_command_near": -float(ahead[1]),
                 "command_far": 1 if cs.spec.kind == "left_turn" else 4, "x_command_far": float(far[0]),
                 "y_command_far": -float(far[1]), "x_target": float(far[0]), "y_target": -float(far[1]),
                 "next_command": 4, "should_brake": 0, "only_ap_brake": 0, "weather": {"cloudiness": 10.0},
                 "sensors": _sensors(m_lh), "bounding_boxes": boxes}
        (clip_dir / "anno" / f"{i:05d}.json.gz").write_bytes(gzip.compress(json.dumps(frame).encode()))
    # hipad-data's own mark (Bench2Drive never writes it): the converter records it, --cameras render requires it
    (clip_dir / SYNTHETIC_MARKER).write_text(json.dumps({"generator": GENERATOR}))
    if images:
        _render(clip_dir, cs, n)


def _fixed_truth(cs: B2DClipSpec) -> dict[str, tuple[F64, F64, F64]]:
    """Right-handed (centre (3,), world_from_box rotation (3, 3), full length / width / height (3,)) of the parked
    car (standing on the plane), the traffic light and the stop sign (upright, at the roadside; their trigger
    volume, in the map, lies on the lane)."""
    px, py, pyaw = cs.parked_xy_yaw
    rot = cs.attitude(pyaw)
    ground = np.array([px, py, float(cs.ground_z(np.array([px, py])))])
    (at, ), (ah, ) = cs.spec.motion.pose_at_s(np.array([25.0]))
    right = np.array([math.sin(ah), -math.cos(ah)])
    light, sign = at + 4.5 * right, at + 4.0 * right + 2.0 * np.array([math.cos(ah), math.sin(ah)])
    lz, sz = float(cs.ground_z(light)), float(cs.ground_z(sign))
    c, s = math.cos(ah), math.sin(ah)
    upright = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    return {"parked": (ground + 0.75 * rot[:, 2], rot, np.array([4.8, 2.0, 1.5])),
            "light": (np.array([light[0], light[1], lz + 3.0]), upright, np.array([0.6, 0.6, 2.0])),
            "sign": (np.array([sign[0], sign[1], sz + 1.5]), upright, np.array([0.2, 0.8, 2.0]))}


def _fixed_actors(cs: B2DClipSpec) -> list[dict[str, Any]]:
    """The parked car (wrong location / rotation, right world2vehicle), a traffic light and a stop sign."""
    truth = _fixed_truth(cs)
    centre, rot, _ = truth["parked"]
    (_, ), (ah, ) = cs.spec.motion.pose_at_s(np.array([25.0]))
    return [{"class": "vehicle", "state": "static", "id": "3000", "type_id": PARKED,
             "location": [0.0, 0.0, 0.0], "rotation": [0.0, 0.0, 0.0],  # wrong, as in the real data
             "center": _lh(centre), "extent": [2.4, 1.0, 0.75], "num_points": 120,
             "world2vehicle": np.linalg.inv(_actor_lh(centre, rot)).tolist()},
            {"class": "traffic_light", "id": "4000", "type_id": "traffic.traffic_light", "state": "Red",
             "affects_ego": True, "center": _lh(truth["light"][0]),
             "rotation": [0.0, 0.0, -math.degrees(ah)], "extent": [0.3, 0.3, 1.0]},
            {"class": "traffic_sign", "id": "5000", "type_id": "traffic.stop",
             "center": _lh(truth["sign"][0]),
             "rotation": [0.0, 0.0, -math.degrees(ah)], "extent": [0.1, 0.4, 1.0]}]


def frame_boxes(cs: B2DClipSpec, i: int) -> list[tuple[F64, tuple[int, int, int]]]:
    """The boxes the generator draws in frame ``i``: ((8, 3) right-handed world corners, BGR colour) of every
    annotated track (standing on the plane), the parked car, the traffic light and the stop sign."""
    from hipad_data.testing.bench2drive_render import box_corners, category_color
    from hipad_data.testing.nuscenes.render import box_color

    t = np.array([i * 0.1])
    out = []
    for tr, _, _ in cs.boxes:
        if i in tr.samples:
            centre, rot = cs.box_truth(tr, t)
            w, length, h = tr.size_wlh
            out.append((box_corners(centre[0], np.array([length, w, h]), rot), box_color(tr.category)))
    truth = _fixed_truth(cs)
    for key, cls in (("parked", "car"), ("light", "traffic_light"), ("sign", "traffic_sign")):
        centre, rot, size = truth[key]
        out.append((box_corners(centre, size, rot), category_color(cls)))
    return out


def world_from_ego(cs: B2DClipSpec, i: int) -> F64:
    """(4, 4) right-handed world_from_ego of frame ``i``: the ego on the plane, with its pitch and roll."""
    ego = cs.ego_truth(np.array([i * 0.1]))
    m = np.eye(4)
    m[:3, :3], m[:3, 3] = ego["rotation"][0], ego["position"][0]
    return m


def render_cameras(cs: B2DClipSpec, i: int) -> dict[str, NDArray[np.uint8]]:
    """The generator's images (H, W, 3) BGR of every camera in frame ``i`` (before JPEG coding): drawn in 3-D
    from the ego's true pose on the sloped plane (``bench2drive_render.draw_camera``), the boxes of
    :func:`frame_boxes`, the road laid out across the HD map's ego-lane Center line as it is written (its 2-m
    points joined by the arcs their vertex headings define, ``sim_render.PolylinePath``; straight past both ends,
    as the ego path is), so that the road in the images is the map's road."""
    from hipad_data.testing.bench2drive_render import cam_from_world, draw_camera
    from hipad_data.testing.nuscenes.render import GroundPlane
    from hipad_data.testing.nuscenes.sim_render import PolylinePath

    g = cs.gradient
    plane = GroundPlane(-(cs.origin_xy[0] * g[0] + cs.origin_xy[1] * g[1]), g)
    path = PolylinePath(cs.spec.motion.pose_at_s(_map_arc_lengths(cs))[0])
    pose = world_from_ego(cs, i)
    s_now = path.project(pose[:2, 3])
    boxes = frame_boxes(cs, i)
    k = np.array(intrinsic())
    return {name: draw_camera(path.pose_at_s, s_now, cam_from_world(pose, cs.camera_truth(name)), k, boxes, plane)
            for name in CAMERA_MOUNTS}


def _render(clip_dir: Path, cs: B2DClipSpec, n: int) -> None:
    import cv2

    for name in CAMERA_MOUNTS:
        (clip_dir / "camera" / FOLDERS[name]).mkdir(parents=True, exist_ok=True)
    for i in range(n):
        for name, img in render_cameras(cs, i).items():
            path = clip_dir / "camera" / FOLDERS[name] / f"{i:05d}.jpg"
            cv2.imwrite(str(path), img, [cv2.IMWRITE_JPEG_QUALITY, 85])


def _map_arc_lengths(cs: B2DClipSpec) -> F64:
    """Arc lengths (m) along the ego path at which the HD map's lane lines have their points (2-m steps)."""
    return np.arange(-40.0, cs.spec.motion.path_length_m * 0.3 + 80.0, 2.0)


def _write_hd_map(path: Path, cs: B2DClipSpec) -> None:
    motion = cs.spec.motion
    s = _map_arc_lengths(cs)
    xy, h = motion.pose_at_s(s)
    normal = np.stack([-np.sin(h), np.cos(h)], -1)
    lanes: dict[str, Any] = {}
    # road 10: the ego's lane -1 (its Center line and its left line; no right line, so that side of the lane
    # polygon falls back to 1.75 m), the Solid line of the shoulder (lane -2, no Center line), and the opposite
    # lane 1 (Center 3.5 m left, driven the other way; like gen_hdmap it stores its own copy of the shared line
    # 1.75 m to its left - typed NONE here so that the map GT does not hold the Broken divider twice - and its
    # SolidSolid line 2.25 m to its right: a 4-m lane from both lines).
    for lane_id, d, kind in (("-1", 0.0, "Center"), ("-1", 1.75, "Broken"), ("-2", -1.75, "Solid"),
                             ("1", 3.5, "Center"), ("1", 1.75, "NONE"), ("1", 5.75, "SolidSolid")):
        order = slice(None, None, -1) if lane_id == "1" else slice(None)
        pts, hh, ss_ = (xy + d * normal)[order], (h + (math.pi if lane_id == "1" else 0.0))[order], s[order]
        z = cs.ground_z(pts)
        lanes.setdefault("10", {}).setdefault(lane_id, []).append({
            # the ego lane's Center points 20-30 m along are in a junction (exercises the intersection layer)
            "Points": [((float(p[0]), -float(p[1]), float(zz)), (0.0, 0.0, -math.degrees(float(a))),
                        bool(kind == "Center" and lane_id == "-1" and 20.0 <= ss <= 30.0))
                       for p, zz, a, ss in zip(pts, z, hh, ss_, strict=True)], "Type": kind, "Color": "White",
            "Topology": []})
    light = motion.pose_at_s(np.array([25.0]))[0][0]
    tv = np.array([[light[0] + dx, -(light[1] + dy), 0.0] for dx, dy in ((-1, -1), (1, -1), (1, 1), (-1, 1))])
    doc = {**lanes, "Trigger_Volumes": [{"Points": tv, "Type": "StopSign",
                                         "ParentActor_Location": (float(light[0]), -float(light[1]), 0.0)}]}
    np.savez(path, arr=np.array(doc, dtype=object))
