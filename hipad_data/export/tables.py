"""``hipad-data export``: flat parquet tables of a cache, in the world frame (metres, radians, nanoseconds).

Every table has an explicit Arrow schema (:data:`SCHEMAS`), so a cache with no rows for a table (no agents, no
map) still exports a file with the same columns and types as a full one.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from hipad_data._atomic import atomic_paths
from hipad_data.cache.store import ClipStore
from hipad_data.clip import Clip
from hipad_data.geometry import yaw_from_quat

Columns = dict[str, "pa.Array | np.ndarray"]


def _fields(kind: pa.DataType, *names: str) -> list[pa.Field]:
    return [pa.field(n, kind) for n in names]


_STR, _F64, _I32, _I64 = pa.string(), pa.float64(), pa.int32(), pa.int64()
_EGO_POSE = ("ego_x_m", "ego_y_m", "ego_z_m", "ego_qw", "ego_qx", "ego_qy", "ego_qz")

#: One row per keyframe: the ego pose (world_from_ego, metres; quaternion w, x, y, z) and its yaw (radians).
FRAMES_SCHEMA = pa.schema([pa.field("clip_id", _STR), pa.field("frame_index", _I32), pa.field("timestamp_ns", _I64),
                           pa.field("token", _STR), *_fields(_F64, *_EGO_POSE, "ego_yaw_rad")])
#: One row per ego pose of the full-rate track: pose, yaw, world-frame velocity (m/s) and planar speed.
EGO_SCHEMA = pa.schema([pa.field("clip_id", _STR), pa.field("timestamp_ns", _I64),
                        *_fields(_F64, "x_m", "y_m", "z_m", "qw", "qx", "qy", "qz", "yaw_rad", "vx_mps", "vy_mps",
                                 "speed_mps"), pa.field("token", _STR)])
#: One row per box per keyframe: centre (world, metres), full sizes, yaw and quaternion, world velocity.
AGENTS_SCHEMA = pa.schema([pa.field("clip_id", _STR), pa.field("frame_index", _I32),
                           *_fields(_STR, "token", "track_id", "category", "source_category"),
                           *_fields(_F64, "x_m", "y_m", "z_m", "length_m", "width_m", "height_m", "yaw_rad", "qw",
                                    "qx", "qy", "qz", "vx_mps", "vy_mps"),
                           *_fields(_I32, "num_lidar_pts", "num_radar_pts"),
                           *_fields(_STR, "attribute", "visibility", "box_token")])
#: One row per valid image: pinhole intrinsics (pixels; ``intrinsics`` row-major 3 x 3), ``ego_from_camera``
#: (row-major 4 x 4, metres), image size (pixels) and the ego pose at the image's time (world, metres).
CAMERAS_SCHEMA = pa.schema([pa.field("clip_id", _STR), pa.field("frame_index", _I32), pa.field("camera", _STR),
                            pa.field("image_path", _STR), pa.field("timestamp_ns", _I64),
                            *_fields(_F64, "fx", "fy", "cx", "cy"),
                            pa.field("intrinsics", pa.list_(_F64, 9)), pa.field("ego_from_camera", pa.list_(_F64, 16)),
                            *_fields(_I32, "width_px", "height_px"), *_fields(_F64, *_EGO_POSE)])
#: One row per map element: its polyline or polygon ring as (x, y, z) world points in metres.
MAP_SCHEMA = pa.schema([*_fields(_STR, "clip_id", "element_id", "kind"),
                        pa.field("points", pa.list_(pa.list_(_F64, 3))), pa.field("subtype", _STR),
                        pa.field("is_polygon", pa.bool_())])

def _ids(clip: Clip, n: int) -> pa.Array:
    return pa.array(np.full(n, clip.clip_id), pa.string())


def frames_table(clip: Clip) -> Columns:
    """The columns of :data:`FRAMES_SCHEMA` for one clip (K rows: one per keyframe)."""
    k = clip.keyframes
    t, q = k.ego_translation_m, k.ego_rotation_wxyz
    return {"clip_id": _ids(clip, len(k)), "frame_index": np.arange(len(k), dtype=np.int32),
            "timestamp_ns": k.timestamp_ns, "token": pa.array(k.token, pa.string()),
            "ego_x_m": t[:, 0], "ego_y_m": t[:, 1], "ego_z_m": t[:, 2], "ego_qw": q[:, 0], "ego_qx": q[:, 1],
            "ego_qy": q[:, 2], "ego_qz": q[:, 3], "ego_yaw_rad": yaw_from_quat(q)}


def ego_table(clip: Clip) -> Columns:
    """The columns of :data:`EGO_SCHEMA` for one clip (T rows: one per ego pose)."""
    e = clip.ego
    t, q, v = e.translation_m, e.rotation_wxyz, e.velocity_mps
    return {"clip_id": _ids(clip, len(e)), "timestamp_ns": e.timestamp_ns, "x_m": t[:, 0], "y_m": t[:, 1],
            "z_m": t[:, 2], "qw": q[:, 0], "qx": q[:, 1], "qy": q[:, 2], "qz": q[:, 3],
            "yaw_rad": yaw_from_quat(q), "vx_mps": v[:, 0], "vy_mps": v[:, 1],
            "speed_mps": np.hypot(v[:, 0], v[:, 1]), "token": pa.array(e.token, pa.string())}


def agents_table(clip: Clip) -> Columns:
    """The columns of :data:`AGENTS_SCHEMA` for one clip (M rows: one per box)."""
    a = clip.agents
    c, s, q, v = a.center_m, a.size_m, a.rotation_wxyz, a.velocity_mps
    return {"clip_id": _ids(clip, len(a)), "frame_index": a.frame_index,
            "token": pa.array(clip.keyframes.token[a.frame_index], pa.string()),
            "track_id": pa.array(a.track_id, pa.string()), "category": pa.array(a.category, pa.string()),
            "source_category": pa.array(a.source_category, pa.string()),
            "x_m": c[:, 0], "y_m": c[:, 1], "z_m": c[:, 2], "length_m": s[:, 0], "width_m": s[:, 1],
            "height_m": s[:, 2], "yaw_rad": a.yaw_rad, "qw": q[:, 0], "qx": q[:, 1], "qy": q[:, 2],
            "qz": q[:, 3], "vx_mps": v[:, 0], "vy_mps": v[:, 1], "num_lidar_pts": a.num_lidar_pts,
            "num_radar_pts": a.num_radar_pts, "attribute": pa.array(a.attribute, pa.string()),
            "visibility": pa.array(a.visibility, pa.string()), "box_token": pa.array(a.token, pa.string())}


def cameras_table(clip: Clip) -> Columns:
    """The columns of :data:`CAMERAS_SCHEMA` for one clip (one row per valid (keyframe, camera) image)."""
    r = clip.cameras
    fi, ci = np.nonzero(r.image_valid)
    k = r.intrinsics[ci]
    t, q = r.image_ego_translation_m[fi, ci], r.image_ego_rotation_wxyz[fi, ci]
    return {"clip_id": _ids(clip, len(fi)), "frame_index": fi.astype(np.int32),
            "camera": pa.array(r.name[ci], pa.string()), "image_path": pa.array(r.image_path[fi, ci], pa.string()),
            "timestamp_ns": r.image_timestamp_ns[fi, ci], "fx": k[:, 0, 0], "fy": k[:, 1, 1], "cx": k[:, 0, 2],
            "cy": k[:, 1, 2],
            "intrinsics": pa.FixedSizeListArray.from_arrays(pa.array(k.reshape(-1)), 9),
            "ego_from_camera": pa.FixedSizeListArray.from_arrays(pa.array(r.ego_from_camera[ci].reshape(-1)), 16),
            "width_px": r.image_size[ci, 0], "height_px": r.image_size[ci, 1],
            "ego_x_m": t[:, 0], "ego_y_m": t[:, 1], "ego_z_m": t[:, 2], "ego_qw": q[:, 0], "ego_qx": q[:, 1],
            "ego_qy": q[:, 2], "ego_qz": q[:, 3]}


def map_table(clip: Clip) -> Columns:
    """The columns of :data:`MAP_SCHEMA` for one clip (one row per map element)."""
    m = clip.map
    points = pa.FixedSizeListArray.from_arrays(pa.array(m.points_m.reshape(-1)), 3)
    return {"clip_id": _ids(clip, len(m)), "element_id": pa.array(m.element_id, pa.string()),
            "kind": pa.array(m.kind, pa.string()),
            "points": pa.ListArray.from_arrays(pa.array(m.point_offsets.astype(np.int32)), points),
            "subtype": pa.array(m.subtype, pa.string()), "is_polygon": m.is_polygon}


#: ``--table`` name -> the function building that table's columns for one clip.
TABLES: dict[str, Callable[[Clip], Columns]] = {
    "frames": frames_table, "ego": ego_table, "agents": agents_table, "cameras": cameras_table, "map": map_table,
}
#: ``--table`` name -> its Arrow schema (the same for every source and for an empty cache).
SCHEMAS: dict[str, pa.Schema] = {
    "frames": FRAMES_SCHEMA, "ego": EGO_SCHEMA, "agents": AGENTS_SCHEMA, "cameras": CAMERAS_SCHEMA, "map": MAP_SCHEMA,
}


def clip_table(clip: Clip, table: str) -> pa.Table:
    """Table ``table`` (a key of :data:`TABLES`) of one clip, with the schema :data:`SCHEMAS` gives it."""
    return pa.table(TABLES[table](clip), schema=SCHEMAS[table])


def export_table(store: ClipStore, table: str, out: str | Path, clip_ids: list[str] | None = None) -> int:
    """Write table ``table`` of every clip (or of ``clip_ids``, in that order) to ``out`` as one parquet file,
    atomically; return the number of rows. A cache without rows for the table still gets a file with the table's
    schema."""
    if table not in TABLES:
        raise ValueError(f"unknown table {table!r}; choose from {', '.join(TABLES)}")
    n = 0
    with atomic_paths([Path(out)]) as (tmp,):
        writer = pq.ParquetWriter(tmp, SCHEMAS[table])
        try:
            for clip_id in clip_ids if clip_ids is not None else store.clip_ids():
                t = clip_table(store.read(clip_id), table)
                writer.write_table(t)
                n += t.num_rows
        finally:
            writer.close()
    return n
