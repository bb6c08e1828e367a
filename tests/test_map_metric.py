"""Vector-map mAP: the worked examples of reference/perception-metrics.md section 2 (M1-M6 and the ring cases,
worked by hand there), resampling equal to shapely's ``interpolate``, GT construction on hand-made maps, and
hypothesis properties (a copy of the GT scores AP 1, a rigid transform of the whole scene or a permutation of
the predictions changes nothing)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from shapely.geometry import LineString

from hipad_data._arrays import strings
from hipad_data.clip import MapElements
from hipad_data.metrics.map import (
    MAP_CLASSES,
    MapConfig,
    MapPolylines,
    evaluate_map,
    frame_poses,
    map_gt,
    resample_polylines,
)
from hipad_data.testing.clips import make_clip

VARIANTS = ("maptr", "sparsedrive")


def seg(*pts: tuple[float, float]) -> np.ndarray:
    return np.array(pts, float)


def run(gt: list[np.ndarray], preds: list[tuple[np.ndarray, float]], variant: str, cls: str = "divider"):
    g = MapPolylines.from_lines([0] * len(gt), [cls] * len(gt), gt)
    p = MapPolylines.from_lines([0] * len(preds), [cls] * len(preds), [q for q, _ in preds], [s for _, s in preds])
    return evaluate_map(p, g, ["t"], MapConfig.for_variant(variant))


LINE = seg((0, 0), (10, 0))


@pytest.mark.parametrize("variant", VARIANTS)
def test_m1_half_metre_offset_is_a_tp_at_half_metre(variant: str) -> None:
    r = run([LINE], [(seg((0, 0.5), (10, 0.5)), 0.9)], variant)
    assert r.matching.chamfer_m[0] == 0.5
    assert r.ap["divider"] == {0.5: 1.0, 1.0: 1.0, 1.5: 1.0}


@pytest.mark.parametrize(("variant", "cd"), [("maptr", 0.6439394), ("sparsedrive", 0.6344221)])
def test_m2_half_line(variant: str, cd: float) -> None:
    r = run([LINE], [(seg((0, 0), (5, 0)), 0.9)], variant)
    # By hand (N = 100): P->G 50 x (5/99) / 100, G->P (10/99 x sum_{j=50}^{99} j - 250) / 100.
    if variant == "maptr":
        assert r.matching.chamfer_m[0] == pytest.approx((50 * 5 / 99 / 100 + (10 / 99 * sum(range(50, 100)) - 250)
                                                         / 100) / 2, abs=1e-12)
    assert r.matching.chamfer_m[0] == pytest.approx(cd, abs=5e-8)
    assert r.ap["divider"] == {0.5: 0.0, 1.0: 1.0, 1.5: 1.0}
    assert r.class_ap("divider") == pytest.approx(2 / 3)


@pytest.mark.parametrize(("variant", "ap"), [("maptr", (0.0, 0.0, 0.0)), ("sparsedrive", (0.0, 1.0, 1.0))])
def test_m3_flat_caps_gate_collinear_lines(variant: str, ap: tuple[float, ...]) -> None:
    """CD 0.6 for both N, but MapTR's flat-cap buffers [0,1]x[-2,2] and [1.1,2.1]x[-2,2] are disjoint."""
    r = run([seg((0, 0), (1, 0))], [(seg((1.1, 0), (2.1, 0)), 0.9)], variant)
    assert tuple(r.ap["divider"].values()) == ap
    if variant == "sparsedrive":
        assert r.matching.chamfer_m[0] == pytest.approx(0.6, abs=1e-7)
    else:
        assert r.matching.nearest_gt[0] == -1


@pytest.mark.parametrize("variant", VARIANTS)
def test_m4_taken_nearest_gt_is_a_fp(variant: str) -> None:
    gt = [LINE, seg((0, 3), (10, 3))]
    preds = [(seg((0, .2), (10, .2)), .9), (seg((0, .4), (10, .4)), .8), (seg((0, 2.9), (10, 2.9)), .7)]
    r = run(gt, preds, variant)
    for v in r.ap["divider"].values():  # recall .5 .5 1, precision 1 .5 2/3
        assert v == pytest.approx(0.5 * 1 + 0.5 * 2 / 3, abs=1e-7)
    assert r.matching.tp[0.5].tolist() == [True, False, True]


@pytest.mark.parametrize("variant", VARIANTS)
def test_m5_second_nearest_gt_is_never_tried(variant: str) -> None:
    r = run([LINE, seg((0, 1), (10, 1))], [(seg((0, .3), (10, .3)), .9), (seg((0, .45), (10, .45)), .8)], variant)
    assert r.ap["divider"][1.0] == 0.5


@pytest.mark.parametrize("variant", VARIANTS)
def test_m6_classes_without_gt_count_zero(variant: str) -> None:
    r = run([LINE], [(LINE, .9)], variant)
    assert r.mean_ap == pytest.approx(1 / 3)
    assert r.mean_ap_classes_with_gt == 1.0
    assert r.to_report()["per_class"]["boundary"]["n_gt"] == 0


SQUARE = seg((0, 0), (4, 0), (4, 4), (0, 4), (0, 0))


@pytest.mark.parametrize(("other", "cd100", "cd200"), [
    (seg((4, 0), (4, 4), (0, 4), (0, 0), (4, 0)), 4 / 99, 4 / 199),
    (seg((0, 0), (4, 0), (4, 4), (0, 4)), 0.153939, 0.139418),
    (SQUARE[::-1], 0.0, 0.0)], ids=["start at (4,0)", "open", "reversed"])
def test_ring_start_vertex_and_closure(other: np.ndarray, cd100: float, cd200: float) -> None:
    for variant, cd in (("maptr", cd100), ("sparsedrive", cd200)):
        r = run([SQUARE], [(other, .9)], variant, "ped_crossing")
        assert r.matching.chamfer_m[0] == pytest.approx(cd, abs=1e-6), variant


def test_resampling_equals_shapely_interpolate() -> None:
    rng = np.random.default_rng(0)
    lines = [rng.normal(0, 10, (k, 2)) * rng.uniform(0.01, 100) + rng.uniform(-1e3, 1e3, 2)
             for k in rng.integers(2, 70, 200)]
    lines += [seg((0, 0), (0, 0), (1, 0), (1, 0), (3, 0)), SQUARE]
    offsets = np.concatenate([[0], np.cumsum([len(x) for x in lines])])
    for n in (100, 200):
        got = resample_polylines(np.concatenate(lines), offsets, n)
        for i, x in enumerate(lines):
            ls = LineString(x)
            want = np.array([ls.interpolate(d).coords[0] for d in np.linspace(0, ls.length, n)])
            assert np.array_equal(got[i], want), i


# ----------------------------------------------------------------------------------------------- properties
def _scene(seed: int, n_lines: int) -> tuple[MapPolylines, MapPolylines]:
    """Random GT lines in 3 samples and noisy predicted copies (distinct scores) plus false lines."""
    rng = np.random.default_rng(seed)
    gts, preds = [], []
    for s in range(3):
        for _ in range(n_lines):
            start = rng.uniform([-28, -13], [28, 13])
            pts = start + np.cumsum(rng.normal(0, 3, (int(rng.integers(2, 8)), 2)), axis=0)
            c = int(rng.integers(0, 3))
            gts.append((s, c, pts))
            if rng.random() < 0.8:
                preds.append((s, c, pts + rng.normal(0, rng.uniform(0.05, 1.2), pts.shape)))
        for _ in range(2):
            a = rng.uniform([-28, -13], [28, 13])
            preds.append((s, int(rng.integers(0, 3)), np.stack([a, a + rng.normal(0, 4, 2)])))
    score = rng.permutation(len(preds)) / len(preds) + 0.01
    g = MapPolylines.from_lines([x[0] for x in gts], [x[1] for x in gts], [x[2] for x in gts])
    p = MapPolylines.from_lines([x[0] for x in preds], [x[1] for x in preds], [x[2] for x in preds], score)
    return g, p


def _moved(lines: MapPolylines, yaw: float, t: np.ndarray) -> MapPolylines:
    c, s = np.cos(yaw), np.sin(yaw)
    return dataclasses.replace(lines, points_m=lines.points_m @ np.array([[c, s], [-s, c]]) + t)


TOKENS = ["a", "b", "c"]


@settings(max_examples=15, deadline=None)
@given(seed=st.integers(0, 10_000), n=st.integers(1, 6), variant=st.sampled_from(VARIANTS))
def test_prediction_equal_to_gt_scores_one(seed: int, n: int, variant: str) -> None:
    g, _ = _scene(seed, n)
    p = dataclasses.replace(g, score=np.linspace(1, 0.1, len(g)))
    r = evaluate_map(p, g, TOKENS, MapConfig.for_variant(variant, gt_simplify_m=None))
    for c in MAP_CLASSES:
        want = 1.0 if r.n_gt[c] else 0.0
        assert all(v == want for v in r.ap[c].values()), (c, r.ap[c])


@settings(max_examples=15, deadline=None)
@given(seed=st.integers(0, 10_000), n=st.integers(1, 6), variant=st.sampled_from(VARIANTS),
       yaw=st.floats(-np.pi, np.pi), tx=st.floats(-500, 500), ty=st.floats(-500, 500))
def test_rigid_transform_of_the_scene_changes_nothing(seed: int, n: int, variant: str, yaw: float, tx: float,
                                                      ty: float) -> None:
    g, p = _scene(seed, n)
    cfg = MapConfig.for_variant(variant)
    a = evaluate_map(p, g, TOKENS, cfg)
    t = np.array([tx, ty])
    b = evaluate_map(_moved(p, yaw, t), _moved(g, yaw, t), TOKENS, cfg)
    for th in cfg.thresholds_m:
        assert np.array_equal(a.matching.tp[th], b.matching.tp[th])
    np.testing.assert_allclose(a.matching.chamfer_m, b.matching.chamfer_m, atol=1e-6)
    assert a.ap == b.ap


@settings(max_examples=15, deadline=None)
@given(seed=st.integers(0, 10_000), n=st.integers(1, 6), variant=st.sampled_from(VARIANTS),
       perm_seed=st.integers(0, 1000))
def test_permuting_predictions_with_distinct_scores_changes_nothing(seed: int, n: int, variant: str,
                                                                    perm_seed: int) -> None:
    g, p = _scene(seed, n)
    cfg = MapConfig.for_variant(variant)
    a = evaluate_map(p, g, TOKENS, cfg)
    perm = np.random.default_rng(perm_seed).permutation(len(p))
    b = evaluate_map(p.take(perm), g, TOKENS, cfg)
    assert a.to_report() == b.to_report()
    for th in cfg.thresholds_m:
        assert np.array_equal(a.matching.tp[th][perm], b.matching.tp[th])


# ----------------------------------------------------------------------------------------------- GT construction
def _clip_with_map(elements: list[tuple[str, str, bool, np.ndarray]]):
    """make_clip(0) whose map holds ``elements`` (kind, id, is_polygon, (n, 2) points in the ego frame of
    keyframe 0), placed in the world through that keyframe's pose."""
    clip = make_clip(0)
    xy, yaw = frame_poses(clip, "ego")
    c, s = np.cos(yaw[0]), np.sin(yaw[0])
    world = [pts @ np.array([[c, s], [-s, c]]) + xy[0] for _, _, _, pts in elements]
    lens = [len(w) for w in world]
    m = MapElements(strings([e[1] for e in elements]), strings([e[0] for e in elements]),
                    strings([""] * len(elements)), np.array([e[2] for e in elements], bool),
                    np.concatenate([[0], np.cumsum(lens)]).astype(np.int64),
                    np.concatenate([np.concatenate(world), np.zeros((sum(lens), 1))], axis=1))
    return dataclasses.replace(clip, map=m)


def _gt_of_frame0(clip, variant: str = "maptr") -> dict[str, list[np.ndarray]]:
    lines, _ = map_gt([clip], MapConfig.for_variant(variant))
    out: dict[str, list[np.ndarray]] = {c: [] for c in MAP_CLASSES}
    for i in np.flatnonzero(lines.sample == 0):
        out[MAP_CLASSES[int(lines.cls[i])]].append(lines.line(int(i)))
    return out


def test_gt_dividers_are_clipped_to_the_region() -> None:
    clip = _clip_with_map([("lane_divider", "d1", False, seg((-40, 2), (40, 2))),
                           ("road_divider", "d2", False, seg((0, -20), (0, 20))),
                           ("lane_centerline", "c1", False, seg((-10, 0), (10, 0)))])
    gt = _gt_of_frame0(clip)
    assert len(gt["divider"]) == 2 and not gt["ped_crossing"] and not gt["boundary"]
    ends = sorted(tuple(np.round(np.sort(x, axis=0)[[0, -1]], 6).ravel()) for x in gt["divider"])
    assert ends == sorted([(-30.0, 2.0, 30.0, 2.0), (0.0, -15.0, 0.0, 15.0)])


def test_gt_ped_crossings_merge_in_maptr_and_by_direction_in_sparsedrive() -> None:
    a = seg((0, 0), (4, 0), (4, 8), (0, 8), (0, 0))
    b = seg((3, 1), (7, 1), (7, 9), (3, 9), (3, 1))  # overlaps a, parallel long side
    far = seg((10, -10), (18, -10), (18, -6), (10, -6), (10, -10))  # apart, long side along x
    clip = _clip_with_map([("ped_crossing", "p1", True, a), ("ped_crossing", "p2", True, b),
                           ("ped_crossing", "p3", True, far)])
    for variant in VARIANTS:
        peds = _gt_of_frame0(clip, variant)["ped_crossing"]
        assert len(peds) == 2, variant
        for ring in peds:
            assert np.allclose(ring[0], ring[-1])  # closed
        areas = sorted(abs(float(np.sum(r[:-1, 0] * r[1:, 1] - r[1:, 0] * r[:-1, 1]))) / 2 for r in peds)
        assert areas == pytest.approx([32.0, 32 + 32 - 7], abs=1e-6)  # the union of a and b: 64 - 1 x 7 overlap


def test_gt_boundary_is_cut_0_2_m_inside_the_patch() -> None:
    ring = seg((-50, -5), (50, -5), (50, 5), (-50, 5), (-50, -5))
    inner = seg((-3, -3), (3, -3), (3, 3), (-3, 3), (-3, -3))
    clip = _clip_with_map([("road_boundary", "road_boundary-0", False, ring),
                           ("road_boundary", "road_boundary-1", False, inner)])
    b = _gt_of_frame0(clip)["boundary"]
    assert len(b) == 3
    spans = sorted((round(float(x[:, 0].min()), 6), round(float(x[:, 0].max()), 6)) for x in b)
    assert spans == [(-29.8, 29.8), (-29.8, 29.8), (-3.0, 3.0)]


def test_gt_ped_crossings_across_each_other_stay_apart_in_sparsedrive_only() -> None:
    a = seg((0, 0), (4, 0), (4, 8), (0, 8), (0, 0))  # long side along y
    c = seg((2, 6), (10, 6), (10, 10), (2, 10), (2, 6))  # long side along x, overlapping a
    clip = _clip_with_map([("ped_crossing", "p1", True, a), ("ped_crossing", "p2", True, c)])
    assert len(_gt_of_frame0(clip, "maptr")["ped_crossing"]) == 1  # MapTR unions every touching crossing
    assert len(_gt_of_frame0(clip, "sparsedrive")["ped_crossing"]) == 2  # SparseDrive: not parallel (90 deg)
