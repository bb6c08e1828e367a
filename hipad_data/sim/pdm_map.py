"""The map layers the PDM score reads, and the per-step ego areas of NAVSIM's ``PDMScorer`` (reference 1.4):
MULTIPLE_LANES, NON_DRIVABLE_AREA, ONCOMING_TRAFFIC, plus membership in an intersection.

Polygons are shapely geometries in the scene frame (metres). Point tests use ``shapely.contains_xy`` (the
interior, like NAVSIM's ``points_in_polygons``), vectorised over every point of a batch.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import shapely
from numpy.typing import NDArray
from shapely.geometry.base import BaseGeometry

F64 = NDArray[np.float64]
BOOL = NDArray[np.bool_]


def _bounds(polys: Sequence[BaseGeometry]) -> F64:
    return np.array([p.bounds for p in polys], float).reshape(-1, 4)


def contains_any(polys: Sequence[BaseGeometry], bounds: F64, x: F64, y: F64) -> NDArray[np.int64]:
    """For points x, y (P,): how many of ``polys`` (bounds (G, 4) from ``.bounds``) contain each point (P,)."""
    count = np.zeros(x.shape, np.int64)
    for g, b in zip(polys, bounds, strict=True):
        near = (x >= b[0]) & (x <= b[2]) & (y >= b[1]) & (y <= b[3])
        if near.any():
            count[near] += shapely.contains_xy(g, x[near], y[near])
    return count


@dataclass(frozen=True)
class PDMMap:
    """Drivable area, lanes and intersections of one scene.

    drivable: polygons that count as drivable (roadblocks / drivable_area; lanes and intersections are added).
    lanes: lane polygons (lanes and lane connectors); lane_on_route: (L,) bool. intersections: polygons.
    centerline: (P, 2) the route centreline (progress for EP, distance for LK).
    """

    drivable: Sequence[BaseGeometry]
    lanes: Sequence[BaseGeometry]
    lane_on_route: BOOL
    intersections: Sequence[BaseGeometry]
    centerline: F64
    _drivable_union: BaseGeometry = field(init=False, repr=False)
    _lane_bounds: F64 = field(init=False, repr=False)
    _isect_bounds: F64 = field(init=False, repr=False)
    _cum_s: F64 = field(init=False, repr=False)

    def __post_init__(self) -> None:
        if len(self.lane_on_route) != len(self.lanes):
            raise ValueError(f"lane_on_route has {len(self.lane_on_route)} entries for {len(self.lanes)} lanes")
        if self.centerline.ndim != 2 or self.centerline.shape[0] < 2 or self.centerline.shape[1] != 2:
            raise ValueError(f"centerline must be (P >= 2, 2), got {self.centerline.shape}")
        u = shapely.union_all([*self.drivable, *self.lanes, *self.intersections])
        shapely.prepare(u)
        for g in [*self.lanes, *self.intersections]:
            shapely.prepare(g)
        object.__setattr__(self, "_drivable_union", u)
        object.__setattr__(self, "_lane_bounds", _bounds(self.lanes))
        object.__setattr__(self, "_isect_bounds", _bounds(self.intersections))
        seg = np.linalg.norm(np.diff(self.centerline, axis=0), axis=1)
        object.__setattr__(self, "_cum_s", np.concatenate([[0.0], np.cumsum(seg)]))

    def in_drivable(self, x: F64, y: F64) -> BOOL:
        """(P,) whether each point lies inside the drivable area."""
        return np.asarray(shapely.contains_xy(self._drivable_union, x, y), bool)

    def lane_counts(self, x: F64, y: F64, on_route_only: bool = False) -> NDArray[np.int64]:
        """(P,) how many lane polygons (only on-route ones if asked) contain each point."""
        if on_route_only:
            idx = np.flatnonzero(self.lane_on_route)
            return contains_any([self.lanes[int(i)] for i in idx], self._lane_bounds[idx], x, y)
        return contains_any(self.lanes, self._lane_bounds, x, y)

    def lane_membership(self, x: F64, y: F64) -> BOOL:
        """(L, P) whether lane l contains point p."""
        out = np.zeros((len(self.lanes), x.shape[0]), bool)
        for i, (g, b) in enumerate(zip(self.lanes, self._lane_bounds, strict=True)):
            near = (x >= b[0]) & (x <= b[2]) & (y >= b[1]) & (y <= b[3])
            if near.any():
                out[i, near] = shapely.contains_xy(g, x[near], y[near])
        return out

    def in_intersection(self, x: F64, y: F64) -> BOOL:
        """(P,) whether each point lies inside an intersection polygon."""
        return contains_any(self.intersections, self._isect_bounds, x, y) > 0

    def project(self, xy: F64) -> tuple[F64, F64]:
        """Arc length (P,) of the projection of points (P, 2) on the centreline and their distance (P,) to it."""
        a, b = self.centerline[:-1], self.centerline[1:]
        d = b - a
        ll = np.maximum((d * d).sum(-1), 1e-12)
        t = np.clip(((xy[:, None, :] - a[None]) * d[None]).sum(-1) / ll[None], 0.0, 1.0)  # (P, S)
        proj = a[None] + t[..., None] * d[None]
        dist = np.linalg.norm(xy[:, None, :] - proj, axis=-1)
        k = np.argmin(dist, axis=1)
        r = np.arange(xy.shape[0])
        return self._cum_s[k] + t[r, k] * np.sqrt(ll[k]), dist[r, k]


@dataclass(frozen=True, slots=True)
class EgoAreas:
    """Per-step ego areas, each (N, T) bool: multiple_lanes, non_drivable, oncoming (centre in no on-route lane),
    center_in_intersection, rear_in_intersection."""

    multiple_lanes: BOOL
    non_drivable: BOOL
    oncoming: BOOL
    center_in_intersection: BOOL
    rear_in_intersection: BOOL


def ego_areas(corners: F64, center: F64, rear: F64, pdm_map: PDMMap) -> EgoAreas:
    """Ego areas for corners (N, T, 4, 2), box centres (N, T, 2) and rear axles (N, T, 2)."""
    n, t = corners.shape[:2]
    cx, cy = corners[..., 0].ravel(), corners[..., 1].ravel()
    member = pdm_map.lane_membership(cx, cy).reshape(-1, n, t, 4)  # (L, N, T, 4)
    some = member.any(-1)
    every = member.all(-1)
    multiple = np.asarray((some.sum(0) > 1) & ~every.any(0), bool)
    non_drivable = np.asarray(~pdm_map.in_drivable(cx, cy).reshape(n, t, 4).all(-1), bool)
    mx, my = center[..., 0].ravel(), center[..., 1].ravel()
    oncoming = (pdm_map.lane_counts(mx, my, on_route_only=True) == 0).reshape(n, t)
    c_isect = pdm_map.in_intersection(mx, my).reshape(n, t)
    r_isect = pdm_map.in_intersection(rear[..., 0].ravel(), rear[..., 1].ravel()).reshape(n, t)
    return EgoAreas(multiple, non_drivable, oncoming, c_isect, r_isect)
