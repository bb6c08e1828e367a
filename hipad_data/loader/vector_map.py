"""Map elements of one keyframe as MapTR-style vectors: clipped to the map region, resampled by arc length.

Open classes (dividers, boundaries, lane lines) are clipped as lines: an element that leaves and re-enters the
region gives one vector per piece inside (MapTR's ``LineString.intersection(patch)`` -> ``MultiLineString``).
Closed classes (``ped_crossing``) are clipped as polygons and give the closed outline of the part inside
(MapTR's ``Polygon.intersection(patch).exterior``), first point repeated at the end before resampling.
A polygon element of an open class (nuScenes ``road_boundary`` outlines) is clipped as its closed ring.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from hipad_data.clip import MapElements

F64 = NDArray[np.float64]
#: Pieces shorter than this (metres) are dropped (a corner grazing the region's edge).
MIN_PIECE_M = 1e-3


def resample_polyline(points: F64, n: int) -> F64:
    """(P, 2) polyline -> (n, 2) points at equal arc-length spacing from the first to the last point (metres)."""
    seg = np.linalg.norm(np.diff(points, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    q = np.linspace(0.0, s[-1], n)
    return np.stack([np.interp(q, s, points[:, 0]), np.interp(q, s, points[:, 1])], axis=1)


def clip_polyline(points: F64, box: tuple[float, float, float, float]) -> list[F64]:
    """The pieces of a (P, 2) polyline inside the rectangle ``box`` = (x_min, y_min, x_max, y_max) (Liang-Barsky
    per segment, contiguous inside segments chained)."""
    x0, y0, x1, y1 = box
    a, b = points[:-1], points[1:]
    d = b - a
    t0, t1 = np.zeros(len(a)), np.ones(len(a))
    ok = np.ones(len(a), bool)
    for p, q in ((-d[:, 0], a[:, 0] - x0), (d[:, 0], x1 - a[:, 0]), (-d[:, 1], a[:, 1] - y0), (d[:, 1], y1 - a[:, 1])):
        parallel = p == 0
        ok &= ~(parallel & (q < 0))
        with np.errstate(divide="ignore", invalid="ignore"):
            r = np.where(parallel, 0.0, q / np.where(parallel, 1.0, p))
        t0 = np.where(~parallel & (p < 0), np.maximum(t0, r), t0)
        t1 = np.where(~parallel & (p > 0), np.minimum(t1, r), t1)
    ok &= t0 <= t1
    idx = np.flatnonzero(ok)
    if idx.size == 0:
        return []
    # A piece starts at an inside segment that enters the box (t0 > 0) or follows a gap or an exit (t1 < 1).
    prev_ok = np.concatenate([[False], ok[:-1]])
    prev_exit = np.concatenate([[True], t1[:-1] < 1])
    new = (~prev_ok | prev_exit | (t0 > 0))[idx]
    entry = a[idx] + t0[idx, None] * d[idx]
    ends = a[idx] + t1[idx, None] * d[idx]
    starts = np.flatnonzero(new)
    pieces = []
    for lo, hi in zip(starts, [*starts[1:], len(idx)], strict=True):
        p = np.concatenate([entry[lo:lo + 1], ends[lo:hi]])
        if len(p) >= 2 and np.linalg.norm(np.diff(p, axis=0), axis=1).sum() > MIN_PIECE_M:
            pieces.append(p)
    return pieces


def clip_polygon(points: F64, box: tuple[float, float, float, float]) -> F64:
    """Sutherland-Hodgman: the (Q, 2) outline of a (P, 2) polygon's part inside the rectangle (Q = 0 if none)."""
    x0, y0, x1, y1 = box
    out = points
    for axis, bound, keep_greater in ((0, x0, True), (0, x1, False), (1, y0, True), (1, y1, False)):
        if len(out) == 0:
            break
        src = out
        res: list[F64] = []
        for i in range(len(src)):
            cur, nxt = src[i], src[(i + 1) % len(src)]
            cin = cur[axis] >= bound if keep_greater else cur[axis] <= bound
            nin = nxt[axis] >= bound if keep_greater else nxt[axis] <= bound
            if cin:
                res.append(cur)
            if cin != nin:
                t = (bound - cur[axis]) / (nxt[axis] - cur[axis])
                res.append(cur + t * (nxt - cur))
        out = np.array(res) if res else np.zeros((0, 2))
    return out


def _selector_mask(kind: NDArray[np.str_], subtype: NDArray[np.str_], selectors: tuple[str, ...]) -> NDArray[np.bool_]:
    mask = np.zeros(len(kind), bool)
    for sel in selectors:
        k, _, sub = sel.partition(":")
        mask |= (kind == k) & ((subtype == sub) if sub else True)
    return mask


def map_vectors(elements: MapElements, ego_from_world: F64, classes: tuple[tuple[str, tuple[str, ...], bool], ...],
                box: tuple[float, float, float, float], n_points: int) -> tuple[F64, NDArray[np.int64]]:
    """(K, n_points, 2) vectors in the keyframe's ego frame (metres) and their (K,) class indices, class after
    class in the order of ``classes`` ((name, ``kind[:subtype]`` selectors, closed)); ``box`` the map region
    (x_min, y_min, x_max, y_max) in the ego frame. Only elements with a point within the region's bounding circle
    are transformed."""
    pts, off = elements.points_m, elements.point_offsets
    if len(elements) == 0:
        return np.zeros((0, n_points, 2)), np.zeros(0, np.int64)
    x0, y0, x1, y1 = box
    # Pre-select by distance in the world frame: the region's circumscribed circle around its centre.
    centre_ego = np.array([(x0 + x1) / 2, (y0 + y1) / 2, 0.0])
    world_from_ego = np.linalg.inv(ego_from_world)
    centre_w = world_from_ego[:3, :3] @ centre_ego + world_from_ego[:3, 3]
    radius = 0.5 * float(np.hypot(x1 - x0, y1 - y0))
    near_pt = np.sum((pts[:, :2] - centre_w[:2]) ** 2, axis=1) <= radius**2
    # An element counts as near when any point is near or any segment could cross: use its bounding box.
    lens = np.diff(off)
    elem = np.repeat(np.arange(len(elements)), lens)
    lo = np.full((len(elements), 2), np.inf)
    hi = np.full((len(elements), 2), -np.inf)
    np.minimum.at(lo, elem, pts[:, :2])
    np.maximum.at(hi, elem, pts[:, :2])
    gap = np.maximum(0.0, np.maximum(lo - centre_w[:2], centre_w[:2] - hi))
    near = (np.sum(gap**2, axis=1) <= radius**2) & (lens >= 2)
    near |= np.bincount(elem[near_pt], minlength=len(elements)).astype(bool) & (lens >= 2)
    vectors: list[F64] = []
    labels: list[int] = []
    for label, (_, selectors, closed) in enumerate(classes):
        for e in np.flatnonzero(near & _selector_mask(elements.kind, elements.subtype, selectors)):
            p = pts[off[e]:off[e + 1]]
            xy = p[:, :2] @ ego_from_world[:2, :2].T + p[:, 2:3] * ego_from_world[:2, 2] + ego_from_world[:2, 3]
            if closed:
                ring = clip_polygon(xy, box)
                if len(ring) < 3:
                    continue
                pieces = [np.concatenate([ring, ring[:1]])]
            else:
                if elements.is_polygon[e]:
                    xy = np.concatenate([xy, xy[:1]])
                pieces = clip_polyline(xy, box)
            for piece in pieces:
                vectors.append(resample_polyline(piece, n_points))
                labels.append(label)
    if not vectors:
        return np.zeros((0, n_points, 2)), np.zeros(0, np.int64)
    return np.stack(vectors), np.array(labels, np.int64)
