"""Shared check of the synthetic camera renderers: a box is drawn where the projection says, and it moved."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
import pytest

cv2 = pytest.importorskip("cv2")


def check_boxes_drawn_where_projected(image: np.ndarray, image_from_ego: np.ndarray, now: np.ndarray,
                                      before: np.ndarray, boxes: Sequence[tuple[str, np.ndarray]],
                                      color_of: Callable[[str], tuple[int, int, int]], where: Any) -> int:
    """For each box wholly in front of the camera, inside ``image`` and not overlapped by another box: at least
    60 % of its projected hull (from the ego pose ``now``) is drawn in its edge or face colour (``color_of``:
    BGR; ``image``: RGB, H x W x 3), at most 1 % of those pixels lie outside the hull grown by 2 px (the 2-px
    edges), and its centre moved by more than 5 px from where the ego pose ``before`` sees it. ``boxes``: (class,
    (8, 3) world corners); ``where``: put in the assertion messages. Returns the number of boxes checked."""
    h, w = image.shape[:2]
    hulls = []
    for cat, corners in boxes:
        uvd = []
        for pose in (now, before):
            p = (image_from_ego @ np.linalg.inv(pose) @ np.c_[corners, np.ones(8)].T).T
            uvd.append((p[:, :2] / p[:, 2:3], p[:, 2]))
        hulls.append((cat, uvd[0], uvd[1]))
    checked = 0
    for j, (cat, (uv, d), (uv_before, _)) in enumerate(hulls):
        if not ((d > 1.0).all() and (uv >= 5).all() and (uv[:, 0] < w - 5).all() and (uv[:, 1] < h - 5).all()):
            continue
        lo, hi = uv.min(0) - 6, uv.max(0) + 6
        others = [o for i, o in enumerate(hulls) if i != j and (o[1][1] > 0).all()
                  and (o[1][0].max(0) >= lo).all() and (o[1][0].min(0) <= hi).all()]
        if others or (hi - lo).min() < 20:
            continue  # overlapped by another box, or too small to measure
        edge = np.array(color_of(cat)[::-1])  # BGR -> RGB
        face = np.array([int(v * 0.7) for v in color_of(cat)][::-1])
        x0, y0 = np.maximum(lo, 0).astype(int)
        x1, y1 = np.minimum(hi, [w - 1, h - 1]).astype(int)
        win = image[y0:y1 + 1, x0:x1 + 1].astype(int)
        mask = (np.abs(win - edge).max(-1) == 0) | (np.abs(win - face).max(-1) == 0)
        hull = cv2.convexHull(uv.astype(np.float32))
        inside = np.zeros(mask.shape, np.uint8)
        cv2.fillConvexPoly(inside, np.round(hull[:, 0] - [x0, y0]).astype(np.int32), 1)
        area, drawn = float(inside.sum()), float(mask.sum())
        assert drawn >= 0.6 * area, (where, drawn, area)
        # the drawn pixels lie inside the predicted hull (grown by 2 px for the 2-px edges) ...
        grown = cv2.dilate(inside, np.ones((5, 5), np.uint8))
        assert (mask & (grown == 0)).sum() <= 0.01 * drawn, where
        # ... and the box moved visibly: its centre shifted by > 5 px from the other pose's
        assert np.hypot(*(uv.mean(0) - uv_before.mean(0))) > 5.0, where
        checked += 1
    return checked
