"""Motion metrics: the worked examples E1-E6 of reference/perception-metrics.md section 3 (worked by hand
there), and hypothesis properties: forecasts equal to the GT score minADE 0 (every protocol), a rigid transform
of the whole scene and a permutation of the predictions (distinct scores) change nothing."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hipad_data.metrics.detection.config import CLASS_INDEX
from hipad_data.metrics.motion import MotionConfig, MotionGT, MotionPreds, evaluate_motion

T = 12
FUT = np.stack([np.zeros(T), np.arange(1, T + 1.0)], -1)  # +1 m per step in y
PROTOCOLS = ("sparsedrive", "vip3d", "vad")


def gt_of(agents: list[tuple[float, float, str, np.ndarray, list[bool]]]) -> MotionGT:
    n = len(agents)
    return MotionGT(np.zeros(n, np.int64), np.array([CLASS_INDEX[a[2]] for a in agents], np.int64),
                    np.array([[a[0], a[1]] for a in agents], float), np.full(n, 5, np.int64),
                    np.array([a[3] for a in agents], float).reshape(n, T, 2),
                    np.array([a[4] for a in agents], bool).reshape(n, T), np.zeros((1, 2)), np.zeros(1), ["t"])


def preds(rows: list[tuple[float, float, str, float, np.ndarray]]) -> MotionPreds:
    return MotionPreds.from_arrays(sample=[0] * len(rows), cls=[r[2] for r in rows],
                                   center_m=[[r[0], r[1]] for r in rows], score=[r[3] for r in rows],
                                   trajs_m=np.array([r[4] for r in rows], float))


def modes(*m: np.ndarray) -> np.ndarray:
    """Six modes: the given ones, the rest far away."""
    out = np.full((6, T, 2), 100.0)
    for i, x in enumerate(m):
        out[i] = x
    return out


def values(g: MotionGT, p: MotionPreds, protocol: str, cls: str = "car") -> dict[str, float]:
    r = evaluate_motion(p, g, MotionConfig.for_protocol(protocol))
    return r.per_class["all" if protocol == "vip3d" else cls].values


ONE = gt_of([(0, 0, "car", FUT, [True] * T)])


@pytest.mark.parametrize("protocol", ["sparsedrive", "vip3d"])
def test_e1_constant_half_metre(protocol: str) -> None:
    v = values(ONE, preds([(0.5, 0, "car", 0.9, modes(FUT + np.array([0.5, 0])))]), protocol)
    assert v == pytest.approx({"minADE": 0.5, "minFDE": 0.5, "MR": 0.0, "EPA": 1.0})


def test_e2_miss_rate_is_max_over_steps_in_sparsedrive_last_step_in_vip3d() -> None:
    f = FUT.copy()
    f[5, 0] = 3.0
    p = preds([(0, 0, "car", 0.9, modes(f))])
    assert values(ONE, p, "sparsedrive") == pytest.approx({"minADE": 0.25, "minFDE": 0.0, "MR": 1.0, "EPA": 1.0})
    assert values(ONE, p, "vip3d") == pytest.approx({"minADE": 0.25, "minFDE": 0.0, "MR": 0.0, "EPA": 1.0})


def test_e3_errors_through_the_tp_curve() -> None:
    """value 1 for recall <= 0.5, 2r above: mean over r = .11 .. 1 -> 115.5 / 90 (plain mean 2.0)."""
    g = gt_of([(0, 0, "car", FUT, [True] * T), (20, 0, "car", FUT + np.array([20, 0]), [True] * T)])
    p = preds([(0, 0, "car", 0.9, modes(FUT + np.array([1, 0]))), (20, 0, "car", 0.5, modes(FUT + np.array([23, 0])))])
    v = values(g, p, "sparsedrive")
    assert v["minADE"] == pytest.approx(115.5 / 90) and v["minFDE"] == pytest.approx(115.5 / 90)
    assert v["MR"] == pytest.approx(12.75 / 90) and v["EPA"] == pytest.approx(0.5)
    assert values(g, p, "vip3d")["minADE"] == pytest.approx(2.0)


def test_e4_epa_pass_pairs_the_lower_score_prediction() -> None:
    p = preds([(0.5, 0, "car", 0.9, modes(FUT + np.array([5, 0]))), (1, 0, "car", 0.8, modes(FUT))])
    assert values(ONE, p, "sparsedrive")["EPA"] == pytest.approx(0.5)
    assert values(ONE, p, "vip3d")["EPA"] == 0.0  # max(0, -0.5): the closer A is assigned


def test_e5_gt_without_future() -> None:
    g = gt_of([(0, 0, "car", np.zeros((T, 2)), [False] * T)])
    v = values(g, preds([(0.2, 0, "car", 0.9, modes(np.zeros((T, 2))))]), "sparsedrive")
    assert v == {"minADE": 0.0, "minFDE": 0.0, "MR": 0.0, "EPA": 0.0}


@pytest.mark.parametrize(("far_score", "epa"), [(0.6, 1.0), (0.61, 0.5)])
def test_e6_vad_score_cut_is_strict(far_score: float, epa: float) -> None:
    g = gt_of([(0.0, 0, "truck", FUT, [True] * T)])
    p = preds([(0.3, 0, "truck", 0.7, modes(FUT)), (25, 10, "car", far_score, modes(FUT))])
    assert values(g, p, "vad")["EPA"] == pytest.approx(epa)


def test_no_match_is_uniads_worst_case() -> None:
    v = values(ONE, preds([(5, 0, "car", 0.9, modes(FUT))]), "sparsedrive")
    assert v == {"minADE": 1.0, "minFDE": 1.0, "MR": 1.0, "EPA": 0.0}
    assert np.isnan(values(ONE, preds([(5, 0, "car", 0.9, modes(FUT))]), "sparsedrive", "pedestrian")["EPA"])


# ----------------------------------------------------------------------------------------------- properties
def _scene(seed: int, n: int) -> tuple[MotionGT, MotionPreds]:
    """n agents in each of 3 samples (cars, trucks, pedestrians), with partial futures; predictions: noisy
    detections with 6 noisy modes, misses and false boxes, distinct scores."""
    rng = np.random.default_rng(seed)
    s_list, c_list, xy, fut, valid = [], [], [], [], []
    ps, pc, pxy, ptr = [], [], [], []
    names = ["car", "truck", "pedestrian", "bicycle"]
    for s in range(3):
        for _ in range(n):
            c = names[int(rng.integers(0, 4))]
            p0 = rng.uniform(-25, 25, 2)
            v = rng.normal(0, 3, 2)
            f = p0 + np.arange(1, T + 1)[:, None] * 0.5 * v
            ok = np.arange(T) < int(rng.integers(0, T + 1))
            s_list.append(s), c_list.append(CLASS_INDEX[c]), xy.append(p0), fut.append(f), valid.append(ok)
            if rng.random() < 0.85:
                ps.append(s), pc.append(CLASS_INDEX[c]), pxy.append(p0 + rng.normal(0, 0.4, 2))
                ptr.append(f[None] + rng.normal(0, rng.uniform(0.1, 3), (6, T, 2)))
        for _ in range(2):
            p0 = rng.uniform(-25, 25, 2)
            ps.append(s), pc.append(CLASS_INDEX[names[int(rng.integers(0, 4))]]), pxy.append(p0)
            ptr.append(np.broadcast_to(p0, (6, T, 2)).copy())
    ego = rng.uniform(-3, 3, (3, 2))
    g = MotionGT(np.array(s_list, np.int64), np.array(c_list, np.int64), np.array(xy), np.full(len(xy), 3, np.int64),
                 np.array(fut), np.array(valid), ego, rng.uniform(-3, 3, 3), ["a", "b", "c"])
    score = (rng.permutation(len(ps)) + 1.0) / (len(ps) + 1)
    p = MotionPreds(np.array(ps, np.int64), np.array(pc, np.int64), np.array(pxy), score, np.array(ptr))
    return g, p


def _moved(g: MotionGT, p: MotionPreds, yaw: float, t: np.ndarray) -> tuple[MotionGT, MotionPreds]:
    c, s = np.cos(yaw), np.sin(yaw)
    r = np.array([[c, s], [-s, c]])
    return (dataclasses.replace(g, center_m=g.center_m @ r + t, future_m=g.future_m @ r + t,
                                ego_xy_m=g.ego_xy_m @ r + t, ego_yaw_rad=g.ego_yaw_rad + yaw),
            dataclasses.replace(p, center_m=p.center_m @ r + t, trajs_m=p.trajs_m @ r + t))


def _all_values(g: MotionGT, p: MotionPreds, protocol: str) -> dict[str, dict[str, float]]:
    r = evaluate_motion(p, g, MotionConfig.for_protocol(protocol))
    return {c: m.values for c, m in r.per_class.items()}


@settings(max_examples=20, deadline=None)
@given(seed=st.integers(0, 10_000), n=st.integers(1, 8), protocol=st.sampled_from(PROTOCOLS))
def test_forecasts_equal_to_the_gt_score_zero(seed: int, n: int, protocol: str) -> None:
    g, _ = _scene(seed, n)
    p = MotionPreds(g.sample, g.cls, g.center_m.copy(), np.linspace(0.95, 0.7, len(g)),
                    np.repeat(g.future_m[:, None], 6, axis=1))
    for c, v in _all_values(g, p, protocol).items():
        for k in ("minADE", "minFDE", "MR"):
            assert v[k] == 0.0 or np.isnan(v[k]), (c, k, v)


@settings(max_examples=20, deadline=None)
@given(seed=st.integers(0, 10_000), n=st.integers(1, 8), protocol=st.sampled_from(PROTOCOLS),
       yaw=st.floats(-np.pi, np.pi), tx=st.floats(-1000, 1000), ty=st.floats(-1000, 1000))
def test_rigid_transform_of_the_scene_changes_nothing(seed: int, n: int, protocol: str, yaw: float, tx: float,
                                                      ty: float) -> None:
    g, p = _scene(seed, n)
    a = _all_values(g, p, protocol)
    b = _all_values(*_moved(g, p, yaw, np.array([tx, ty])), protocol)
    for c in a:
        for k in a[c]:
            assert a[c][k] == pytest.approx(b[c][k], abs=1e-9, nan_ok=True), (c, k)


@settings(max_examples=20, deadline=None)
@given(seed=st.integers(0, 10_000), n=st.integers(1, 8), protocol=st.sampled_from(PROTOCOLS),
       perm_seed=st.integers(0, 1000))
def test_permuting_predictions_with_distinct_scores_changes_nothing(seed: int, n: int, protocol: str,
                                                                    perm_seed: int) -> None:
    g, p = _scene(seed, n)
    perm = np.random.default_rng(perm_seed).permutation(len(p))
    q = MotionPreds(p.sample[perm], p.cls[perm], p.center_m[perm], p.score[perm], p.trajs_m[perm])
    a, b = _all_values(g, p, protocol), _all_values(g, q, protocol)
    for c in a:
        for k in a[c]:
            assert a[c][k] == pytest.approx(b[c][k], abs=1e-12, nan_ok=True), (c, k)


def test_vad_averages_the_first_n_steps_whatever_the_flags() -> None:
    """VAD counts n valid flags and averages the *first* n steps; a masked step holds the previous position
    (VAD's zero offset). GT steps 1..6 with step 3 masked: n = 5, steps 1..5 averaged, step 3's GT = step 2's
    position (0, 2). A forecast equal to the true positions errs 1 m at step 3 only: ADE 1 / 5; no FDE (not all 6
    valid), so no hit and N_gt 0 (EPA NaN)."""
    ok = [True, True, False, True, True, True] + [False] * 6
    g = gt_of([(0, 0, "car", FUT, ok)])
    v = values(g, preds([(0.3, 0, "car", 0.9, modes(FUT))]), "vad")
    assert v["minADE"] == pytest.approx(1 / 5)
    assert np.isnan(v["minFDE"]) and np.isnan(v["EPA"])
