"""Spatial ``arc`` waypoints end at a gap in the ego track and where the ego reverses (hand-worked straight-line
cases: positions x = speed * t along the heading 0)."""

from __future__ import annotations

import numpy as np

from hipad_data.gt import spatial_waypoints_arc

S = 1_000_000_000  # ns


def _line(times_s: list[float], speed: float = 2.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    t = (np.asarray(times_s) * S).astype(np.int64)
    xy = np.stack([speed * np.asarray(times_s), np.zeros(len(times_s))], axis=1)
    return t, xy, np.zeros(len(t))


def test_points_every_spacing_without_gap() -> None:
    t, xy, yaw = _line([0.1 * i for i in range(51)])  # 0 .. 5 s at 2 m/s: 10 m of path
    pts, ok = spatial_waypoints_arc(t, xy, yaw, np.array([0], np.int64), 2.0, 6, 1.0)
    assert ok.tolist() == [[True] * 5 + [False]]  # 2, 4, 6, 8, 10 m; 12 m is past the end
    assert np.allclose(pts[0, :5, 0], [2, 4, 6, 8, 10]) and pts[0, 5].tolist() == [0.0, 0.0]


def test_path_ends_at_a_gap_longer_than_max_gap() -> None:
    # 0 .. 2 s, then nothing until 3.5 s (a 1.5 s gap), then on to 5 s: the path ends at 4 m (t = 2 s).
    times = [0.1 * i for i in range(21)] + [3.5 + 0.1 * i for i in range(16)]
    t, xy, yaw = _line(times)
    pts, ok = spatial_waypoints_arc(t, xy, yaw, np.array([0], np.int64), 2.0, 6, 1.0)
    assert ok.tolist() == [[True, True, False, False, False, False]]
    assert np.allclose(pts[0, :2, 0], [2, 4])
    # with a larger max_gap_s the gap is bridged: 2 .. 10 m
    _, ok_bridged = spatial_waypoints_arc(t, xy, yaw, np.array([0], np.int64), 2.0, 6, 2.0)
    assert ok_bridged.tolist() == [[True] * 5 + [False]]
    # an origin after the gap is not affected by it
    _, ok_after = spatial_waypoints_arc(t, xy, yaw, np.array([int(3.5 * S)], np.int64), 1.0, 4, 1.0)
    assert ok_after.tolist() == [[True, True, True, False]]  # 7 -> 10 m: 8, 9, 10 m


def test_path_ends_where_the_ego_reverses() -> None:
    t, xy, yaw = _line([0.1 * i for i in range(31)])  # 6 m forward by t = 3 s ...
    xy[21:, 0] = xy[20, 0] - (xy[21:, 0] - xy[20, 0])  # ... but from t = 2 s it backs up (heading still 0)
    pts, ok = spatial_waypoints_arc(t, xy, yaw, np.array([0], np.int64), 1.0, 6, 1.0)
    assert ok.tolist() == [[True, True, True, True, False, False]]  # 1 .. 4 m, where the reversing starts
    assert np.allclose(pts[0, :4, 0], [1, 2, 3, 4])
