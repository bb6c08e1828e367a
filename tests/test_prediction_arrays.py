"""Predictions.from_arrays: a model's outputs scored without a file, with the file readers' rules and errors."""

from __future__ import annotations

import copy
import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from hipad_data.cache import ClipStore
from hipad_data.errors import HipadInputError
from hipad_data.metrics.baselines import make_baseline
from hipad_data.metrics.predictions import Predictions, load_predictions

FIELDS = ("box_sample", "translation_m", "size_wlh_m", "rotation_wxyz", "velocity_mps", "velocity_missing", "cls",
          "score", "attribute")


def _arrays_of(doc: dict[str, Any]) -> dict[str, Any]:
    """The from_arrays arguments of a predictions document (wrapped format, every token with every plan)."""
    tokens = list(doc["results"])
    rows = [(i, b) for i, t in enumerate(tokens) for b in doc["results"][t]["boxes"]]
    grans = list(doc["results"][tokens[0]]["plan"])
    return {"tokens": tokens, "box_sample": [i for i, _ in rows],
            "translation_m": [b["translation"] for _, b in rows], "size_wlh_m": [b["size"] for _, b in rows],
            "rotation_wxyz": [b["rotation"] for _, b in rows], "detection_name": [b["detection_name"] for _, b in rows],
            "detection_score": [b["detection_score"] for _, b in rows],
            "velocity_mps": [b.get("velocity") or [math.nan, math.nan] for _, b in rows],
            "attribute_name": [b.get("attribute_name", "") for _, b in rows],
            "plans": {g: [doc["results"][t]["plan"][g] for t in tokens] for g in grans}, "meta": doc.get("meta")}


def _same(a: Predictions, b: Predictions) -> None:
    assert a.tokens == b.tokens and a.meta == b.meta and a.has_boxes == b.has_boxes
    for f in FIELDS:
        x, y = getattr(a, f), getattr(b, f)
        assert x.dtype == y.dtype and x.shape == y.shape, f
        np.testing.assert_array_equal(x, y, err_msg=f)
    assert list(a.plans) == list(b.plans)
    for t, by in a.plans.items():
        assert list(by) == list(b.plans[t])
        for g, arr in by.items():
            assert arr.dtype == b.plans[t][g].dtype
            np.testing.assert_array_equal(arr, b.plans[t][g])


@pytest.fixture(scope="module")
def noisy(nuscenes_cache: ClipStore, tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict[str, Any]]:
    """The gt-noise baseline (boxes and plans of every granularity) with every fourth box's velocity left out."""
    path = tmp_path_factory.mktemp("arrays") / "preds.json"
    make_baseline("gt-noise", nuscenes_cache.root, path, seed=5)
    doc = json.loads(path.read_text())
    boxes = [b for v in doc["results"].values() for b in v["boxes"]]
    for b in boxes[::4]:
        del b["velocity"]
    assert len(boxes) > 100
    path.write_text(json.dumps(doc))
    return path, doc


def test_file_and_arrays_give_identical_reports(nuscenes_cache: ClipStore, noisy: tuple[Path, dict[str, Any]],
                                                monkeypatch: pytest.MonkeyPatch) -> None:
    """The same predictions through the file reader and through from_arrays: equal Predictions (every array, its
    dtype, the plans), and byte-identical reports and tables of hipad-eval's open-loop evaluation."""
    import hipad_data.metrics.open_loop as open_loop
    from hipad_data.metrics.report_files import json_ready as _clean

    path, doc = noisy
    from_file = load_predictions(path)
    from_arrays = Predictions.from_arrays(**_arrays_of(doc))
    _same(from_arrays, from_file)
    assert int(from_arrays.velocity_missing.sum()) == len(from_arrays.box_sample[::4])
    opts = open_loop.OpenLoopOptions(tables=True)
    report_file, tables_file = open_loop.evaluate_open_loop(nuscenes_cache.root, path, opts)
    monkeypatch.setattr(open_loop, "load_predictions", lambda *_, **__: from_arrays)
    report_arrays, tables_arrays = open_loop.evaluate_open_loop(nuscenes_cache.root, path, opts)
    assert report_file["detection"]["pred_boxes_without_velocity"] > 0 and "planning" in report_file
    assert json.dumps(_clean(report_arrays)) == json.dumps(_clean(report_file))
    assert list(tables_arrays) == list(tables_file)
    for name, columns in tables_file.items():
        assert list(tables_arrays[name]) == list(columns)
        for col, values in columns.items():
            np.testing.assert_array_equal(np.asarray(tables_arrays[name][col]), np.asarray(values), err_msg=col)


def _small_doc() -> dict[str, Any]:
    rng = np.random.default_rng(9)
    results = {}
    for t in ("a" * 32, "b" * 32, "c" * 32):
        results[t] = {"boxes": [{"sample_token": t, "translation": rng.normal(0, 20, 3).tolist(),
                                 "size": rng.uniform(0.5, 4, 3).tolist(), "rotation": rng.normal(0, 1, 4).tolist(),
                                 "velocity": rng.normal(0, 2, 2).tolist(), "detection_name": "car",
                                 "detection_score": float(rng.uniform()), "attribute_name": "vehicle.moving"}
                                for _ in range(3)],
                      "plan": {"temporal_2hz": rng.normal(0, 5, (6, 2)).tolist()}}
    return {"meta": {"use_camera": True}, "results": results}


def _box(doc: dict[str, Any], token: int, box: int) -> dict[str, Any]:
    return list(doc["results"].values())[token]["boxes"][box]  # type: ignore[no-any-return]


def _plan(doc: dict[str, Any], token: int) -> list[list[float]]:
    return list(doc["results"].values())[token]["plan"]["temporal_2hz"]  # type: ignore[no-any-return]


MUTATIONS = {  # each names the problem the record-by-record reader meets first
    "NaN translation": lambda d: _box(d, 1, 1).update(translation=[math.nan, 0.0, 0.0]),
    "infinite size": lambda d: _box(d, 1, 1).update(size=[1.0, math.inf, 1.0]),
    "zero size": lambda d: _box(d, 1, 1).update(size=[1.0, 0.0, 1.0]),
    "zero quaternion": lambda d: _box(d, 1, 1).update(rotation=[0.0, 0.0, 0.0, 0.0]),
    "unknown class": lambda d: _box(d, 1, 1).update(detection_name="ufo"),
    "NaN score": lambda d: _box(d, 1, 1).update(detection_score=math.nan),
    "unknown attribute": lambda d: _box(d, 1, 1).update(attribute_name="ufo.flying"),
    "NaN plan point": lambda d: _plan(d, 1)[3].__setitem__(0, math.nan),
    "first box of the token first": lambda d: (_box(d, 1, 2).update(size=[0.0, 1.0, 1.0]),
                                               _box(d, 1, 0).update(detection_name="ufo")),
    "first field of the box first": lambda d: (_box(d, 1, 1).update(detection_name="ufo"),
                                               _box(d, 1, 1).update(rotation=[0.0, 0.0, 0.0, 0.0])),
    "plan of an earlier token first": lambda d: (_box(d, 2, 0).update(size=[0.0, 1.0, 1.0]),
                                                 _plan(d, 1).__setitem__(0, [math.inf, 0.0])),
    "boxes before the plan": lambda d: (_box(d, 1, 2).update(size=[0.0, 1.0, 1.0]),
                                        _plan(d, 1).__setitem__(0, [math.inf, 0.0])),
}


@pytest.mark.parametrize("name", list(MUTATIONS))
def test_errors_name_token_and_field_as_the_file_reader(tmp_path: Path, name: str) -> None:
    doc = copy.deepcopy(_small_doc())
    MUTATIONS[name](doc)
    path = tmp_path / "p.json"
    path.write_text(json.dumps(doc))  # Python's json writes NaN / Infinity, which the reader accepts and checks
    with pytest.raises(HipadInputError) as from_file:
        load_predictions(path)
    with pytest.raises(HipadInputError) as from_arrays:
        Predictions.from_arrays(**_arrays_of(doc))
    got, want = from_arrays.value, from_file.value
    assert (got.record, got.field, got.reason) == (want.record, want.field, want.reason)
    assert got.record == "b" * 32 or name == "plan of an earlier token first"
    assert str(got) == f"record {want.record}: field {want.field}: {want.reason}"  # one line, no file


def test_too_many_boxes_as_the_file_reader(tmp_path: Path) -> None:
    doc = _small_doc()
    path = tmp_path / "p.json"
    path.write_text(json.dumps(doc))
    with pytest.raises(HipadInputError) as from_file:
        load_predictions(path, max_boxes=2)
    with pytest.raises(HipadInputError) as from_arrays:
        Predictions.from_arrays(**_arrays_of(doc), max_boxes=2)
    assert (from_arrays.value.record, from_arrays.value.field, from_arrays.value.reason) == (
        "a" * 32, "boxes", "3 boxes; at most 2 per sample") == (
        from_file.value.record, from_file.value.field, from_file.value.reason)


def test_well_formed_arrays_read_as_the_file(tmp_path: Path) -> None:
    """Indices instead of names, integer inputs, no velocity and no attribute at all, plans only."""
    doc = _small_doc()
    path = tmp_path / "p.json"
    for b in (b for v in doc["results"].values() for b in v["boxes"]):
        del b["velocity"], b["attribute_name"]
        b["translation"] = [round(x) for x in b["translation"]]
    path.write_text(json.dumps(doc))
    args = _arrays_of(doc)
    args.update(detection_name=np.zeros(9, np.int64), velocity_mps=None, attribute_name=None,
                translation_m=np.asarray(args["translation_m"], np.int32))
    _same(Predictions.from_arrays(**args), load_predictions(path))
    plans_only = Predictions.from_arrays(["x", "y"], plans={"temporal_2hz": np.zeros((2, 6, 2), np.float32)})
    assert not plans_only.has_boxes and len(plans_only.box_sample) == 0
    assert plans_only.plans["y"]["temporal_2hz"].dtype == np.float64 and plans_only.plans["y"]["temporal_2hz"].shape \
        == (6, 2)


@pytest.mark.parametrize(("change", "field", "words"), [
    ({"tokens": ["a", "a"]}, "tokens", "duplicated token"),
    ({"detection_score": None}, "detection_score", "missing (give every box array, or none)"),
    ({"box_sample": [0, 1, 3]}, "box_sample", "row 2 is 3, not an index into the 3 tokens"),
    ({"translation_m": np.zeros((3, 2))}, "translation_m", "expected an array of shape (3, 3)"),
    ({"detection_name": [0, 1, 10]}, "boxes[0].detection_name", "unknown class 10"),  # token c, its box 0
    ({"plans": {"temporal_2hz": np.zeros((2, 6, 2))}}, "plan.temporal_2hz", "expected an array of shape (3, n, 2)"),
], ids=["duplicate token", "partial boxes", "sample index", "translation width", "class index", "plan count"])
def test_array_shape_errors_name_the_argument(change: dict[str, Any], field: str, words: str) -> None:
    args: dict[str, Any] = {"tokens": ["a", "b", "c"], "box_sample": [0, 1, 2], "translation_m": np.zeros((3, 3)),
                            "size_wlh_m": np.ones((3, 3)), "rotation_wxyz": np.tile([1.0, 0, 0, 0], (3, 1)),
                            "detection_name": ["car"] * 3, "detection_score": [0.5] * 3,
                            "plans": {"temporal_2hz": np.zeros((3, 6, 2))}}
    args.update(change)
    with pytest.raises(HipadInputError) as err:
        Predictions.from_arrays(**args)
    assert err.value.field == field and err.value.reason.startswith(words), str(err.value)


def test_validate_names_the_field_of_a_predictions_built_directly() -> None:
    good = Predictions.from_arrays(["a"], box_sample=[0], translation_m=[[0.0, 0.0, 0.0]], size_wlh_m=[[1.0, 1, 1]],
                                   rotation_wxyz=[[1.0, 0, 0, 0]], detection_name=["car"], detection_score=[0.5])
    good.validate()
    cases = {"box_sample": np.array([1]), "cls": np.array([0.0]), "size_wlh_m": np.array([[1.0, -1.0, 1.0]]),
             "attribute": np.array([-2]), "has_boxes": False}
    import dataclasses

    for name, value in cases.items():
        with pytest.raises(HipadInputError) as err:
            dataclasses.replace(good, **{name: value}).validate()
        assert err.value.field == f"Predictions.{name}", (name, str(err.value))
