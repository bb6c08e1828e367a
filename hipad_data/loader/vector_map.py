"""Map elements of one keyframe as MapTR-style vectors: clipped to the map region, resampled by arc length.

Open classes (dividers, boundaries, lane lines) are clipped as lines: an element that leaves and re-enters the
region gives one vector per piece inside (MapTR's ``LineString.intersection(patch)`` -> ``MultiLineString``).
Closed classes (``ped_crossing``) are clipped as polygons and give the closed outline of the part inside
(MapTR's ``Polygon.intersection(patch).exterior``), first point repeated at the end before resampling.
A polygon element of an open class (nuScenes ``road_boundary`` outlines) is clipped as its closed ring.
"""

from __future__ import annotations

import weakref
from typing import Any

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
    a, b = points[:-1], points[1:]
    d = b - a
    ok, t0, t1 = _clip_segments(a, b, box)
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


def _clip_segments(a: F64, b: F64, box: tuple[float, float, float, float]) -> tuple[NDArray[np.bool_], F64, F64]:
    """Liang-Barsky for S segments a -> b (S, 2): inside flag and the parameters t0 <= t1 of the inside part."""
    x0, y0, x1, y1 = box
    d = b - a
    t0, t1 = np.zeros(len(a)), np.ones(len(a))
    ok = np.ones(len(a), bool)
    for p, q in ((-d[:, 0], a[:, 0] - x0), (d[:, 0], x1 - a[:, 0]), (-d[:, 1], a[:, 1] - y0), (d[:, 1], y1 - a[:, 1])):
        parallel = p == 0
        ok &= ~(parallel & (q < 0))
        r = q / np.where(parallel, 1.0, p)
        t0 = np.where(~parallel & (p < 0), np.maximum(t0, r), t0)
        t1 = np.where(~parallel & (p > 0), np.minimum(t1, r), t1)
    return ok & (t0 <= t1), t0, t1


def _open_pieces(xy: F64, elem: NDArray[np.int64], closed_ring: NDArray[np.bool_],
                 box: tuple[float, float, float, float]) -> tuple[F64, NDArray[np.int64], NDArray[np.int64]]:
    """Every element's pieces inside ``box``, all elements at once: (Q, 2) points, (Q,) piece of each point and
    (pieces,) element of each piece. ``xy`` (P, 2) points sorted by element ``elem`` (P,); ``closed_ring`` per
    element: add the segment from its last point back to its first."""
    same = elem[1:] == elem[:-1]
    a, b, seg_elem = xy[:-1][same], xy[1:][same], elem[:-1][same]
    if closed_ring.any():
        first = np.flatnonzero(np.concatenate([[True], ~same]))
        last = np.concatenate([first[1:] - 1, [len(elem) - 1]])
        ring = closed_ring[elem[first]]
        a = np.concatenate([a, xy[last[ring]]])
        b = np.concatenate([b, xy[first[ring]]])
        seg_elem = np.concatenate([seg_elem, elem[first[ring]]])
        order = np.argsort(seg_elem, kind="stable")
        a, b, seg_elem = a[order], b[order], seg_elem[order]
    ok, t0, t1 = _clip_segments(a, b, box)
    idx = np.flatnonzero(ok)
    if idx.size == 0:
        return np.zeros((0, 2)), np.zeros(0, np.int64), np.zeros(0, np.int64)
    first_seg = np.concatenate([[True], seg_elem[1:] != seg_elem[:-1]])
    prev_ok = np.concatenate([[False], ok[:-1]])
    prev_exit = np.concatenate([[True], t1[:-1] < 1])
    new = (first_seg | ~prev_ok | prev_exit | (t0 > 0))[idx]
    count = 1 + new.astype(np.int64)
    end_pos = np.cumsum(count) - 1
    pts = np.empty((int(count.sum()), 2))
    d = b[idx] - a[idx]
    pts[end_pos] = a[idx] + t1[idx, None] * d
    pts[end_pos[new] - 1] = (a[idx] + t0[idx, None] * d)[new]
    piece_of_seg = np.cumsum(new) - 1
    piece = np.repeat(piece_of_seg, count)
    return pts, piece, seg_elem[idx][new]


def _resample_pieces(pts: F64, piece: NDArray[np.int64], n_pieces: int, n: int) -> tuple[F64, NDArray[np.bool_]]:
    """(pieces, n, 2) equal arc-length resampling of every piece at once, and which pieces are long enough."""
    step = np.zeros(len(pts))
    same = piece[1:] == piece[:-1]
    step[1:] = np.where(same, np.linalg.norm(np.diff(pts, axis=0), axis=1), 0.0)
    cum = np.cumsum(step)
    start = np.searchsorted(piece, np.arange(n_pieces))
    base = cum[start]
    length = np.zeros(n_pieces)
    np.add.at(length, piece, step)
    gap = 1.0 + np.arange(n_pieces)  # separates the pieces on one increasing axis
    s = cum - base[piece] + (np.cumsum(length) - length)[piece] + gap[piece]
    q = (np.cumsum(length) - length + gap)[:, None] + np.linspace(0.0, 1.0, n)[None, :] * length[:, None]
    out = np.stack([np.interp(q, s, pts[:, 0]), np.interp(q, s, pts[:, 1])], axis=-1)
    return out, length > MIN_PIECE_M


_INDEX: weakref.WeakKeyDictionary[Any, dict[Any, tuple[F64, F64, NDArray[np.int64], NDArray[np.bool_]]]] = \
    weakref.WeakKeyDictionary()


def _element_index(elements: MapElements, classes: tuple[tuple[str, tuple[str, ...], bool], ...]) -> tuple[
        F64, F64, NDArray[np.int64], NDArray[np.bool_]]:
    """Per element (computed once per map object and class list): the (K, 2) world bounding box corners, the
    class index (-1: no class, or fewer than 2 points) and whether the class is closed."""
    per_map = _INDEX.setdefault(elements, {})
    hit = per_map.get(classes)
    if hit is not None:
        return hit
    pts, off = elements.points_m, elements.point_offsets
    lens = np.diff(off)
    nonempty = lens > 0
    lo = np.full((len(elements), 2), np.inf)
    hi = np.full((len(elements), 2), -np.inf)
    lo[nonempty] = np.minimum.reduceat(pts[:, :2], off[:-1][nonempty], axis=0)
    hi[nonempty] = np.maximum.reduceat(pts[:, :2], off[:-1][nonempty], axis=0)
    label = np.full(len(elements), -1, np.int64)
    closed = np.zeros(len(elements), bool)
    for i, (_, selectors, is_closed) in enumerate(classes):
        m = (lens >= 2) & (label < 0) & _selector_mask(elements.kind, elements.subtype, selectors)
        label[m] = i
        closed[m] = is_closed
    per_map[classes] = (lo, hi, label, closed)
    return lo, hi, label, closed


def map_vectors(elements: MapElements, ego_from_world: F64, classes: tuple[tuple[str, tuple[str, ...], bool], ...],
                box: tuple[float, float, float, float], n_points: int) -> tuple[F64, NDArray[np.int64]]:
    """(K, n_points, 2) vectors in the keyframe's ego frame (metres) and their (K,) class indices, class after
    class in the order of ``classes`` ((name, ``kind[:subtype]`` selectors, closed)), elements in cache order
    within a class; ``box`` the map region (x_min, y_min, x_max, y_max) in the ego frame. Only elements whose
    bounding box comes within the region's circumscribed circle are transformed."""
    empty = (np.zeros((0, n_points, 2)), np.zeros(0, np.int64))
    pts, off = elements.points_m, elements.point_offsets
    if len(elements) == 0:
        return empty
    x0, y0, x1, y1 = box
    r = ego_from_world[:3, :3]
    centre_w = r.T @ (np.array([(x0 + x1) / 2, (y0 + y1) / 2, 0.0]) - ego_from_world[:3, 3])
    radius = 0.5 * float(np.hypot(x1 - x0, y1 - y0))
    lo, hi, class_label, class_closed = _element_index(elements, classes)
    lens = np.diff(off)
    gap = np.maximum(0.0, np.maximum(lo - centre_w[:2], centre_w[:2] - hi))
    near = np.sum(gap**2, axis=1) <= radius**2
    label = np.where(near, class_label, -1)
    closed = class_closed
    chosen = np.flatnonzero(label >= 0)
    if chosen.size == 0:
        return empty
    counts = lens[chosen]
    within = np.arange(int(counts.sum())) - np.repeat(np.cumsum(counts) - counts, counts)
    idx = np.repeat(off[chosen], counts) + within
    elem = np.repeat(chosen, counts)
    p = pts[idx]
    xy = p @ r[:2].T + ego_from_world[:2, 3]
    vectors: list[F64] = []
    labels: list[NDArray[np.int64]] = []
    keys: list[NDArray[np.int64]] = []
    is_open = ~closed[elem]
    if is_open.any():
        q, piece, piece_elem = _open_pieces(xy[is_open], elem[is_open], elements.is_polygon, box)
        if len(piece_elem):
            v, long_enough = _resample_pieces(q, piece, len(piece_elem), n_points)
            vectors.append(v[long_enough])
            labels.append(label[piece_elem[long_enough]])
            keys.append(piece_elem[long_enough])
    for e in chosen[closed[chosen]]:
        ring = clip_polygon(xy[elem == e], box)
        if len(ring) >= 3:
            vectors.append(resample_polyline(np.concatenate([ring, ring[:1]]), n_points)[None])
            labels.append(label[[e]])
            keys.append(np.array([e]))
    if not vectors:
        return empty
    v, lab, key = np.concatenate(vectors), np.concatenate(labels), np.concatenate(keys)
    order = np.lexsort((np.arange(len(key)), key, lab))  # class, then element, then piece
    return v[order], lab[order]
