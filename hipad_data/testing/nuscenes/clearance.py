"""How far synthetic traffic keeps from the ego: the gap between oriented boxes, at the same instants.

The planning benchmarks report predicted collisions only where the GT trajectory itself is clear
(``pred & ~gt``), so traffic placed on the ego's own path hides most predicted collisions. The generators
therefore reject tracks that come closer than a margin to the ego's footprint at any instant they are annotated
(the footprint the planning protocols use: 4.084 m x 1.85 m, centred 0.5 m ahead of the ego origin).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

F64 = NDArray[np.float64]
EGO_LENGTH_M, EGO_WIDTH_M, EGO_FORWARD_M = 4.084, 1.85, 0.5


def _corners(center: F64, length: F64, width: F64, yaw: F64) -> F64:
    """(N, 4, 2) corners of oriented rectangles."""
    c, s = np.cos(yaw), np.sin(yaw)
    hx, hy = length / 2, width / 2
    local = np.array([[1, 1], [1, -1], [-1, -1], [-1, 1]], dtype=np.float64)
    dx = local[None, :, 0] * hx[:, None]
    dy = local[None, :, 1] * hy[:, None]
    return np.stack([center[:, None, 0] + dx * c[:, None] - dy * s[:, None],
                     center[:, None, 1] + dx * s[:, None] + dy * c[:, None]], axis=-1)


def _separated(a: F64, b: F64) -> NDArray[np.bool_]:
    """Separating-axis test for convex quadrilaterals a, b (N, 4, 2): True where they do not overlap."""
    out = np.zeros(len(a), bool)
    for poly in (a, b):
        for i in range(2):  # a rectangle has two edge directions
            edge = poly[:, i + 1] - poly[:, i]
            axis = np.stack([-edge[:, 1], edge[:, 0]], axis=-1)
            pa = np.einsum("nkd,nd->nk", a, axis)
            pb = np.einsum("nkd,nd->nk", b, axis)
            out |= (pa.max(1) < pb.min(1)) | (pb.max(1) < pa.min(1))
    return out


def ego_clear(ego_xy: F64, ego_yaw: F64, box_xy: F64, box_length: F64, box_width: F64, box_yaw: F64,
              margin_m: float) -> NDArray[np.bool_]:
    """Per instant: is the box at least ``margin_m`` from the ego footprint (the footprint grown by the margin on
    every side does not overlap the box)?"""
    ego_xy, ego_yaw = np.asarray(ego_xy, np.float64), np.asarray(ego_yaw, np.float64)
    n = len(ego_yaw)
    centre = ego_xy + EGO_FORWARD_M * np.stack([np.cos(ego_yaw), np.sin(ego_yaw)], axis=-1)
    ego = _corners(centre, np.full(n, EGO_LENGTH_M + 2 * margin_m), np.full(n, EGO_WIDTH_M + 2 * margin_m), ego_yaw)
    box = _corners(np.asarray(box_xy, np.float64), np.broadcast_to(box_length, (n,)).astype(np.float64),
                   np.broadcast_to(box_width, (n,)).astype(np.float64),
                   np.broadcast_to(box_yaw, (n,)).astype(np.float64))
    return _separated(ego, box)
