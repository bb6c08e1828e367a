"""The PDM score's vectorised geometry against plain references: rectangle overlap = shapely ``intersects`` (touching
included), candidate pairs = the pairs whose bounding rectangles meet, the LQR curvature fit = the least-squares
normal equations written out with the full design matrix."""

from __future__ import annotations

import numpy as np
import shapely

from hipad_data.sim.box_overlap import boxes_overlap
from hipad_data.sim.lqr import _tril_design, curvature_profile
from hipad_data.sim.pdm_metrics import BatchObjects, candidate_pairs


def _rects(rng: np.random.Generator, n: int) -> np.ndarray:
    c = rng.normal(0, 3, (n, 2))
    yaw = rng.uniform(-np.pi, np.pi, n)
    length, width = rng.uniform(1, 5, n), rng.uniform(0.5, 2, n)
    loc = np.array([[1, 1], [-1, 1], [-1, -1], [1, -1]]) * 0.5
    x, y = loc[None, :, 0] * length[:, None], loc[None, :, 1] * width[:, None]
    ca, sa = np.cos(yaw)[:, None], np.sin(yaw)[:, None]
    return np.stack([c[:, None, 0] + ca * x - sa * y, c[:, None, 1] + sa * x + ca * y], -1)


def test_boxes_overlap_equals_shapely() -> None:
    rng = np.random.default_rng(3)
    a, b = _rects(rng, 3000), _rects(rng, 3000)
    b[:100] = a[:100] + (a[:100, 0] - a[:100, 1])[:, None, :]  # shifted by one edge: touching exactly
    want = shapely.intersects(shapely.polygons(a), shapely.polygons(b))
    got = boxes_overlap(a, b)
    assert got[:100].all()  # exact touching counts (within TOUCH_TOL_M; shapely's answer there is round-off)
    np.testing.assert_array_equal(got[100:], want[100:])
    assert 0.1 < want[100:].mean() < 0.9


def test_candidate_pairs_are_the_pairs_whose_rectangles_meet() -> None:
    rng = np.random.default_rng(4)
    n, t, m = 7, 5, 9
    ego = rng.normal(0, 10, (n, t, 2))
    bounds = np.sort(rng.normal(0, 12, (n, m, 2, 2)), axis=2).transpose(0, 1, 3, 2).reshape(n, m, 4)
    bounds = bounds[..., [0, 2, 1, 3]]  # xmin, ymin, xmax, ymax
    objs = BatchObjects(np.zeros((n, t, m, 5)), np.ones((n, t, m), bool), np.zeros((n, t, m)), np.ones((n, m), bool),
                        np.ones((n, t, m)), bounds)
    pn, pm = candidate_pairs(ego, 1.5, objs)
    want = [(i, j) for i in range(n) for j in range(m)
            if bounds[i, j, 0] <= ego[i, :, 0].max() + 1.5 and bounds[i, j, 2] >= ego[i, :, 0].min() - 1.5
            and bounds[i, j, 1] <= ego[i, :, 1].max() + 1.5 and bounds[i, j, 3] >= ego[i, :, 1].min() - 1.5]
    assert list(zip(pn.tolist(), pm.tolist(), strict=True)) == want
    assert 0 < len(want) < n * m


def test_curvature_fit_equals_the_normal_equations() -> None:
    rng = np.random.default_rng(5)
    poses = np.cumsum(rng.normal(0, 0.2, (6, 41, 3)), axis=1)
    speeds = rng.uniform(0, 15, (6, 40))
    got = curvature_profile(poses, speeds, 0.1, 1e-4, 1e-2)
    dh = np.angle(np.exp(1j * np.diff(poses[:, :, 2], axis=1)))
    for b in range(6):
        a = _tril_design(speeds[b:b + 1], 0.1)[0]
        q = 1e-4 * np.eye(40)
        q[0, 0] = 1e-2
        x = np.linalg.solve(a.T @ a + q, a.T @ dh[b])
        want = np.concatenate([x[:1], x[:1] + 0.1 * np.cumsum(x[1:])])
        np.testing.assert_allclose(got[b], want, rtol=1e-9, atol=1e-12)
