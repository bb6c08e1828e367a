"""HiP-AD matching (hipad_data.model.matching): costs re-derived here in plain numpy loops from the official
formulas (nullmax-vision/HiP-AD ``det/target.py``, ``map/match_cost.py``, ``datasets/pipelines/vectorize.py``
``permute_line``), assignments against brute force over ``itertools.permutations``, reference modes by hand."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from hipad_data.model.matching import (  # noqa: E402
    CONE_INSTANCE_WEIGHTS,
    det_match_cost,
    encode_gt_boxes,
    hungarian,
    map_match_cost,
    map_permutations,
    masked_mode_distance,
    plan_reference_mode,
)

CONE = 5


def _focal_cost_np(logit: float, alpha: float = 0.25, gamma: float = 2.0, eps: float = 1e-12) -> float:
    p = 1.0 / (1.0 + math.exp(-logit))
    pos = -math.log(p + eps) * alpha * (1 - p) ** gamma
    neg = -math.log(1 - p + eps) * (1 - alpha) * p**gamma
    return pos - neg


def _det_cost_np(cls: np.ndarray, box: np.ndarray, gt: np.ndarray, labels: np.ndarray) -> np.ndarray:
    reg_w = [2.0, 2.0, 2.0, 0.5, 0.5, 0.5, 0.0, 0.0, 0.0, 0.0]
    out = np.zeros((len(cls), len(gt)))
    for i in range(len(cls)):
        for j in range(len(gt)):
            x, y, z, length, width, height, yaw, vx, vy = gt[j]
            target = [x, y, z, math.log(length), math.log(width), math.log(height), math.sin(yaw), math.cos(yaw),
                      vx, vy]
            inst = CONE_INSTANCE_WEIGHTS if labels[j] == CONE else [1.0] * 10
            box_cost = sum(abs(box[i, k] - target[k]) * inst[k] * reg_w[k] for k in range(10))
            out[i, j] = _focal_cost_np(cls[i, labels[j]]) * 2.0 + box_cost * 0.25
    return out


def _brute_force(cost: np.ndarray) -> tuple[float, list[tuple[int, int]]]:
    n, m = cost.shape
    best = (math.inf, [])
    if n >= m:
        for rows in itertools.permutations(range(n), m):
            total = sum(cost[r, c] for c, r in enumerate(rows))
            if total < best[0]:
                best = (total, sorted((r, c) for c, r in enumerate(rows)))
    else:
        for cols in itertools.permutations(range(m), n):
            total = sum(cost[r, c] for r, c in enumerate(cols))
            if total < best[0]:
                best = (total, sorted(enumerate(cols)))
    return best


def _random_det(rng: np.random.Generator, n: int, m: int) -> tuple[np.ndarray, ...]:
    cls = rng.normal(0, 2, (n, 9))
    gt = np.concatenate([rng.uniform(-10, 10, (m, 3)), rng.uniform(0.5, 5, (m, 3)), rng.uniform(-3, 3, (m, 1)),
                         rng.normal(0, 2, (m, 2))], axis=1)
    box = np.concatenate([rng.uniform(-10, 10, (n, 3)), rng.normal(0.5, 1, (n, 3)), rng.normal(0, 1, (n, 2)),
                          rng.normal(0, 2, (n, 3))], axis=1)
    labels = rng.integers(0, 9, m)
    labels[0] = CONE
    return cls, box, gt, labels


@pytest.mark.parametrize(("n", "m", "seed"), [(5, 3, 0), (6, 4, 1), (4, 4, 2), (3, 5, 3)],
                         ids=["5x3", "6x4", "4x4", "fewer-preds"])
def test_det_assignment_is_the_brute_force_minimum(n: int, m: int, seed: int) -> None:
    cls, box, gt, labels = _random_det(np.random.default_rng(seed), n, m)
    cost = det_match_cost(torch.tensor(cls), torch.tensor(box), torch.tensor(gt), torch.tensor(labels),
                          {CONE: CONE_INSTANCE_WEIGHTS})
    want = _det_cost_np(cls, box, gt, labels)
    np.testing.assert_allclose(cost.numpy(), want, rtol=1e-10, atol=1e-10)
    rows, cols = hungarian(cost)
    total, pairs = _brute_force(want)
    assert sorted(zip(rows.tolist(), cols.tolist(), strict=True)) == pairs
    assert float(cost[rows, cols].sum()) == pytest.approx(total, rel=1e-12)


def test_det_cost_replaces_nan_and_minus_inf_only() -> None:
    cls = torch.zeros(2, 9)
    box = torch.zeros(2, 11)
    box[0, 0] = float("nan")
    box[1, 0] = float("inf")
    gt = torch.tensor([[1.0, 0, 0, 1, 1, 1, 0, 0, 0]])
    cost = det_match_cost(cls, box, gt, torch.tensor([0]))
    assert cost[0, 0] == 1e8 and math.isinf(float(cost[1, 0])) and float(cost[1, 0]) > 0


def test_encode_gt_boxes_by_hand() -> None:
    enc = encode_gt_boxes(torch.tensor([[1.0, 2.0, 3.0, math.e, 1.0, math.e**2, math.pi / 2, 4.0, 5.0]]))
    np.testing.assert_allclose(enc.numpy()[0], [1, 2, 3, 1, 0, 2, 1, 0, 4, 5], atol=1e-6)


def _permute_np(line: np.ndarray) -> np.ndarray:
    """HiP-AD's ``permute_line`` as written there (np.roll / np.flip, padding 1e5)."""
    p = len(line)
    k = p - 1
    if np.allclose(line[0], line[-1], atol=1e-3):
        body = line[:-1]
        rows = [np.roll(body, s, axis=0) for s in range(k)] + [np.roll(np.flip(body, 0), s, axis=0) for s in range(k)]
        return np.stack([np.concatenate([r, r[:1]]) for r in rows])
    return np.concatenate([np.stack([line, np.flip(line, 0)]), np.full((2 * k - 2, p, 2), 1e5)])


def _map_cost_np(cls: np.ndarray, pred: np.ndarray, gt: np.ndarray, labels: np.ndarray
                 ) -> tuple[np.ndarray, np.ndarray, list[np.ndarray]]:
    p = gt.shape[1]
    norm = np.array([60.0 + 1e-5, 30.0 + 1e-5])
    origin = np.array([-30.0, -15.0])
    perms = [_permute_np(g) for g in gt]
    cost = np.zeros((len(pred), len(gt)))
    choice = np.zeros((len(pred), len(gt)), int)
    for i in range(len(pred)):
        a = ((pred[i].reshape(p, 2) - origin) / norm).ravel()
        for j in range(len(gt)):
            per_perm = []
            for q in perms[j]:
                b = ((q - origin) / norm).ravel()
                d = np.abs(a - b)
                per_perm.append(np.where(d < 0.01, 0.5 * d * d / 0.01, d - 0.005).sum() / p)
            choice[i, j] = int(np.argmin(per_perm))
            cost[i, j] = _focal_cost_np(cls[i, labels[j]]) + 10.0 * min(per_perm)
    return cost, choice, perms


def _random_map(rng: np.random.Generator, n: int, m: int, p: int) -> tuple[np.ndarray, ...]:
    gt = rng.uniform(-14, 14, (m, p, 2)).cumsum(axis=1) / p
    gt[0, -1] = gt[0, 0]  # a closed polyline
    cls = rng.normal(0, 2, (n, 4))
    pred = np.empty((n, p * 2))
    for i in range(n):  # noisy, sometimes reversed / rolled copies of a GT, so that the permutation matters
        src = _permute_np(gt[i % m])[rng.integers(0, 2)]
        pred[i] = (src + rng.normal(0, 0.3, src.shape)).ravel()
    return cls, pred, gt, rng.integers(0, 4, m)


@pytest.mark.parametrize(("n", "m", "p", "seed"), [(5, 3, 8, 0), (4, 4, 20, 1), (6, 2, 5, 2), (2, 4, 6, 3)],
                         ids=["5x3-p8", "4x4-p20", "6x2-p5", "fewer-preds"])
def test_map_assignment_and_permutation_are_the_brute_force_minimum(n: int, m: int, p: int, seed: int) -> None:
    cls, pred, gt, labels = _random_map(np.random.default_rng(seed), n, m, p)
    cost, perm_idx, perms = map_match_cost(torch.tensor(cls), torch.tensor(pred), torch.tensor(gt),
                                           torch.tensor(labels))
    want, choice, want_perms = _map_cost_np(cls, pred, gt, labels)
    np.testing.assert_allclose(cost.numpy(), want, rtol=1e-9, atol=1e-9)
    assert np.array_equal(perm_idx.numpy(), choice)
    for j in range(m):
        np.testing.assert_allclose(perms[j].numpy(), want_perms[j], atol=1e-12)
    rows, cols = hungarian(cost)
    total, pairs = _brute_force(want)
    assert sorted(zip(rows.tolist(), cols.tolist(), strict=True)) == pairs
    assert float(cost[rows, cols].sum()) == pytest.approx(total, rel=1e-12)


def test_permutation_counts_and_a_closed_square_by_hand() -> None:
    assert map_permutations(torch.zeros(1, 20, 2) + torch.arange(20.0)[None, :, None]).shape == (1, 38, 20, 2)
    sq = torch.tensor([[[0.0, 0], [1, 0], [1, 1], [0, 0]]])  # closed: 3 distinct points a, b, c
    a, b, c = [0.0, 0], [1.0, 0], [1.0, 1]
    want = [[a, b, c, a], [c, a, b, c], [b, c, a, b], [c, b, a, c], [a, c, b, a], [b, a, c, b]]
    assert map_permutations(sq)[0].tolist() == want
    line = torch.tensor([[[0.0, 0], [1, 0], [2, 0], [3, 1]]])  # open: itself, reversed, 4 padding rows
    perms = map_permutations(line)[0]
    assert perms[0].tolist() == line[0].tolist() and perms[1].tolist() == line[0].flip(0).tolist()
    assert bool((perms[2:] == 1e5).all())
    # the class flag closes an open polyline too
    assert not bool((map_permutations(line, torch.tensor([True]))[0, 2:] == 1e5).any())


def test_hungarian_on_empty_and_device() -> None:
    rows, cols = hungarian(torch.zeros(4, 0))
    assert rows.shape == (0,) and cols.shape == (0,) and rows.dtype == torch.long


def test_plan_reference_mode_is_the_masked_mean_l2_argmin_by_hand() -> None:
    rng = np.random.default_rng(5)
    b, m, t = 4, 7, 6
    pred = rng.normal(0, 3, (b, m, t, 2)).cumsum(axis=2)
    gt = rng.normal(0, 3, (b, t, 2)).cumsum(axis=1)
    valid = rng.random((b, t)) > 0.4
    valid[0] = False  # nothing valid: every distance 0, the first mode wins
    want = []
    for i in range(b):
        dists = [sum(math.hypot(*(pred[i, k, s] - gt[i, s])) for s in range(t) if valid[i, s]) / t for k in range(m)]
        want.append(int(np.argmin(dists)))
    got = plan_reference_mode(torch.tensor(pred), torch.tensor(gt), torch.tensor(valid))
    assert got.tolist() == want and want[0] == 0


def test_mode_distance_divides_by_all_steps_and_masked_steps_count_zero() -> None:
    gt = torch.zeros(1, 3, 2)
    pred = torch.zeros(1, 2, 3, 2)
    pred[0, 0, :, 0] = torch.tensor([0.9, 50.0, 50.0])  # far off on the masked steps: they count 0
    pred[0, 1, :, 1] = torch.tensor([1.2, 0.0, 0.0])
    valid = torch.tensor([[True, False, False]])
    dist = masked_mode_distance(pred, gt, valid)
    assert dist[0].tolist() == pytest.approx([0.9 / 3, 1.2 / 3])
    assert plan_reference_mode(pred, gt, valid).tolist() == [0]
