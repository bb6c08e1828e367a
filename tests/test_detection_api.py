"""The in-memory detection API: DetBoxes.from_arrays, gt_boxes, evaluate_detection -> DetectionResult.

Golden numbers: nuscenes-devkit 1.2.0 (tests/golden/detection_devkit.json, see benchmarks/detection_reference_check.py);
the rest is worked out by hand in the docstrings.
"""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from hipad_data.cache import ClipStore
from hipad_data.errors import HipadInputError
from hipad_data.geometry import quat_from_yaw
from hipad_data.metrics.detection import (
    ATTRIBUTE_INDEX,
    CLASS_INDEX,
    DetBoxes,
    DetectionConfig,
    DetectionGT,
    EvalScene,
    evaluate_detection,
    gt_boxes,
    yaw_of,
)

GOLDEN = Path(__file__).parent / "golden" / "detection_devkit.json"


def _scene(n_samples: int = 1) -> EvalScene:
    """Egos at the origin, no bike rack."""
    return EvalScene([f"s{i}" for i in range(n_samples)], np.zeros((n_samples, 2)), np.zeros(0, np.int64),
                     np.zeros((0, 3)), np.zeros((0, 3)), np.zeros((0, 3, 3)))


def test_from_arrays_converts_names_and_defaults() -> None:
    b = DetBoxes.from_arrays(sample=[0, 1], cls=["car", "barrier"], translation_m=[[1, 2, 3], [4, 5, 6]],
                             size_wlh_m=[[2, 4, 1.5], [0.5, 2, 1]], yaw_rad=[0.1, -0.2], score=[0.9, 0.4],
                             velocity_mps=[[1.0, 0.0], [np.nan, np.nan]], attribute=["vehicle.moving", ""])
    assert b.cls.tolist() == [CLASS_INDEX["car"], CLASS_INDEX["barrier"]] and b.cls.dtype == np.int64
    assert b.attribute.tolist() == [ATTRIBUTE_INDEX["vehicle.moving"], -1]
    assert b.translation_m.dtype == np.float64 and b.translation_m.tolist() == [[1, 2, 3], [4, 5, 6]]
    assert b.num_pts.tolist() == [-1, -1]  # unknown, as for every prediction
    assert b.velocity_missing.tolist() == [False, True]  # an all-NaN velocity is no velocity
    c = DetBoxes.from_arrays(sample=np.array([0], np.int32), cls=np.array([3]), translation_m=np.zeros((1, 3)),
                             size_wlh_m=np.ones((1, 3)), yaw_rad=[0.0], score=[1.0])
    assert c.attribute.tolist() == [-1] and c.velocity_missing.tolist() == [True] and np.isnan(c.velocity_mps).all()
    empty = DetBoxes.from_arrays(sample=[], cls=[], translation_m=np.zeros((0, 3)), size_wlh_m=np.zeros((0, 3)),
                                 yaw_rad=[], score=[])
    assert len(empty) == 0


def _one(**over: Any) -> dict[str, Any]:
    args: dict[str, Any] = {"sample": [0], "cls": ["car"], "translation_m": [[0.0, 0.0, 0.0]],
                            "size_wlh_m": [[2.0, 4.0, 1.5]], "yaw_rad": [0.0], "score": [0.5]}
    args.update(over)
    return args


@pytest.mark.parametrize(("over", "field", "words"), [
    ({"sample": [-1]}, "sample", "must be >= 0"),
    ({"sample": [0.0]}, "sample", "expected integers"),
    ({"cls": ["ufo"]}, "cls", "unknown name 'ufo'"),
    ({"cls": [10]}, "cls", "class indices must lie in 0 .. 9"),
    ({"attribute": ["ufo.flying"]}, "attribute", "unknown name"),
    ({"attribute": [8]}, "attribute", "-1 .. 7"),
    ({"translation_m": [[0.0, 0.0]]}, "translation_m", "expected shape (1, 3)"),
    ({"translation_m": [[np.nan, 0.0, 0.0]]}, "translation_m", "non-finite"),
    ({"size_wlh_m": [[0.0, 1.0, 1.0]]}, "size_wlh_m", "sizes must be > 0"),
    ({"yaw_rad": [np.inf]}, "yaw_rad", "non-finite"),
    ({"score": [True]}, "score", "expected numbers"),
    ({"score": [0.1, 0.2]}, "score", "expected shape (1), got (2,)"),
    ({"velocity_mps": [[1.0, 2.0, 3.0]]}, "velocity_mps", "expected shape (1, 2)"),
    ({"num_pts": [-2]}, "num_pts", "or -1 (unknown)"),
], ids=["negative sample", "float sample", "unknown class", "class index", "unknown attribute", "attribute index",
        "short translation", "NaN translation", "zero size", "infinite yaw", "bool score", "score length",
        "velocity width", "point count"])
def test_from_arrays_names_the_field(over: dict[str, Any], field: str, words: str) -> None:
    with pytest.raises(HipadInputError) as err:
        DetBoxes.from_arrays(**_one(**over))
    assert err.value.field == f"DetBoxes.{field}" and words in err.value.reason, str(err.value)


def test_validate_catches_a_box_built_directly() -> None:
    b = DetBoxes.from_arrays(**_one())
    bad = DetBoxes(b.sample, b.cls, b.translation_m.astype(np.float32), b.size_wlh_m, b.yaw_rad, b.velocity_mps,
                   b.attribute, b.score, b.num_pts, b.velocity_missing)
    with pytest.raises(HipadInputError, match="expected dtype float64") as err:
        bad.validate()
    assert err.value.field == "DetBoxes.translation_m"
    with pytest.raises(HipadInputError):  # evaluate_detection checks what it is given
        evaluate_detection(bad, DetectionGT(b, _scene()), DetectionConfig())


def _hand_case() -> tuple[DetBoxes, DetectionGT]:
    """One sample, ego at the origin. GT: a car at (5, 0) with 5 points and an attribute. Predictions: (0) the
    exact copy (score 0.6), (1) a car 60 m away (0.9: outside the car range of 50 m, dropped by the filter), (2) a
    pedestrian at (3, 3) without velocity (0.2, kept: no pedestrian GT)."""
    gt = DetBoxes.from_arrays(sample=[0], cls=["car"], translation_m=[[5.0, 0.0, 0.5]], size_wlh_m=[[2.0, 4.0, 1.5]],
                              yaw_rad=[0.3], score=[0.0], velocity_mps=[[1.0, 0.0]], attribute=["vehicle.moving"],
                              num_pts=[5])
    pred = DetBoxes.from_arrays(
        sample=[0, 0, 0], cls=["car", "car", "pedestrian"], translation_m=[[5.0, 0.0, 0.5], [60.0, 0.0, 0.5],
                                                                           [3.0, 3.0, 0.5]],
        size_wlh_m=[[2.0, 4.0, 1.5], [2.0, 4.0, 1.5], [0.6, 0.6, 1.7]], yaw_rad=[0.3, 0.0, 0.0],
        score=[0.6, 0.9, 0.2], velocity_mps=[[1.0, 0.0], [0.0, 0.0], [np.nan, np.nan]],
        attribute=["vehicle.moving", "vehicle.moving", ""])
    return pred, DetectionGT(gt, _scene())


def test_evaluate_detection_hand_computed() -> None:
    """Car: one GT, its exact copy the only kept car (the 60 m one is dropped, else it would be a false positive
    ranked first): precision 1 at recall 1 on every recall bin, so AP 1 at each threshold, TP errors 0. The
    other nine classes have no GT: AP 0 and TP errors 1, the undefined ones NaN (traffic_cone: attr, vel,
    orient; barrier: attr, vel). mAP = 1 / 10. The nan-aware means over classes: mATE = mASE = 9 / 10 (nine
    ones, car 0), mAOE = 8 / 9 (traffic_cone undefined), mAVE = mAAE = 7 / 8 (traffic_cone and barrier
    undefined). NDS = (5 mAP + sum of (1 - mTP)) / 10 = (0.5 + 0.1 + 0.1 + 1/9 + 1/8 + 1/8) / 10."""
    pred, gt = _hand_case()
    r = evaluate_detection(pred, gt, DetectionConfig())
    rep = r.to_report()
    assert list(rep) == ["mAP", "NDS", "mATE", "mASE", "mAOE", "mAVE", "mAAE", "per_class", "gt_boxes",
                         "gt_boxes_unknown_points", "gt_boxes_without_attribute", "pred_boxes_without_velocity",
                         "notes"]
    assert rep["mAP"] == pytest.approx(0.1, abs=1e-15)
    want = {"mATE": 0.9, "mASE": 0.9, "mAOE": 8 / 9, "mAVE": 7 / 8, "mAAE": 7 / 8}
    for k, v in want.items():
        assert rep[k] == pytest.approx(v, abs=1e-15), k
    assert rep["NDS"] == pytest.approx((0.5 + 0.1 + 0.1 + 1 / 9 + 1 / 8 + 1 / 8) / 10, abs=1e-15)
    car = rep["per_class"]["car"]
    got = [car[k] for k in ("AP", "AP@0.5", "AP@1.0", "AP@2.0", "AP@4.0", "ATE", "ASE", "AOE", "AVE", "AAE")]
    assert got == pytest.approx([1.0, 1.0, 1.0, 1.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0], abs=1e-15)  # (0.9 / 0.9)
    cone = rep["per_class"]["traffic_cone"]
    assert cone["AP"] == 0.0 and cone["ATE"] == 1.0 and math.isnan(cone["AOE"]) and math.isnan(cone["AAE"])
    assert (rep["gt_boxes"], rep["gt_boxes_unknown_points"], rep["gt_boxes_without_attribute"],
            rep["pred_boxes_without_velocity"]) == (1, 0, 0, 1)
    assert len(rep["notes"]) == 1 and rep["notes"][0].startswith("1 predicted boxes have no velocity")
    b = r.per_box
    assert b["token"].tolist() == ["s0"] * 3 and b["box"].tolist() == [0, 1, 2]
    assert b["class"].tolist() == ["car", "car", "pedestrian"] and b["kept"].tolist() == [True, False, True]
    assert b["tp@0.5"].tolist() == [True, False, False] and b["trans_err"][0] == 0.0
    assert np.isnan(b["trans_err"][1:]).all()
    s = r.per_sample
    assert s["class"].tolist() == ["car", "pedestrian"] and s["gt"].tolist() == [1, 0]
    assert s["pred"].tolist() == [1, 1] and s["tp@4.0"].tolist() == [1, 0]  # the dropped car is not counted
    assert set(r.tables()) == {"detection_boxes", "detection_per_sample"}
    assert r.matches.kept.tolist() == [True, False, True]


@pytest.mark.parametrize("case", ["sample outside the GT", "too many boxes"])
def test_evaluate_detection_refuses(case: str) -> None:
    pred, gt = _hand_case()
    cfg = DetectionConfig()
    if case == "sample outside the GT":
        pred = DetBoxes(pred.sample + np.array([0, 0, 1]), *(getattr(pred, f) for f in (
            "cls", "translation_m", "size_wlh_m", "yaw_rad", "velocity_mps", "attribute", "score", "num_pts",
            "velocity_missing")))
        words, record = "row 2 is of sample 1; the GT has 1 samples", ""
    else:
        cfg = DetectionConfig(max_boxes_per_sample=2)
        words, record = "3 boxes; at most 2 per sample", "s0"
    with pytest.raises(HipadInputError) as err:
        evaluate_detection(pred, gt, cfg)
    assert err.value.field == "DetBoxes.sample" and err.value.reason == words and err.value.record == record


@pytest.fixture(scope="module")
def golden_run(tmp_path_factory: pytest.TempPathFactory):  # type: ignore[no-untyped-def]
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
    import detection_reference_check as ref

    _, cache, preds = ref.build(tmp_path_factory.mktemp("det-api"))
    return ref, cache, preds


def _boxes_of_file(path: Path, tokens: list[str]) -> DetBoxes:
    """The submission's boxes as arrays, straight from the JSON (not through the file reader)."""
    doc = json.loads(path.read_text())
    index = {t: i for i, t in enumerate(tokens)}
    rows = [(index[t], b) for t, boxes in doc["results"].items() for b in boxes]
    vel = [b.get("velocity") or [math.nan, math.nan] for _, b in rows]
    return DetBoxes.from_arrays(
        sample=[s for s, _ in rows], cls=[b["detection_name"] for _, b in rows],
        translation_m=[b["translation"] for _, b in rows], size_wlh_m=[b["size"] for _, b in rows],
        yaw_rad=yaw_of(np.array([b["rotation"] for _, b in rows], float)),
        score=[b["detection_score"] for _, b in rows],
        velocity_mps=vel, attribute=[b["attribute_name"] for _, b in rows])


def test_in_memory_equals_the_devkit(golden_run) -> None:  # type: ignore[no-untyped-def]
    """gt_boxes + DetBoxes.from_arrays + evaluate_detection, with no file reader, give every number of the golden
    prediction sets as nuscenes-devkit 1.2.0 to 1e-9."""
    ref, cache, preds = golden_run
    golden = json.loads(GOLDEN.read_text())
    store = ClipStore(cache)
    clips = [store.read(c) for c in sorted(store.clip_ids())]
    cfg = DetectionConfig()
    gt = gt_boxes(clips, cfg)
    assert gt.tokens == [str(t) for c in clips for t in c.keyframes.token]
    for p in preds:
        result = evaluate_detection(_boxes_of_file(p, gt.tokens), gt, cfg)
        bad = ref.compare(golden["sets"][p.stem], ref.ours_flat(result.to_report()))
        assert bad == [], (p.stem, bad[:5])


def test_yaw_of_is_the_devkit_quaternion_yaw() -> None:
    """quaternion_yaw of a yaw-only quaternion is the yaw; of a non-normalised one (x2) the same."""
    yaw = np.array([0.0, 0.5, -3.0])
    np.testing.assert_allclose(yaw_of(2 * quat_from_yaw(yaw)), yaw, atol=1e-12)


@pytest.mark.parametrize("over", [
    {"cls": [9]}, {"cls": [0]}, {"attribute": [-1]}, {"attribute": [7]}, {"attribute": [0]}, {"num_pts": [-1]},
    {"num_pts": [0]}, {"sample": [0]}, {"size_wlh_m": [[1e-6, 1e-6, 1e-6]]},
    {"velocity_mps": [[np.nan, np.nan]]}, {"score": [0.0]},
], ids=["last class", "first class", "no attribute", "last attribute", "first attribute", "unknown points",
        "zero points", "first sample", "tiny size", "no velocity", "zero score"])
def test_from_arrays_accepts_every_boundary_value(over: dict[str, Any]) -> None:
    b = DetBoxes.from_arrays(**_one(**over))
    assert b.problems() == []
    key = next(iter(over))
    assert np.array_equal(getattr(b, key), np.asarray(over[key]), equal_nan=True)


@pytest.mark.parametrize(("field", "value", "words"), [
    ("cls", np.array([-1]), "class indices must lie in 0 .. 9 (CLASS_INDEX); row 0 holds -1"),
    ("attribute", np.array([-2]), "attribute indices must lie in -1 .. 7 (ATTRIBUTE_INDEX, -1: none); row 0 holds -2"),
    ("num_pts", np.array([-5]), "point counts must be >= 0, or -1 (unknown); row 0 holds -5"),
    ("size_wlh_m", np.array([[1.0, -1.0, 1.0]]), "sizes must be > 0 m; row 0 holds [1.0, -1.0, 1.0]"),
    ("velocity_missing", np.array([1]), "expected dtype bool, got int64"),
])
def test_problems_of_boxes_built_directly(field: str, value: Any, words: str) -> None:
    import dataclasses

    b = dataclasses.replace(DetBoxes.from_arrays(**_one()), **{field: value})
    found = b.problems()
    assert [(p.field, p.message) for p in found] == [(field, words)]
