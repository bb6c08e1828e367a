"""Map-expansion JSON (v1.3) and map-mask PNGs for the synthetic nuScenes data.

Each scene gets a road along its ego path: two lanes in the driving direction (the ego's lane and one to its
left), one opposing lane, a lane divider, a road divider, walkways, a pedestrian crossing, road segments and the
lanes' arcline paths (so that lane centre lines can be discretised exactly as the devkit does).
"""

from __future__ import annotations

import itertools
import struct
import zlib
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import orjson

from hipad_data.testing.nuscenes.scenes import SceneSpec

LANE_W = 3.5
#: (lateral offset of the lane centre from the ego path, +1 forward / -1 opposing)
LANES = ((0.0, 1), (LANE_W, 1), (2 * LANE_W, -1))
ROAD = (-LANE_W / 2, 2.5 * LANE_W)
CHUNK_M = 40.0


def write_png(path: Path, width: int, height: int) -> None:
    """A grayscale 8-bit PNG (the map mask), drivable area white in its centre."""
    img = np.zeros((height, width), np.uint8)
    img[height // 4: 3 * height // 4, width // 4: 3 * width // 4] = 255
    raw = b"".join(b"\x00" + img[r].tobytes() for r in range(height))

    def chunk(kind: bytes, data: bytes) -> bytes:
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF)

    png = b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", width, height, 8, 0, 0, 0, 0))
    png += chunk(b"IDAT", zlib.compress(raw, 9)) + chunk(b"IEND", b"")
    path.write_bytes(png)


class _Layers:
    def __init__(self, tok: Callable[[], str]) -> None:
        self.tok = tok
        self.d: dict[str, Any] = {k: [] for k in (
            "polygon", "line", "node", "drivable_area", "road_segment", "road_block", "lane", "ped_crossing",
            "walkway", "stop_line", "carpark_area", "road_divider", "lane_divider", "traffic_light",
            "lane_connector")}
        self.d["arcline_path_3"] = {}
        self.d["connectivity"] = {}

    def nodes(self, xy: np.ndarray) -> list[str]:
        tokens = []
        for x, y in xy:
            t = self.tok()
            self.d["node"].append({"token": t, "x": float(x), "y": float(y)})
            tokens.append(t)
        return tokens

    def line(self, xy: np.ndarray) -> tuple[str, list[str]]:
        t = self.tok()
        nodes = self.nodes(xy)
        self.d["line"].append({"token": t, "node_tokens": nodes})
        return t, nodes

    def polygon(self, xy: np.ndarray) -> str:
        t = self.tok()
        self.d["polygon"].append({"token": t, "exterior_node_tokens": self.nodes(xy), "holes": []})
        return t


def _offset(spec: SceneSpec, s: np.ndarray, d: float) -> tuple[np.ndarray, np.ndarray]:
    xy, h = spec.motion.pose_at_s(s)
    return xy + d * np.stack([-np.sin(h), np.cos(h)], axis=-1), h


def _band(spec: SceneSpec, s0: float, s1: float, d0: float, d1: float) -> np.ndarray:
    s = np.linspace(s0, s1, max(2, int(np.ceil((s1 - s0) / 2.0)) + 1))
    right, _ = _offset(spec, s, d0)
    left, _ = _offset(spec, s, d1)
    return np.concatenate([right, left[::-1]])


def _piece_bounds(spec: SceneSpec) -> list[tuple[float, float, float]]:
    """(s_start, s_end, curvature) of the path pieces, with straight extensions on both sides."""
    out = [(-np.inf, 0.0, 0.0)]
    s = 0.0
    for p in spec.motion.pieces:
        out.append((s, s + p.length_m, p.curvature))
        s += p.length_m
    out.append((s, np.inf, 0.0))
    return out


def _arclines(spec: SceneSpec, s0: float, s1: float, d: float, direction: int) -> list[dict[str, Any]]:
    """Arcline paths of the lane centre at offset d over [s0, s1]: an offset arc has curvature k / (1 - k d)."""
    parts = []
    for a, b, k in _piece_bounds(spec):
        lo, hi = max(a, s0), min(b, s1)
        if hi - lo > 1e-9:
            parts.append((lo, hi, k))
    if direction < 0:
        parts = parts[::-1]
    paths = []
    for lo, hi, k in parts:
        kd = k / (1.0 - k * d)
        length = (hi - lo) * (1.0 - k * d)
        start_s = lo if direction > 0 else hi
        xy, h = _offset(spec, np.array([start_s]), d)
        yaw = float(h[0] if direction > 0 else h[0] + np.pi)
        yaw = (yaw + np.pi) % (2 * np.pi) - np.pi
        kd = kd * direction
        if abs(kd) < 1e-12:
            shape, seg, radius = "LSL", [0.0, float(length), 0.0], 999.0
        else:
            shape, seg, radius = ("LSL" if kd > 0 else "RSR"), [float(length), 0.0, 0.0], float(1.0 / abs(kd))
        paths.append({"start_pose": [float(xy[0, 0]), float(xy[0, 1]), yaw],
                      "end_pose": [0.0, 0.0, 0.0], "shape": shape, "radius": radius, "segment_length": seg})
    return paths


def write_map_expansion(path: Path, scenes: list[SceneSpec], tok: Callable[[], str]) -> None:
    """Write a nuScenes map-expansion JSON at ``path`` holding the roads, lanes, dividers and crossings along every
    scene of ``scenes`` (one location); ``tok`` makes the record tokens."""
    L = _Layers(tok)
    max_xy = np.array([1000.0, 1000.0])
    for spec in scenes:
        s_end = float(spec.motion.arc_length(spec.t_s(spec.sample_us[-1:]))[0])
        s_lo, s_hi = -40.0, s_end + 60.0
        edges = np.arange(s_lo, s_hi + CHUNK_M, CHUNK_M)
        edges[-1] = min(edges[-1], s_hi) if edges[-1] > s_hi else edges[-1]
        segment_polys: list[str] = []
        prev_lanes: dict[float, str] = {}
        drivable = tok()
        for a, b in itertools.pairwise(edges):
            seg_poly = L.polygon(_band(spec, a, b, *ROAD))
            segment_polys.append(seg_poly)
            seg = tok()
            # one chunk per scene is an intersection, so the intersection layer is exercised
            L.d["road_segment"].append({"token": seg, "polygon_token": seg_poly, "is_intersection": bool(
                                            a <= s_end / 2 < b),
                                        "drivable_area_token": drivable})
            for d, direction in LANES:
                lane = tok()
                start, _ = L.line(_offset(spec, np.array([a if direction > 0 else b] * 2), d)[0]
                                  + np.array([[0.0, 0.0], [1e-3, 0.0]]))
                end, _ = L.line(_offset(spec, np.array([b if direction > 0 else a] * 2), d)[0]
                                + np.array([[0.0, 0.0], [1e-3, 0.0]]))
                L.d["lane"].append({
                    "token": lane, "polygon_token": L.polygon(_band(spec, a, b, d - LANE_W / 2, d + LANE_W / 2)),
                    "lane_type": "CAR", "from_edge_line_token": start, "to_edge_line_token": end,
                    "left_lane_divider_segments": [], "right_lane_divider_segments": []})
                L.d["arcline_path_3"][lane] = _arclines(spec, a, b, d, direction)
                before = prev_lanes.get(d)
                L.d["connectivity"][lane] = {"incoming": [], "outgoing": []}
                if before is not None:
                    (L.d["connectivity"][before]["outgoing"] if direction > 0 else
                     L.d["connectivity"][before]["incoming"]).append(lane)
                    (L.d["connectivity"][lane]["incoming"] if direction > 0 else
                     L.d["connectivity"][lane]["outgoing"]).append(before)
                prev_lanes[d] = lane
            s = np.linspace(a, b, max(2, int((b - a) / 2.0) + 1))
            lane_div, nodes = L.line(_offset(spec, s, LANE_W / 2)[0])
            L.d["lane_divider"].append({"token": tok(), "line_token": lane_div, "lane_divider_segments": [
                {"node_token": n, "segment_type": "DOUBLE_DASHED_WHITE"} for n in nodes]})
            road_div, _ = L.line(_offset(spec, s, 1.5 * LANE_W)[0])
            L.d["road_divider"].append({"token": tok(), "line_token": road_div, "road_segment_token": seg})
            for w0, w1 in ((ROAD[0] - 3.0, ROAD[0]), (ROAD[1], ROAD[1] + 3.0)):
                L.d["walkway"].append({"token": tok(), "polygon_token": L.polygon(_band(spec, a, b, w0, w1))})
        s_mid = s_end / 2
        L.d["ped_crossing"].append({"token": tok(), "polygon_token": L.polygon(_band(spec, s_mid - 2, s_mid + 2,
                                                                                       *ROAD)),
                                    "road_segment_token": L.d["road_segment"][-1]["token"]})
        L.d["drivable_area"].append({"token": drivable, "polygon_tokens": segment_polys})
        xy, _ = spec.motion.pose_at_s(np.linspace(s_lo, s_hi, 50))
        max_xy = np.maximum(max_xy, xy.max(axis=0) + 100.0)
    doc = {"version": "1.3", "canvas_edge": [float(max_xy[0]), float(max_xy[1])], **L.d}
    path.write_bytes(orjson.dumps(doc))
