"""ROS 1 and ROS 2 logs -> clips, read through ``rosbags``.

Inputs: a rosbag2 directory (sqlite3 or mcap storage), a bare ROS 2 ``.mcap`` file, or a ROS 1 ``.bag``. The
topic mapping is a :class:`RosProfile` (``ros2``, ``ros1`` or a TOML file; see ``ros_profile``):

- ego poses from ``nav_msgs/Odometry`` (header stamp, ``pose.pose``) or from ``tf2_msgs/TFMessage`` transforms
  world_frame -> ego_frame on ``/tf``; velocity, acceleration and yaw rate by centred differences;
- one keyframe per box message (``vision_msgs/Detection3DArray`` or ``visualization_msgs/MarkerArray``), at its
  header stamp, with the ego pose interpolated there; boxes in the ego frame are moved to the world frame;
- Detection3D, in each vision_msgs version: track id ``id`` (ROS 2, vision_msgs >= 3) or ``tracking_id``
  (ROS 1 and ROS 2 vision_msgs 2); a detection without one is its own track (no velocity). Label: the
  highest-scoring hypothesis's ``hypothesis.class_id`` (vision_msgs >= 3) or ``id`` (ROS 1: an integer, which a
  profile's ``[categories]`` maps, e.g. ``"3" = "car"``; vision_msgs 2: a string); size ``bbox.size``;
- Marker: CUBE markers with action ADD, track id ``<ns>/<id>``, category ``ns``, size ``scale``;
- box velocities by centred differences over keyframes;
- cameras from ``sensor_msgs/CameraInfo`` (K, size; extrinsics from the ego_frame -> camera frame transform on
  ``/tf_static`` or ``/tf``), images from ``sensor_msgs/CompressedImage``, recorded as ``<file>#<topic>@<ns>``.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from hipad_data._arrays import strings
from hipad_data.categories import IGNORE, NUSCENES_TO_UNIFIED, UNIFIED_CATEGORIES
from hipad_data.clip import Agents, Clip, Keyframes, MapElements, Provenance
from hipad_data.converters.mcap.images import plan_image_extraction
from hipad_data.converters.mcap.ros_profile import RosProfile
from hipad_data.converters.mcap.timeline import camera_rig, ego_track, track_velocities
from hipad_data.converters.mcap.units import files_fingerprint, log_clip_id
from hipad_data.converters.side_files import Converted
from hipad_data.errors import HipadInputError
from hipad_data.geometry import matrix_from_pose, quat_multiply, quat_normalize, quat_rotate, yaw_from_quat
from hipad_data.kinematics import poses_at
from hipad_data.version import __version__

# vision_msgs (ROS 2 Humble, v4) interface definitions: not in rosbags' stores; used when a log embeds none
# (ROS 1's store also lacks tf2_msgs/TFMessage).
VISION_MSGS = {
    "vision_msgs/msg/ObjectHypothesis": "string class_id\nfloat64 score\n",
    "vision_msgs/msg/ObjectHypothesisWithPose": "vision_msgs/ObjectHypothesis hypothesis\n"
                                                "geometry_msgs/PoseWithCovariance pose\n",
    "vision_msgs/msg/BoundingBox3D": "geometry_msgs/Pose center\ngeometry_msgs/Vector3 size\n",
    "vision_msgs/msg/Detection3D": "std_msgs/Header header\nvision_msgs/ObjectHypothesisWithPose[] results\n"
                                   "vision_msgs/BoundingBox3D bbox\nstring id\n",
    "vision_msgs/msg/Detection3DArray": "std_msgs/Header header\nvision_msgs/Detection3D[] detections\n",
}
# ROS 1 (noetic) vision_msgs: integer class ids on the hypotheses, tracking ids on the detections.
VISION_MSGS_ROS1 = {
    "vision_msgs/msg/ObjectHypothesisWithPose": "int64 id\nfloat64 score\ngeometry_msgs/PoseWithCovariance pose\n",
    "vision_msgs/msg/BoundingBox3D": "geometry_msgs/Pose center\ngeometry_msgs/Vector3 size\n",
    "vision_msgs/msg/Detection3D": "std_msgs/Header header\nvision_msgs/ObjectHypothesisWithPose[] results\n"
                                   "vision_msgs/BoundingBox3D bbox\nsensor_msgs/PointCloud2 source_cloud\n"
                                   "bool is_tracking\nstring tracking_id\n",
    "vision_msgs/msg/Detection3DArray": "std_msgs/Header header\nvision_msgs/Detection3D[] detections\n",
}
DETECTIONS = "vision_msgs/msg/Detection3DArray"
MARKERS = "visualization_msgs/msg/MarkerArray"


def typestore(ros1: bool) -> Any:
    """rosbags' ROS 1 Noetic or ROS 2 Humble type store, with the vision_msgs (and for ROS 1 tf2_msgs) types it
    lacks."""
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    store = get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)
    extra = {"tf2_msgs/msg/TFMessage": "geometry_msgs/TransformStamped[] transforms\n", **VISION_MSGS_ROS1} if ros1 \
        else VISION_MSGS
    for name, text in extra.items():
        if name not in store.types:
            store.register(get_types_from_msg(text, name))
    return store


@dataclass(frozen=True)
class RosUnit:
    """One ROS log to convert with a topic profile."""

    path: str
    clip_id: str
    fingerprint: str
    profile: RosProfile
    extract_images: str = ""  # folder for JPEGs ('' = keep the images in the log)


def list_units(paths: list[str | Path], profile: RosProfile, extract_images: str | Path = "") -> list[RosUnit]:
    """One unit per log; each input is a log (a rosbag2 directory, a .mcap file or a .bag file) or a folder of
    logs. ``profile`` maps the topics; ``extract_images``: a folder for the images as JPEGs ('' keeps them in the
    log, referenced as ``file#topic@time``)."""
    logs: list[Path] = []
    for p in paths:
        path = Path(p)
        if not path.exists():
            raise HipadInputError("no such file or directory", file=str(path))
        if path.is_dir() and not (path / "metadata.yaml").exists():
            found = sorted([*path.glob("*.bag"), *path.glob("*.mcap"), *(d for d in path.iterdir()
                                                                         if (d / "metadata.yaml").exists())])
            if not found:
                raise HipadInputError("no rosbag2 directory, .mcap or .bag inside", file=str(path))
            logs.extend(found)
        else:
            logs.append(path)
    units = []
    for log in logs:
        files = sorted(log.iterdir()) if log.is_dir() else [log]
        stem = log.stem if log.suffix in (".bag", ".mcap") else log.name
        units.append(RosUnit(str(log), log_clip_id("ros", stem), files_fingerprint(files, profile, extract_images),
                             profile, str(extract_images or "")))
    return units


def _stamp(header: Any) -> int:
    return int(header.stamp.sec) * 1_000_000_000 + int(header.stamp.nanosec)


def _messages(path: Path, prof: RosProfile) -> Iterator[tuple[str, str, int, Any]]:
    from rosbags.highlevel import AnyReader

    ros1 = path.suffix == ".bag"
    wanted = {prof.ego_topic, prof.boxes_topic, "/tf", "/tf_static"}
    with AnyReader([path], default_typestore=typestore(ros1)) as reader:
        conns = [c for c in reader.connections if c.topic in wanted or c.topic.endswith(prof.info_suffix)
                 or c.topic.endswith(prof.image_suffix)]
        for conn, t, raw in reader.messages(connections=conns):
            if conn.topic.endswith(prof.image_suffix):
                yield conn.topic, conn.msgtype, t, None  # images are located, not decoded
            else:
                yield conn.topic, conn.msgtype, t, reader.deserialize(raw, conn.msgtype)


def convert(u: RosUnit) -> Clip | Converted:
    """One ROS 1 / ROS 2 log -> its clip (with the images to extract, if the unit asks); pure.

    Ego poses from the profile's odometry or tf source (world frame: the log's world / map frame, metres,
    quaternion w, x, y, z), velocities, accelerations and yaw rate by centred differences (m/s, m/s^2, rad/s);
    one keyframe per box message at its header stamp (ns), the ego pose interpolated there by timestamp; boxes
    given in the ego frame are moved to the world frame; cameras from CameraInfo and ``/tf(_static)``.
    """
    path, prof = Path(u.path), u.profile
    ego: list[tuple[int, tuple[float, ...]]] = []
    boxes: list[tuple[int, str, Any]] = []
    calib: dict[str, np.ndarray] = {}
    infos: dict[str, Any] = {}
    images: dict[str, list[tuple[int, str]]] = {}
    try:
        for topic, msgtype, t, msg in _messages(path, prof):
            if topic.endswith(prof.image_suffix):
                images.setdefault(topic[: -len(prof.image_suffix)].strip("/"), []).append((t, f"{path}#{topic}@{t}"))
            elif topic.endswith(prof.info_suffix):
                infos.setdefault(topic[: -len(prof.info_suffix)].strip("/"), msg)
            elif topic == prof.boxes_topic:
                if msgtype not in (DETECTIONS, MARKERS):
                    raise HipadInputError(f"boxes topic has type {msgtype}, expected {DETECTIONS} or {MARKERS}",
                                          file=str(path), field=topic)
                boxes.append((_stamp(msg.header) if msgtype == DETECTIONS else
                              (_stamp(msg.markers[0].header) if len(msg.markers) else t), msgtype, msg))
            elif prof.ego_source == "odometry" and topic == prof.ego_topic:
                p, q = msg.pose.pose.position, msg.pose.pose.orientation
                ego.append((_stamp(msg.header), (p.x, p.y, p.z, q.w, q.x, q.y, q.z)))
            if topic in ("/tf", "/tf_static") and msgtype == "tf2_msgs/msg/TFMessage":
                for tf in msg.transforms:
                    tr, r = tf.transform.translation, tf.transform.rotation
                    parent, child = tf.header.frame_id.strip("/"), tf.child_frame_id.strip("/")
                    if prof.ego_source == "tf" and (parent, child) == (prof.world_frame, prof.ego_frame):
                        ego.append((_stamp(tf.header), (tr.x, tr.y, tr.z, r.w, r.x, r.y, r.z)))
                    elif parent == prof.ego_frame:
                        calib[child] = matrix_from_pose(np.array([tr.x, tr.y, tr.z]), np.array([r.w, r.x, r.y, r.z]))
    except HipadInputError:
        raise
    except Exception as e:  # rosbags raises its own error types for every kind of damage
        raise HipadInputError(f"unreadable log ({type(e).__name__}: {e})", file=str(path)) from e
    source = prof.ego_topic if prof.ego_source == "odometry" else f"/tf {prof.world_frame}->{prof.ego_frame}"
    if not ego:
        raise HipadInputError("missing topic (no ego poses)", file=str(path), field=source)
    if not boxes:
        raise HipadInputError("missing topic (no box messages)", file=str(path), field=prof.boxes_topic)
    ego.sort(key=lambda e: e[0])
    t_ns = np.array([e[0] for e in ego], np.int64)
    if (np.diff(t_ns) <= 0).any():
        i = int(np.argmax(np.diff(t_ns) <= 0)) + 1
        raise HipadInputError("ego poses are not strictly increasing in time", file=str(path), record=str(t_ns[i]),
                              field=source)
    pose = np.array([e[1] for e in ego], np.float64)
    pos, quat = np.ascontiguousarray(pose[:, :3]), quat_normalize(pose[:, 3:])
    kf_t = np.array([b[0] for b in boxes], np.int64)  # in log order: a stamp going back is an error
    if (np.diff(kf_t) <= 0).any():
        i = int(np.argmax(np.diff(kf_t) <= 0)) + 1
        raise HipadInputError("box messages are not strictly increasing in time", file=str(path),
                              record=str(kf_t[i]), field=prof.boxes_topic)
    kf_pos, kf_q = poses_at(t_ns, pos, quat, kf_t)
    keyframes = Keyframes(kf_t, strings([f"{path.name}@{t}" for t in kf_t.tolist()]), kf_pos, kf_q)
    agents = _agents(boxes, prof, kf_t, kf_pos, kf_q, path)
    names = sorted(infos)
    k = np.array([np.asarray(infos[n].k if hasattr(infos[n], "k") else infos[n].K, np.float64)  # ROS 2 / ROS 1
                  for n in names]).reshape(len(names), 3, 3)
    ego_from_cam = np.array([calib.get(infos[n].header.frame_id.strip("/"), np.eye(4)) for n in names])
    size = np.array([[infos[n].width, infos[n].height] for n in names], np.int32)
    rig = camera_rig(names, k, ego_from_cam.reshape(len(names), 4, 4), size.reshape(len(names), 2), images, kf_t,
                     t_ns, pos, quat)
    prov = Provenance("ros", prof.name, path.name, "", __version__, attributes={"file": str(path)})
    clip = Clip(u.clip_id, prov, keyframes, ego_track(t_ns, pos, quat, "ego"), agents, MapElements.empty(), rig, None)
    return plan_image_extraction(clip, u.extract_images, "ros") if u.extract_images else clip


def _category(label: str, prof: RosProfile) -> str:
    if label in prof.categories:
        return prof.categories[label]
    if label in UNIFIED_CATEGORIES:
        return label
    return NUSCENES_TO_UNIFIED.get(label, IGNORE)


def _detection_track(d: Any) -> str:
    """``id`` (vision_msgs >= 3) or ``tracking_id`` (ROS 1, vision_msgs 2); '' when the detection has none."""
    for name in ("id", "tracking_id"):
        value = getattr(d, name, None)
        if value is not None and str(value) != "":
            return str(value)
    return ""


def _detection_label(d: Any) -> str:
    """The label of the highest-scoring hypothesis (the first of equal ones, NaN lowest); '' without any."""
    found: list[tuple[float, str]] = []
    for hyp in d.results:
        src = getattr(hyp, "hypothesis", None) or hyp  # vision_msgs >= 3: hypothesis.class_id; else hyp.id
        score = float(getattr(src, "score", 0.0))
        found.append((score if score == score else -np.inf, str(getattr(src, "class_id", getattr(src, "id", "")))))
    if not found:
        return ""
    return found[max(range(len(found)), key=lambda i: (found[i][0], -i))][1]


def _agents(boxes: list[tuple[int, str, Any]], prof: RosProfile, kf_t: np.ndarray, kf_pos: np.ndarray,
            kf_q: np.ndarray, path: Path) -> Agents:
    frame: list[int] = []
    track: list[str] = []
    label: list[str] = []
    nums: list[tuple[float, ...]] = []
    in_ego: list[bool] = []
    for fi, (_, msgtype, msg) in enumerate(boxes):
        if msgtype == DETECTIONS:
            ego_frame = msg.header.frame_id.strip("/") == prof.ego_frame
            for k, d in enumerate(msg.detections):
                c, q, s = d.bbox.center.position, d.bbox.center.orientation, d.bbox.size
                frame.append(fi)
                track.append(_detection_track(d) or f"untracked/{fi}/{k}")
                label.append(_detection_label(d))
                nums.append((c.x, c.y, c.z, s.x, s.y, s.z, q.w, q.x, q.y, q.z))
                in_ego.append(ego_frame)
        else:
            for mk in msg.markers:
                if mk.type != 1 or mk.action != 0:  # CUBE, ADD
                    continue
                c, q, s = mk.pose.position, mk.pose.orientation, mk.scale
                frame.append(fi)
                track.append(f"{mk.ns}/{mk.id}")
                label.append(str(mk.ns))
                nums.append((c.x, c.y, c.z, s.x, s.y, s.z, q.w, q.x, q.y, q.z))
                in_ego.append(mk.header.frame_id.strip("/") == prof.ego_frame)
    m = len(frame)
    if m == 0:
        return Agents.empty()
    f = np.array(frame, np.int32)
    arr = np.array(nums, np.float64)
    center, quat = arr[:, :3].copy(), quat_normalize(arr[:, 6:])
    ego_rows = np.array(in_ego)
    if ego_rows.any():  # ego frame -> world with the ego pose at the message stamp
        center[ego_rows] = kf_pos[f[ego_rows]] + quat_rotate(kf_q[f[ego_rows]], center[ego_rows])
        quat[ego_rows] = quat_normalize(quat_multiply(kf_q[f[ego_rows]], quat[ego_rows]))
    tracks = strings(track)
    order = np.lexsort((tracks, f))  # rows sorted by message, then track id: a repeat sits next to its twin
    twice = np.flatnonzero((f[order][1:] == f[order][:-1]) & (tracks[order][1:] == tracks[order][:-1]))
    if len(twice):
        r = order[twice[0]]
        raise HipadInputError(f"track id {tracks[r]} twice in one message", file=str(path), record=str(kf_t[f[r]]),
                              field=prof.boxes_topic)
    vel = track_velocities(tracks, f, center, (kf_t - kf_t[0]) * 1e-9)
    return Agents(f, tracks, strings([""] * m), strings([_category(x, prof) for x in label]), strings(label),
                  center, np.ascontiguousarray(arr[:, 3:6]), yaw_from_quat(quat), quat, vel,
                  np.full(m, -1, np.int32), np.full(m, -1, np.int32), strings([""] * m), strings([""] * m))
