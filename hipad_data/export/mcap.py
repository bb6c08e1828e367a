"""``hipad-data export-mcap``: one MCAP per clip in the layout of foxglove's nuScenes converter.

Topics (foxglove protobuf schemas): ``/tf`` (FrameTransform map -> base_link at every ego pose, base_link ->
each camera), ``/markers/annotations`` (SceneUpdate at each keyframe: one cube per box in frame ``map``, size
(l, w, h), metadata ``category`` / ``unified_category`` / ``token`` (the box token)), ``/<CAMERA>/camera_info``
(CameraCalibration) and ``/<CAMERA>/image_rect_compressed`` (CompressedImage, when the image file exists),
``/map`` lines (SceneUpdate of map polylines), and line primitives for ground-truth and predicted waypoints on
``/plan/gt/<granularity>`` and ``/plan/pred/<granularity>`` (frame base_link). Entity ids are the full track ids
(the original converter truncates them to 4 hex characters, which collides; the reader handles both).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from hipad_data._atomic import atomic_open
from hipad_data.cache.store import ClipStore
from hipad_data.clip import Clip
from hipad_data.errors import HipadInputError
from hipad_data.geometry import pose_from_matrix

ANNOTATIONS = "/markers/annotations"


def _pb() -> Any:
    try:
        from foxglove_schemas_protobuf import (
            CameraCalibration_pb2,
            Color_pb2,
            CompressedImage_pb2,
            CubePrimitive_pb2,
            FrameTransform_pb2,
            KeyValuePair_pb2,
            LinePrimitive_pb2,
            Point3_pb2,
            Pose_pb2,
            Quaternion_pb2,
            SceneEntity_pb2,
            SceneUpdate_pb2,
            Vector3_pb2,
        )
    except ImportError as e:  # pragma: no cover - depends on the environment
        raise HipadInputError("MCAP support needs the [mcap] extra: pip install 'hipad-data[mcap]'") from e
    return {"cal": CameraCalibration_pb2, "color": Color_pb2, "img": CompressedImage_pb2, "cube": CubePrimitive_pb2,
            "tf": FrameTransform_pb2, "kv": KeyValuePair_pb2, "line": LinePrimitive_pb2, "p3": Point3_pb2,
            "pose": Pose_pb2, "q": Quaternion_pb2, "ent": SceneEntity_pb2, "upd": SceneUpdate_pb2, "v3": Vector3_pb2}


def _stamp(pb: Any, ns: int) -> Any:
    from google.protobuf.timestamp_pb2 import Timestamp

    t = Timestamp()
    t.FromNanoseconds(int(ns))
    return t


def _tf(pb: Any, ns: int, parent: str, child: str, t: np.ndarray, q: np.ndarray) -> Any:
    return pb["tf"].FrameTransform(timestamp=_stamp(pb, ns), parent_frame_id=parent, child_frame_id=child,
                                   translation=pb["v3"].Vector3(x=float(t[0]), y=float(t[1]), z=float(t[2])),
                                   rotation=pb["q"].Quaternion(x=float(q[1]), y=float(q[2]), z=float(q[3]),
                                                               w=float(q[0])))


def _lines(pb: Any, ns: int, frame: str, eid: str, polylines: list[np.ndarray], rgba: tuple[float, ...]) -> Any:
    color = pb["color"].Color(r=rgba[0], g=rgba[1], b=rgba[2], a=rgba[3])
    prims = [pb["line"].LinePrimitive(type=0, thickness=0.2, points=[pb["p3"].Point3(x=float(p[0]), y=float(p[1]),
                                                                                  z=float(p[2]) if len(p) > 2 else 0.0)
                                                                    for p in pl], color=color)
             for pl in polylines if len(pl) > 1]
    return pb["ent"].SceneEntity(timestamp=_stamp(pb, ns), frame_id=frame, id=eid, lines=prims)


def write_clip_mcap(clip: Clip, path: Path, source_root: Path | None = None,
                    plans: dict[str, dict[str, np.ndarray]] | None = None, id_chars: int | None = None,
                    uppercase: bool = False) -> None:
    """One clip to ``path`` (atomically): poses and boxes in the world frame ``map`` (metres), waypoints in
    ``base_link`` (the ego frame, x forward, y left). ``plans``: {"gt/<name>" or "pred/<name>": {keyframe token:
    (n, 2) ego-frame waypoints, metres}}.

    ``id_chars`` truncates entity ids as foxglove's converter does (4), ``uppercase`` writes the older topic style
    (``/CAM_FRONT/...``, ``/MARKERS/ANNOTATIONS``); both exist to produce the real files' variants."""
    from mcap_protobuf.writer import Writer

    pb = _pb()
    with atomic_open(path) as f:
        w = Writer(f)
        e, k, a, rig = clip.ego, clip.keyframes, clip.agents, clip.cameras
        for i in range(len(e)):
            w.write_message("/tf", _tf(pb, int(e.timestamp_ns[i]), "map", "base_link", e.translation_m[i],
                                       e.rotation_wxyz[i]),
                            log_time=int(e.timestamp_ns[i]), publish_time=int(e.timestamp_ns[i]))
        for c in range(rig.n_cameras):
            t, q = pose_from_matrix(rig.ego_from_camera[c])
            ns0 = int(k.timestamp_ns[0])
            w.write_message("/tf", _tf(pb, ns0, "base_link", str(rig.name[c]), t, q), log_time=ns0,
                            publish_time=ns0)
        for i in range(len(k)):
            ns = int(k.timestamp_ns[i])
            sl = clip.agents_at(i)
            ents = []
            for r in range(sl.start, sl.stop):
                q = a.rotation_wxyz[r]
                cube = pb["cube"].CubePrimitive(
                    pose=pb["pose"].Pose(position=pb["v3"].Vector3(x=float(a.center_m[r, 0]),
                                                                   y=float(a.center_m[r, 1]),
                                                                   z=float(a.center_m[r, 2])),
                                         orientation=pb["q"].Quaternion(x=float(q[1]), y=float(q[2]),
                                                                        z=float(q[3]), w=float(q[0]))),
                    size=pb["v3"].Vector3(x=float(a.size_m[r, 0]), y=float(a.size_m[r, 1]),
                                          z=float(a.size_m[r, 2])),
                    color=pb["color"].Color(r=1.0, g=0.5, b=0.0, a=0.5))
                meta = [pb["kv"].KeyValuePair(key="category", value=str(a.source_category[r])),
                        pb["kv"].KeyValuePair(key="unified_category", value=str(a.category[r])),
                        pb["kv"].KeyValuePair(key="token", value=str(a.token[r]))]
                eid = str(a.track_id[r])[:id_chars] if id_chars else str(a.track_id[r])
                ents.append(pb["ent"].SceneEntity(timestamp=_stamp(pb, ns), frame_id="map", id=eid,
                                                  metadata=meta, cubes=[cube]))
            w.write_message(ANNOTATIONS.upper() if uppercase else ANNOTATIONS, pb["upd"].SceneUpdate(entities=ents),
                            log_time=ns, publish_time=ns)
            for c in range(rig.n_cameras):
                name = str(rig.name[c])
                kk = rig.intrinsics[c]
                p = np.concatenate([kk, np.zeros((3, 1))], axis=1)
                w.write_message(f"/{name}/{'CAMERA_INFO' if uppercase else 'camera_info'}",
                                pb["cal"].CameraCalibration(
                    timestamp=_stamp(pb, ns), frame_id=name, width=int(rig.image_size[c, 0]),
                    height=int(rig.image_size[c, 1]), distortion_model="plumb_bob", K=kk.reshape(-1).tolist(),
                    R=np.eye(3).reshape(-1).tolist(), P=p.reshape(-1).tolist()), log_time=ns, publish_time=ns)
                img = (source_root / str(rig.image_path[i, c])) if source_root and rig.image_valid[i, c] else None
                if img is not None and img.is_file():
                    t_img = int(rig.image_timestamp_ns[i, c])
                    w.write_message(f"/{name}/image_rect_compressed", pb["img"].CompressedImage(
                        timestamp=_stamp(pb, t_img), frame_id=name, data=img.read_bytes(), format="jpeg"),
                        log_time=t_img, publish_time=t_img)
            for key, by_token in (plans or {}).items():
                pts = by_token.get(str(k.token[i]))
                if pts is not None and len(pts):  # nothing to draw where every point is masked
                    xyz = np.concatenate([np.zeros((1, 2)), np.asarray(pts)[:, :2]])
                    ent = _lines(pb, ns, "base_link", key, [np.concatenate([xyz, np.zeros((len(xyz), 1))], 1)],
                                 (0.2, 1.0, 0.2, 1.0) if key.startswith("gt") else (1.0, 0.2, 0.2, 1.0))
                    w.write_message(f"/plan/{key}", pb["upd"].SceneUpdate(entities=[ent]), log_time=ns,
                                    publish_time=ns)
        if len(clip.map):
            ns0 = int(k.timestamp_ns[0])
            ent = _lines(pb, ns0, "map", "map", [clip.map.points(j) for j in range(len(clip.map))],
                         (0.8, 0.8, 0.8, 1.0))
            w.write_message("/map", pb["upd"].SceneUpdate(entities=[ent]), log_time=ns0, publish_time=ns0)
        w.finish()  # type: ignore[no-untyped-call]


def export_mcap(cache: str | Path, out_dir: str | Path, source_root: str | Path | None = None,
                plans: dict[str, dict[str, np.ndarray]] | None = None, id_chars: int | None = None,
                uppercase: bool = False) -> list[Path]:
    """Every clip of the cache at ``cache`` to ``out_dir/<clip_id>.mcap`` (see :func:`write_clip_mcap` for the
    topics and options); images are read from ``source_root`` (the converted dataset's root) when given.
    ``plans``: {"gt/<name>" or "pred/<name>": {keyframe token: (n, 2) waypoints, ego frame, metres}}.
    Returns the paths written, in the cache's clip order."""
    store = ClipStore(cache)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    written = []
    for clip_id in store.clip_ids():
        path = out / f"{clip_id}.mcap"
        write_clip_mcap(store.read(clip_id), path, Path(source_root) if source_root else None, plans, id_chars,
                        uppercase)
        written.append(path)
    return written
