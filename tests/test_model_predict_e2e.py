"""End to end (needs the loader of issue 13): the tiny model predicts on the demo cache, hipad-eval scores it."""

from __future__ import annotations

import json

import pytest

pytest.importorskip("torch")
pytest.importorskip("hipad_data.loader")

from typer.testing import CliRunner

from hipad_data.cli.data_app import app as data_app
from hipad_data.cli.eval_app import app as eval_app
from hipad_data.cli.model_app import app as model_app

runner = CliRunner()


@pytest.mark.slow
def test_tiny_predicts_on_the_demo_cache_and_hipad_eval_scores_it(tmp_path) -> None:
    demo = tmp_path / "demo"
    res = runner.invoke(data_app, ["demo", "--out", str(demo), "--scenes", "1", "--samples-per-scene", "8",
                                   "--with-images"])
    assert (demo / "cache").is_dir() and (demo / "GT.parquet").is_file(), res.output
    preds = tmp_path / "preds.json"
    res = runner.invoke(model_app, ["predict", "--config", "tiny", "--cache", str(demo / "cache"), "--out",
                                    str(preds), "--image-root", str(demo / "nuscenes"), "--missing-images-black"])
    assert res.exit_code == 0, res.output
    doc = json.loads(preds.read_text())
    assert doc["meta"]["model"] == "tiny" and len(doc["results"]) > 0
    report = tmp_path / "report.json"
    res = runner.invoke(eval_app, ["--pred", str(preds), "--cache", str(demo / "cache"), "--gt",
                                   str(demo / "GT.parquet"), "--out", str(report),
                                   "--metrics", "planning,detection,tracking,map,motion"])
    assert res.exit_code == 0, res.output
    scored = json.loads(report.read_text())
    assert scored["planning"]["n_samples"] > 0 and "mAP" in scored["detection"]
    # every metric the toolkit has scores the model's file: tracking ids, map polylines and forecasts are in it
    assert "amota" in scored["tracking"] and "mAP" in scored["map"] and "minADE" in scored["motion"]
