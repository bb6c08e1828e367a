"""Bench2Drive ``TownXX_HD_map.npz`` -> map elements in the right-handed world, via the restricted unpickler.

The file's ``arr`` is a dict road_id -> lane_id -> [lane line {Points: [((x, y, z), (roll, pitch, yaw)[,
in_junction]), ...], Type: Broken | Solid | SolidSolid | Other | NONE | Center, Color, Topology, ...}], plus
'Trigger_Volumes': [{Points: (N, 3), Type: StopSign | TrafficLight, ParentActor_Location}]. CARLA's world is
left-handed: y flips sign. Schema 2 adds polygon layers built from the Center lines and the lane lines stored
with them (each lane's left and right lines): ``lane``, ``intersection`` and ``drivable_area`` (see
:func:`_lane_layers`). gen_hdmap's own archive is ``np.array(list(dict.items()))`` with the trigger volumes inside
each road; both that and a plain dict are read.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import shapely
from shapely.geometry import Polygon

from hipad_data._arrays import strings
from hipad_data.clip import MapElements
from hipad_data.converters.bench2drive.restricted_pickle import restricted_load_npz
from hipad_data.errors import HipadInputError

LH_TO_RH = np.array([1.0, -1.0, 1.0])
#: Lane width where a lane has no line on a side (the HD map stores lines, not widths).
LANE_WIDTH_M = 3.5


def _outline(geom: Any) -> list[np.ndarray]:
    parts = [g for g in getattr(geom, "geoms", [geom]) if isinstance(g, Polygon) and not g.is_empty]
    return [np.concatenate([np.asarray(g.exterior.coords)[:, :2], np.zeros((len(g.exterior.coords), 1))], 1)
            for g in parts]


#: Side points farther along the centre line than this from their nearest centre point are another piece's.
SIDE_ALONG_TOL_M = 0.25
#: Side points closer to the centre line than this are not a side line (a line drawn on the centre).
SIDE_MIN_OFFSET_M = 0.1


def _normals(centre: np.ndarray) -> np.ndarray:
    """Left unit normals (P, 2) of a polyline (P >= 2, 2): of the bisector of the adjacent segments."""
    u = np.diff(centre, axis=0)
    u /= np.maximum(np.linalg.norm(u, axis=1, keepdims=True), 1e-12)
    t = np.concatenate([u[:1], u]) + np.concatenate([u, u[-1:]])
    t /= np.maximum(np.linalg.norm(t, axis=1, keepdims=True), 1e-12)
    return np.stack([-t[:, 1], t[:, 0]], -1)


def _closest_per_point(idx: np.ndarray, dist: np.ndarray, pts: np.ndarray, edge: np.ndarray) -> np.ndarray:
    """Write into ``edge`` (P, 2), for each centre index in ``idx`` (M,), the point of ``pts`` (M, 2) with the
    smallest ``dist`` (M,); return the mask (P,) of centre points that got one."""
    got = np.zeros(len(edge), bool)
    if len(idx):
        order = np.lexsort((dist, idx))
        first = order[np.concatenate([[True], np.diff(idx[order]) != 0])]
        edge[idx[first]] = pts[first]
        got[idx[first]] = True
    return got


def lane_edges(centre: np.ndarray, sides: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Left and right edges (P, 2) of the lane of a Center line (P, 2) from its lane's other lines (each
    (Q_i, 2)), and the mask (2, P) of the edge points that come from a line. gen_hdmap writes every lane line as
    the lane's waypoints shifted -+0.5 lane width, so each side point lies across from one centre point: its
    nearest centre point, within SIDE_ALONG_TOL_M along the line. Each edge point is the side point nearest the
    centre line on that side; where none exists, the centre point shifted LANE_WIDTH_M / 2 along its normal."""
    from scipy.spatial import cKDTree

    n = len(centre)
    nrm = _normals(centre)
    left, right = centre + LANE_WIDTH_M / 2 * nrm, centre - LANE_WIDTH_M / 2 * nrm
    got = np.zeros((2, n), bool)
    pts = np.concatenate(sides) if sides else np.zeros((0, 2))
    if len(pts):
        _, idx = cKDTree(centre).query(pts)
        rel = pts - centre[idx]
        along = np.abs(rel[:, 0] * nrm[idx, 1] - rel[:, 1] * nrm[idx, 0])
        lat = (rel * nrm[idx]).sum(1)
        ok = along <= SIDE_ALONG_TOL_M
        for k, (mask, edge) in enumerate(((ok & (lat > SIDE_MIN_OFFSET_M), left),
                                          (ok & (lat < -SIDE_MIN_OFFSET_M), right))):
            got[k] = _closest_per_point(idx[mask], np.abs(lat[mask]), pts[mask], edge)
    return left, right, got


def _band(left: np.ndarray, right: np.ndarray) -> Any:
    """The polygon between a left and a right edge (P, 2), both in the driving order."""
    if len(left) < 2:
        return Polygon()
    return Polygon(np.concatenate([left, right[::-1]])).buffer(0)


def _lane_layers(centres: list[tuple[str, np.ndarray, np.ndarray, list[np.ndarray]]]
                 ) -> list[tuple[str, str, np.ndarray]]:
    """Schema-2 polygon layers from the Center lines and their lanes' side lines: ``lane`` (``lane:<line id>``,
    the band between the lane's left and right lines, see :func:`lane_edges`; +-LANE_WIDTH_M / 2 on a side
    without a line; the Center line's point order is the driving direction), ``intersection`` (each run of
    in_junction points of a Center line, the same band) and ``drivable_area`` (the union of the lanes, one
    polygon per part)."""
    out: list[tuple[str, str, np.ndarray]] = []
    lanes = []
    for name, xyz, junction, sides in centres:
        left, right, _ = lane_edges(xyz[:, :2], sides)
        g = _band(left, right)
        lanes.append(g)
        for k, ring in enumerate(_outline(g)):
            out.append((f"lane:{name}{f'#{k}' if k else ''}", "lane", ring))
        edges = np.flatnonzero(np.diff(np.concatenate([[0], junction.astype(np.int8), [0]])))
        for run, (a, b) in enumerate(zip(edges[::2], edges[1::2], strict=True)):
            if b - a >= 2:
                for k, ring in enumerate(_outline(_band(left[a:b], right[a:b]))):
                    out.append((f"intersection:{name}#{run}.{k}", "intersection", ring))
    if lanes:
        for k, ring in enumerate(_outline(shapely.union_all(lanes))):
            out.append((f"drivable_area-{k}", "drivable_area", ring))
    return out


def _roads(doc: Any) -> tuple[dict[Any, Any], list[Any]]:
    """(road_id -> lane_id -> lines, trigger volumes) from the archive's ``arr``: gen_hdmap saves
    ``np.array(list(dict.items()))`` (an (N, 2) object array) with each road's ``Trigger_Volumes`` inside it; a
    plain dict with a top-level ``Trigger_Volumes`` is read too."""
    if isinstance(doc, np.ndarray) and doc.ndim == 2 and doc.shape[1] == 2:
        doc = {k: v for k, v in doc.tolist()}
    if not isinstance(doc, dict):
        raise TypeError("expected a dict road_id -> lane_id -> lane lines")
    roads, triggers = {}, list(doc.get("Trigger_Volumes", []))
    for road_id, lanes in doc.items():
        if road_id == "Trigger_Volumes":
            continue
        roads[road_id] = {k: v for k, v in lanes.items() if k != "Trigger_Volumes"}
        triggers.extend(lanes.get("Trigger_Volumes", []))
    return roads, triggers


def read_hd_map(path: str | Path) -> MapElements:
    """Read a Bench2Drive ``<Town>_HD_map.npz`` (through the restricted unpickler: numpy arrays and plain
    containers only) into the cache's map elements: lane lines with their ``Type`` as subtype and the stop-sign /
    traffic-light trigger volumes as polygons, in CARLA's world frame turned right-handed (metres; y negated)."""
    p = Path(path)
    data = restricted_load_npz(p)
    if "arr" not in data:
        raise HipadInputError("no 'arr' in the HD-map archive", file=str(p), field="arr")
    arr = data["arr"]
    doc: Any = arr.item() if isinstance(arr, np.ndarray) and arr.shape == () else arr
    if not isinstance(doc, dict) and not (isinstance(doc, np.ndarray) and doc.ndim == 2 and doc.shape[1:] == (2,)):
        raise HipadInputError("expected a dict road_id -> lane_id -> lane lines", file=str(p), field="arr")
    ids, kinds, subtypes, polys, pts = [], [], [], [], []
    lane_polys: list[tuple[str, np.ndarray, np.ndarray, list[np.ndarray]]] = []
    try:
        roads, triggers = _roads(doc)
        for road_id, lanes in roads.items():
            for lane_id, lines in lanes.items():
                centres, sides = [], []
                for i, line in enumerate(lines):
                    xyz = np.array([pt[0] for pt in line["Points"]], np.float64).reshape(-1, 3) * LH_TO_RH
                    if len(xyz) < 2:
                        continue
                    ids.append(f"road{road_id}_lane{lane_id}_{i}")
                    kinds.append("lane_line")
                    subtypes.append(str(line.get("Type", "")))
                    polys.append(False)
                    pts.append(xyz)
                    if str(line.get("Type", "")) == "Center":
                        junction = np.array([len(pt) > 2 and bool(pt[2]) for pt in line["Points"]], bool)
                        centres.append((f"road{road_id}_lane{lane_id}_{i}", xyz, junction))
                    else:
                        sides.append(xyz[:, :2])
                lane_polys.extend((name, xyz, junction, sides) for name, xyz, junction in centres)
        for i, tv in enumerate(triggers):
            xyz = np.asarray(tv["Points"], np.float64).reshape(-1, 3) * LH_TO_RH
            ids.append(f"trigger{i}")
            kinds.append("stop_sign_trigger" if tv.get("Type") == "StopSign" else "traffic_light_trigger")
            subtypes.append(str(tv.get("Type", "")))
            polys.append(True)
            pts.append(xyz)
    except (KeyError, TypeError, ValueError, AttributeError) as e:
        raise HipadInputError(f"malformed HD map ({e!r})", file=str(p), field="arr") from e
    for name, layer, poly in _lane_layers(lane_polys):
        ids.append(name)
        kinds.append(layer)
        subtypes.append("")
        polys.append(True)
        pts.append(poly)
    lens = np.array([len(x) for x in pts], np.int64)
    return MapElements(strings(ids), strings(kinds), strings(subtypes), np.array(polys, bool),
                       np.concatenate([[0], np.cumsum(lens)]).astype(np.int64),
                       np.concatenate(pts) if pts else np.zeros((0, 3)))
