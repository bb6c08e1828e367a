"""Bench2Drive ``TownXX_HD_map.npz`` -> map elements in the right-handed world, via the restricted unpickler.

The file's ``arr`` is a dict road_id -> lane_id -> [lane line {Points: [((x, y, z), (roll, pitch, yaw)[,
in_junction]), ...], Type: Broken | Solid | SolidSolid | Other | NONE | Center, Color, Topology, ...}], plus
'Trigger_Volumes': [{Points: (N, 3), Type: StopSign | TrafficLight, ParentActor_Location}]. CARLA's world is
left-handed: y flips sign. Schema 2 adds polygon layers built from the Center lines: ``lane``, ``intersection``
and ``drivable_area`` (see :func:`_lane_layers`).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import shapely
from shapely.geometry import LineString, Polygon

from hipad_data._arrays import strings
from hipad_data.clip import MapElements
from hipad_data.converters.bench2drive.restricted_pickle import restricted_load_npz
from hipad_data.errors import HipadInputError

LH_TO_RH = np.array([1.0, -1.0, 1.0])
#: Lane width for the lane polygons built from Center lines (the HD map stores lines, not widths).
LANE_WIDTH_M = 3.5


def _outline(geom: Any) -> list[np.ndarray]:
    parts = [g for g in getattr(geom, "geoms", [geom]) if isinstance(g, Polygon) and not g.is_empty]
    return [np.concatenate([np.asarray(g.exterior.coords)[:, :2], np.zeros((len(g.exterior.coords), 1))], 1)
            for g in parts]


def _lane_layers(centres: list[tuple[str, np.ndarray, np.ndarray]]) -> list[tuple[str, str, np.ndarray]]:
    """Schema-2 polygon layers from the Center lines: ``lane`` (``lane:<line id>``, the centre line buffered by
    half of LANE_WIDTH_M with flat ends; the Center line's point order is the driving direction),
    ``intersection`` (each run of in_junction points of a Center line, buffered the same way) and
    ``drivable_area`` (the union of the lanes, one polygon per part)."""
    out: list[tuple[str, str, np.ndarray]] = []
    lanes = []
    for name, xyz, junction in centres:
        g = LineString(xyz[:, :2]).buffer(LANE_WIDTH_M / 2, cap_style="flat")
        lanes.append(g)
        for k, ring in enumerate(_outline(g)):
            out.append((f"lane:{name}{f'#{k}' if k else ''}", "lane", ring))
        edges = np.flatnonzero(np.diff(np.concatenate([[0], junction.astype(np.int8), [0]])))
        for run, (a, b) in enumerate(zip(edges[::2], edges[1::2], strict=True)):
            if b - a >= 2:
                for k, ring in enumerate(_outline(LineString(xyz[a:b, :2]).buffer(LANE_WIDTH_M / 2,
                                                                                  cap_style="flat"))):
                    out.append((f"intersection:{name}#{run}.{k}", "intersection", ring))
    if lanes:
        for k, ring in enumerate(_outline(shapely.union_all(lanes))):
            out.append((f"drivable_area-{k}", "drivable_area", ring))
    return out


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
    if not isinstance(doc, dict):
        raise HipadInputError("expected a dict road_id -> lane_id -> lane lines", file=str(p), field="arr")
    ids, kinds, subtypes, polys, pts = [], [], [], [], []
    lane_polys: list[tuple[str, np.ndarray, np.ndarray]] = []
    try:
        for road_id, lanes in doc.items():
            if road_id == "Trigger_Volumes":
                continue
            for lane_id, lines in lanes.items():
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
                        lane_polys.append((f"road{road_id}_lane{lane_id}_{i}", xyz, junction))
        for i, tv in enumerate(doc.get("Trigger_Volumes", [])):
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
