"""Write a clip as a ROS 2 or ROS 1 log (rosbags): the inputs of ``convert mcap --profile ros2|ros1``.

Ego on ``/odom`` (nav_msgs/Odometry) or ``/tf``; boxes on ``/detections`` as vision_msgs/Detection3DArray (ROS 2:
vision_msgs 4, string class ids; ROS 1: noetic, integer class ids from :data:`ROS1_LABELS` and ``tracking_id``)
or visualization_msgs/MarkerArray, in the map or the base_link frame; cameras ``/<CAM>/camera_info`` and
``/<CAM>/image/compressed`` with base_link -> camera on ``/tf_static``.
"""

from __future__ import annotations

import shutil
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from hipad_data.categories import NUSCENES_TO_UNIFIED
from hipad_data.clip import Clip
from hipad_data.geometry import invert_rigid, matrix_from_pose, pose_from_matrix

DETECTIONS = "vision_msgs/msg/Detection3DArray"
MARKERS = "visualization_msgs/msg/MarkerArray"
# The message definitions the writer needs beyond rosbags' built-in stores, from the vision_msgs packages (ROS 2
# Humble: vision_msgs 4.x, string class ids, ``id`` on the detection; ROS 1 Noetic: vision_msgs 0.0.x, integer
# class ids, ``is_tracking`` / ``tracking_id``) and tf2_msgs (absent from rosbags' ROS 1 store). Written here, not
# imported from the converter, so that the ROS tests do not compare the converter's definitions with themselves.
_ROS2_TYPES = {
    "vision_msgs/msg/ObjectHypothesis": "string class_id\nfloat64 score\n",
    "vision_msgs/msg/ObjectHypothesisWithPose": "vision_msgs/ObjectHypothesis hypothesis\n"
                                                "geometry_msgs/PoseWithCovariance pose\n",
    "vision_msgs/msg/BoundingBox3D": "geometry_msgs/Pose center\ngeometry_msgs/Vector3 size\n",
    "vision_msgs/msg/Detection3D": "std_msgs/Header header\nvision_msgs/ObjectHypothesisWithPose[] results\n"
                                   "vision_msgs/BoundingBox3D bbox\nstring id\n",
    "vision_msgs/msg/Detection3DArray": "std_msgs/Header header\nvision_msgs/Detection3D[] detections\n",
}
_ROS1_TYPES = {
    "tf2_msgs/msg/TFMessage": "geometry_msgs/TransformStamped[] transforms\n",
    "vision_msgs/msg/ObjectHypothesisWithPose": "int64 id\nfloat64 score\ngeometry_msgs/PoseWithCovariance pose\n",
    "vision_msgs/msg/BoundingBox3D": "geometry_msgs/Pose center\ngeometry_msgs/Vector3 size\n",
    "vision_msgs/msg/Detection3D": "std_msgs/Header header\nvision_msgs/ObjectHypothesisWithPose[] results\n"
                                   "vision_msgs/BoundingBox3D bbox\nsensor_msgs/PointCloud2 source_cloud\n"
                                   "bool is_tracking\nstring tracking_id\n",
    "vision_msgs/msg/Detection3DArray": "std_msgs/Header header\nvision_msgs/Detection3D[] detections\n",
}


def typestore(ros1: bool) -> Any:
    """rosbags' ROS 1 Noetic or ROS 2 Humble store, with the message types above registered."""
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    store = get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)
    for name, text in (_ROS1_TYPES if ros1 else _ROS2_TYPES).items():
        if name not in store.types:
            store.register(get_types_from_msg(text, name))
    return store


# ROS 1 vision_msgs class ids are integers: 1, 2, ... for the nuScenes categories in sorted order.
ROS1_LABELS = {name: i + 1 for i, name in enumerate(sorted(NUSCENES_TO_UNIFIED))}


def ros1_labels_profile(ego_source: str = "odometry") -> str:
    """A TOML profile (the ros1 defaults plus ``[categories]``) that maps :data:`ROS1_LABELS` to categories."""
    lines = ["# hipad-data convert mcap --profile this.toml: the ros1 profile, with the integer class ids of",
             "# the synthetic ROS 1 Detection3DArray messages mapped to categories.",
             *_ego_lines(ego_source), "[categories]"]
    lines += [f'"{code}" = "{NUSCENES_TO_UNIFIED[name]}"  # {name}' for name, code in ROS1_LABELS.items()]
    return "\n".join(lines) + "\n"


def _ego_lines(ego_source: str) -> list[str]:
    lines = ["[ego]", f'source = "{ego_source}"']
    if ego_source == "tf":  # the transform write_ros_log puts on /tf
        lines += ['world_frame = "map"', 'ego_frame = "base_link"']
    return lines


def matching_profile(flavour: str, ego: str, boxes: str) -> tuple[str, str] | None:
    """(file name, TOML text) of the profile that ``convert mcap`` needs for logs written with these options, or
    None when the built-in ``--profile ros2|ros1`` reads them as they are (ego on /odom, string labels)."""
    if flavour == "ros1" and boxes == "detections":  # integer class ids need a [categories] table
        return "ros1_labels.toml", ros1_labels_profile(ego)
    if ego == "tf":  # the built-in profiles read the ego from /odom
        lines = [f"# hipad-data convert mcap --profile this.toml: the {flavour} profile, with the ego poses taken",
                 "# from the /tf transforms map -> base_link (the logs have no /odom).", *_ego_lines("tf")]
        return f"{flavour}_tf.toml", "\n".join(lines) + "\n"
    return None


class _Msgs:
    def __init__(self, store: Any, ros1: bool) -> None:
        self.s, self.ros1 = store, ros1

    def __call__(self, name: str, **kw: Any) -> Any:
        return self.s.types[name](**kw)

    def header(self, ns: int, frame: str) -> Any:
        sec, nsec = divmod(int(ns), 1_000_000_000)
        stamp = self("builtin_interfaces/msg/Time", sec=sec, nanosec=nsec)
        if self.ros1:
            return self("std_msgs/msg/Header", seq=0, stamp=stamp, frame_id=frame)
        return self("std_msgs/msg/Header", stamp=stamp, frame_id=frame)

    def pose(self, t: np.ndarray, q: np.ndarray) -> Any:
        return self("geometry_msgs/msg/Pose", position=self("geometry_msgs/msg/Point", x=float(t[0]), y=float(t[1]),
                                                             z=float(t[2])),
                    orientation=self("geometry_msgs/msg/Quaternion", x=float(q[1]), y=float(q[2]), z=float(q[3]),
                                     w=float(q[0])))

    def vec(self, v: np.ndarray) -> Any:
        return self("geometry_msgs/msg/Vector3", x=float(v[0]), y=float(v[1]), z=float(v[2]))

    def tf(self, ns: int, parent: str, child: str, t: np.ndarray, q: np.ndarray) -> Any:
        tr = self("geometry_msgs/msg/Transform", translation=self.vec(t),
                  rotation=self("geometry_msgs/msg/Quaternion", x=float(q[1]), y=float(q[2]), z=float(q[3]),
                                w=float(q[0])))
        return self("tf2_msgs/msg/TFMessage", transforms=[self("geometry_msgs/msg/TransformStamped",
                                                               header=self.header(ns, parent), child_frame_id=child,
                                                               transform=tr)])


def write_ros_log(clip: Clip, out: str | Path, flavour: str = "ros2", storage: str = "mcap", boxes: str = "detections",
                  ego: str = "odometry", box_frame: str = "map", source_root: str | Path | None = None,
                  tracked: bool = True) -> Path:
    """Write ``clip``; returns the log path (rosbag2 directory, ``.mcap`` file when storage is ``bare-mcap``, or a
    ROS 1 ``.bag``). Detection ids are the clip's track ids ('' when not ``tracked``), marker ids the index of
    the track among the sorted track ids (marker namespace = source category); labels are the source categories
    (ROS 1 detections: their :data:`ROS1_LABELS` code)."""
    ros1 = flavour == "ros1"
    store = typestore(ros1)
    m = _Msgs(store, ros1)
    out = Path(out)
    records: list[tuple[str, str, int, Any]] = []
    e, k, a, rig = clip.ego, clip.keyframes, clip.agents, clip.cameras
    for i in range(len(e)):
        ns = int(e.timestamp_ns[i])
        if ego == "odometry":
            cov = np.zeros(36)
            msg = m("nav_msgs/msg/Odometry", header=m.header(ns, "map"), child_frame_id="base_link",
                    pose=m("geometry_msgs/msg/PoseWithCovariance", pose=m.pose(e.translation_m[i], e.rotation_wxyz[i]),
                           covariance=cov),
                    twist=m("geometry_msgs/msg/TwistWithCovariance", twist=m("geometry_msgs/msg/Twist",
                            linear=m.vec(np.zeros(3)), angular=m.vec(np.zeros(3))), covariance=cov))
            records.append(("/odom", "nav_msgs/msg/Odometry", ns, msg))
        else:
            records.append(("/tf", "tf2_msgs/msg/TFMessage", ns,
                            m.tf(ns, "map", "base_link", e.translation_m[i], e.rotation_wxyz[i])))
    marker_id = {t: j for j, t in enumerate(np.unique(a.track_id).tolist())}  # a stable integer per track
    ns0 = int(k.timestamp_ns[0])
    for c in range(rig.n_cameras):
        t, q = pose_from_matrix(rig.ego_from_camera[c])
        records.append(("/tf_static", "tf2_msgs/msg/TFMessage", ns0, m.tf(ns0, "base_link", str(rig.name[c]), t, q)))
    for i in range(len(k)):
        ns = int(k.timestamp_ns[i])
        sl = clip.agents_at(i)
        world_from_ego = matrix_from_pose(k.ego_translation_m[i], k.ego_rotation_wxyz[i])
        to_frame = invert_rigid(world_from_ego) if box_frame == "base_link" else np.eye(4)
        items = []
        for r in range(sl.start, sl.stop):
            t, q = pose_from_matrix(to_frame @ matrix_from_pose(a.center_m[r], a.rotation_wxyz[r]))
            if boxes == "detections":
                items.append(_detection(m, ns, box_frame, str(a.source_category[r]),
                                        str(a.track_id[r]) if tracked else "", t, q, a.size_m[r]))
            else:
                items.append(_marker(m, ns, box_frame, str(a.source_category[r]), marker_id[str(a.track_id[r])], t, q,
                                     a.size_m[r], ros1))
        if boxes == "detections":
            records.append(("/detections", DETECTIONS, ns, m(DETECTIONS, header=m.header(ns, box_frame),
                                                               detections=items)))
        else:
            records.append(("/detections", MARKERS, ns, m(MARKERS, markers=items)))
        for c in range(rig.n_cameras):
            name = str(rig.name[c])
            kk = rig.intrinsics[c]
            p = np.concatenate([kk, np.zeros((3, 1))], axis=1).reshape(-1)
            fields = dict(header=m.header(ns, name), height=int(rig.image_size[c, 1]), width=int(rig.image_size[c, 0]),
                          distortion_model="plumb_bob", binning_x=0, binning_y=0,
                          roi=m("sensor_msgs/msg/RegionOfInterest", x_offset=0, y_offset=0, height=0, width=0,
                                do_rectify=False))
            mats = {"D": np.zeros(5), "K": kk.reshape(-1), "R": np.eye(3).reshape(-1), "P": p}
            fields.update({key if ros1 else key.lower(): v for key, v in mats.items()})
            records.append((f"/{name}/camera_info", "sensor_msgs/msg/CameraInfo", ns, m("sensor_msgs/msg/CameraInfo",
                                                                                        **fields)))
            img = Path(source_root) / str(rig.image_path[i, c]) if source_root and rig.image_valid[i, c] else None
            if img is not None and img.is_file():
                t_img = int(rig.image_timestamp_ns[i, c])
                records.append((f"/{name}/image/compressed", "sensor_msgs/msg/CompressedImage", t_img,
                                m("sensor_msgs/msg/CompressedImage", header=m.header(t_img, name), format="jpeg",
                                  data=np.frombuffer(img.read_bytes(), np.uint8))))
    records.sort(key=lambda r: r[2])
    return _write(records, out, store, ros1, storage)


def _detection(m: _Msgs, ns: int, frame: str, label: str, track: str, t: np.ndarray, q: np.ndarray,
               size: np.ndarray) -> Any:
    pose = m("geometry_msgs/msg/PoseWithCovariance", pose=m.pose(t, q), covariance=np.zeros(36))
    bbox = m("vision_msgs/msg/BoundingBox3D", center=m.pose(t, q), size=m.vec(size))
    if m.ros1:  # noetic: an integer class id, a tracking id, the source cloud (empty here)
        hyps = [m("vision_msgs/msg/ObjectHypothesisWithPose", id=ROS1_LABELS[label], score=0.9, pose=pose),
                m("vision_msgs/msg/ObjectHypothesisWithPose", id=0, score=0.1, pose=pose)]  # a weaker second guess
        cloud = m("sensor_msgs/msg/PointCloud2", header=m.header(ns, frame), height=0, width=0, fields=[],
                  is_bigendian=False, point_step=0, row_step=0, data=np.zeros(0, np.uint8), is_dense=True)
        return m("vision_msgs/msg/Detection3D", header=m.header(ns, frame), results=hyps[::-1], bbox=bbox,
                 source_cloud=cloud, is_tracking=bool(track), tracking_id=track)
    hyp = m("vision_msgs/msg/ObjectHypothesisWithPose",
            hypothesis=m("vision_msgs/msg/ObjectHypothesis", class_id=label, score=1.0), pose=pose)
    return m("vision_msgs/msg/Detection3D", header=m.header(ns, frame), results=[hyp], bbox=bbox, id=track)


def _marker(m: _Msgs, ns: int, frame: str, label: str, idx: int, t: np.ndarray, q: np.ndarray, size: np.ndarray,
            ros1: bool) -> Any:
    kw: dict[str, Any] = dict(header=m.header(ns, frame), ns=label, id=idx, type=1, action=0, pose=m.pose(t, q),
                              scale=m.vec(size), color=m("std_msgs/msg/ColorRGBA", r=1.0, g=0.5, b=0.0, a=0.5),
                              lifetime=m("builtin_interfaces/msg/Duration", sec=0, nanosec=0), frame_locked=False,
                              points=[], colors=[], text="", mesh_resource="", mesh_use_embedded_materials=False)
    if not ros1:
        kw.update(texture_resource="", texture=m("sensor_msgs/msg/CompressedImage", header=m.header(0, ""),
                                                 format="", data=np.zeros(0, np.uint8)), uv_coordinates=[],
                  mesh_file=m("visualization_msgs/msg/MeshFile", filename="", data=np.zeros(0, np.uint8)))
    return m(MARKERS.replace("Array", ""), **kw)


def _write(records: list[tuple[str, str, int, Any]], out: Path, store: Any, ros1: bool, storage: str) -> Path:
    if ros1:
        from rosbags.rosbag1 import Writer as Writer1

        path = out.with_suffix(".bag")
        path.unlink(missing_ok=True)
        with Writer1(path) as w1:
            conns: dict[str, Any] = {}
            for topic, msgtype, t, msg in records:
                if topic not in conns:
                    conns[topic] = w1.add_connection(topic, msgtype, typestore=store)
                w1.write(conns[topic], t, store.serialize_ros1(msg, msgtype))
        return path
    from rosbags.rosbag2 import StoragePlugin, Writer

    bare = storage == "bare-mcap"
    target = Path(tempfile.mkdtemp()) / out.name if bare else out
    if target.exists():
        shutil.rmtree(target)
    plugin = StoragePlugin.SQLITE3 if storage == "sqlite3" else StoragePlugin.MCAP
    with Writer(target, version=9, storage_plugin=plugin) as w2:
        conns2: dict[str, Any] = {}
        for topic, msgtype, t, msg in records:
            if topic not in conns2:
                conns2[topic] = w2.add_connection(topic, msgtype, typestore=store)
            w2.write(conns2[topic], t, store.serialize_cdr(msg, msgtype))
    if not bare:
        return target
    (mcap_file,) = target.glob("*.mcap")
    dest = out.with_suffix(".mcap")
    shutil.move(str(mcap_file), dest)
    shutil.rmtree(target.parent)
    return dest
