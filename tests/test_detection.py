"""nuScenes detection metrics: hand-computed cases and the devkit's golden numbers."""

from __future__ import annotations

import json
import math
import sys
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pytest

from hipad_data.geometry import quat_from_yaw, quat_to_matrix
from hipad_data.metrics.detection import (
    CLASS_INDEX,
    DetBoxes,
    DetectionConfig,
    EvalScene,
    accumulate,
    calc_ap,
    class_metrics,
    filter_mask,
    point_counts,
)
from hipad_data.metrics.detection.evaluate import cummean, match_class
from hipad_data.metrics.prediction_scan import scan_boxes

GOLDEN = Path(__file__).parent / "golden" / "detection_devkit.json"


def boxes(xy, cls=0, score=None, sample=None):  # type: ignore[no-untyped-def]
    n = len(xy)
    return DetBoxes(np.asarray(sample if sample is not None else np.zeros(n), np.int64), np.full(n, cls, np.int64),
                    np.concatenate([np.asarray(xy, float), np.zeros((n, 1))], 1), np.ones((n, 3)), np.zeros(n),
                    np.zeros((n, 2)), np.full(n, -1, np.int64),
                    np.asarray(score if score is not None else np.ones(n), float), np.full(n, 1, np.int64),
                    np.zeros(n, bool))


@pytest.mark.parametrize(("pred_xy", "scores", "target_ap"), [
    ([[0, 0], [10, 0]], [1.0, 1.0], 1.0),  # both GT found
    # Recall 0.5 with precision 1: np.interp gives precision 1 on the recall bins 0 .. 0.50 and 0 after
    # (right=0); calc_ap averages bins 11 .. 100 (90 bins, 40 of them at 1 - 0.1) and divides by 0.9: 40 / 90.
    ([[0, 0]], [1.0], 40 / 90),
    ([[50, 50]], [1.0], 0.0),  # no match
], ids=["perfect", "half-recall", "miss"])
def test_ap_hand_computed(pred_xy, scores, target_ap) -> None:  # type: ignore[no-untyped-def]
    gt = boxes([[0, 0], [10, 0]])
    md = accumulate(gt, boxes(pred_xy, score=scores), 1, 0, "car", 2.0)
    ap = calc_ap(md, 0.1, 0.1)
    assert ap == pytest.approx(target_ap, abs=1e-12)


def test_greedy_matching_order_and_ties() -> None:
    # Two predictions near one GT: the higher score wins; with equal scores the later prediction is visited first.
    gt = boxes([[0, 0]])
    a = accumulate(gt, boxes([[0.4, 0], [0.1, 0]], score=[0.9, 0.5]), 1, 0, "car", 2.0)
    b = accumulate(gt, boxes([[0.4, 0], [0.1, 0]], score=[0.5, 0.5]), 1, 0, "car", 2.0)
    assert a.errors["trans_err"][0] == pytest.approx(0.4)
    assert b.errors["trans_err"][0] == pytest.approx(0.1)


def test_matching_stays_within_samples() -> None:
    """Two GT boxes at (0, 0), one in sample 0 and one in sample 1; two predictions, both in sample 0, equal
    scores. The later one (0.2 m off) is visited first and takes sample 0's GT; the other cannot take sample 1's
    GT: TP, FP. Precision [1, 0.5] at recall [0.5, 0.5]; np.interp on the 101 recall bins gives 1 below 0.5,
    fp[-1] = 0.5 at exactly 0.5 (x == xp[-1]) and 0 above (right=0). calc_ap over bins 11 .. 100 (0.11 .. 1.00):
    39 bins at 1 - 0.1 = 0.9, one at 0.5 - 0.1 = 0.4, 50 at 0: (39 * 0.9 + 0.4) / 90 / 0.9 = 35.5 / 81.
    (Were the matching across samples, both would be TPs and AP 1.)"""
    gt = boxes([[0, 0], [0, 0]], sample=[0, 1])
    pred = boxes([[0, 0], [0.2, 0]], sample=[0, 0])
    md = accumulate(gt, pred, 2, 0, "car", 2.0)
    np.testing.assert_array_equal(md.precision[48:53], [1.0, 1.0, 0.5, 0.0, 0.0])
    assert calc_ap(md, 0.1, 0.1) == pytest.approx(35.5 / 81, abs=1e-15)
    assert md.errors["trans_err"][0] == pytest.approx(0.2, abs=1e-15)  # the first match is the 0.2 m one


@pytest.mark.parametrize(("offset_m", "tp"), [(0.5, {0.5: False, 1.0: True}), (0.25, {0.5: True, 1.0: True}),
                                              (1.0, {0.5: False, 1.0: False})])
def test_match_threshold_is_strict(offset_m: float, tp: dict[float, bool]) -> None:
    """The devkit matches when ``min_dist < dist_th`` (algo.py ``is_match = min_dist < dist_th``): a prediction
    exactly 0.5 m from its GT (sqrt(0.25) is exactly 0.5) is a false positive at 0.5 m and a TP at 1 m. One GT,
    one prediction: a TP gives AP 1 (precision 1 on every recall bin), a miss AP 0."""
    gt = boxes([[3.0, 4.0]])
    pred = boxes([[3.0 + offset_m, 4.0]])
    for th, want in tp.items():
        _, matched = match_class(gt, pred, 1, th)
        assert (matched[0] >= 0) == want, th
        assert calc_ap(accumulate(gt, pred, 1, 0, "car", th), 0.1, 0.1) == pytest.approx(float(want), abs=1e-15)


def test_cummean_nan_rules() -> None:
    np.testing.assert_array_equal(cummean(np.array([np.nan, np.nan])), [1.0, 1.0])
    np.testing.assert_allclose(cummean(np.array([np.nan, 2.0, 4.0])), [0.0, 2.0, 3.0])


def test_no_gt_and_undefined_tp_metrics() -> None:
    cfg = DetectionConfig()
    gt = boxes([[0, 0]], cls=cfg.class_names.index("traffic_cone"))
    r = class_metrics(gt, boxes([[0, 0]], cls=cfg.class_names.index("traffic_cone")), 1, cfg)
    assert math.isnan(r.label_tp["traffic_cone"]["vel_err"]) and math.isnan(r.label_tp["barrier"]["attr_err"])
    assert r.label_aps["car"][2.0] == 0.0 and r.label_tp["car"]["trans_err"] == 1.0


@pytest.fixture(scope="module")
def golden_run(tmp_path_factory: pytest.TempPathFactory):  # type: ignore[no-untyped-def]
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
    import detection_reference_check as ref

    tmp = tmp_path_factory.mktemp("det")
    _, cache, preds = ref.build(tmp)
    return ref, cache, preds


def test_devkit_golden_numbers(golden_run) -> None:  # type: ignore[no-untyped-def]
    """Every number of the four golden prediction sets equals nuscenes-devkit 1.2.0 to 1e-9."""
    ref, cache, preds = golden_run
    golden = json.loads(GOLDEN.read_text())
    assert golden["synth"] == ref.SYNTH
    for p in preds:
        assert scan_boxes(p, 500) is not None, p  # the numbers come from the fast reader
        want = golden["sets"][p.stem]
        bad = ref.compare(want, ref.ours_flat(ref.ours(cache, p)))
        assert bad == [], (p.stem, bad[:5])


def _scene(ego_xy: list[list[float]], racks: Sequence[tuple[int, list[float], list[float], float]] = ()) -> EvalScene:
    """An EvalScene: per sample the ego xy; racks as (sample, centre, (w, l, h), yaw)."""
    return EvalScene([f"s{i}" for i in range(len(ego_xy))], np.asarray(ego_xy, float),
                     np.array([r[0] for r in racks], np.int64), np.array([r[1] for r in racks], float).reshape(-1, 3),
                     np.array([r[2] for r in racks], float).reshape(-1, 3),
                     quat_to_matrix(quat_from_yaw(np.array([r[3] for r in racks], float))).reshape(-1, 3, 3))


def _classed(xy: list[list[float]], names: list[str], num_pts: list[int] | None = None) -> DetBoxes:
    b = boxes(xy)
    return DetBoxes(b.sample, np.array([CLASS_INDEX[n] for n in names], np.int64), b.translation_m, b.size_wlh_m,
                    b.yaw_rad, b.velocity_mps, b.attribute, b.score,
                    np.asarray(num_pts if num_pts is not None else [1] * len(xy), np.int64), b.velocity_missing)


def test_range_filter_is_strict_and_by_name() -> None:
    """The devkit keeps ``box.ego_dist < max_dist[name]`` (loaders.py filter_eval_boxes). Ego at (100, 200):
    offsets (30, 40) and (24, 32) are exactly 50 m and 40 m away (3-4-5 triangles, exact in floating point).
    The config lists its classes in reverse order and gives pedestrians 45 m: ranges are looked up by name, so a
    pedestrian 44.9 m away is kept and a car at exactly 50 m is dropped whatever the key order."""
    ranges = {**DetectionConfig().class_range, "pedestrian": 45.0}
    cfg = DetectionConfig(class_range=dict(reversed(list(ranges.items()))))
    xy = [[130, 240], [130, 239.99], [124, 232], [100 + 44.9, 200], [100 + 45, 200], [127, 236], [118, 224]]
    names = ["car", "car", "pedestrian", "pedestrian", "pedestrian", "barrier", "barrier"]
    # distances: 50, 49.99.., 40, 44.9, 45, 45, 30
    keep = filter_mask(_classed(xy, names), _scene([[100, 200]]), cfg)
    assert keep.tolist() == [False, True, True, True, False, False, False]


def test_bike_rack_filter() -> None:
    """Bicycles and motorcycles whose centre lies in a bike rack of their sample are dropped (devkit
    ``points_in_box``, bounds inclusive); other classes and other samples are not. Rack in sample 0 at (10, 0, 0.5),
    w 2, l 4, h 1, turned 90 degrees: it spans x 9 .. 11, y -2 .. 2, z 0 .. 1."""
    scene = _scene([[0, 0], [0, 0]], [(0, [10.0, 0.0, 0.5], [2.0, 4.0, 1.0], np.pi / 2)])
    xy = [[10.0, 1.5], [10.5, -1.9], [11.0, 2.0], [11.5, 0.0], [10.0, 0.0], [10.0, 1.5]]
    b = _classed(xy, ["bicycle", "motorcycle", "bicycle", "bicycle", "car", "bicycle"])
    b = DetBoxes(np.array([0, 0, 0, 0, 0, 1]), b.cls, b.translation_m + np.array([0, 0, 0.5]), b.size_wlh_m,
                 b.yaw_rad, b.velocity_mps, b.attribute, b.score, b.num_pts, b.velocity_missing)
    # inside, inside, on the corner (inclusive), outside in x, a car inside, the same point in sample 1; the first
    # five give the same answers through nuscenes-devkit 1.2.0 points_in_box (Box([10, 0, 0.5], [2, 4, 1],
    # Quaternion(axis=[0, 0, 1], angle=pi / 2))): True, True, True, False, True.
    assert filter_mask(b, scene, DetectionConfig()).tolist() == [False, False, False, True, True, True]


def test_point_counts_unknown_is_kept() -> None:
    """GT ``num_pts`` from lidar and radar counts, -1 meaning unknown (boxes.point_counts): both unknown ->
    unknown (-1, kept: the devkit drops only ``num_pts == 0``); one known -> the known one (Bench2Drive: CARLA's
    lidar count, no radar), so a known 0 beside an unknown is dropped; both known -> the sum (nuScenes)."""
    lidar = np.array([5, 0, -1, -1, 0, -1, 0])
    radar = np.array([2, 0, -1, 3, -1, 0, 4])
    counts = point_counts(lidar, radar)
    assert counts.tolist() == [7, 0, -1, 3, 0, 0, 4]
    keep = filter_mask(_classed([[1.0, 0.0]] * 7, ["car"] * 7, counts.tolist()), _scene([[0, 0]]), DetectionConfig())
    assert keep.tolist() == [True, False, True, True, False, False, True]


def test_zero_point_gt_makes_a_perfect_copy_score_below_one() -> None:
    """The devkit quirk behind the golden 'perfect' set (mAP below 1): GT boxes known to hold no point are dropped,
    but a prediction is never dropped for points, so copying such a GT box gives a false positive. GT: a car with
    points at (0, 0) and one with none at (10, 0); the copies in file order (0, 0) then (10, 0), equal scores: the
    later copy is visited first (FP), then the other (TP). tp [0, 1], fp [1, 1]: precision [0, 0.5] at recall
    [0, 1]; on the recall bins r, precision 0.5 r. calc_ap over r = 0.11 .. 1.00 of max(0.5 r - 0.1, 0): zero up
    to r = 0.20, then 0.5 * (0.21 + ... + 1.00) - 0.1 * 80 = 0.5 * 48.4 - 8 = 16.2; 16.2 / 90 / 0.9 = 0.2."""
    gt = _classed([[0.0, 0.0], [10.0, 0.0]], ["car", "car"], [12, 0])
    scene = _scene([[0, 0]])
    gt_f = gt.take(filter_mask(gt, scene, DetectionConfig()))
    pred = _classed([[0.0, 0.0], [10.0, 0.0]], ["car", "car"], [-1, -1])
    pred = pred.take(filter_mask(pred, scene, DetectionConfig()))
    assert len(gt_f) == 1 and len(pred) == 2
    md = accumulate(gt_f, pred, 1, CLASS_INDEX["car"], "car", 2.0)
    assert calc_ap(md, 0.1, 0.1) == pytest.approx(0.2, abs=1e-15)


def test_detection_tables_hand_computed() -> None:
    """GT at (0, 0) and (10, 0) in sample 0. Predictions (file order): 0.7 m off the first GT (score 0.9), 0.3 m
    off the second (0.8), a far false positive (0.5), one in sample 1 (0.4), one dropped by the filter (0.95)."""
    from hipad_data.metrics.detection.tables import detection_tables

    cfg = DetectionConfig()
    gt = boxes([[0, 0], [10, 0]])
    pred = boxes([[0.7, 0], [10, 0.3], [50, 0], [3, 3], [0, 0]], score=[0.9, 0.8, 0.5, 0.4, 0.95],
                 sample=[0, 0, 0, 1, 1])
    kept = np.array([True, True, True, True, False])
    matches = class_metrics(gt, pred.take(kept), 2, cfg).matching
    assert sorted(matches) == [(0, th) for th in cfg.dist_ths]  # only car has GT
    t = detection_tables(gt, pred, kept, matches, cfg, ["s0", "s1"])
    b = t["detection_boxes"]
    assert b["token"].tolist() == ["s0", "s0", "s0", "s1", "s1"] and b["box"].tolist() == [0, 1, 2, 0, 1]
    assert b["tp@0.5"].tolist() == [False, True, False, False, False]
    assert b["tp@1.0"].tolist() == [True, True, False, False, False]
    assert b["tp@4.0"].tolist() == [True, True, False, False, False]
    np.testing.assert_allclose(b["trans_err"][:2], [0.7, 0.3], atol=1e-12)
    assert np.isnan(b["trans_err"][2:]).all()
    np.testing.assert_allclose(b["scale_err"][:2], 0.0, atol=1e-12)  # equal unit boxes
    s = t["detection_per_sample"]
    assert s["token"].tolist() == ["s0", "s1"] and s["class"].tolist() == ["car", "car"]
    assert s["gt"].tolist() == [2, 0] and s["pred"].tolist() == [3, 1]  # the dropped box is not counted
    assert s["tp@0.5"].tolist() == [1, 0] and s["tp@2.0"].tolist() == [2, 0]
