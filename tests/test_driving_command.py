"""The driving command from the last *valid* point (hand-worked cases; reference/hipad-gt.md's rule: |lateral| of
the last valid temporal point >= 2 m turns; no valid point: straight)."""

from __future__ import annotations

import numpy as np

from hipad_data.gt.waypoints import driving_command


def test_last_valid_point_decides() -> None:
    pts = np.zeros((5, 6, 2))
    pts[:, :, 0] = np.arange(1, 7)  # forward 1 .. 6 m
    valid = np.ones((5, 6), bool)
    pts[0, 2, 1] = 3.0   # row 0: only points 0..2 valid; the last valid one is 3 m left, point 5 (invalid) is 0
    valid[0, 3:] = False
    pts[1, 5, 1] = 5.0   # row 1: point 5 is 5 m left but invalid; point 3 (the last valid) is -2 m: right
    pts[1, 3, 1] = -2.0
    valid[1, 4:] = False
    valid[2] = False     # row 2: nothing valid: straight, whatever the points hold
    pts[2, :, 1] = 9.0
    pts[3, 5, 1] = 1.999  # row 3: just under the threshold
    valid[4, 1] = False   # row 4: a hole before the end does not matter; the last point is 2.0 m left
    pts[4, 5, 1] = 2.0
    assert driving_command(pts, valid, 1, 1.0, 2.0).tolist() == ["left", "right", "straight", "straight", "left"]


def test_lidar_axis_and_sign() -> None:
    # LIDAR_TOP frame: x right, y forward, so the lateral axis is 0 and left is negative x.
    pts = np.zeros((2, 6, 2))
    pts[0, 5, 0] = -2.5
    pts[1, 5, 0] = 2.5
    assert driving_command(pts, np.ones((2, 6), bool), 0, -1.0, 2.0).tolist() == ["left", "right"]
