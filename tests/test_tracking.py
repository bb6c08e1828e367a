"""nuScenes tracking metrics: the devkit's golden numbers, hand-worked cases and properties."""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from cli_checks import assert_one_error_line
from hypothesis import given, settings
from hypothesis import strategies as st
from typer.testing import CliRunner

from hipad_data.cache import ClipStore
from hipad_data.errors import HipadInputError
from hipad_data.metrics.detection.ground_truth import EvalScene
from hipad_data.metrics.prediction_scan import scan_boxes
from hipad_data.metrics.predictions import load_predictions
from hipad_data.metrics.tracking import TrackBoxes, TrackingConfig, TrackingGT, evaluate_tracking
from hipad_data.metrics.tracking.ground_truth import keep_mask
from hipad_data.metrics.tracking.matching import motmetrics_lsa, pairwise_distances
from hipad_data.metrics.tracking.tracks import interpolate

GOLDEN = Path(__file__).parent / "golden" / "tracking_devkit.json"
HALF_S = 500_000_000  # ns between keyframes (2 Hz)


def _scene(n: int, ego: Any = None) -> EvalScene:
    return EvalScene([f"s{i}" for i in range(n)], np.zeros((n, 2)) if ego is None else np.asarray(ego, float),
                     np.zeros(0, np.int64), np.zeros((0, 3)), np.zeros((0, 3)), np.zeros((0, 3, 3)))


def _boxes(rows: list[tuple[Any, ...]], gt: bool) -> TrackBoxes:
    """rows: (sample, id, x[, score[, y[, class]]])."""
    return TrackBoxes.from_arrays(
        sample=np.array([r[0] for r in rows], np.int64), cls=[r[5] if len(r) > 5 else "car" for r in rows],
        track=[str(r[1]) for r in rows], translation_m=[[r[2], r[4] if len(r) > 4 else 0.0, 0.0] for r in rows],
        score=[-1.0 if gt else r[3] for r in rows], num_pts=[5 if gt else -1 for _ in rows])


def _gt(rows: list[tuple[Any, ...]], n: int, scene_of: Any, ego: Any = None) -> TrackingGT:
    """A TrackingGT of ``rows`` (filtered as tracking_gt filters), ``n`` samples 0.5 s apart."""
    scene = _scene(n, ego)
    b = _boxes(rows, True)
    return TrackingGT(b.take(keep_mask(b, scene, TrackingConfig())), scene, np.asarray(scene_of, np.int64),
                      np.arange(n, dtype=np.int64) * HALF_S)


def _run(n: int, gt: list[tuple[Any, ...]], pred: list[tuple[Any, ...]], scene_of: Any = None) -> dict[str, Any]:
    g = _gt(gt, n, np.zeros(n, np.int64) if scene_of is None else scene_of)
    return evaluate_tracking(_boxes(pred, False), g, TrackingConfig()).to_report()


A4 = [(k, "A", 0.0) for k in range(4)]
B4 = [(k, "B", 20.0) for k in range(4)]


def test_t1_perfect_offset_track() -> None:
    """perception-metrics.md T1: one track 0.5 m off -> AMOTA 1, AMOTP 0.5, MOTA 1, MOTP 0.5."""
    r = _run(4, A4, [(k, "a", 0.5, 0.9) for k in range(4)])["per_class"]["car"]
    assert (r["amota"], r["amotp"], r["mota"], r["motp"]) == (1.0, 0.5, 1.0, 0.5)


def test_t2_switch_is_not_a_recall_tp() -> None:
    """T2: a switch at frame 2 is left out of the thresholds' recall: 29 of 40 thresholds, AMOTA 0.725,
    AMOTP 0.55, MOTA 0.75, recall 1, one IDS."""
    r = _run(4, A4, [(0, "p1", 0, .8), (1, "p1", 0, .8), (2, "p2", 0, .8), (3, "p2", 0, .8), (0, "p3", 10, .3)])
    c = r["per_class"]["car"]
    assert c["amota"] == pytest.approx(0.725, abs=1e-12) and c["amotp"] == pytest.approx(0.55, abs=1e-12)
    assert (c["mota"], c["recall"], c["ids"]) == (0.75, 1.0, 1.0)


def test_t3_false_track_always_kept() -> None:
    """T3 (the false track at x = 45, inside the 50 m range): MOTAR 0.5 on 18 thresholds -> AMOTA 0.225, AMOTP 1.1,
    MOTA 0.25, FAF 50."""
    c = _run(4, A4 + B4, [(k, "a", 0, .9) for k in range(4)] + [(0, "f", 45, .95), (1, "f", 45, .95)])
    r = c["per_class"]["car"]
    assert r["amota"] == pytest.approx(0.225, abs=1e-12) and r["amotp"] == pytest.approx(1.1, abs=1e-12)
    assert r["mota"] == 0.25 and r["faf"] == 50.0


def test_t4_interpolated_thresholds() -> None:
    """T4: the second track enters at the lower thresholds: AMOTP 17 x 0.5 / 40, AMOTA 1."""
    r = _run(4, A4 + B4, [(k, "a", 0, .9) for k in range(4)] + [(k, "b", 21, .6) for k in range(4)])["per_class"]
    assert r["car"]["amota"] == 1.0 and r["car"]["amotp"] == pytest.approx(17 * 0.5 / 40, abs=1e-12)


def test_t5_gap_in_prediction_is_interpolated() -> None:
    """A track on frames 1, 2, 4 of a 6-frame GT track. The devkit interpolates the prediction's gap at frame 3
    (``create_tracks`` interpolates predictions too), so TP 4, FN 2: MOTA 2/3, 25 of 40 thresholds achieved
    (recall <= 4/6) at MOTAR 1 -> AMOTA 0.625, FRAG 0, TID 0.5 s (frame 1), LGD 0.5 s. (The T5 row of
    perception-metrics.md, TP 3 FN 3, leaves the interpolation of the prediction out; the devkit's own code gives
    these numbers: tests/golden/tracking_toys_devkit.json.)"""
    r = _run(6, [(k, "A", 0.0) for k in range(6)], [(k, "a", 0, .7) for k in (1, 2, 4)])["per_class"]["car"]
    assert r["mota"] == pytest.approx(2 / 3, abs=1e-12) and r["amota"] == 0.625
    assert (r["frag"], r["tid"], r["lgd"], r["mt"], r["ml"], r["tp"], r["fn"]) == (0.0, 0.5, 0.5, 0.0, 0.0, 4.0, 2.0)


def test_fragment_and_longest_gap() -> None:
    """Two separate prediction tracks on one GT track leave frames 2-3 uncovered (no interpolation across two
    ids): FRAG 1, LGD 1 s; the second is a switch."""
    pred = [(k, "a", 0, .7) for k in (0, 1)] + [(k, "b", 0, .7) for k in (4, 5)]
    r = _run(6, [(k, "A", 0.0) for k in range(6)], pred)["per_class"]["car"]
    assert (r["frag"], r["lgd"], r["tid"], r["ids"], r["tp"], r["fn"]) == (1.0, 1.0, 0.0, 1.0, 3.0, 2.0)


def test_swapped_interpolation_weights() -> None:
    """The devkit fills a track's gap with swapped weights: x = 0 at t0 and 3 at t3 give 2.0 at t1 and 1.0 at t2
    (a linear fill, ``swap_weights=False``, gives 1.0 and 2.0)."""
    b = _boxes([(0, "A", 0.0, 0.5), (3, "A", 3.0, 0.5)], gt=False)
    out, new = interpolate(b, np.zeros(4, np.int64), np.arange(4, dtype=np.int64) * HALF_S)
    assert out.translation_m[:, 0].tolist() == [0.0, 2.0, 1.0, 3.0] and new.tolist() == [False, True, True, False]
    lin, _ = interpolate(b, np.zeros(4, np.int64), np.arange(4, dtype=np.int64) * HALF_S, swap_weights=False)
    assert lin.translation_m[:, 0].tolist() == [0.0, 1.0, 2.0, 3.0]


def test_class_without_match_gets_worst_values_and_without_gt_nan() -> None:
    """A class with GT and no matched prediction: AMOTA 0, AMOTP 2, the devkit's worst values; a class without
    GT: NaN, left out of the means (the sums see 0)."""
    r = _run(4, A4, [(k, "p", 30, .5, 0, "pedestrian") for k in range(2)])
    car, bus = r["per_class"]["car"], r["per_class"]["bus"]
    assert (car["amota"], car["amotp"], car["motp"], car["faf"], car["tid"], car["lgd"], car["fn"], car["ml"]) == \
        (0.0, 2.0, 2.0, 500.0, 20.0, 20.0, 4.0, 1.0)
    assert math.isnan(car["fp"]) and math.isnan(car["ids"]) and math.isnan(car["frag"])
    assert all(math.isnan(v) for v in bus.values())
    assert r["amota"] == 0.0 and r["fn"] == 4.0


def test_distances_equal_sklearn_form() -> None:
    """The distances are the dot-product form (sklearn's), not hypot: on global coordinates they differ."""
    x = np.array([[1234.567, -987.654], [1000.1, 1000.2]])
    y = np.array([[1234.9, -987.1]])
    d = pairwise_distances(x, y)
    xx, yy = (x * x).sum(1)[:, None], (y * y).sum(1)[None]
    assert np.allclose(d, np.hypot(*(x[:, None] - y[None]).transpose(2, 0, 1)), atol=1e-6)
    assert np.array_equal(d, np.sqrt(np.maximum(-2 * (x @ y.T) + xx + yy, 0)))


def test_lsa_prefers_more_pairs_over_lower_cost() -> None:
    """motmetrics' large constant: two pairs at 1.9 m beat one pair at 0.1 m."""
    nan = np.nan
    rids, cids = motmetrics_lsa(np.array([[0.1, 1.9], [1.9, nan]]))
    assert sorted(zip(rids.tolist(), cids.tolist(), strict=True)) == [(0, 1), (1, 0)]


def _random_scene(seed: int) -> tuple[list[tuple[Any, ...]], int, list[int]]:
    rng = np.random.default_rng(seed)
    n_scenes, per = int(rng.integers(1, 4)), int(rng.integers(3, 9))
    rows: list[tuple[Any, ...]] = []
    for s in range(n_scenes):
        for t in range(int(rng.integers(1, 8))):
            first = int(rng.integers(0, per))
            last = int(rng.integers(first, per))
            x0, y0 = rng.uniform(-30, 30, 2)
            v = rng.normal(0, 1, 2)
            cls = ["car", "pedestrian", "bus"][int(rng.integers(0, 3))]
            for k in range(first, last + 1):
                if rng.random() < 0.2 and first < k < last:
                    continue  # a gap: interpolated in GT and copy alike
                rows.append((s * per + k, f"{s}-{t}", x0 + v[0] * k, 0.0, y0 + v[1] * k, cls))
    return rows, n_scenes * per, [s for s in range(n_scenes) for _ in range(per)]


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 10_000))
def test_perfect_tracks_score_amota_one(seed: int) -> None:
    """Predictions equal to the GT tracks (ids renamed, any scores) score AMOTA 1, MOTA 1, no IDS and MOTP about 0
    (the devkit's dot-product distance of two equal points is sqrt of a rounding residue, up to ~1e-7 m)."""
    gt, n, scene_of = _random_scene(seed)
    rng = np.random.default_rng(seed + 1)
    score = {r[1]: float(rng.uniform(0.1, 1)) for r in gt}
    pred = [(r[0], f"p{r[1]}", r[2], score[r[1]], r[4], r[5]) for r in gt]
    g = _gt(gt, n, scene_of)
    r = evaluate_tracking(_boxes(pred, False), g, TrackingConfig()).to_report()
    assert r["amota"] == 1.0 and r["mota"] == 1.0 and r["ids"] == 0.0 and r["motp"] < 1e-6


@settings(max_examples=20, deadline=None)
@given(st.integers(0, 10_000), st.floats(-math.pi, math.pi), st.floats(-500, 500), st.floats(-500, 500))
def test_rigid_transform_invariance(seed: int, yaw: float, tx: float, ty: float) -> None:
    """Rotating and shifting the whole scene (GT, predictions and ego) changes no number beyond rounding."""
    gt, n, scene_of = _random_scene(seed)
    rng = np.random.default_rng(seed + 2)
    pred = [(r[0], f"p{r[1]}", r[2] + rng.normal(0, 0.6), round(float(rng.uniform(0, 1)), 1), r[4] + rng.normal(0, .6),
             r[5]) for r in gt if rng.random() < 0.9]
    c, s = math.cos(yaw), math.sin(yaw)

    def moved(rows: list[tuple[Any, ...]]) -> list[tuple[Any, ...]]:
        return [(r[0], r[1], c * r[2] - s * r[4] + tx, *r[3:4], s * r[2] + c * r[4] + ty, r[5]) for r in rows]

    ego = np.zeros((n, 2))
    out = []
    for rows_g, rows_p, e in ((gt, pred, ego), (moved(gt), moved(pred), ego + np.array([tx, ty]))):
        g = _gt(rows_g, n, scene_of, e)
        out.append(evaluate_tracking(_boxes(rows_p, False), g, TrackingConfig()).to_report())
    for k in ("amota", "amotp", "mota", "motp", "ids", "frag", "tp", "fp", "fn"):
        a, b = out[0][k], out[1][k]
        assert (math.isnan(a) and math.isnan(b)) or a == pytest.approx(b, abs=1e-7), k


@pytest.fixture(scope="module")
def golden_run(tmp_path_factory: pytest.TempPathFactory):  # type: ignore[no-untyped-def]
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
    import tracking_reference_check as ref

    tmp = tmp_path_factory.mktemp("trk")
    _, cache, preds = ref.build(tmp)
    return ref, cache, preds


def test_devkit_golden_numbers(golden_run) -> None:  # type: ignore[no-untyped-def]
    """Every number (17 metrics over classes and per class) of the four golden submissions equals
    nuscenes-devkit 1.2.0 TrackingEval to 1e-9 (tests/golden/tracking_devkit.json)."""
    ref, cache, preds = golden_run
    golden = json.loads(GOLDEN.read_text())
    assert golden["synth"] == ref.SYNTH
    assert sorted(golden["sets"]) == sorted(p.stem for p in preds)
    for p in preds:
        assert scan_boxes(p, 500) is not None, p  # a plain tracking submission takes the fast reader
        bad = ref.compare(golden["sets"][p.stem], ref.ours_flat(ref.ours(cache, p)))
        assert bad == [], (p.stem, bad[:5])


def test_fast_and_slow_readers_agree_on_tracking_fields(golden_run, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    """The columnar reader and the record reader give the same tracking columns (a backslash in the file sends
    it to the record reader)."""
    from hipad_data.metrics.baselines import make_baseline

    _, cache, preds = golden_run
    mixed = tmp_path / "gt_noise.json"  # detection boxes, some with tracking fields, some without
    make_baseline("gt-noise", cache, mixed, seed=2)
    doc = json.loads(mixed.read_text())
    for entry in doc["results"].values():  # map lines send a file to the record reader; boxes are what is tested
        entry.pop("map", None)
    mixed.write_text(json.dumps(doc))
    for path in (preds[0], mixed):
        doc = json.loads(path.read_text())
        doc["meta"]["note"] = "a\\b"  # a backslash: the fast reader declines
        slow_path = tmp_path / "slow.json"
        slow_path.write_text(json.dumps(doc))
        assert scan_boxes(path, 500) is not None and scan_boxes(slow_path, 500) is None
        fast, slow = load_predictions(path), load_predictions(slow_path)
        for f in ("tracking_id", "tracking_cls", "tracking_score", "cls", "score", "attribute", "translation_m"):
            assert np.array_equal(getattr(fast, f), getattr(slow, f), equal_nan=f == "tracking_score"), f
        assert (fast.tracking_cls >= 0).any() and (path == preds[0]) == bool((fast.tracking_cls >= 0).all())


BAD: dict[str, tuple[dict[str, Any], str, str]] = {
    "partial": ({"tracking_id": "a", "tracking_score": 0.5}, "boxes[0].tracking_name", "missing"),
    "unknown-class": ({"tracking_id": "a", "tracking_name": "barrier", "tracking_score": 0.5},
                      "boxes[0].tracking_name", "unknown tracking class"),
    "nan-score": ({"tracking_id": "a", "tracking_name": "car", "tracking_score": float("nan")},
                  "boxes[0].tracking_score", "finite"),
    "empty-id": ({"tracking_id": "", "tracking_name": "car", "tracking_score": 0.5}, "boxes[0].tracking_id",
                 "non-empty"),
}


@pytest.mark.parametrize("case", list(BAD))
def test_bad_tracking_fields_name_file_token_field(case: str, tmp_path: Path) -> None:
    fields, fld, words = BAD[case]
    box = {"sample_token": "t0", "translation": [0, 0, 0], "size": [1, 2, 1], "rotation": [1, 0, 0, 0], **fields}
    p = tmp_path / "p.json"
    p.write_text(json.dumps({"results": {"t0": [box]}}))
    with pytest.raises(HipadInputError) as e:
        load_predictions(p)
    assert (e.value.file, e.value.record, e.value.field) == (str(p), "t0", fld) and words in e.value.reason


def test_cli_tracking_report_tables_and_duplicate_ids(nuscenes_cache: ClipStore, tmp_path: Path) -> None:
    """``hipad-eval --metrics tracking`` on the gt-noise baseline: report key ``tracking`` with per-class values,
    the two CSV tables; a track id repeated within a sample is one error line naming file, token and field."""
    from hipad_data.cli.eval_app import app as eval_app
    from hipad_data.metrics.baselines import make_baseline

    preds = tmp_path / "preds.json"
    make_baseline("gt-noise", nuscenes_cache.root, preds, seed=3)
    out, csv = tmp_path / "report.json", tmp_path / "csv"
    r = CliRunner().invoke(eval_app, ["--pred", str(preds), "--cache", str(nuscenes_cache.root), "--metrics",
                                      "tracking,detection", "--out", str(out), "--csv", str(csv)])
    assert r.exit_code == 0, r.output
    rep = json.loads(out.read_text())["tracking"]
    assert 0.3 < rep["amota"] <= 1 and rep["ids"] > 0 and set(rep["per_class"]) >= {"car", "pedestrian"}
    assert (csv / "tracking_per_sample.csv").exists() and (csv / "tracking_per_track.parquet").exists()
    doc = json.loads(preds.read_text())
    token, entry = next((t, v) for t, v in doc["results"].items() if len(v["boxes"]) > 1 and all(
        "tracking_id" in b for b in v["boxes"][:2]))
    entry["boxes"][1]["tracking_id"] = entry["boxes"][0]["tracking_id"]
    bad = tmp_path / "dup.json"
    bad.write_text(json.dumps(doc))
    r = CliRunner().invoke(eval_app, ["--pred", str(bad), "--cache", str(nuscenes_cache.root), "--metrics",
                                      "tracking"])
    assert_one_error_line(r, "unique per sample", file=bad, record=token, field="tracking_id")


TOYS = Path(__file__).parent / "golden" / "tracking_toys_devkit.json"


@pytest.mark.parametrize("case", sorted(json.loads(TOYS.read_text())["cases"]))
def test_devkit_toy_cases(case: str) -> None:
    """The small cases run through the devkit's own ``interpolate_tracks`` + ``TrackingEvaluation``
    (tests/golden/make_tracking_toys.py): every number equal to 1e-12 (the cases skip only the dataset filters,
    and every box here is in range)."""
    c = json.loads(TOYS.read_text())["cases"][case]
    gt = [(r[0], r[1], r[2]) for r in c["gt"]]
    pred = [(r[0], r[1], r[2], r[3]) for r in c["pred"]]
    got = _run(c["samples"], gt, pred)["per_class"]["car"]
    for k, v in c["devkit"].items():
        assert got[k] == pytest.approx(v, abs=1e-12), (k, got[k], v)


def test_track_mean_scores_of_no_boxes_is_empty() -> None:
    # hypothesis found it (test_rigid_transform_invariance, seed=247): a class or scene without predicted boxes
    from hipad_data.metrics.tracking.tracks import track_mean_scores

    none = TrackBoxes.from_arrays(sample=[], cls=[], track=[], translation_m=np.zeros((0, 3)), score=[])
    assert track_mean_scores(none, np.zeros(7, np.int64)).shape == (0,)
    two = TrackBoxes.from_arrays(sample=[0, 1], cls=["car", "car"], track=[3, 3], translation_m=np.zeros((2, 3)),
                                 score=[0.2, 0.6])
    assert track_mean_scores(two, np.zeros(2, np.int64)).tolist() == [0.4, 0.4]
