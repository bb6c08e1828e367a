"""nuScenes detection metrics: hand-computed cases and the devkit's golden numbers."""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path

import numpy as np
import pytest

from hipad_data.metrics.detection.config import DetectionConfig
from hipad_data.metrics.detection.evaluate import DetBoxes, accumulate, calc_ap, cummean, evaluate_detection
from hipad_data.metrics.prediction_scan import scan_boxes

GOLDEN = Path(__file__).parent / "golden" / "detection_devkit.json"


def boxes(xy, cls=0, score=None, sample=None):  # type: ignore[no-untyped-def]
    n = len(xy)
    return DetBoxes(np.asarray(sample if sample is not None else np.zeros(n), np.int64), np.full(n, cls, np.int64),
                    np.concatenate([np.asarray(xy, float), np.zeros((n, 1))], 1), np.ones((n, 3)), np.zeros(n),
                    np.zeros((n, 2)), np.full(n, -1, np.int64),
                    np.asarray(score if score is not None else np.ones(n), float), np.full(n, 1, np.int64))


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
    gt = boxes([[0, 0], [0, 0]], sample=[0, 1])
    pred = boxes([[0, 0], [0.2, 0]], sample=[0, 0])
    md = accumulate(gt, pred, 2, 0, "car", 2.0)
    assert md.precision[1] == pytest.approx(1.0) and md.recall[-1] == 1.0
    assert calc_ap(md, 0.1, 0.1) < 0.6  # the second prediction cannot take sample 1's GT


def test_cummean_nan_rules() -> None:
    np.testing.assert_array_equal(cummean(np.array([np.nan, np.nan])), [1.0, 1.0])
    np.testing.assert_allclose(cummean(np.array([np.nan, 2.0, 4.0])), [0.0, 2.0, 3.0])


def test_no_gt_and_undefined_tp_metrics() -> None:
    cfg = DetectionConfig()
    gt = boxes([[0, 0]], cls=cfg.class_names.index("traffic_cone"))
    r = evaluate_detection(gt, boxes([[0, 0]], cls=cfg.class_names.index("traffic_cone")), 1, cfg)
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
    # The devkit quirk: copying every GT box, zero-point ones included, scores below 1.
    assert golden["sets"]["perfect"]["mAP"] < 0.95


def test_detection_tables_hand_computed() -> None:
    """GT at (0, 0) and (10, 0) in sample 0. Predictions (file order): 0.7 m off the first GT (score 0.9), 0.3 m
    off the second (0.8), a far false positive (0.5), one in sample 1 (0.4), one dropped by the filter (0.95)."""
    from hipad_data.metrics.detection.tables import detection_tables

    cfg = DetectionConfig()
    gt = boxes([[0, 0], [10, 0]])
    pred = boxes([[0.7, 0], [10, 0.3], [50, 0], [3, 3], [0, 0]], score=[0.9, 0.8, 0.5, 0.4, 0.95],
                 sample=[0, 0, 0, 1, 1])
    kept = np.array([True, True, True, True, False])
    matches: dict = {}  # type: ignore[type-arg]
    evaluate_detection(gt, pred.take(kept), 2, cfg, matches)
    assert sorted(matches) == [(0, th) for th in cfg.dist_ths]  # only car has GT
    t = detection_tables(gt, pred, kept, matches, cfg, ["s0", "s1"], np.array([0, 1, 2, 0, 1]))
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
