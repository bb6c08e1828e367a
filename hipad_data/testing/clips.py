"""Seeded, valid :class:`~hipad_data.clip.Clip` objects built directly (no source format), for cache tests."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hipad_data._arrays import strings
from hipad_data.categories import DETECTION_CLASSES
from hipad_data.clip import Agents, CameraRig, Clip, EgoTrack, Keyframes, MapElements, Provenance
from hipad_data.geometry import matrix_from_pose, quat_from_yaw
from hipad_data.kinematics import centred_difference


def make_clip(
    seed: int = 0, *, clip_id: str | None = None, n_frames: int = 8, agents_per_frame: int = 5,
    n_cameras: int = 2, with_map: bool = True, with_lidar: bool = True,
) -> Clip:
    """A random but valid clip: an ego on a gentle curve at 2 Hz keyframes / 20 Hz poses, boxes, map, cameras."""
    rng = np.random.default_rng(seed)
    t0 = 1_532_402_927_647_951_000 + int(rng.integers(0, 10**9))
    kf_t = t0 + np.arange(n_frames, dtype=np.int64) * 500_000_000 + rng.integers(-5_000_000, 5_000_000, n_frames)
    kf_t = np.sort(kf_t).astype(np.int64)
    speed, yaw_rate = rng.uniform(2, 12), rng.uniform(-0.1, 0.1)

    def pose(t_ns: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        s = (t_ns - t0) * 1e-9
        yaw = yaw_rate * s
        xy = np.stack([speed * s * np.cos(yaw / 2), speed * s * np.sin(yaw / 2)], axis=-1)
        xyz = np.concatenate([xy + np.array([600.0, 1600.0]), np.zeros((len(s), 1))], axis=-1)
        return xyz, quat_from_yaw(yaw), yaw

    ego_t = np.arange(kf_t[0] - 200_000_000, kf_t[-1] + 200_000_000, 50_000_000, dtype=np.int64)
    ego_xyz, ego_q, ego_yaw = pose(ego_t)
    vel = np.stack([speed * np.cos(ego_yaw), speed * np.sin(ego_yaw), np.zeros_like(ego_yaw)], axis=-1)
    acc = np.full_like(vel, np.nan)
    acc[1:-1] = (vel[2:] - vel[:-2]) / 0.1
    ego = EgoTrack(ego_t, strings([f"pose{i:05d}" for i in range(len(ego_t))]), ego_xyz, ego_q, vel, acc,
                   np.full(len(ego_t), yaw_rate))
    kf_xyz, kf_q, _ = pose(kf_t)
    keyframes = Keyframes(kf_t, strings([f"{seed:04d}sample{i:04d}" for i in range(n_frames)]), kf_xyz, kf_q,
                          extra={"command": rng.integers(0, 3, n_frames).astype(np.int64),
                                 "can_speed_mps": np.full(n_frames, speed)})

    m = n_frames * agents_per_frame
    frame_index = np.repeat(np.arange(n_frames, dtype=np.int32), agents_per_frame)
    track = np.tile(np.arange(agents_per_frame), n_frames)
    yaw = rng.uniform(-np.pi, np.pi, m)
    vel2 = rng.normal(0, 3, (m, 2))
    vel2[rng.random(m) < 0.2] = np.nan
    cats = np.array(DETECTION_CLASSES)[track % len(DETECTION_CLASSES)]
    agents = Agents(
        frame_index=frame_index, track_id=strings([f"inst{seed}_{k}" for k in track]),
        token=strings([f"ann{i}" for i in range(m)]), category=strings(cats),
        source_category=strings([f"src.{c}" for c in cats]),
        center_m=kf_xyz[frame_index] + rng.uniform(-40, 40, (m, 3)) * [1, 1, 0.05],
        size_m=rng.uniform(0.3, 12, (m, 3)), yaw_rad=yaw, rotation_wxyz=quat_from_yaw(yaw), velocity_mps=vel2,
        num_lidar_pts=rng.integers(0, 500, m).astype(np.int32), num_radar_pts=rng.integers(-1, 9, m).astype(np.int32),
        attribute=strings(np.where(rng.random(m) < 0.5, "vehicle.moving", "")),
        visibility=strings(rng.choice(["1", "2", "3", "4"], m)),
        extra={"speed_flag": rng.random(m) < 0.5},
    )
    if with_map:
        lens = rng.integers(2, 9, 6)
        offsets = np.concatenate([[0], np.cumsum(lens)]).astype(np.int64)
        map_elements = MapElements(
            strings([f"el{i}" for i in range(6)]),
            strings(["lane_divider", "road_divider", "ped_crossing", "road_boundary", "lane_centerline",
                     "lane_divider"]),
            strings(["", "", "", "", "", "Broken"]), np.array([False, False, True, True, False, False]),
            offsets, rng.uniform(500, 700, (int(offsets[-1]), 3)))
    else:
        map_elements = MapElements.empty()
    if n_cameras:
        names = strings([f"CAM_{i}" for i in range(n_cameras)])
        k = np.tile(np.array([[1266.4, 0, 816.3], [0, 1266.4, 491.5], [0, 0, 1.0]]), (n_cameras, 1, 1))
        cam_yaw = np.linspace(0, 2 * np.pi, n_cameras, endpoint=False)
        ego_from_cam = matrix_from_pose(np.tile([1.7, 0.0, 1.5], (n_cameras, 1)), quat_from_yaw(cam_yaw))
        img_t = kf_t[:, None] + rng.integers(-20_000_000, 20_000_000, (n_frames, n_cameras))
        xyz, q, _ = pose(img_t.reshape(-1))
        valid = np.ones((n_frames, n_cameras), bool)
        valid[-1, -1] = False
        paths = np.array([[f"samples/{c}/{i:04d}.jpg" for c in names] for i in range(n_frames)])
        paths[~valid] = ""
        cameras = CameraRig(names, k, ego_from_cam, np.tile(np.array([1600, 900], np.int32), (n_cameras, 1)),
                            paths, img_t.astype(np.int64), valid, xyz.reshape(n_frames, n_cameras, 3),
                            q.reshape(n_frames, n_cameras, 4))
    else:
        cameras = CameraRig.empty(n_frames)
    lidar = matrix_from_pose(np.array([0.94, 0.0, 1.84]), quat_from_yaw(-np.pi / 2)) if with_lidar else None
    return Clip(
        clip_id=clip_id or f"synthetic-{seed:04d}",
        provenance=Provenance("synthetic", "v0", f"scene-{seed:04d}", "test-town", "0.1.0", split="train",
                              attributes={"weather": "clear"}),
        keyframes=keyframes, ego=ego, agents=agents, map=map_elements, cameras=cameras, ego_from_lidar=lidar)


def make_ego_clip(t_ns: np.ndarray, xy: np.ndarray, yaw: np.ndarray, keyframe_index: np.ndarray, *,
                  clip_id: str = "ego-only", with_lidar: bool = True) -> Clip:
    """A clip with just an ego track (T poses) and keyframes at the given track indices (for GT tests)."""
    t_ns = np.asarray(t_ns, dtype=np.int64)
    xyz = np.concatenate([np.asarray(xy, dtype=np.float64), np.zeros((len(t_ns), 1))], axis=1)
    q = quat_from_yaw(np.asarray(yaw, dtype=np.float64))
    nan3 = np.full((len(t_ns), 3), np.nan)
    if len(t_ns) > 1:
        ts = (t_ns - t_ns[0]) * 1e-9
        vel = centred_difference(xyz, ts)
        acc = centred_difference(vel, ts)
        yaw_rate = centred_difference(np.unwrap(yaw), ts)
    else:
        vel, acc, yaw_rate = nan3, nan3, np.full(len(t_ns), np.nan)
    ego = EgoTrack(t_ns, strings([f"p{i}" for i in range(len(t_ns))]), xyz, q, vel, acc, yaw_rate)
    k = np.asarray(keyframe_index, dtype=np.int64)
    keyframes = Keyframes(t_ns[k], strings([f"kf{i}" for i in range(len(k))]), xyz[k], q[k])
    lidar = matrix_from_pose(np.array([0.94, 0.0, 1.84]), quat_from_yaw(-np.pi / 2)) if with_lidar else None
    return Clip(clip_id, Provenance("synthetic", "v0", clip_id, "nowhere", "0.1.0"), keyframes, ego, Agents.empty(),
                MapElements.empty(), CameraRig.empty(len(k)), lidar)


@dataclass(frozen=True)
class ScriptedTrack:
    """An analytic box track for :func:`make_scripted_clip`, in the ego frame of the clip's start (x forward along
    the ego's line, y left): centre ``xy0_m + velocity_mps * t``, constant ``yaw_rad`` relative to the ego's
    heading; annotated at every keyframe whose time (s from the start) lies in [t_from_s, t_to_s]."""

    track_id: str
    category: str  # unified class
    source_category: str  # the nuScenes name (what the ROS / MCAP writers label the box with)
    xy0_m: tuple[float, float]
    velocity_mps: tuple[float, float]
    yaw_rad: float
    length_m: float
    width_m: float
    t_from_s: float = 0.0
    t_to_s: float = 1e9
    num_lidar_pts: int = 10


def make_scripted_clip(tracks: tuple[ScriptedTrack, ...] = (), *, keyframe_hz: float = 2.0, duration_s: float = 4.0,
                       speed_mps: float = 4.0, heading_rad: float = 0.6,
                       origin_xy: tuple[float, float] = (100.0, 200.0), drop_keyframes_s: tuple[float, ...] = (),
                       ego_hz: float = 20.0, clip_id: str = "scripted",
                       ego_from_lidar: np.ndarray | None = None, t0_ns: int = 1_600_000_000_000_000_000) -> Clip:
    """A hand-made clip for end-to-end metric tests: the ego on a straight line at constant speed, yawed by
    ``heading_rad`` in the world, keyframes every 1 / keyframe_hz s from 0 to ``duration_s`` (minus
    ``drop_keyframes_s``), ego poses every 1 / ego_hz s over the same span, and analytic box tracks.
    ``ego_from_lidar`` defaults to the LIDAR_TOP axes of nuScenes (x right, y forward: yaw -pi/2) 1 m ahead of
    the ego origin and 1.8 m up, so the lidar frame's forward coordinates are the ego frame's minus 1 m."""
    c, s = np.cos(heading_rad), np.sin(heading_rad)
    rot = np.array([[c, -s], [s, c]])
    origin = np.asarray(origin_xy, np.float64)

    def world(xy_fl: np.ndarray) -> np.ndarray:
        return np.asarray(np.asarray(xy_fl, np.float64) @ rot.T + origin)

    def ns(t_s: np.ndarray) -> np.ndarray:
        return np.asarray(t0_ns + np.round(np.asarray(t_s) * 1e9).astype(np.int64), np.int64)

    ego_s = np.arange(round(duration_s * ego_hz) + 1) / ego_hz
    ego_xy = world(np.stack([speed_mps * ego_s, np.zeros_like(ego_s)], 1))
    n_ego = len(ego_s)
    vel = np.tile([speed_mps * c, speed_mps * s, 0.0], (n_ego, 1))
    ego = EgoTrack(ns(ego_s), strings([f"pose{i}" for i in range(n_ego)]),
                   np.concatenate([ego_xy, np.zeros((n_ego, 1))], 1), quat_from_yaw(np.full(n_ego, heading_rad)), vel,
                   np.zeros((n_ego, 3)), np.zeros(n_ego))
    kf_all = np.arange(round(duration_s * keyframe_hz) + 1) / keyframe_hz
    kf_s = np.array([t for t in kf_all if not any(abs(t - d) < 1e-9 for d in drop_keyframes_s)])
    n_kf = len(kf_s)
    kf_xy = world(np.stack([speed_mps * kf_s, np.zeros_like(kf_s)], 1))
    keyframes = Keyframes(ns(kf_s), strings([f"{clip_id}-kf{i:03d}" for i in range(n_kf)]),
                          np.concatenate([kf_xy, np.zeros((n_kf, 1))], 1), quat_from_yaw(np.full(n_kf, heading_rad)))
    rows = [(k, tr) for k in range(n_kf) for tr in tracks if tr.t_from_s - 1e-9 <= kf_s[k] <= tr.t_to_s + 1e-9]
    m = len(rows)
    if m:
        t_r = np.array([kf_s[k] for k, _ in rows])
        fl = np.array([tr.xy0_m for _, tr in rows]) + np.array([tr.velocity_mps for _, tr in rows]) * t_r[:, None]
        yaw = np.array([(tr.yaw_rad + heading_rad + np.pi) % (2 * np.pi) - np.pi for _, tr in rows])
        vel_w = np.array([tr.velocity_mps for _, tr in rows]) @ rot.T
        agents = Agents(
            frame_index=np.array([k for k, _ in rows], np.int32), track_id=strings([tr.track_id for _, tr in rows]),
            token=strings([f"{tr.track_id}@{k}" for k, tr in rows]), category=strings([tr.category for _, tr in rows]),
            source_category=strings([tr.source_category for _, tr in rows]),
            center_m=np.concatenate([world(fl), np.full((m, 1), 0.8)], 1),
            size_m=np.array([[tr.length_m, tr.width_m, 1.6] for _, tr in rows]), yaw_rad=yaw,
            rotation_wxyz=quat_from_yaw(yaw), velocity_mps=vel_w,
            num_lidar_pts=np.array([tr.num_lidar_pts for _, tr in rows], np.int32),
            num_radar_pts=np.full(m, -1, np.int32), attribute=strings([""] * m), visibility=strings([""] * m))
    else:
        agents = Agents.empty()
    lidar = ego_from_lidar if ego_from_lidar is not None else matrix_from_pose(np.array([1.0, 0.0, 1.8]),
                                                                               quat_from_yaw(-np.pi / 2))
    return Clip(clip_id, Provenance("synthetic", "v0", clip_id, "nowhere", "0.1.0"), keyframes, ego, agents,
                MapElements.empty(), CameraRig.empty(n_kf), lidar)
