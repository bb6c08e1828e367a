"""Decoding and preds.json: the official post-processing rules, the collision check, and a file round trip."""

from __future__ import annotations

import math

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from model_batches import synthetic_batch  # noqa: E402

from hipad_data.metrics.predictions import load_predictions  # noqa: E402
from hipad_data.model.collision import plan_collides, trajectory_yaw  # noqa: E402
from hipad_data.model.config import get_config  # noqa: E402
from hipad_data.model.decode import decode  # noqa: E402
from hipad_data.model.hipad import HipAD  # noqa: E402
from hipad_data.model.submission import frame_record, write_predictions  # noqa: E402


@pytest.fixture(scope="module")
def tiny_outputs():
    cfg = get_config("tiny")
    torch.manual_seed(0)
    model = HipAD(cfg).eval()
    with torch.no_grad():
        out, mem = model(synthetic_batch(cfg, batch=2))
        out2, _ = model(synthetic_batch(cfg, batch=2, t_s=0.5, first=False), mem)
    return cfg, out, out2


def test_decode_follows_the_official_rules(tiny_outputs) -> None:
    cfg, out, _ = tiny_outputs
    frames = decode(out, cfg)
    assert len(frames) == 2
    f = frames[0]
    assert f.boxes.shape == (cfg.num_det_out, 10) and np.all(np.diff(f.scores) <= 0)
    cls = torch.sigmoid(out["det_cls"][-1][0]).max(-1).values.double().numpy()
    quality = torch.sigmoid(out["det_quality"][-1][0, :, 0]).double().numpy()
    rows = f.track_ids  # first frame, sample 0: query q has id q
    assert set(rows.tolist()) == set(np.argsort(-cls, kind="stable")[: cfg.num_det_out].tolist())
    assert np.allclose(f.scores, cls[rows] * quality[rows])
    scores = out["plan_score"][-1][0].reshape(len(cfg.plan_groups), -1)
    assert f.plan_mode == int(scores[1].argmax())  # spat_2m is group 1
    anchors = out["plan_anchor"][-1][0].reshape(len(cfg.plan_groups), cfg.num_plan_modes, -1, 2)
    assert np.allclose(f.plans["spatial_2m"], anchors[1, f.plan_mode].double().numpy())
    assert set(f.plans) == {"temporal_5hz", "spatial_2m", "temporal_2hz", "spatial_5m", "style_5hz", "style_2hz"}
    assert f.map_points.shape == (cfg.num_map_out, cfg.map_points, 2)
    offsets = out["motion_reg"][-1][0, rows].double().numpy()
    assert np.allclose(f.motion, np.cumsum(offsets, axis=2) + f.boxes[:, None, None, :2])
    assert np.allclose(f.boxes[:, 3:6], np.exp(out["det_anchor"][-1][0, rows, 3:6].double().numpy()))


def test_tracking_ids_carry_over_frames(tiny_outputs) -> None:
    cfg, out, out2 = tiny_outputs
    assert out["instance_id"].flatten().tolist() == list(range(2 * cfg.num_det))  # numbered over the batch
    first, second = out["instance_id"][0].tolist(), out2["instance_id"][0].tolist()
    k = cfg.num_temp_det
    assert set(second[:k]) <= set(first) and len(set(second[:k])) == k  # the cached rows keep their ids
    assert min(second[k:]) >= 2 * cfg.num_det  # the fresh rows get new ones


def test_trajectory_yaw_follows_the_path_and_holds_when_static() -> None:
    traj = np.array([[0, 0], [1, 0], [2, 1], [2, 2]], float)
    yaw = trajectory_yaw(traj, 0.3)
    assert yaw[0] == 0.3 and math.isclose(yaw[1], math.atan2(1, 2)) and math.isclose(yaw[3], math.pi / 2)
    assert np.all(trajectory_yaw(traj * 0.1, 0.3) == 0.3)


def test_a_plan_through_a_parked_car_collides_and_one_beside_it_does_not() -> None:
    t = np.arange(1, 7)[:, None] * 0.2
    straight = np.concatenate((t * 10, np.zeros_like(t)), 1)  # 10 m/s: point 6 at 12 m
    aside = straight + np.array([0.0, 8.0])
    car_xy, lw, yaw = np.array([[12.0, 0.0]]), np.array([[4.0, 2.0]]), np.array([0.0])
    motion = np.zeros((1, 6, 6, 2))
    col = plan_collides(np.stack((straight, aside)), (4.89, 1.84), car_xy, lw, yaw, np.array([0.9]), motion,
                        np.ones((1, 6)), 0.15)
    assert col.tolist() == [True, False]
    low = plan_collides(np.stack((straight,)), (4.89, 1.84), car_xy, lw, yaw, np.array([0.1]), motion,
                        np.ones((1, 6)), 0.15)
    assert low.tolist() == [False]  # below the confidence threshold: moved away


def test_preds_json_round_trip_equals_the_decoded_boxes(tiny_outputs, tmp_path) -> None:
    cfg, out, _ = tiny_outputs
    cfg = type(cfg)(**{**cfg.__dict__, "submission_names": {c: "car" for c in cfg.det_classes}})
    frames = decode(out, cfg)
    yaw0 = 0.7
    world_from_ego = np.eye(4)
    world_from_ego[:2, :2] = [[math.cos(yaw0), -math.sin(yaw0)], [math.sin(yaw0), math.cos(yaw0)]]
    world_from_ego[:3, 3] = [100.0, -50.0, 2.0]
    path = tmp_path / "preds.json"
    write_predictions(path, [(f"tok{i}", frame_record(f, world_from_ego, cfg)) for i, f in enumerate(frames)])
    preds = load_predictions(path)
    assert preds.tokens == ["tok0", "tok1"]
    f = frames[0]
    sel = preds.box_sample == 0
    back = preds.translation_m[sel] - world_from_ego[:3, 3]
    back = back @ world_from_ego[:3, :3]  # R^T applied row-wise: back to the ego frame
    assert np.allclose(back, f.boxes[:, :3], atol=1e-9)
    assert np.allclose(preds.size_wlh_m[sel], f.boxes[:, [4, 3, 5]])
    assert np.allclose(preds.score[sel], f.scores)
    w, z = preds.rotation_wxyz[sel, 0], preds.rotation_wxyz[sel, 3]
    yaw = 2 * np.arctan2(z, w)
    assert np.allclose(np.angle(np.exp(1j * (yaw - yaw0 - f.boxes[:, 6]))), 0, atol=1e-9)
    c, s = math.cos(yaw0), math.sin(yaw0)
    assert np.allclose(preds.velocity_mps[sel], f.boxes[:, 7:9] @ np.array([[c, s], [-s, c]]), atol=1e-9)
    for name, plan in f.plans.items():
        assert np.allclose(preds.plans["tok0"][name], plan)
