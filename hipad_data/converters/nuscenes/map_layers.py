"""Map elements from the nuScenes map expansion (v1.3), cropped to a clip's driven area.

Kinds (as MapTR / VAD / SparseDrive build their vector maps): ``lane_divider`` and ``road_divider`` polylines,
``ped_crossing`` outlines, ``road_boundary`` (the outline of the union of road_segment and lane polygons), and
``lane_centerline`` (each lane's arcline paths, discretised); and the polygon layers of schema 2:
``drivable_area`` (the parts of that union), ``lane`` (id ``lane:<lane token>``) and ``intersection`` (road
segments flagged ``is_intersection``). Everything stays in world coordinates (z = 0).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import orjson
import shapely
from numpy.typing import NDArray
from shapely.geometry import LineString, Polygon
from shapely.strtree import STRtree

from hipad_data.errors import HipadInputError

CENTERLINE_RESOLUTION_M = 1.0


@dataclass(frozen=True)
class PreparedMap:
    """One location's elements as shapely geometries with an R-tree, prepared once per conversion run."""

    location: str
    ids: NDArray[np.str_]
    kinds: NDArray[np.str_]
    geoms: NDArray[np.object_]
    tree: STRtree


@dataclass(frozen=True)
class CroppedMap:
    """The map elements near one scene, flattened: element ids and kinds (E,), ``is_polygon`` (E,), CSR
    ``point_offsets`` (E + 1,) into ``points_m`` (P, 2), global frame, metres."""
    element_id: NDArray[np.str_]
    kind: NDArray[np.str_]
    is_polygon: NDArray[np.bool_]
    point_offsets: NDArray[np.int64]
    points_m: NDArray[np.float64]


def _arcline_poses(path: dict[str, Any], resolution_m: float) -> NDArray[np.float64]:
    """Poses (x, y, yaw) along one arcline path (three segments of constant curvature), end included."""
    shape = path["shape"]
    signs = (1 if shape[0] == "L" else -1, {"L": 1, "R": -1}.get(shape[1], 0), 1 if shape[2] == "L" else -1)
    lengths = [float(v) for v in path["segment_length"]]
    radius = float(path["radius"])
    total = sum(lengths)
    n = int(max(math.ceil(total / resolution_m) + 1.5, 2))
    s = np.linspace(0.0, total, n)
    x, y, yaw = (float(v) for v in path["start_pose"])
    out = np.empty((n, 3))
    seg_start = 0.0
    for k in range(3):
        seg_end = seg_start + lengths[k]
        m = (s >= seg_start) & ((s <= seg_end) if k == 2 else (s < seg_end))
        kappa = signs[k] / radius
        ds = s[m] - seg_start
        out[m] = _advance(x, y, yaw, kappa, ds)
        x, y, yaw = _advance(x, y, yaw, kappa, np.array([lengths[k]]))[0]
        seg_start = seg_end
    return out


def _advance(x: float, y: float, yaw: float, kappa: float, ds: NDArray[np.float64]) -> NDArray[np.float64]:
    if abs(kappa) < 1e-9:
        return np.stack([x + ds * np.cos(yaw), y + ds * np.sin(yaw), yaw + 0 * ds], axis=-1)
    h = yaw + kappa * ds
    return np.stack([x + (np.sin(h) - np.sin(yaw)) / kappa, y - (np.cos(h) - np.cos(yaw)) / kappa, h], axis=-1)


def lane_centerline(arclines: list[dict[str, Any]],
                    resolution_m: float = CENTERLINE_RESOLUTION_M) -> NDArray[np.float64]:
    """(n, 2) points of a lane's centre line, consecutive duplicates removed."""
    pts = np.concatenate([_arcline_poses(p, resolution_m)[:, :2] for p in arclines]) if arclines else np.zeros((0, 2))
    if len(pts) > 1:
        keep = np.concatenate([[True], np.linalg.norm(np.diff(pts, axis=0), axis=1) > 1e-6])
        pts = pts[keep]
    return pts


def prepare_map(path: Path, location: str) -> PreparedMap:
    """Parse one nuScenes map-expansion JSON (``maps/expansion/<location>.json``) into shapely geometries with an
    STRtree, ready for cropping around each scene; bad JSON is a one-line error naming the file."""
    try:
        doc = orjson.loads(path.read_bytes())
    except orjson.JSONDecodeError as e:
        raise HipadInputError(f"invalid JSON ({e})", file=str(path)) from e
    if not isinstance(doc, dict):
        raise HipadInputError("expected a JSON object of map layers", file=str(path))
    version = str(doc.get("version", "1.0"))
    if version < "1.3":
        raise HipadInputError(f"map expansion version {version} is too old (need >= 1.3)", file=str(path),
                              field="version")
    at = {"layer": "", "record": ""}  # where the parse is, for the error message

    def records(layer: str) -> list[Any]:
        at["layer"], at["record"] = layer, ""
        if layer not in doc:
            raise HipadInputError("missing layer", file=str(path), field=layer)
        rows = doc[layer]
        if not isinstance(rows, list):
            raise TypeError(f"expected a list of records, got {type(rows).__name__}")
        return rows

    def token(r: Any) -> Any:
        at["record"] = str(r.get("token", "")) if isinstance(r, dict) else ""
        return r

    try:
        nodes = {n["token"]: (float(n["x"]), float(n["y"])) for n in map(token, records("node"))}
        lines = {ln["token"]: ln["node_tokens"] for ln in map(token, records("line"))}
        polys = {p["token"]: p for p in map(token, records("polygon"))}

        def line_xy(tok: str) -> NDArray[np.float64]:
            return np.array([nodes[n] for n in lines[tok]], dtype=np.float64)

        def polygon(tok: str) -> Polygon:
            p = polys[tok]
            holes = [[nodes[n] for n in h["node_tokens"]] for h in p.get("holes", [])]
            return Polygon([nodes[n] for n in p["exterior_node_tokens"]], holes)

        ids: list[str] = []
        kinds: list[str] = []
        geoms: list[Any] = []
        for layer in ("lane_divider", "road_divider"):
            for r in map(token, records(layer)):
                xy = line_xy(r["line_token"])
                if len(xy) >= 2:
                    ids.append(r["token"])
                    kinds.append(layer)
                    geoms.append(LineString(xy))
        for r in map(token, records("ped_crossing")):
            ids.append(r["token"])
            kinds.append("ped_crossing")
            geoms.append(polygon(r["polygon_token"]).buffer(0))
        road = [polygon(r["polygon_token"]).buffer(0)
                for layer in ("road_segment", "lane") for r in map(token, records(layer))]
        union = shapely.unary_union(road) if road else shapely.GeometryCollection()
        for k, ring in enumerate(_boundary_lines(union)):
            ids.append(f"road_boundary-{k}")
            kinds.append("road_boundary")
            geoms.append(ring)
        # The layers the PDM score and the log-replay simulator need (schema 2): the drivable area (the same
        # union, one polygon per part, holes dropped), each lane's polygon ("lane:<token>", its centre line is
        # the lane_centerline element "<token>", whose point order is the driving direction) and the
        # intersections (road_segment.is_intersection).
        for k, part in enumerate(p for p in getattr(union, "geoms", [union]) if isinstance(p, Polygon)):
            ids.append(f"drivable_area-{k}")
            kinds.append("drivable_area")
            geoms.append(Polygon(part.exterior.coords))
        for r in map(token, records("lane")):
            ids.append(f"lane:{r['token']}")
            kinds.append("lane")
            geoms.append(polygon(r["polygon_token"]).buffer(0))
        for r in map(token, records("road_segment")):
            if r.get("is_intersection") is True:
                ids.append(f"intersection:{r['token']}")
                kinds.append("intersection")
                geoms.append(polygon(r["polygon_token"]).buffer(0))
        at["layer"], at["record"] = "arcline_path_3", ""
        for lane_token, arclines in doc.get("arcline_path_3", {}).items():
            at["record"] = str(lane_token)
            xy = lane_centerline(arclines)
            if len(xy) >= 2:
                ids.append(lane_token)
                kinds.append("lane_centerline")
                geoms.append(LineString(xy))
    except HipadInputError:
        raise
    except KeyError as e:
        raise HipadInputError(f"dangling or missing token {e.args[0]!r}", file=str(path), record=at["record"],
                              field=at["layer"]) from e
    except (TypeError, ValueError, AttributeError, IndexError) as e:
        # A wrong type somewhere in a record ("x": "a", a layer that is not a list, a malformed arcline path).
        raise HipadInputError(f"malformed record ({e})", file=str(path), record=at["record"],
                              field=at["layer"]) from e
    garr = np.empty(len(geoms), dtype=object)
    garr[:] = geoms
    return PreparedMap(location, np.array(ids, dtype=str), np.array(kinds, dtype=str), garr, STRtree(garr))


def _boundary_lines(union: Any) -> list[LineString]:
    polys = list(getattr(union, "geoms", [union])) if not union.is_empty else []
    out = []
    for p in polys:
        if isinstance(p, Polygon):
            out.append(LineString(p.exterior.coords))
            out += [LineString(r.coords) for r in p.interiors]
    return out


def crop_map(prepared: PreparedMap, driven_xy: NDArray[np.float64], margin_m: float) -> CroppedMap:
    """Elements within ``margin_m`` of the driven path, clipped to that region (multi-parts split)."""
    path = LineString(driven_xy) if len(np.unique(driven_xy, axis=0)) > 1 else shapely.Point(driven_xy[0])
    region = path.simplify(0.5).buffer(margin_m, quad_segs=8)
    hits = np.sort(prepared.tree.query(region, predicate="intersects"))
    ids, kinds, is_poly, pts = [], [], [], []
    clipped = shapely.intersection(prepared.geoms[hits], region)
    for i, geom in zip(hits, clipped, strict=True):
        parts = [g for g in getattr(geom, "geoms", [geom]) if not g.is_empty]
        for j, part in enumerate(parts):
            if isinstance(part, Polygon):
                coords = np.asarray(part.exterior.coords)
                poly = True
            elif isinstance(part, LineString):
                coords = np.asarray(part.coords)
                poly = False
            else:
                continue
            if len(coords) < 2:
                continue
            ids.append(str(prepared.ids[i]) + (f"#{j}" if len(parts) > 1 else ""))
            kinds.append(str(prepared.kinds[i]))
            is_poly.append(poly)
            pts.append(coords[:, :2])
    lens = np.array([len(p) for p in pts], dtype=np.int64)
    points = np.concatenate(pts) if pts else np.zeros((0, 2))
    return CroppedMap(np.array(ids, dtype=str).reshape(-1), np.array(kinds, dtype=str).reshape(-1),
                      np.array(is_poly, dtype=bool), np.concatenate([[0], np.cumsum(lens)]).astype(np.int64),
                      np.concatenate([points, np.zeros((len(points), 1))], axis=1))
