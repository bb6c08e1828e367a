"""Vector-map GT from a clip's map elements, built per keyframe as MapTR's / SparseDrive's GT extractors do.

Per keyframe the patch is the region (``MapConfig.half_extent_m``) around the frame's origin, rotated by the
yaw of its x axis (MapTR: ``quaternion_yaw`` of lidar2global). Geometry is moved into that frame, then:

- divider: every divider line clipped to the patch; multi-part results are separate instances;
- ped_crossing, ``maptr``: the crossing polygons clipped to the patch, their union, each exterior ring made
  clockwise (holes counter-clockwise), intersected with the patch grown by 0.2 m (so each stays a closed ring);
  ``sparsedrive``: a crossing absorbs every other whose bounding box overlaps it and whose minimum rotated
  rectangle's long side is parallel within ``1 - |cos| < 0.01``; the union is split again if disjoint; each
  exterior made counter-clockwise, intersected with the exact patch, pieces line-merged and, if several remain,
  their vertex lists concatenated into one polyline;
- boundary: each road-boundary ring (the cache stores the outline of the union of road_segment and lane
  polygons, as both references build it) intersected with the patch shrunk by 0.2 m, line-merged, split.

What the cache cannot give back exactly: the vertex at which GEOS starts a clipped or unioned ring (it shifts
a ring's resampled points by a fraction of their spacing) and holes of ped crossings (the converter keeps
exteriors only). Orientation never matters: a reversed ring or line gives the same resampled point set.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import shapely
from numpy.typing import NDArray
from shapely.geometry import LineString, MultiLineString, Polygon
from shapely.ops import linemerge

from hipad_data.clip import Clip
from hipad_data.errors import HipadInputError
from hipad_data.geometry import quat_to_matrix
from hipad_data.metrics.map.config import MAP_CLASS_INDEX, MapConfig, MapVariant
from hipad_data.metrics.map.polylines import MapPolylines

F64 = NDArray[np.float64]
DIVIDER, PED, BOUNDARY = (MAP_CLASS_INDEX[c] for c in ("divider", "ped_crossing", "boundary"))
PATCH_MARGIN_M = 0.2  # MapTR / SparseDrive grow (crossings) or shrink (boundaries) the patch by this


def frame_poses(clip: Clip, frame: str) -> tuple[F64, F64]:
    """(K, 2) world x, y of the frame's origin at each keyframe and (K,) yaw (rad) of its x axis (the devkit's
    ``quaternion_yaw``: arctan2 of the rotated x axis). ``frame``: ``ego`` or ``lidar`` (LIDAR_TOP, needs the
    clip's calibration)."""
    k = clip.keyframes
    rot = quat_to_matrix(k.ego_rotation_wxyz)
    t = k.ego_translation_m
    if frame == "lidar":
        if clip.ego_from_lidar is None:
            raise HipadInputError("the lidar frame needs a LIDAR_TOP calibration, which this clip lacks",
                                  record=clip.clip_id, field="ego_from_lidar")
        t = t + np.einsum("kij,j->ki", rot, clip.ego_from_lidar[:3, 3])
        rot = rot @ clip.ego_from_lidar[:3, :3]
    return t[:, :2].copy(), np.arctan2(rot[:, 1, 0], rot[:, 0, 0])


def _classes(clip: Clip, cfg: MapConfig) -> NDArray[np.int64]:
    m = clip.map
    out = np.full(len(m), -1, np.int64)
    for i, (kind, sub) in enumerate(zip(m.kind.tolist(), m.subtype.tolist(), strict=True)):
        name = cfg.kind_classes.get(f"{kind}:{sub}", cfg.kind_classes.get(kind))
        if name is not None:
            out[i] = MAP_CLASS_INDEX[name]
    return out


def _lines_of(geom: Any) -> list[LineString]:
    """The non-empty LineStrings of a geometry (points from touching edges dropped)."""
    if geom is None or geom.is_empty:
        return []
    if isinstance(geom, LineString):
        return [geom] if len(geom.coords) >= 2 else []
    if hasattr(geom, "geoms"):
        return [g for part in geom.geoms for g in _lines_of(part)]
    return []


def _merged(parts: list[LineString]) -> list[LineString]:
    if len(parts) > 1:
        return _lines_of(linemerge(MultiLineString(parts)))
    return parts


def _ring(ring: Any, clockwise: bool) -> LineString:
    coords = list(ring.coords)
    if ring.is_ccw == clockwise:
        coords = coords[::-1]
    return LineString(coords)


def _ped_maptr(polys: list[Polygon], hx: float, hy: float) -> list[LineString]:
    if not polys:
        return []
    union = shapely.unary_union(polys)
    grown = shapely.box(-hx - PATCH_MARGIN_M, -hy - PATCH_MARGIN_M, hx + PATCH_MARGIN_M, hy + PATCH_MARGIN_M)
    parts = [p for p in getattr(union, "geoms", [union]) if isinstance(p, Polygon) and not p.is_empty]
    out: list[LineString] = []
    for rings, cw in (([p.exterior for p in parts], True), ([r for p in parts for r in p.interiors], False)):
        for r in rings:
            out += _merged(_lines_of(_ring(r, cw).intersection(grown)))
    return out


def _direction(geom: Polygon) -> tuple[F64, float]:
    rect = np.asarray(geom.minimum_rotated_rectangle.exterior.coords)[:3]
    v = rect[1:] - rect[:-1]
    n = np.linalg.norm(v, axis=-1)
    i = int(n.argmax())
    return v[i], float(n[i])


def _ped_sparsedrive(polys: list[Polygon], hx: float, hy: float) -> list[LineString]:
    polys = [p for p in polys if p.is_valid and not p.is_empty]
    if not polys:
        return []
    tree = shapely.STRtree(polys)
    remain = list(range(len(polys)))
    merged: list[Any] = []
    for i, p in enumerate(polys):
        if i not in remain:
            continue
        remain.remove(i)
        v, n = _direction(p)
        merged.append(p)
        for o in sorted(tree.query(p).tolist()):
            if o not in remain:
                continue
            vo, no = _direction(polys[o])
            if 1 - abs(float(v @ vo) / (n * no)) < 0.01:  # SparseDrive: theta < 8 degrees
                merged[-1] = merged[-1].union(polys[o])
                remain.remove(o)
    patch = shapely.box(-hx, -hy, hx, hy)
    out: list[LineString] = []
    for m in merged:
        for p in getattr(m, "geoms", [m]):
            if not isinstance(p, Polygon) or p.is_empty or not p.is_valid:
                continue
            lines = _ring(p.exterior, clockwise=False).intersection(patch)
            if not isinstance(lines, LineString):
                pieces = _merged(_lines_of(lines))
                if not pieces:
                    continue
                lines = pieces[0] if len(pieces) == 1 else LineString(
                    np.concatenate([np.asarray(q.coords) for q in pieces]))
            if not lines.is_empty:
                out.append(lines)
    return out


def _local(geoms: NDArray[np.object_], xy: F64, yaw: float) -> NDArray[np.object_]:
    c, s = np.cos(yaw), np.sin(yaw)
    rot = np.array([[c, -s], [s, c]])
    out: NDArray[np.object_] = shapely.transform(geoms, lambda p: (p - xy) @ rot)
    return out


def _sample_lines(geoms: NDArray[np.object_], cls: NDArray[np.int64], ring: NDArray[np.int64], xy: F64, yaw: float,
                  tree: shapely.STRtree, cfg: MapConfig, hx: float, hy: float) -> list[tuple[int, LineString]]:
    c, s = np.cos(yaw), np.sin(yaw)
    corners = np.array([[-hx, -hy], [hx, -hy], [hx, hy], [-hx, hy]]) @ np.array([[c, s], [-s, c]]) + xy
    hits = np.sort(tree.query(shapely.polygons(corners)))
    if not len(hits):
        return []
    local = _local(geoms[hits], xy, yaw)
    hc, hr = cls[hits], ring[hits]
    patch = shapely.box(-hx, -hy, hx, hy)
    out: list[tuple[int, LineString]] = []
    div = local[hc == DIVIDER]
    for g in shapely.intersection(div, patch):
        out += [(DIVIDER, ln) for ln in _lines_of(g)]
    peds = [p for p in shapely.intersection(local[hc == PED], patch) if not p.is_empty]
    polys = [q for p in peds for q in getattr(p, "geoms", [p]) if isinstance(q, Polygon) and not q.is_empty]
    ped_fn = _ped_sparsedrive if cfg.variant is MapVariant.SPARSEDRIVE else _ped_maptr
    out += [(PED, ln) for ln in ped_fn(polys, hx, hy)]
    shrunk = shapely.box(-hx + PATCH_MARGIN_M, -hy + PATCH_MARGIN_M, hx - PATCH_MARGIN_M, hy - PATCH_MARGIN_M)
    bnd = hc == BOUNDARY
    clipped = shapely.intersection(local[bnd], shrunk)
    rings = hr[bnd]
    for r in np.unique(rings).tolist():
        pieces = [ln for g in clipped[rings == r] for ln in _lines_of(g)]
        out += [(BOUNDARY, ln) for ln in _merged(pieces)]
    return out


def _world_geoms(clip: Clip, cls: NDArray[np.int64]) -> tuple[NDArray[np.object_], NDArray[np.int64]]:
    """Shapely geometries (world xy) of the classified elements (polygons for crossings) and each boundary
    piece's ring number (the cache splits a cropped ring into ``<id>#<j>`` pieces)."""
    m = clip.map
    geoms = np.empty(len(m), dtype=object)
    ring = np.full(len(m), -1, np.int64)
    ring_ids: dict[str, int] = {}
    for i in np.flatnonzero(cls >= 0).tolist():
        xy = m.points(i)[:, :2]
        if cls[i] == PED:
            g = Polygon(xy) if len(xy) >= 3 else None
            geoms[i] = g if g is not None and g.is_valid else None  # MapTR skips invalid crossing polygons
        else:
            geoms[i] = LineString(xy)
        if cls[i] == BOUNDARY:
            ring[i] = ring_ids.setdefault(str(m.element_id[i]).split("#")[0], len(ring_ids))
    return geoms, ring


def map_gt(clips: Sequence[Clip], config: MapConfig, frame: str = "ego") -> tuple[MapPolylines, list[str]]:
    """The map GT lines of every keyframe of ``clips`` (clip then keyframe order) in the keyframe's ``frame``
    (``ego``: x forward, y left, region ``config.half_extent_m``; ``lidar``: LIDAR_TOP, x right, y forward, the
    region's axes swapped as in MapTR's pc_range), and the (S,) sample tokens. Lines keep their clipped
    vertices (no resampling, no simplification: :func:`evaluate_map` applies ``config.gt_simplify_m``)."""
    if frame not in ("ego", "lidar"):
        raise HipadInputError(f"frame must be ego or lidar, got {frame!r}", field="frame")
    hx, hy = config.half_extent_m if frame == "ego" else config.half_extent_m[::-1]
    samples, classes, lines, tokens = [], [], [], []
    offset = 0
    for clip in clips:
        tokens += [str(t) for t in clip.keyframes.token]
        cls = _classes(clip, config)
        if not (cls >= 0).any():
            offset += clip.n_frames
            continue
        geoms, ring = _world_geoms(clip, cls)
        ok = np.flatnonzero(np.array([g is not None for g in geoms], bool))
        tree = shapely.STRtree(geoms[ok])
        xy, yaw = frame_poses(clip, frame)
        for k in range(clip.n_frames):
            for ci, ln in _sample_lines(geoms[ok], cls[ok], ring[ok], xy[k], float(yaw[k]), tree, config, hx, hy):
                samples.append(offset + k)
                classes.append(ci)
                lines.append(np.asarray(ln.coords)[:, :2])
        offset += clip.n_frames
    if not lines:
        return MapPolylines.empty(), tokens
    return MapPolylines.from_lines(np.asarray(samples, np.int64), np.asarray(classes, np.int64), lines), tokens


def simplify_lines(lines: MapPolylines, tolerance_m: float) -> MapPolylines:
    """Each line simplified as SparseDrive's eval pipeline does: ``LineString.simplify(tolerance_m,
    preserve_topology=True)`` (Douglas-Peucker), vertices kept as they come out."""
    if not len(lines):
        return lines
    geoms = np.empty(len(lines), dtype=object)
    geoms[:] = [LineString(lines.line(i)) for i in range(len(lines))]
    out = [np.asarray(g.coords)[:, :2] for g in shapely.simplify(geoms, tolerance_m, preserve_topology=True)]
    return MapPolylines.from_lines(lines.sample, lines.cls, out, lines.score)
