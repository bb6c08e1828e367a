"""The fast prediction reader (numpy + Arrow) against the record-by-record one, and the Arrow-to-numpy helpers.

The reference is ``_validate_slowly`` on Python's ``json.loads`` of the same file: the fast reader must return
the same arrays, or decline (None) so that the slow reader names the problem.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hipad_data._arrow_numpy import as_numpy, buffer_values, valid_mask
from hipad_data.errors import HipadInputError
from hipad_data.metrics.prediction_scan import scan_boxes
from hipad_data.metrics.predictions import Predictions, _validate_slowly, load_predictions

CLASSES = ["car", "pedestrian", "barrier", "bicycle"]
ATTRS = ["", "vehicle.moving", "pedestrian.standing", "cycle.without_rider"]
FIELDS = ("box_sample", "translation_m", "size_wlh_m", "rotation_wxyz", "velocity_mps", "velocity_missing", "cls",
          "score", "attribute")


def _box(rng: np.random.Generator, token: str) -> dict[str, Any]:
    return {"sample_token": token, "translation": rng.normal(0, 50, 3).tolist(),
            "size": rng.uniform(0.2, 5, 3).tolist(), "rotation": rng.normal(0, 1, 4).tolist(),
            "velocity": rng.normal(0, 3, 2).tolist(), "detection_name": CLASSES[int(rng.integers(len(CLASSES)))],
            "detection_score": float(rng.uniform()), "attribute_name": ATTRS[int(rng.integers(len(ATTRS)))]}


def _results(seed: int, n_tokens: int, wrapped: bool, max_boxes: int = 6) -> dict[str, Any]:
    rng = np.random.default_rng(seed)
    out: dict[str, Any] = {}
    for i in range(n_tokens):
        token = f"{seed:08x}{i:024x}"
        boxes = [_box(rng, token) for _ in range(int(rng.integers(0, max_boxes)))]
        for b in boxes:
            if rng.random() < 0.1:  # a box without velocity: NaN in both readers
                del b["velocity"]
        out[token] = {"boxes": boxes, "plan": {"temporal_2hz": rng.normal(0, 5, (6, 2)).tolist()}} if wrapped \
            else boxes
    return out


def _write(path: Path, doc: Any, style: str) -> Path:
    if style == "compact":
        path.write_text(json.dumps(doc, separators=(",", ":")))
    elif style == "indent":
        path.write_text(json.dumps(doc, indent=2))
    else:
        path.write_text(json.dumps(doc))
    return path


def _reference(path: Path) -> Predictions:
    return _validate_slowly(json.loads(path.read_text()), path, 500)


def _same(a: Predictions, b: Predictions) -> None:
    assert a.tokens == b.tokens and a.meta == b.meta and a.has_boxes == b.has_boxes
    for f in FIELDS:
        x, y = getattr(a, f), getattr(b, f)
        assert x.shape == y.shape or (x.size == 0 and y.size == 0), f
        np.testing.assert_array_equal(x.reshape(y.shape) if x.size == y.size else x, y, err_msg=f)
    assert a.plans.keys() == b.plans.keys()
    for t, by in a.plans.items():
        assert by.keys() == b.plans[t].keys()
        for g, arr in by.items():
            np.testing.assert_array_equal(arr, b.plans[t][g])


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**31), n_tokens=st.integers(1, 12), wrapped=st.booleans(),
       style=st.sampled_from(["default", "compact", "indent"]))
def test_fast_reader_equals_record_by_record(tmp_path_factory: pytest.TempPathFactory, seed: int, n_tokens: int,
                                             wrapped: bool, style: str) -> None:
    results = _results(seed, n_tokens, wrapped)
    path = _write(tmp_path_factory.mktemp("p") / "p.json", {"meta": {"use_camera": True}, "results": results}, style)
    fast = scan_boxes(path, 500)
    has_boxes = any(v["boxes"] if wrapped else v for v in results.values())
    assert (fast is not None) == has_boxes  # the fast path takes every well-formed file with boxes
    _same(load_predictions(path), _reference(path))


def _variant(tmp: Path, name: str, mutate: Any) -> Path:
    results = _results(7, 5, wrapped=False, max_boxes=4)
    results[next(iter(results))] = [_box(np.random.default_rng(1), next(iter(results)))]
    doc = {"meta": {"use_lidar": False}, "results": results}
    mutate(doc)
    return _write(tmp / f"{name}.json", doc, "default")


def _first(doc: dict[str, Any]) -> dict[str, Any]:
    return next(iter(doc["results"].values()))[0]  # type: ignore[no-any-return]


ODD = {  # files the fast reader must read the same as the slow one, or decline
    "brace in meta string": lambda d: d["meta"].update(note="model {v2} } {"),
    "brace in box string": lambda d: _first(d).update(note="}, {\"detection_name\": \"car\"}"),
    "brace in token": lambda d: d["results"].update({"a{b}": []}),
    "escaped quote": lambda d: d["meta"].update(note='say "hi"'),
    "nested object in box": lambda d: _first(d).update(extra={"a": 1}),
    "missing attribute": lambda d: _first(d).pop("attribute_name"),
    "integer numbers": lambda d: _first(d).update(translation=[1, 2, 3], detection_score=1),
    "NaN velocity": lambda d: _first(d).update(velocity=[math.nan, 1.0]),
    "null velocity": lambda d: _first(d).update(velocity=[None, None]),
    "missing velocity": lambda d: _first(d).pop("velocity"),
    "velocity null": lambda d: _first(d).update(velocity=None),
    "missing sample_token": lambda d: _first(d).pop("sample_token"),
    "empty result lists": lambda d: d["results"].update({"e" * 32: [], "f" * 32: []}),
    "unicode token": lambda d: d["results"].update({"tökén": []}),
    "no meta": lambda d: d.pop("meta"),
    "meta with nested object": lambda d: d["meta"].update(sub={"x": [1, {"y": 2}]}),
}

BAD = {  # files the slow reader rejects: the fast one must decline, so that the error names the field
    "box under another token": (lambda d: _first(d).update(sample_token="x" * 32), "boxes[0].sample_token"),
    "short translation": (lambda d: _first(d).update(translation=[1.0, 2.0]), "boxes[0].translation"),
    "string score": (lambda d: _first(d).update(detection_score="0.5"), "boxes[0].detection_score"),
    "bool score": (lambda d: _first(d).update(detection_score=True), "boxes[0].detection_score"),
    "NaN translation": (lambda d: _first(d).update(translation=[math.nan, 0.0, 0.0]), "boxes[0].translation"),
    "infinite size": (lambda d: _first(d).update(size=[math.inf, 1.0, 1.0]), "boxes[0].size"),
    "zero size": (lambda d: _first(d).update(size=[0.0, 1.0, 1.0]), "boxes[0].size"),
    "zero quaternion": (lambda d: _first(d).update(rotation=[0.0, 0.0, 0.0, 0.0]), "boxes[0].rotation"),
    "unknown class": (lambda d: _first(d).update(detection_name="ufo"), "boxes[0].detection_name"),
    "unknown attribute": (lambda d: _first(d).update(attribute_name="ufo.flying"), "boxes[0].attribute_name"),
    "missing class": (lambda d: _first(d).pop("detection_name"), "boxes[0].detection_name"),
    "missing rotation": (lambda d: _first(d).pop("rotation"), "boxes[0].rotation"),
    "null attribute": (lambda d: _first(d).update(attribute_name=None), "boxes[0].attribute_name"),
    "literal zero in list": (lambda d: next(iter(d["results"].values())).append(0), "boxes[1]"),
    "string in translation": (lambda d: _first(d).update(translation=["1", 2.0, 3.0]), "boxes[0].translation"),
    "bool in size": (lambda d: _first(d).update(size=[True, 2.0, 3.0]), "boxes[0].size"),
    "box is a number": (lambda d: next(iter(d["results"].values())).insert(0, 3), "boxes[0]"),
}


@pytest.mark.parametrize("name", sorted(ODD))
def test_odd_files_read_the_same(tmp_path: Path, name: str) -> None:
    path = _variant(tmp_path, name.replace(" ", "_"), ODD[name])
    _same(load_predictions(path), _reference(path))


@pytest.mark.parametrize("name", sorted(BAD))
def test_bad_files_are_declined_and_named(tmp_path: Path, name: str) -> None:
    mutate, field = BAD[name]
    path = _variant(tmp_path, name.replace(" ", "_"), mutate)
    assert scan_boxes(path, 500) is None
    with pytest.raises(HipadInputError) as err:
        load_predictions(path)
    assert err.value.field == field


def _no_velocity_doc() -> dict[str, Any]:
    rng = np.random.default_rng(4)
    token = "a" * 32
    boxes = [_box(rng, token) for _ in range(4)]
    boxes[0]["velocity"] = [1.5, -2.0]
    del boxes[1]["velocity"]
    boxes[2]["velocity"] = None
    boxes[3]["velocity"] = [math.nan, 0.5]  # NaN given: the devkit's own spelling; not counted as missing
    return {"meta": {}, "results": {token: boxes}}


@pytest.mark.parametrize("reader", ["fast", "slow", "load", "load-declined"])
def test_missing_velocity_is_nan(tmp_path: Path, reader: str) -> None:
    """A box without velocity (key absent, or null) reads as NaN, never [0, 0], and is marked; an explicit NaN is
    read as given and not marked. Through the fast reader, the record-by-record one, and load_predictions on a
    file each of them takes (a backslash in the meta makes the fast reader decline)."""
    doc = _no_velocity_doc()
    if reader == "load-declined":
        doc["meta"]["note"] = "a \\ b"
    path = _write(tmp_path / "p.json", doc, "default")
    if reader == "fast":
        got: Any = scan_boxes(path, 500)
        assert got is not None
        vel, missing = got["velocity_mps"], got["velocity_missing"]
    else:
        if reader == "load-declined":
            assert scan_boxes(path, 500) is None
        p = _reference(path) if reader == "slow" else load_predictions(path)
        vel, missing = p.velocity_mps, p.velocity_missing
    np.testing.assert_array_equal(vel, [[1.5, -2.0], [math.nan, math.nan], [math.nan, math.nan], [math.nan, 0.5]])
    assert missing.tolist() == [False, True, True, False]


def test_too_many_boxes_declined(tmp_path: Path) -> None:
    path = _variant(tmp_path, "many", lambda d: None)
    assert scan_boxes(path, 1) is None
    with pytest.raises(HipadInputError) as err:
        load_predictions(path, max_boxes=1)
    assert err.value.field == "boxes"


def test_plan_only_and_truncated_files(tmp_path: Path) -> None:
    plans = _write(tmp_path / "plans.json", {"results": {"a" * 32: {"plan": {"temporal_2hz": [[1.0, 2.0]] * 6}}}},
                   "default")
    assert scan_boxes(plans, 500) is None  # no boxes: orjson reads it
    assert load_predictions(plans).plans["a" * 32]["temporal_2hz"].shape == (6, 2)
    full = _write(tmp_path / "full.json", {"results": _results(3, 4, wrapped=False)}, "default")
    cut = tmp_path / "cut.json"
    cut.write_bytes(full.read_bytes()[:-40])
    assert scan_boxes(cut, 500) is None
    with pytest.raises(HipadInputError, match="truncated"):
        load_predictions(cut)


@pytest.mark.parametrize("typ", [pa.float64(), pa.float32(), pa.int64(), pa.int32(), pa.uint8(), pa.int16()])
def test_as_numpy_matches_to_numpy(typ: pa.DataType) -> None:
    arr = pa.array([1, 2, 3, 4, 5, 6, 7], typ)
    for a in (arr, arr.slice(2, 4), arr.slice(7)):
        got = as_numpy(a)
        assert got.dtype == a.to_numpy().dtype
        np.testing.assert_array_equal(got, a.to_numpy())
        np.testing.assert_array_equal(buffer_values(a), a.to_numpy())
    with_null = pa.array([1, None, 3], typ).slice(1)
    with pytest.raises(ValueError):
        as_numpy(with_null)
    np.testing.assert_array_equal(as_numpy(with_null, null=np.nan), [np.nan, 3.0])
    assert valid_mask(with_null).tolist() == [False, True]


def test_as_numpy_bools_strings_chunks() -> None:
    bools = pa.array([True, False, True, True, False, False, True, False, True, True]).slice(3, 6)
    np.testing.assert_array_equal(as_numpy(bools), bools.to_numpy(zero_copy_only=False))
    strings = pa.array(["a", "bb", "", "ccc"]).slice(1)
    assert as_numpy(strings).tolist() == ["bb", "", "ccc"] and as_numpy(strings).dtype.kind == "U"
    chunked = pa.chunked_array([pa.array([1.0, 2.0]), pa.array([3.0])])
    np.testing.assert_array_equal(as_numpy(chunked), [1.0, 2.0, 3.0])
    with pytest.raises(TypeError):
        as_numpy(pa.array([[1.0]]))


def test_mostly_plans_goes_to_orjson(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import hipad_data.metrics.prediction_scan as scan

    results = _results(11, 6, wrapped=True, max_boxes=2)
    for v in results.values():
        v["plan"].update({f"spatial_{k}m": [[float(k), 1.0]] * 40 for k in range(8)})
    path = _write(tmp_path / "plans.json", {"results": results}, "default")
    assert scan.scan_boxes(path, 500) is not None
    monkeypatch.setattr(scan, "MAX_SKELETON_BYTES", 0)
    assert scan.scan_boxes(path, 500) is None  # over a quarter of the file is not boxes
    _same(load_predictions(path), _reference(path))


def test_reads_from_a_pipe(tmp_path: Path) -> None:
    import os
    import threading

    path = _write(tmp_path / "p.json", {"results": _results(5, 4, wrapped=False)}, "default")
    bad = path.read_bytes().replace(b'"detection_name": "', b'"detection_name": "ufo-')
    assert bad != path.read_bytes()
    for text in (path.read_bytes(), bad):
        fifo = tmp_path / "fifo"
        if fifo.exists():
            fifo.unlink()
        os.mkfifo(fifo)
        writer = threading.Thread(target=fifo.write_bytes, args=(text,))
        writer.start()
        try:
            if text is bad:  # declined by the fast reader, then named by the slow one from the same bytes
                with pytest.raises(HipadInputError, match="unknown class 'ufo-"):
                    load_predictions(fifo)
            else:
                _same(load_predictions(fifo), _reference(path))
        finally:
            writer.join()


@settings(max_examples=40, deadline=None)
@given(note=st.text(alphabet='{}[],: a0"', max_size=12), where=st.sampled_from(["meta", "box", "token"]),
       style=st.sampled_from(["default", "compact", "indent"]))
def test_json_syntax_inside_strings(tmp_path_factory: pytest.TempPathFactory, note: str, where: str,
                                    style: str) -> None:
    """Braces, brackets, commas and quotes inside strings never change what is read."""
    results = _results(17, 3, wrapped=False, max_boxes=3)
    first = next(iter(results))
    results[first] = [_box(np.random.default_rng(2), first)]
    doc: dict[str, Any] = {"meta": {"use_camera": True}, "results": results}
    if where == "meta":
        doc["meta"]["note"] = note
    elif where == "box":
        results[first][0]["note"] = note
    else:
        results[note] = []
    path = _write(tmp_path_factory.mktemp("s") / "p.json", doc, style)
    _same(load_predictions(path), _reference(path))


def test_arrow_builders() -> None:
    from hipad_data._arrow_numpy import arrow_numbers, arrow_strings

    cases = (["a", "", "ünï", "dd"], np.array(["x", "yy"]), [], np.array(["ab", "cd"]), np.array(["ä", "b"]),
             np.array(["a\x00b", ""]), np.zeros(0, dtype=str), np.array(["", ""]), ("t1", "t22"))
    for values in cases:
        got = arrow_strings(values)
        assert got.type == pa.string() and got.to_pylist() == [str(v) for v in values], values
    assert arrow_strings(np.array([["a", "bc"], ["d", ""]])).to_pylist() == ["a", "bc", "d", ""]
    for arr in (np.arange(5, dtype=np.int64), np.linspace(0, 1, 4), np.arange(10, dtype=np.int32)[::3]):
        got = arrow_numbers(arr)
        assert got.type == pa.from_numpy_dtype(arr.dtype) and got.to_pylist() == arr.tolist()
    with pytest.raises(TypeError):
        arrow_numbers(np.zeros((2, 2)))
