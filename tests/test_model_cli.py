"""hipad-model info / predict, the closed-loop planner and predict_samples on synthetic frames."""

from __future__ import annotations

import json

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from model_batches import synthetic_batch  # noqa: E402
from typer.testing import CliRunner  # noqa: E402

from hipad_data.cli.model_app import app  # noqa: E402
from hipad_data.metrics.predictions import load_predictions  # noqa: E402
from hipad_data.model.closed_loop import RoundRobinPlanner  # noqa: E402
from hipad_data.model.config import get_config  # noqa: E402
from hipad_data.model.hipad import HipAD  # noqa: E402
from hipad_data.model.predict import predict_samples  # noqa: E402
from hipad_data.model.submission import write_predictions  # noqa: E402

runner = CliRunner()


def test_info_json_reports_the_paper_size() -> None:
    res = runner.invoke(app, ["info", "--config", "paper-nuscenes", "--json"])
    assert res.exit_code == 0, res.output
    doc = json.loads(res.output)
    assert doc["trainable_params"] == 90_037_529
    assert abs(doc["gmac"] - 202.9) / 202.9 < 0.02
    assert sum(m["trainable"] for m in doc["modules"].values()) == doc["trainable_params"]


def test_info_rejects_an_unknown_config_in_one_line() -> None:
    res = runner.invoke(app, ["info", "--config", "huge"])
    assert res.exit_code == 2 and "unknown model config 'huge'" in res.output


def test_predict_refuses_a_pickle_checkpoint(tmp_path) -> None:
    ckpt = tmp_path / "hipad_stage2.pth"
    ckpt.write_bytes(b"\x80\x04junk")
    (tmp_path / "cache").mkdir()
    res = runner.invoke(app, ["predict", "--ckpt", str(ckpt), "--cache", str(tmp_path / "cache"), "--out",
                              str(tmp_path / "p.json")])
    assert res.exit_code == 2 and "pickle checkpoints are not loaded" in res.output
    assert not (tmp_path / "p.json").exists()


def _samples(cfg, n: int):
    for i in range(n):
        b = synthetic_batch(cfg, t_s=0.5 * i, first=i == 0, seed=i)
        sample = {k: v[0].numpy() for k, v in b.items()}
        sample["token"] = f"t{i}"
        pose = np.eye(4)
        pose[0, 3] = 5.0 * i
        yield sample, pose


def test_predict_samples_writes_a_preds_json_that_loads(tmp_path) -> None:
    cfg = get_config("paper-nuscenes").__class__(**{**get_config("tiny").__dict__, "name": "tiny-nus",
                                                   "submission_names": {c: "car" for c in get_config("tiny")
                                                                        .det_classes}})
    model = HipAD(cfg)
    records = list(predict_samples(model, _samples(cfg, 3)))
    write_predictions(tmp_path / "preds.json", records)
    preds = load_predictions(tmp_path / "preds.json")
    assert preds.tokens == ["t0", "t1", "t2"] and len(preds.score) == 3 * cfg.num_det_out
    assert set(preds.plans["t2"]) >= {"temporal_2hz", "spatial_2m", "style_5hz"}
    ids = [[b["tracking_id"] for b in r["boxes"]] for _, r in records]
    assert set(ids[0]) & set(ids[1])  # tracks carried from frame to frame


def test_round_robin_planner_keeps_ten_memories_stepping_half_a_second() -> None:
    cfg = get_config("tiny")
    planner = RoundRobinPlanner(HipAD(cfg))
    assert len(planner.slots) == 10
    for tick in range(12):
        b = synthetic_batch(cfg, t_s=tick / 20, seed=tick)
        obs = {k: v[0].numpy() for k, v in b.items()}
        obs["world_from_ego"] = np.eye(4)
        plans = planner.plan(obs)
        assert plans["spatial_2m"].shape == (cfg.plan_steps, 2)
    assert all(s.memory is not None for s in planner.slots)
    # slot 0 saw ticks 0 and 10: its memory is from t = 0.5 s; slot 2 from tick 2 only
    assert float(planner.slots[0].memory.timestamp_s[0]) == pytest.approx(0.5)
    assert planner.slots[0].timestamp_ns == 500_000_000 and planner.slots[2].timestamp_ns == 100_000_000
