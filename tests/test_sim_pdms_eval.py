"""``hipad-eval --metrics pdms`` on synthetic route clips: the logged human plan scores 1 on the straight clip,
a standing plan scores lower, a NaN plan and a clip without map layers give one-line errors."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from hipad_data.cache.store import ClipStore
from hipad_data.cli.eval_app import app as eval_app
from hipad_data.clip import Clip, MapElements
from hipad_data.errors import HipadInputError
from hipad_data.geometry import yaw_from_quat
from hipad_data.metrics.predictions import load_predictions
from hipad_data.sim.pdm_eval import evaluate_pdms
from hipad_data.testing.sim_clips import make_sim_clip


def _human_plans(clip: Clip, every: int = 5) -> dict[str, list[list[float]]]:
    """Logged ego positions 0.5 ... 3.0 s ahead in the ego frame of keyframes 0, 5, 10, ..."""
    xy = clip.keyframes.ego_translation_m[:, :2]
    yaw = yaw_from_quat(clip.keyframes.ego_rotation_wxyz)
    out = {}
    for k in range(0, clip.n_frames - 60, every):
        d = xy[k + 5:k + 31:5] - xy[k]
        c, s = np.cos(yaw[k]), np.sin(yaw[k])
        out[str(clip.keyframes.token[k])] = np.stack([c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1]],
                                                     -1).tolist()
    return out


def _preds(tmp_path: Path, plans: dict[str, list[list[float]]], name: str = "preds.json") -> Path:
    p = tmp_path / name
    p.write_text(json.dumps({"results": {t: {"plan": {"temporal_2hz": v}} for t, v in plans.items()}}))
    return p


def test_human_plan_scores_one_on_the_straight_clip(tmp_path: Path) -> None:
    clip = make_sim_clip("straight")
    preds = load_predictions(_preds(tmp_path, _human_plans(clip)))
    section, table = evaluate_pdms([clip], preds)
    rep = section["pdms"]
    assert rep["n_samples"] == len(_human_plans(clip))
    np.testing.assert_allclose(table["pdms_per_sample"]["pdms"], 1.0, atol=1e-9)
    np.testing.assert_allclose(table["pdms_per_sample"]["epdms"], 1.0, atol=1e-9)
    assert any("extended to 4 s" in n for n in rep["notes"])
    # every sample but the first has a scored sample 0.5 s earlier: EC is computed there
    ec = np.array(table["pdms_per_sample"]["ec"], float)
    assert np.isnan(ec[0]) and (ec[1:] == 1.0).all()


def test_standing_plan_scores_lower(tmp_path: Path) -> None:
    clip = make_sim_clip("straight")
    human = _human_plans(clip)
    stand = {t: [[0.0, 0.0]] * 6 for t in human}
    h, _ = evaluate_pdms([clip], load_predictions(_preds(tmp_path, human)))
    s, tab = evaluate_pdms([clip], load_predictions(_preds(tmp_path, stand, "stand.json")))
    assert s["pdms"]["pdms"] < h["pdms"]["pdms"]
    assert max(tab["pdms_per_sample"]["ep_v2"]) < 0.5  # the tracker cannot stop from 8 m/s at once


def test_cli_writes_the_pdms_section_and_table(tmp_path: Path) -> None:
    clip = make_sim_clip("curve")
    store = ClipStore(tmp_path / "cache", create=True)
    store.commit([store.write_clip(clip)])
    pred = _preds(tmp_path, _human_plans(clip, every=20))
    r = CliRunner().invoke(eval_app, ["--pred", str(pred), "--cache", str(tmp_path / "cache"), "--metrics", "pdms",
                                      "--allow-missing",
                                      "--out", str(tmp_path / "r.json"), "--csv", str(tmp_path / "csv")])
    assert r.exit_code == 0, r.output
    rep = json.loads((tmp_path / "r.json").read_text())
    assert 0.0 <= rep["pdms"]["pdms"] <= 1.0 and "epdms" in rep["pdms"]
    assert (tmp_path / "csv" / "pdms_per_sample.csv").exists()


def test_nan_plan_names_clip_and_token(tmp_path: Path) -> None:
    clip = make_sim_clip("straight")
    plans = _human_plans(clip)
    tok = next(iter(plans))
    plans[tok][2] = [float("nan"), 0.0]
    path = tmp_path / "p.json"
    path.write_text(json.dumps({"results": {t: {"plan": {"temporal_2hz": v}} for t, v in plans.items()}})
                    .replace("NaN", "NaN"))
    try:
        preds = load_predictions(path)
    except HipadInputError as e:  # the predictions reader refuses NaN itself
        assert tok in str(e) and "\n" not in str(e)
        return
    with pytest.raises(HipadInputError) as info:
        evaluate_pdms([clip], preds)
    assert clip.clip_id in str(info.value) and tok in str(info.value)


def test_clip_without_map_layers_asks_to_re_convert(tmp_path: Path) -> None:
    clip = make_sim_clip("straight")
    m = clip.map
    keep = np.array([k == "lane_line" for k in m.kind])
    idx = np.flatnonzero(keep)
    pts = [m.points(int(i)) for i in idx]
    bare = MapElements(m.element_id[keep], m.kind[keep], m.subtype[keep], m.is_polygon[keep],
                       np.concatenate([[0], np.cumsum([len(p) for p in pts])]).astype(np.int64), np.concatenate(pts))
    old = Clip(clip.clip_id, clip.provenance, clip.keyframes, clip.ego, clip.agents, bare, clip.cameras)
    with pytest.raises(HipadInputError, match="re-convert") as info:
        evaluate_pdms([old], load_predictions(_preds(tmp_path, _human_plans(clip))))
    assert clip.clip_id in str(info.value)
