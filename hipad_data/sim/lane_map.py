"""The driving lanes of a clip as CARLA's ``map.get_waypoint`` sees them, for the log-replay criteria
(reference/simulation.md 2.6): the nearest lane centre point of a location, with that lane's identity, direction,
width and junction flag, and points further along the same lane.

Sources: Bench2Drive ``lane_line`` elements of subtype ``Center`` (id ``road<r>_lane<l>_<i>``; the lane identity
is ``road<r>_lane<l>``, CARLA's (road_id, lane_id)) or nuScenes ``lane_centerline`` elements (the lane token);
point order = driving direction. Width = area of the lane polygon ``lane:<id>`` / centre-line length (3.5 m where
a lane has no polygon). Junction: the lane's own ``intersection:<id>#..`` polygons (Bench2Drive) or any
``intersection`` polygon (nuScenes), tested at each segment's midpoint. No lane topology: walking past a lane's
end continues straight along its last segment.

Right-handed world frame, metres, radians.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass

import numpy as np
import shapely
from numpy.typing import NDArray
from shapely.geometry import Polygon

from hipad_data.clip import MapElements

F64 = NDArray[np.float64]

DEFAULT_LANE_WIDTH_M = 3.5
#: Above this many segments :meth:`LaneMap.nearest` prefilters them with a k-d tree of their end points.
BRUTE_FORCE_SEGMENTS = 256
_PIECE = re.compile(r"_\d+$")


@dataclass(frozen=True, slots=True)
class LanePoint:
    """A waypoint: the nearest point ``xy`` (2,) on lane ``lane`` (index) with identity ``key``, distance from the
    query (m), driving direction ``yaw`` (rad), lane ``width_m``, ``junction`` flag, and its station ``s_m``
    along the lane's centre line."""

    lane: int
    key: str
    xy: F64
    dist_m: float
    yaw: float
    width_m: float
    junction: bool
    s_m: float


class LaneMap:
    """Lane centre lines as segments; :meth:`nearest` is CARLA's ``get_waypoint(location)`` (projection onto the
    nearest driving lane centre)."""

    def __init__(self, lines: list[F64], keys: list[str], widths_m: list[float], junction: list[NDArray[np.bool_]]):
        """lines: centre lines (P_i, 2) in driving order; keys: lane identities; widths_m: lane widths (m);
        junction: per line (P_i - 1,) bool, whether each segment is inside a junction."""
        self.keys = list(keys)
        self.widths = np.asarray(widths_m, float)
        self.lines = [np.asarray(x, float) for x in lines]
        a, d, lane, s0, jn = [], [], [], [], []
        self._cum: list[F64] = []
        for i, (p, j) in enumerate(zip(self.lines, junction, strict=True)):
            seg = np.diff(p, axis=0)
            a.append(p[:-1])
            d.append(seg)
            lane.append(np.full(len(seg), i))
            cum = np.concatenate([[0.0], np.cumsum(np.linalg.norm(seg, axis=1))])
            self._cum.append(cum)
            s0.append(cum[:-1])
            jn.append(np.asarray(j, bool))
        self.a = np.concatenate(a) if a else np.zeros((0, 2))
        self.d = np.concatenate(d) if d else np.zeros((0, 2))
        self.lane = np.concatenate(lane).astype(np.int64) if lane else np.zeros(0, np.int64)
        self.s0 = np.concatenate(s0) if s0 else np.zeros(0)
        self.junction = np.concatenate(jn) if jn else np.zeros(0, bool)
        self.ll = np.maximum((self.d * self.d).sum(-1), 1e-12)
        self._tree = None
        if len(self.a) > BRUTE_FORCE_SEGMENTS:
            from scipy.spatial import cKDTree

            self._tree = cKDTree(np.concatenate([self.a, self.a + self.d]))
            self._half_max = 0.5 * math.sqrt(float(self.ll.max()))

    def __len__(self) -> int:
        return len(self.lines)

    def nearest(self, xy: F64) -> LanePoint | None:
        """The nearest lane centre point of ``xy`` (2,) (first segment on ties); None without lanes."""
        if not len(self.a):
            return None
        cand = self._candidates(xy)
        a, d = self.a[cand], self.d[cand]
        t = np.clip(((xy - a) * d).sum(-1) / self.ll[cand], 0.0, 1.0)
        p = a + t[:, None] * d
        dist2 = ((xy - p) ** 2).sum(-1)
        j = int(np.argmin(dist2))
        k = int(cand[j])
        i = int(self.lane[k])
        dx, dy = self.d[k]
        s = float(self.s0[k] + t[j] * math.sqrt(self.ll[k]))
        return LanePoint(i, self.keys[i], p[j], math.sqrt(float(dist2[j])), math.atan2(dy, dx),
                         float(self.widths[i]), bool(self.junction[k]), s)

    def _candidates(self, xy: F64) -> NDArray[np.int64]:
        """Segment indices (sorted) that contain every nearest segment of ``xy``: all of them on a small map; on
        a large one those with an end point within sqrt(d^2 + (L_max / 2)^2) of ``xy``, d being the distance to
        the nearest end point (a segment closer than d has an end point that near)."""
        if self._tree is None:
            return np.arange(len(self.a))
        d0 = float(self._tree.query(xy)[0])
        idx = np.asarray(self._tree.query_ball_point(xy, math.hypot(d0, self._half_max) + 1e-9), np.int64)
        return np.unique(idx % len(self.a))

    def ahead(self, wp: LanePoint, step_m: float, n: int) -> F64:
        """(n + 1, 2) points at stations s, s + step, ..., s + n step along ``wp``'s lane (straight past its end)."""
        line, cum = self.lines[wp.lane], self._cum[wp.lane]
        s = wp.s_m + step_m * np.arange(n + 1)
        out = np.stack([np.interp(s, cum, line[:, 0]), np.interp(s, cum, line[:, 1])], -1)
        past = s > cum[-1]
        if past.any():
            d = line[-1] - line[-2]
            d = d / max(float(np.linalg.norm(d)), 1e-12)
            out[past] = line[-1] + (s[past] - cum[-1])[:, None] * d
        return out

    def near(self, points: F64, margin_m: float) -> LaneMap:
        """The lanes with a centre-line point within ``margin_m`` of any of ``points`` (M, 2) (speeds up
        :meth:`nearest` on a town-sized map)."""
        from scipy.spatial import cKDTree

        if not len(self.lines) or not len(points):
            return self
        tree = cKDTree(points)
        keep = [i for i, p in enumerate(self.lines)
                if np.isfinite(tree.query(p, distance_upper_bound=margin_m)[0]).any()]
        jn = np.split(self.junction, np.cumsum([len(p) - 1 for p in self.lines])[:-1])
        return LaneMap([self.lines[i] for i in keep], [self.keys[i] for i in keep],
                       [float(self.widths[i]) for i in keep], [jn[i] for i in keep])


def lane_map(m: MapElements) -> LaneMap:
    """The :class:`LaneMap` of a clip's map elements (see the module docstring for the sources and rules)."""
    areas: dict[str, float] = {}
    own: dict[str, list[Polygon]] = {}
    shared: list[Polygon] = []
    for k in range(len(m)):
        kind, eid = str(m.kind[k]), str(m.element_id[k])
        if kind == "lane" and eid.startswith("lane:"):
            key = eid[5:].split("#")[0]
            areas[key] = areas.get(key, 0.0) + float(Polygon(m.points(k)[:, :2]).buffer(0).area)
        elif kind == "intersection":
            g = Polygon(m.points(k)[:, :2]).buffer(0)
            name = eid[len("intersection:"):]
            if "#" in name:
                own.setdefault(name.split("#")[0], []).append(g)
            else:
                shared.append(g)
    lines, keys, widths, junction = [], [], [], []
    for k in range(len(m)):
        kind, sub = str(m.kind[k]), str(m.subtype[k])
        if not (kind == "lane_centerline" or (kind == "lane_line" and sub == "Center")):
            continue
        p = m.points(k)[:, :2]
        if len(p) < 2:
            continue
        eid = str(m.element_id[k])
        length = float(np.linalg.norm(np.diff(p, axis=0), axis=1).sum())
        area = areas.get(eid)
        widths.append(area / length if area and length > 0 else DEFAULT_LANE_WIDTH_M)
        lines.append(p)
        keys.append(_PIECE.sub("", eid) if kind == "lane_line" else eid)
        zone = own.get(eid, []) if kind == "lane_line" else shared
        mid = 0.5 * (p[1:] + p[:-1])
        flag = np.zeros(len(mid), bool)
        for g in zone:
            flag |= shapely.contains_xy(g, mid[:, 0], mid[:, 1])
        junction.append(flag)
    return LaneMap(lines, keys, widths, junction)
