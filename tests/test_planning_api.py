"""The in-memory planning API: planning_inputs -> evaluate_planning -> PlanningResult, the streaming PlanningMetric,
and the validate() of every planning type."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from hipad_data.errors import HipadInputError
from hipad_data.metrics.planning import (
    PAST_END,
    PlanningInputs,
    PlanningMetric,
    Protocol,
    Raster,
    StepBoxes,
    StepStats,
    evaluate_planning,
    planning_inputs,
)

ALL = tuple(Protocol)


def _hand_inputs() -> PlanningInputs:
    """Two samples (module docstring of the test below)."""
    plan = np.array([[[2.0 * (j + 1), 0.0] for j in range(6)]] * 2)
    gt = plan + np.array([0.0, 3.0])
    gt_valid = np.ones((2, 6), bool)
    gt[1, 5], gt_valid[1, 5] = 0.0, False
    step_source = np.zeros((2, 6), np.int8)
    step_source[1, 5] = PAST_END
    box = StepBoxes(np.array([0]), np.array([2]), np.array([[8.0, 0.0]]), np.array([1.0]), np.array([1.0]),
                    np.array([0.0]), np.array(["car"]), np.array([5]))
    return PlanningInputs(np.array(["a", "b"]), plan, gt, gt_valid, step_source, box, box)


# Worked by hand. Sample a: plan p_j = (2 (j + 1), 0), GT 3 m to the left (L2 = 3 at every step), one 1 x 1 car at
# (8, 0) at step 2 only (plan point (6, 0)), both as a future box and as a moved agent. Sample b: the same plan,
# GT invalid at step 5 (stored 0: L2 there |(12, 0)| = 12) which lies past the scene's end; no box.
# - sparsedrive: box x [7.5, 8.5] meets the ego box x [6 - 1.542, 6 + 2.542] = [4.458, 8.542], |y| <= 0.925;
#   the GT box |y - 3| <= 0.925 does not. Only a counts (b lacks a GT step): collision per step [0, 0, 1, 0, 0, 0]
#   -> mean of steps 1..2h: 0, 1/4, 1/6, avg 5/36; GT 0; L2 3.
# - stp3: 0.5 m raster, ego rows (6 + 0.5 +- 2.042 around) 109 ... 116, columns 98 ... 101; the agent box rows
#   round((8 +- 0.5 + 50) / 0.5) = 115 ... 117, columns 99 ... 101: hit at step 2; the GT's columns 92 ... 95 miss.
#   Same numbers as sparsedrive.
# - uniad: the same raster hit, but every sample counts and the value is the rate at step 2h: collision rates per
#   step [0, 0, 1/2, 0, 0, 0] -> 0, 0, 0, avg 0. b's step 5 is past the end: fully occupied, so plan and GT both
#   collide there and nothing is reported; GT rates [0, 0, 0, 0, 0, 1/2] -> 0, 0, 1/2, avg 1/6. L2 counts each
#   valid step: step 6 only a's 3 (b's 12 is invalid) -> 3, 3, 3.
# - bevplanner: 0.1 m raster, box centre 1.485793 m ahead (heading 0: p_2 - p_1 = (2, 0), over 1 m): x [5.444,
#   9.528] meets [7.5, 8.5]; the GT misses. No subtraction, any in steps 1..2h over a: 0, 1, 1, avg 2/3.
HAND = {
    "sparsedrive": (1, (0.0, 0.25, 1 / 6, 5 / 36), (0.0, 0.0, 0.0, 0.0)),
    "stp3": (1, (0.0, 0.25, 1 / 6, 5 / 36), (0.0, 0.0, 0.0, 0.0)),
    "uniad": (2, (0.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.5, 1 / 6)),
    "bevplanner": (1, (0.0, 1.0, 1.0, 2 / 3), (0.0, 0.0, 0.0, 0.0)),
}
KEYS = ("1s", "2s", "3s", "avg")


@pytest.mark.parametrize("protocol", list(HAND))
def test_hand_worked_values_and_validity(protocol: str) -> None:
    r = evaluate_planning(_hand_inputs(), protocol)
    n, col, gt_col = HAND[protocol]
    rep = r.to_report()
    assert rep["n_samples"] == n
    assert [rep["collision"][k] for k in KEYS] == pytest.approx(col, abs=1e-15)
    assert [rep["gt_collision"][k] for k in KEYS] == pytest.approx(gt_col, abs=1e-15)
    assert [rep["L2"][k] for k in KEYS] == pytest.approx([3.0] * 4, abs=1e-12)
    assert r.collision.value[0].tolist() == [False, False, True, False, False, False]
    np.testing.assert_allclose(r.l2_m.value[0], 3.0)
    assert r.l2_m.value[1, 5] == pytest.approx(12.0)
    if protocol == "uniad":  # every sample counts; L2 each valid GT step
        assert r.collision.valid.all() and r.l2_m.valid.tolist() == [[True] * 6, [True] * 5 + [False]]
        assert r.gt_collision.value[1].tolist() == [False] * 5 + [True]
    else:  # only the sample with 6 valid GT steps
        assert r.collision.valid.tolist() == r.l2_m.valid.tolist() == [[True] * 6, [False] * 6]
    table = r.per_sample_table()
    assert list(table)[:2] == ["token", "l2_1"] and table["token"] == ["a", "b"]
    assert table["counted"].tolist() == ([1.0, 1.0] if protocol == "uniad" else [1.0, 0.0])
    assert table["collision_3"].tolist() == [1.0, 0.0]


@pytest.fixture(scope="module")
def cache_inputs(nuscenes_cache) -> tuple[list[Any], PlanningInputs]:  # type: ignore[no-untyped-def]
    """Every keyframe of the synthetic nuScenes cache, plans = the computed GT + 0.6 m noise (so that some plans
    collide and some do not), boundaries on."""
    clips = [nuscenes_cache.read(c) for c in nuscenes_cache.clip_ids()]
    clip = np.concatenate([np.full(c.n_frames, i) for i, c in enumerate(clips)]).astype(np.int64)
    frame = np.concatenate([np.arange(c.n_frames) for c in clips]).astype(np.int64)
    exact = planning_inputs(clips, np.zeros((len(clip), 6, 2)), clip, frame, protocols=())
    rng = np.random.default_rng(7)
    plans = exact.gt_m + rng.normal(0, 0.6, exact.gt_m.shape)
    return clips, planning_inputs(clips, plans, clip, frame)


def _same_report(stream: dict[str, Any], one: dict[str, Any], path: str = "") -> None:
    """Equal, except that L2 (sums of floats added in another order) may differ by rounding."""
    assert list(stream) == list(one), path
    for k, v in one.items():
        w = stream[k]
        if isinstance(v, dict):
            _same_report(w, v, f"{path}.{k}")
        elif isinstance(v, float) and math.isnan(v):
            assert math.isnan(w), f"{path}.{k}"
        elif path == ".L2":
            assert w == pytest.approx(v, rel=1e-12, abs=0), f"{path}.{k}"
        else:
            assert w == v, f"{path}.{k}"


def _random_batches(n: int, rng: np.random.Generator) -> list[np.ndarray]:
    order = rng.permutation(n)
    cuts = np.sort(rng.choice(np.arange(1, n), size=rng.integers(2, 7), replace=False))
    return np.split(order, cuts)


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("protocol", ALL, ids=[p.value for p in ALL])
def test_streaming_random_batches_equals_one_shot(cache_inputs, protocol: Protocol, seed: int) -> None:  # type: ignore[no-untyped-def]
    _, x = cache_inputs
    one = evaluate_planning(x, protocol)
    assert one.summary.n_samples > 0 and one.summary.boundary is not None
    assert one.summary.collision.avg > 0 or one.summary.gt_collision.avg > 0  # not a comparison of zeros
    metric = PlanningMetric(protocol)
    batches = _random_batches(x.n_samples, np.random.default_rng(seed))
    batch_samples = [metric.update(x.take(idx)).n_samples for idx in batches]
    assert sum(batch_samples) == one.summary.n_samples
    _same_report(metric.compute().to_report(), one.to_report())
    assert metric.compute().notes == one.notes
    metric.reset()
    with pytest.raises(HipadInputError):
        metric.compute()


def test_batches_built_from_the_clips_equal_one_shot(cache_inputs) -> None:  # type: ignore[no-untyped-def]
    """Each batch built by planning_inputs from its own samples (GT, obstacles, agents computed per batch)."""
    clips, x = cache_inputs
    clip = np.concatenate([np.full(c.n_frames, i) for i, c in enumerate(clips)]).astype(np.int64)
    frame = np.concatenate([np.arange(c.n_frames) for c in clips]).astype(np.int64)
    metrics = {p: PlanningMetric(p) for p in ALL}
    for idx in _random_batches(x.n_samples, np.random.default_rng(11)):
        batch = planning_inputs(clips, x.plan_m[idx], clip[idx], frame[idx])
        np.testing.assert_array_equal(batch.token, x.token[idx])
        for m in metrics.values():
            m.update(batch)
    for p, m in metrics.items():
        _same_report(m.compute().to_report(), evaluate_planning(x, p).to_report())


def test_in_memory_equals_the_file_evaluation(nuscenes_cache, cache_inputs, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    """evaluate_open_loop (predictions file in, report out) is planning_inputs + evaluate_planning."""
    from hipad_data.metrics.open_loop import OpenLoopOptions, evaluate_open_loop

    _, x = cache_inputs
    pred = tmp_path / "pred.json"
    pred.write_text(json.dumps({"results": {str(t): {"plan": {"temporal_2hz": p.tolist()}}
                                            for t, p in zip(x.token, x.plan_m, strict=True)}}))
    for p in (Protocol.STP3, Protocol.UNIAD):
        report, tables = evaluate_open_loop(nuscenes_cache.root, pred, OpenLoopOptions(metrics=("planning",),
                                                                                       protocol=p))
        mine = evaluate_planning(x, p)
        assert json.dumps(report["planning"]) == json.dumps(mine.to_report())
        assert report["config"]["protocol_spec"] == mine.summary.spec.to_report()
        table = mine.per_sample_table()
        assert tables["planning_per_sample"]["token"] == table["token"]
        for k in table:
            np.testing.assert_array_equal(tables["planning_per_sample"][k], table[k])


def test_stp3_computes_the_ground_truth_once(nuscenes_cache, cache_inputs, monkeypatch, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    """Without --gt, stp3 needs the GT trajectories and the agent futures: one batch_ground_truth pass gives both."""
    import hipad_data.metrics.planning.inputs as inputs_module
    from hipad_data.metrics.open_loop import OpenLoopOptions, evaluate_open_loop

    _, x = cache_inputs
    pred = tmp_path / "pred.json"
    pred.write_text(json.dumps({"results": {str(t): {"plan": {"temporal_2hz": p.tolist()}}
                                            for t, p in zip(x.token, x.plan_m, strict=True)}}))
    calls: list[bool] = []
    real = inputs_module.batch_ground_truth

    def counting(*args: Any, **kwargs: Any) -> Any:
        calls.append(kwargs.get("with_agents", True))
        return real(*args, **kwargs)

    monkeypatch.setattr(inputs_module, "batch_ground_truth", counting)
    report, _ = evaluate_open_loop(nuscenes_cache.root, pred, OpenLoopOptions(metrics=("planning",),
                                                                              protocol="stp3"))
    assert calls == [True]
    assert report["planning"] == evaluate_planning(x, "stp3").to_report()


def _replace(x: PlanningInputs, **changes: Any) -> PlanningInputs:
    fields = {f: getattr(x, f) for f in PlanningInputs.__dataclass_fields__}
    return PlanningInputs(**{**fields, **changes})


def _box(**changes: Any) -> StepBoxes:
    fields: dict[str, Any] = {"sample": np.array([0]), "step": np.array([2]), "center_m": np.array([[8.0, 0.0]]),
                              "length_m": np.array([1.0]), "width_m": np.array([1.0]), "yaw_rad": np.array([0.0])}
    return StepBoxes(**{**fields, **changes})


@pytest.mark.parametrize(("make", "field"), [
    (lambda: _box(center_m=np.array([[8.0, 0.0]], np.float32)), "StepBoxes.center_m"),
    (lambda: _box(center_m=np.array([8.0, 0.0])), "StepBoxes.center_m"),
    (lambda: _box(length_m=np.array([np.nan])), "StepBoxes.length_m"),
    (lambda: _box(yaw_rad=np.array([np.inf])), "StepBoxes.yaw_rad"),
    (lambda: _box(step=np.array([1, 2])), "StepBoxes.step"),
    (lambda: _box(sample=np.array([-1])), "StepBoxes.sample"),
    (lambda: _box(category=np.array([1])), "StepBoxes.category"),
    (lambda: Raster(0.0), "Raster.res_m"),
    (lambda: Raster(0.5, float("inf")), "Raster.half_m"),
    (lambda: _replace(_hand_inputs(), plan_m=np.zeros((2, 5, 2))), "PlanningInputs.plan_m"),
    (lambda: _replace(_hand_inputs(), plan_m=np.full((2, 6, 2), np.nan)), "PlanningInputs.plan_m"),
    (lambda: _replace(_hand_inputs(), gt_m=np.full((2, 6, 2), np.nan)), "PlanningInputs.gt_m"),
    (lambda: _replace(_hand_inputs(), gt_valid=np.ones((2, 6))), "PlanningInputs.gt_valid"),
    (lambda: _replace(_hand_inputs(), step_source=np.zeros((2, 6))), "PlanningInputs.step_source"),
    (lambda: _replace(_hand_inputs(), token=np.array(["a"])), "PlanningInputs.plan_m"),
    (lambda: _replace(_hand_inputs(), future_boxes=_box(step=np.array([6]))), "PlanningInputs.future_boxes.step"),
    (lambda: _replace(_hand_inputs(), agent_boxes=_box(sample=np.array([2]))), "PlanningInputs.agent_boxes.sample"),
    (lambda: _replace(_hand_inputs(), boundaries_m=[[]]), "PlanningInputs.boundaries_m"),
    (lambda: _replace(_hand_inputs(), boundaries_m=[[np.zeros((3, 3))], []]), "PlanningInputs.boundaries_m[0][0]"),
    (lambda: _replace(_hand_inputs(), boundaries_m=[[], [np.zeros((2, 2)), np.array([[0.0, np.nan]])]]),
     "PlanningInputs.boundaries_m[1][1]"),
    (lambda: StepStats(np.zeros(6), np.zeros(5, np.int64), np.zeros(3), np.zeros(3, np.int64)), "StepStats.count"),
    (lambda: evaluate_planning(_hand_inputs(), "vad"), "protocol"),
    (lambda: evaluate_planning(_replace(_hand_inputs(), agent_boxes=None), "stp3"), "PlanningInputs.agent_boxes"),
    (lambda: evaluate_planning(_replace(_hand_inputs(), future_boxes=_box()), "uniad"), "StepBoxes.category"),
    (lambda: evaluate_planning(_replace(_hand_inputs(), future_boxes=_box()), "sparsedrive"),
     "PlanningInputs.future_boxes.num_lidar_pts"),
    (lambda: _hand_inputs().take(np.array([0, 0])), "idx"),
    (lambda: _hand_inputs().take(np.array([2])), "idx"),
], ids=["float32", "1-d centre", "nan length", "inf yaw", "short step", "negative sample", "int category",
        "zero res", "inf half", "5 steps", "nan plan", "nan gt where valid", "float mask", "float source",
        "token count", "step 6", "sample 2", "boundary count", "boundary shape", "boundary nan", "stats shape",
        "bad protocol", "no agents", "no category", "no lidar points", "take twice", "take outside"])
def test_validate_names_the_field(make: Any, field: str) -> None:
    with pytest.raises(HipadInputError) as e:
        make()
    assert e.value.field == field


def test_gt_may_be_anything_where_invalid() -> None:
    x = _hand_inputs()
    gt = x.gt_m.copy()
    gt[1, 5] = np.nan  # invalid there: not scored, so not checked
    assert evaluate_planning(_replace(x, gt_m=gt), "uniad").summary.n_samples == 2


def test_planning_inputs_bad_arguments(nuscenes_cache) -> None:  # type: ignore[no-untyped-def]
    clips = [nuscenes_cache.read(nuscenes_cache.clip_ids()[0])]
    ok = (np.zeros((1, 6, 2)), np.array([0]), np.array([0]))
    cases = {
        "plans_m": ((np.zeros((1, 6, 3)), *ok[1:]), {}),
        "sample_clip": ((ok[0], np.array([1]), ok[2]), {}),
        "sample_frame": ((ok[0], ok[1], np.array([clips[0].n_frames])), {}),
        "plan_key": (ok, {"plan_key": "temporal_1hz"}),
        "gt_valid": (ok, {"gt_valid": np.ones((1, 6), bool)}),
        "gt_m": (ok, {"gt_m": np.zeros((1, 6, 2))}),
        "frame": (ok, {"frame": "camera"}),
        "protocols": (ok, {"protocols": ("vad",)}),
    }
    for field, (args, kwargs) in cases.items():
        with pytest.raises(HipadInputError) as e:
            planning_inputs(clips, *args, **kwargs)
        assert e.value.field == field, field


def test_stats_of_another_protocol_do_not_add() -> None:
    x = _hand_inputs()
    with pytest.raises(HipadInputError) as e:
        evaluate_planning(x, "uniad").stats.merge(evaluate_planning(x, "stp3").stats)
    assert e.value.field == "PlanningStats.protocol"
