"""``validate()`` of the metric and GT input types (issue 12): a well-formed value passes; each broken field is
named in one HipadInputError."""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np
import pytest

from hipad_data.errors import HipadInputError
from hipad_data.gt import GTInput
from hipad_data.metrics.closed_loop.comfort import trace_from_arrays
from hipad_data.metrics.detection import DetectionConfig, gt_boxes
from hipad_data.metrics.planning.obstacles import future_obstacles
from hipad_data.testing.clips import make_clip

CLIPS = [make_clip(seed=1), make_clip(seed=2, clip_id="second")]


def _broken(value: Any, field: str, new: Any, expected: str) -> None:
    value.validate()  # the original is fine
    with pytest.raises(HipadInputError) as e:
        dataclasses.replace(value, **{field: new}).validate()
    assert expected in str(e.value)


def test_gt_input() -> None:
    g = GTInput.from_clip(CLIPS[0])
    _broken(g, "kf_translation_m", g.kf_translation_m[:-1], "GTInput.kf_translation_m: expected shape (8, 3)")
    _broken(g, "ego_timestamp_ns", g.ego_timestamp_ns[::-1].copy(), "GTInput.ego_timestamp_ns: timestamps not "
                                                                     "strictly increasing at row 1")
    bad = g.agent_frame_index.copy()
    bad[3] = 8
    _broken(g, "agent_frame_index", bad, "GTInput.agent_frame_index: index 8 at row 3 is outside [0, 8)")
    nan = g.agent_center_m.copy()
    nan[2, 1] = np.nan
    _broken(g, "agent_center_m", nan, "GTInput.agent_center_m: non-finite value at row 2")
    _broken(g, "agent_category", g.agent_category[:-1], "GTInput.agent_category: expected")


def test_detection_gt() -> None:
    gt = gt_boxes(CLIPS, DetectionConfig())
    assert len(gt.boxes.sample) > 0
    bad_boxes = dataclasses.replace(gt.boxes, sample=gt.boxes.sample + 100)
    _broken(gt, "boxes", bad_boxes, "DetectionGT.boxes.sample: index")
    _broken(gt, "scene", dataclasses.replace(gt.scene, ego_xy_m=gt.scene.ego_xy_m[:, :1]),
            "EvalScene.ego_xy_m: expected shape (16, 2)")


def test_trace() -> None:
    t = np.linspace(0, 1, 10)
    acc = np.stack([t, 0 * t, 0 * t], 1)
    fwd = np.tile([1.0, 0.0, 0.0], (10, 1))
    right = np.tile([0.0, 1.0, 0.0], (10, 1))
    trace = trace_from_arrays(acc, 0 * acc, fwd, right)
    _broken(trace, "right_vector", right[:5], "Trace.right_vector: expected shape (10, 3)")
    _broken(trace, "acceleration", acc[:2], "Trace.acceleration: expected at least 3 steps")


def test_future_obstacles() -> None:
    obs = future_obstacles(CLIPS, np.array([0, 1, 1]), np.array([0, 2, 7]), 6)
    assert len(obs.sample) > 0
    _broken(obs, "step", obs.step + 6, "FutureObstacles.step: index")
    codes = obs.step_source.copy()
    codes[0, 0] = 7
    _broken(obs, "step_source", codes, "FutureObstacles.step_source: step codes")
    _broken(obs, "yaw_rad", obs.yaw_rad[:-1], "FutureObstacles.yaw_rad: expected shape")
