"""Predictions.from_arrays with tracking fields, motion forecasts and map polylines (issue 16 item 6): the same
predictions as a file and as arrays give equal Predictions and identical tracking / map / motion reports; bad
arrays name the token and field as the file reader does."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from test_prediction_arrays import _arrays_of as base_arrays_of

from hipad_data.cache import ClipStore
from hipad_data.errors import HipadInputError
from hipad_data.metrics.baselines import make_baseline
from hipad_data.metrics.map import MapPolylines
from hipad_data.metrics.predictions import Predictions, load_predictions


def _arrays_of(doc: dict[str, Any], traj_type: str = "global") -> dict[str, Any]:
    """The from_arrays arguments of a predictions document (boxes, plans: ``test_prediction_arrays``' helper),
    tracking, forecasts and map added."""
    args = base_arrays_of(doc)
    tokens = args["tokens"]
    rows = [(i, b) for i, t in enumerate(tokens) for b in doc["results"][t]["boxes"]]
    els = [(i, el) for i, t in enumerate(tokens) for el in doc["results"][t].get("map", [])]
    trajs = np.array([b["trajs"] for _, b in rows], np.float64)
    if traj_type == "offset":
        trajs = trajs - np.array([b["translation"][:2] for _, b in rows])[:, None, None, :]
    args.update({
        "tracking_id": [b.get("tracking_id", "") for _, b in rows],
        "tracking_name": [b.get("tracking_name", "") for _, b in rows],
        "tracking_score": [b.get("tracking_score", math.nan) for _, b in rows], "trajs_m": trajs,
        "traj_type": traj_type, "traj_scores": [b["traj_scores"] for _, b in rows],
        "map_lines": MapPolylines.from_lines([i for i, _ in els], [el["label"] for _, el in els],
                                             [np.asarray(el["points"]) for _, el in els],
                                             [el["score"] for _, el in els])})
    return args


@pytest.fixture(scope="module")
def full(nuscenes_cache: ClipStore, tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict[str, Any]]:
    """The gt-noise baseline: tracked boxes with forecasts, map polylines and plans."""
    path = tmp_path_factory.mktemp("arrays-extras") / "preds.json"
    make_baseline("gt-noise", nuscenes_cache.root, path, seed=3)
    doc = json.loads(path.read_text())
    boxes = [b for v in doc["results"].values() for b in v["boxes"]]
    assert all("trajs" in b for b in boxes) and any("tracking_id" in b for b in boxes)
    assert not all("tracking_id" in b for b in boxes)  # untracked classes (barriers, cones) as well
    assert any(v.get("map") for v in doc["results"].values())
    rng = np.random.default_rng(0)
    for b in boxes:  # mode scores, which the baseline leaves out
        b["traj_scores"] = rng.uniform(size=len(b["trajs"])).tolist()
    path.write_text(json.dumps(doc))
    return path, doc


@pytest.mark.parametrize("traj_type", ["global", "offset"])
def test_file_and_arrays_agree_on_tracking_map_and_motion(nuscenes_cache: ClipStore, full: tuple[Path, dict[str, Any]],
                                                          monkeypatch: pytest.MonkeyPatch, traj_type: str) -> None:
    import hipad_data.metrics.open_loop as open_loop
    from hipad_data.metrics.modes import OpenLoopMetric
    from hipad_data.metrics.report_files import json_ready

    path, doc = full
    a, f = Predictions.from_arrays(**_arrays_of(doc, traj_type)), load_predictions(path)
    for name in ("tracking_id", "tracking_cls", "tracking_score", "traj_scores"):
        x, y = getattr(a, name), getattr(f, name)
        assert x.dtype == y.dtype and x.shape == y.shape, name
        np.testing.assert_array_equal(x, y, err_msg=name)
    assert a.trajs_m is not None and f.trajs_m is not None
    np.testing.assert_allclose(a.trajs_m, f.trajs_m, rtol=0, atol=1e-9 if traj_type == "offset" else 0)
    assert a.map_lines is not None and f.map_lines is not None
    for name in ("sample", "cls", "score", "offsets", "points_m"):
        np.testing.assert_array_equal(getattr(a.map_lines, name), getattr(f.map_lines, name), err_msg=name)
    metrics = (OpenLoopMetric.TRACKING, OpenLoopMetric.MAP, OpenLoopMetric.MOTION)
    opts = open_loop.OpenLoopOptions(metrics=metrics)
    from_file, _ = open_loop.evaluate_open_loop(nuscenes_cache.root, path, opts)
    monkeypatch.setattr(open_loop, "load_predictions", lambda *_, **__: a)
    from_arrays, _ = open_loop.evaluate_open_loop(nuscenes_cache.root, path, opts)
    assert {"tracking", "map", "motion"} <= set(from_file)
    assert from_file["map"]["mAP"] > 0 and from_file["tracking"]["amota"] > 0
    if traj_type == "global":
        assert json.dumps(json_ready(from_arrays)) == json.dumps(json_ready(from_file))
    else:  # offsets re-added to the centres: equal to rounding
        assert from_arrays["motion"]["minADE"] == pytest.approx(from_file["motion"]["minADE"], abs=1e-9)


def _bad(doc: dict[str, Any], **change: Any) -> dict[str, Any]:
    args = _arrays_of(doc)
    args.update(change)
    return args


def test_bad_extras_name_token_and_field(full: tuple[Path, dict[str, Any]]) -> None:
    _, doc = full
    args = _arrays_of(doc)
    n = len(args["box_sample"])
    tracked = np.asarray(args["tracking_id"], object) != ""
    row = int(np.flatnonzero((np.asarray(args["box_sample"]) == 1) & tracked)[0])  # a tracked box of token 1
    k = int(np.sum(np.asarray(args["box_sample"])[:row] == 1))  # its index among the token's boxes
    token = args["tokens"][1]
    trajs = np.array(args["trajs_m"])
    trajs[row, 0, 3, 1] = np.nan
    with pytest.raises(HipadInputError, match=rf"record {token}: field boxes\[{k}\]\.trajs: NaN or infinite"):
        Predictions.from_arrays(**_bad(doc, trajs_m=trajs))
    with pytest.raises(HipadInputError, match=r"field trajs_m: expected shape \(N, K, T, 2\)"):
        Predictions.from_arrays(**_bad(doc, trajs_m=np.zeros((n, 6, 12, 3))))
    names = list(args["tracking_name"])
    names[row] = "traffic_cone"  # a detection class, not a tracking class
    with pytest.raises(HipadInputError, match=rf"record {token}: field boxes\[{k}\]\.tracking_name: unknown tracking"):
        Predictions.from_arrays(**_bad(doc, tracking_name=names))
    with pytest.raises(HipadInputError, match="field tracking_score: missing"):
        Predictions.from_arrays(**_bad(doc, tracking_score=None))
    with pytest.raises(HipadInputError, match="field traj_scores: given without trajs_m"):
        Predictions.from_arrays(**_bad(doc, trajs_m=None))
    lines = args["map_lines"]
    moved = MapPolylines(lines.sample + len(args["tokens"]), lines.cls, lines.score, lines.offsets, lines.points_m)
    with pytest.raises(HipadInputError, match=r"field map_lines\.sample: line 0"):
        Predictions.from_arrays(**_bad(doc, map_lines=moved))
    with pytest.raises(HipadInputError, match="field traj_type: expected one of global, offset"):
        Predictions.from_arrays(**_bad(doc, traj_type="relative"))
