"""``hipad-data export``: flat parquet tables of a cache, in the world frame (metres, radians, nanoseconds)."""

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


def _ids(clip: Clip, n: int) -> pa.Array:
    return pa.array(np.full(n, clip.clip_id), pa.string())


def frames_table(clip: Clip) -> Columns:
    k = clip.keyframes
    t, q = k.ego_translation_m, k.ego_rotation_wxyz
    return {"clip_id": _ids(clip, len(k)), "frame_index": np.arange(len(k), dtype=np.int32),
            "timestamp_ns": k.timestamp_ns, "token": pa.array(k.token, pa.string()),
            "ego_x_m": t[:, 0], "ego_y_m": t[:, 1], "ego_z_m": t[:, 2], "ego_qw": q[:, 0], "ego_qx": q[:, 1],
            "ego_qy": q[:, 2], "ego_qz": q[:, 3], "ego_yaw_rad": yaw_from_quat(q)}


def ego_table(clip: Clip) -> Columns:
    e = clip.ego
    t, q, v = e.translation_m, e.rotation_wxyz, e.velocity_mps
    return {"clip_id": _ids(clip, len(e)), "timestamp_ns": e.timestamp_ns, "x_m": t[:, 0], "y_m": t[:, 1],
            "z_m": t[:, 2], "qw": q[:, 0], "qx": q[:, 1], "qy": q[:, 2], "qz": q[:, 3],
            "yaw_rad": yaw_from_quat(q), "vx_mps": v[:, 0], "vy_mps": v[:, 1],
            "speed_mps": np.hypot(v[:, 0], v[:, 1]), "token": pa.array(e.token, pa.string())}


def agents_table(clip: Clip) -> Columns:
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
    m = clip.map
    points = pa.FixedSizeListArray.from_arrays(pa.array(m.points_m.reshape(-1)), 3)
    return {"clip_id": _ids(clip, len(m)), "element_id": pa.array(m.element_id, pa.string()),
            "kind": pa.array(m.kind, pa.string()),
            "points": pa.ListArray.from_arrays(pa.array(m.point_offsets.astype(np.int32)), points),
            "subtype": pa.array(m.subtype, pa.string()), "is_polygon": m.is_polygon}


TABLES: dict[str, Callable[[Clip], Columns]] = {
    "frames": frames_table, "ego": ego_table, "agents": agents_table, "cameras": cameras_table, "map": map_table,
}


def export_table(store: ClipStore, table: str, out: str | Path, clip_ids: list[str] | None = None) -> int:
    """Write one flat table of every clip to ``out`` (parquet, atomically); return the number of rows."""
    if table not in TABLES:
        raise ValueError(f"unknown table {table!r}; choose from {', '.join(TABLES)}")
    build = TABLES[table]
    out = Path(out)
    writer: pq.ParquetWriter | None = None
    n = 0
    with atomic_paths([out]) as (tmp,):
        try:
            for clip_id in clip_ids if clip_ids is not None else store.clip_ids():
                t = pa.table(build(store.read(clip_id)))
                if writer is None:
                    writer = pq.ParquetWriter(tmp, t.schema)
                writer.write_table(t)
                n += t.num_rows
            if writer is None:  # an empty cache still gets a file with the right columns
                from hipad_data.testing.clips import make_clip

                schema = pa.table(build(make_clip(0, n_frames=1))).schema
                writer = pq.ParquetWriter(tmp, schema)
        finally:
            if writer is not None:
                writer.close()
    return n
