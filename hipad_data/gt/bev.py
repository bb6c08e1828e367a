"""A bird's-eye view of one keyframe's ground truth, drawn with OpenCV: map, past path, waypoints, agents."""

from __future__ import annotations

from typing import Any

import numpy as np
import pyarrow.compute as pc
from numpy.typing import NDArray

from hipad_data.clip import Clip
from hipad_data.geometry import invert_rigid, matrix_from_pose, transform_points

RANGE_M = 40.0
PX_PER_M = 10
_COLORS = {"temporal_2hz": (40, 40, 230), "temporal_5hz": (0, 140, 255), "spatial_2m": (60, 200, 60),
           "spatial_5m": (220, 200, 0)}
_MAP = {"lane_divider": (150, 150, 150), "road_divider": (0, 200, 230), "road_boundary": (235, 235, 235),
        "ped_crossing": (180, 120, 200), "lane_centerline": (90, 90, 90)}


def _px(xy: NDArray[np.float64]) -> NDArray[np.int32]:
    """Ego frame (x forward = up, y left = left) to pixels."""
    size = int(2 * RANGE_M * PX_PER_M)
    u = size / 2 - xy[..., 1] * PX_PER_M
    v = size / 2 - xy[..., 0] * PX_PER_M
    return np.round(np.stack([u, v], axis=-1) * 4).astype(np.int32)  # 2 fractional bits


def render_bev(clip: Clip, frame_index: int, points: dict[str, NDArray[np.float64]],
               valid: dict[str, NDArray[np.bool_]], title: str = "") -> NDArray[np.uint8]:
    """One keyframe: ``points[name]`` (n, 2) ego-frame positions (not offsets) and their masks."""
    import cv2

    size = int(2 * RANGE_M * PX_PER_M)
    img = np.full((size, size, 3), 30, np.uint8)
    k = frame_index
    ego_from_world = invert_rigid(matrix_from_pose(clip.keyframes.ego_translation_m[k],
                                                   clip.keyframes.ego_rotation_wxyz[k]))
    m = clip.map
    for e in range(len(m)):
        pts = transform_points(ego_from_world, m.points(e))[:, :2]
        color = _MAP.get(str(m.kind[e]), (120, 120, 120))
        cv2.polylines(img, [_px(pts)], bool(m.is_polygon[e]), color, 1, cv2.LINE_AA, shift=2)
    t_kf = clip.keyframes.timestamp_ns[k]
    past = clip.ego.translation_m[clip.ego.timestamp_ns <= t_kf]
    if len(past) > 1:
        cv2.polylines(img, [_px(transform_points(ego_from_world, past)[:, :2])], False, (255, 120, 60), 2,
                      cv2.LINE_AA, shift=2)
    sl = clip.agents_at(k)
    a = clip.agents
    for r in range(sl.start, sl.stop):
        c = transform_points(ego_from_world, a.center_m[r][None])[0, :2]
        yaw = a.yaw_rad[r] + np.arctan2(ego_from_world[1, 0], ego_from_world[0, 0])  # world yaw - ego yaw
        length, width = a.size_m[r, 0], a.size_m[r, 1]
        dx = np.array([np.cos(yaw), np.sin(yaw)]) * length / 2
        dy = np.array([-np.sin(yaw), np.cos(yaw)]) * width / 2
        corners = np.array([c + dx + dy, c + dx - dy, c - dx - dy, c - dx + dy])
        color = (200, 200, 200) if a.category[r] == "ignore" else (80, 80, 255)
        cv2.polylines(img, [_px(corners)], True, color, 1, cv2.LINE_AA, shift=2)
    ego_box = np.array([[3.0, 0.925], [3.0, -0.925], [-1.08, -0.925], [-1.08, 0.925]])
    cv2.fillPoly(img, [_px(ego_box)], (255, 255, 255), cv2.LINE_AA, shift=2)
    for name, pts in points.items():
        color = _COLORS.get(name, (255, 0, 255))
        for p, ok in zip(pts, valid[name], strict=True):
            if ok:
                cv2.circle(img, tuple(int(v) for v in _px(p)), 4 * 4, color, -1, cv2.LINE_AA, shift=2)
    y = 22
    for name, color in [*_COLORS.items(), ("past path", (255, 120, 60))]:
        cv2.putText(img, name, (10, y), cv2.FONT_HERSHEY_SIMPLEX, 0.5, color, 1, cv2.LINE_AA)
        y += 20
    if title:
        cv2.putText(img, title, (10, size - 12), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (230, 230, 230), 1, cv2.LINE_AA)
    return img


def write_bev_pngs(clips: list[Clip], gt_table: Any, out_dir: Any) -> list[Any]:
    """One PNG per clip, at its middle keyframe, from a GT.parquet table of positions (not offsets)."""
    import cv2

    out_dir.mkdir(parents=True, exist_ok=True)
    names = [n for n in _COLORS if n in gt_table.column_names]
    written = []
    for clip in clips:
        rows = gt_table.filter(pc.equal(gt_table["clip_id"], clip.clip_id))
        if rows.num_rows == 0:
            continue
        k = rows.num_rows // 2
        row = rows.slice(k, 1).to_pylist()[0]
        points = {n: np.asarray(row[n], dtype=np.float64) for n in names}
        valid = {n: np.asarray(row[f"{n}_valid"], dtype=bool) for n in names}
        title = f"{clip.clip_id} frame {row['frame_index']}  style {row['style_label']}  {row['command']}"
        img = render_bev(clip, int(row["frame_index"]), points, valid, title)
        path = out_dir / f"{clip.clip_id}.png"
        cv2.imwrite(str(path), img)
        written.append(path)
    return written
