"""End-to-end planning metrics on a hand-made clip, with every expected value worked out by hand below.

The scene (``make_scripted_clip``), in the ego frame of the first keyframe (x forward along the ego's line, y
left); the world frame is this rotated by 0.6 rad and shifted, so nothing is axis-aligned in the world. The
LIDAR_TOP calibration is yaw -pi/2 (x right, y forward) 1 m ahead of the ego origin: in the lidar frame every
obstacle's forward coordinate is 1 m smaller, the ego's displacements are the same.

- Ego: 4 m/s straight ahead, keyframes at 2 Hz (also 10 Hz, and 2 Hz with the 2.5 s keyframe dropped) from 0
  to 4 s, poses at 20 Hz. GT at step j (t_j = 0.5 (j + 1) s): (2 (j + 1), 0). Prediction of the sample at 0 s:
  (j + 1, 0) (half the speed), so L2_j = j + 1.
- A: car crossing from the left, centre x = 6, y(t) = 14.5 - 5 t, 4 m along y (yaw -pi/2) x 2 m, observed 0 ... 3
  s, lidar point count unknown (-1). y at t_j: 12, 9.5, 7, 4.5, 2, -0.5: it enters the lane (|y| <= 2 + 0.925) at
  step 4 (y range [0, 4]) and stays at step 5 ([-2.5, 1.5]); at step 3 it is at [2.5, 6.5].
- C: traffic cone 1 x 1 at (2.5, 0), annotated only at t = 1.5 s (step 2), with 0 lidar points.
- E: oncoming car, x(t) = 29.5 - 5 t, y = 0, 4 m along x x 2 m, 50 points, observed 0 ... 3 s: x ranges at t_j:
  [25, 29], [22.5, 26.5], [20, 24], [17.5, 21.5], [15, 19], [12.5, 16.5].
- F: car crossing from the left, x = 9, y(t) = 15.5 - 7.75 t (4 m along y x 2 m), 50 points, observed 0 ... 3 s:
  in the lane only at step 3 (y range [-2, 2]; [1.875, 5.875] at step 2, [-5.875, -1.875] at step 4).
  At t = 0 it is 15.5 m to the left: outside VAD's +-15 m window. A (14.5 m left) and E (29.5 m ahead) are inside.

Sparsedrive (oriented box 4.084 x 1.85, centre 0.5 m ahead; heading 0 on these straight plans): the box spans
x in [p - 1.542, p + 2.542], |y| <= 0.925. Prediction (p = j + 1): [j - 0.542, j + 3.542]; GT (p = 2 (j + 1)):
[2j + 0.458, 2j + 4.542].
- prediction: A at steps 4 ([5, 7] vs [3.458, 7.542]) and 5 (vs [4.458, 8.542]); C at step 2 ([2, 3] vs
  [1.458, 5.542]) but C has no points: dropped; E never (8.542 < 12.5); F at step 3: [8, 10] vs [2.458, 6.542]
  no. -> [0, 0, 0, 0, 1, 1].
- GT: F at step 3 ([8, 10] vs [6.458, 10.542]); E at step 5 ([12.5, 16.5] vs [10.458, 14.542]), not at 4
  ([15, 19] vs [8.458, 12.542]); A never ([5, 7] vs [8.458, ...]). -> [0, 0, 0, 1, 0, 1].
- reported = prediction & ~GT = [0, 0, 0, 0, 1, 0]: collision 1 s 0, 2 s 0, 3 s 1/6, avg 1/18; GT collision
  0, 1/4, 1/3, avg 7/36; L2 (mean of steps 1..2h) 1.5, 2.5, 3.5, avg 2.5.
In the lidar frame (obstacles 1 m closer): A [4, 6] still meets the prediction at 4 and 5 and not the GT; F
[7, 9] meets the GT at 3 ([6.458, 10.542]) and not the prediction ([2.458, 6.542]); E [11.5, 15.5] at step 5
meets the GT, [14, 18] at step 4 does not ([8.458, 12.542]): the same numbers.

Rasters (0.5 m, cell index round((c + 50) / 0.5), rows forward, columns to the right): the 32-cell ego box at
waypoint p covers rows p / 0.5 + 97 ... 104 and columns 98 ... 101. Prediction rows: step j: 99 + 2j ... 106 + 2j;
GT: 101 + 4j ... 108 + 4j. Obstacle rows R(x_lo) ... R(x_hi): A 110 ... 114; E at step 5 125 ... 133, at
step 4 130 ... 138; F 116 ... 120. Columns: A at step 4 (right [-4, 0]) 92 ... 100, at step 5 97 ... 105, at
step 3 87 ... 95 (no overlap with 98 ... 101); E 98 ... 102; F at step 3 96 ... 104, at step 2 88 ... 96, at step
4 104 ... 112.
- stp3 (VAD: agents of the current keyframe inside the window, moved along their GT futures: A and E, not F,
  not C which appears later): prediction A at steps 4 (rows 107 ... 114) and 5 (109 ... 116); GT E at step 5
  (121 ... 128 vs 125 ... 133). -> prediction [0, 0, 0, 0, 1, 1], GT [0, 0, 0, 0, 0, 1], reported [0, 0, 0, 0, 1, 0]:
  collision 0, 0, 1/6, avg 1/18; GT collision 0, 0, 1/6, avg 1/18.
  Lidar frame: A rows 108 ... 112 (prediction steps 4, 5), E at step 5 123 ... 131 (GT rows 121 ... 128), at step 4
  128 ... 136 (GT 117 ... 124): the same; A is then 14.5 m left and E 28.5 m ahead, both inside.
- uniad (future vehicle boxes A, E, F; value at step 2h): prediction A at 4, 5; GT F at 3 (113 ... 120 vs
  116 ... 120), E at 5. -> reported [0, 0, 0, 0, 1, 0], GT [0, 0, 0, 1, 0, 1].
- bevplanner (0.1 m, box 1.485793 m ahead, heading 0: x in [p - 0.556, p + 3.528]; prediction [j + 0.444,
  j + 4.528], GT [2j + 1.444, 2j + 5.528]): prediction A at 4, 5; F at 3: [8, 10] vs [3.444, 7.528] no; GT F
  at 3, E at 5 ([12.5, 16.5] vs [11.444, 15.528]), not at 4 ([15, 19] vs [9.444, 13.528]). Reported = prediction
  (no subtraction): collision = any over steps 1..2h: 0, 0, 1, avg 1/3; GT 0, 1, 1, avg 2/3.
  Lidar frame: F [7, 9] now meets the prediction at step 3 ([3.444, 7.528]): prediction [0, 0, 0, 1, 1, 1],
  collision 0, 1, 1, avg 2/3.

The second sample, at t = 3.0 s (uniad's past-the-end case): steps 3.5 and 4.0 s lie on keyframes without boxes
(A, E and F end at 3 s), steps 2 ... 5 (4.5 ... 6.0 s) lie past the last keyframe: uniad fills them, so its GT
collides there ([0, 0, 1, 1, 1, 1]) and nothing is reported. Its GT is valid at steps 0 and 1 only: the other
protocols do not count it. uniad over both samples: collision per step [0, 0, 0, 0, 1/2, 0] -> 0, 0, 0, avg 0;
GT [0, 0, 1/2, 1, 1/2, 1] -> step 2: 0, step 4: 1, step 6: 1, avg 2/3; L2 (valid points only) per step
[1, 2, 3, 4, 5, 6] -> 2, 4, 6, avg 4.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from hipad_data.cache import ClipStore
from hipad_data.clip import Clip
from hipad_data.metrics.open_loop import OpenLoopOptions, evaluate_open_loop
from hipad_data.testing.clips import ScriptedTrack, make_scripted_clip

HALF_PI = np.pi / 2
TRACKS = (
    ScriptedTrack("A", "car", "vehicle.car", (6.0, 14.5), (0.0, -5.0), -HALF_PI, 4.0, 2.0, 0.0, 3.0, -1),
    ScriptedTrack("C", "traffic_cone", "movable_object.trafficcone", (2.5, 0.0), (0.0, 0.0), 0.0, 1.0, 1.0, 1.5,
                  1.5, 0),
    ScriptedTrack("E", "car", "vehicle.car", (29.5, 0.0), (-5.0, 0.0), np.pi, 4.0, 2.0, 0.0, 3.0, 50),
    ScriptedTrack("F", "car", "vehicle.car", (9.0, 15.5), (0.0, -7.75), -HALF_PI, 4.0, 2.0, 0.0, 3.0, 50),
)
#: The two scored samples: at 0 s and at 3 s.
SAMPLE_TIMES_S = (0.0, 3.0)
PRED_EGO = [[float(j + 1), 0.0] for j in range(6)]  # (j + 1, 0): half the ego's speed
PRED_LIDAR = [[0.0, float(j + 1)] for j in range(6)]  # the same in LIDAR_TOP axes (x right, y forward)

ZERO = [0.0] * 6
#: Per protocol and frame: per-step (collision, GT collision) of the sample at 0 s (module docstring).
STEPS = {
    ("sparsedrive", "ego"): ([0, 0, 0, 0, 1, 0], [0, 0, 0, 1, 0, 1]),
    ("sparsedrive", "lidar"): ([0, 0, 0, 0, 1, 0], [0, 0, 0, 1, 0, 1]),
    ("stp3", "ego"): ([0, 0, 0, 0, 1, 0], [0, 0, 0, 0, 0, 1]),
    ("stp3", "lidar"): ([0, 0, 0, 0, 1, 0], [0, 0, 0, 0, 0, 1]),
    ("uniad", "ego"): ([0, 0, 0, 0, 1, 0], [0, 0, 0, 1, 0, 1]),
    ("uniad", "lidar"): ([0, 0, 0, 0, 1, 0], [0, 0, 0, 1, 0, 1]),
    ("bevplanner", "ego"): ([0, 0, 0, 0, 1, 1], [0, 0, 0, 1, 0, 1]),
    ("bevplanner", "lidar"): ([0, 0, 0, 1, 1, 1], [0, 0, 0, 1, 0, 1]),
}
L2_MEAN = {"1s": 1.5, "2s": 2.5, "3s": 3.5, "avg": 2.5}  # mean of steps 1..2h of L2_j = j + 1
#: Per protocol and frame: the report's collision and GT collision (1 s, 2 s, 3 s, avg) and L2.
REPORT = {
    ("sparsedrive", "ego"): ((0, 0, 1 / 6, 1 / 18), (0, 1 / 4, 1 / 3, 7 / 36), L2_MEAN),
    ("stp3", "ego"): ((0, 0, 1 / 6, 1 / 18), (0, 0, 1 / 6, 1 / 18), L2_MEAN),
    ("uniad", "ego"): ((0, 0, 0, 0), (0, 1, 1, 2 / 3), {"1s": 2.0, "2s": 4.0, "3s": 6.0, "avg": 4.0}),
    ("bevplanner", "ego"): ((0, 0, 1, 1 / 3), (0, 1, 1, 2 / 3), L2_MEAN),
    ("bevplanner", "lidar"): ((0, 1, 1, 2 / 3), (0, 1, 1, 2 / 3), L2_MEAN),
}
for _p in ("sparsedrive", "stp3", "uniad"):
    REPORT[(_p, "lidar")] = REPORT[(_p, "ego")]


def write_cache(root: Path, clips: list[Clip]) -> Path:
    store = ClipStore(root, create=True)
    store.commit([store.write_clip(c, c.clip_id) for c in clips])
    return root


def plans_at(clip: Clip, times_s: tuple[float, ...], plan: list[list[float]]) -> dict[str, Any]:
    """{"results": {token: {"plan": ...}}} for the keyframes at these times (s from the clip's start)."""
    t = (clip.keyframes.timestamp_ns - clip.keyframes.timestamp_ns[0]) * 1e-9
    toks = [str(clip.keyframes.token[int(np.argmin(np.abs(t - s)))]) for s in times_s]
    return {"results": {tok: {"plan": {"temporal_2hz": plan}} for tok in toks}}


def evaluate(tmp: Path, clip: Clip, protocol: str, frame: str, plan: list[list[float]] | None = None,
             times_s: tuple[float, ...] = SAMPLE_TIMES_S, **opts: Any) -> tuple[dict[str, Any], dict[str, Any]]:
    cache = tmp / f"cache-{clip.clip_id}"
    if not cache.exists():
        write_cache(cache, [clip])
    pred = tmp / f"pred-{clip.clip_id}-{frame}.json"
    chosen = plan if plan is not None else (PRED_LIDAR if frame == "lidar" else PRED_EGO)
    pred.write_text(json.dumps(plans_at(clip, times_s, chosen)))
    return evaluate_open_loop(cache, pred, OpenLoopOptions(metrics=("planning",), protocol=protocol,
                                                           pred_frame=frame, allow_missing=True, **opts))


def first_sample(table: dict[str, Any], name: str) -> list[float]:
    return [float(table[f"{name}_{j + 1}"][0]) for j in range(6)]


def check(report: dict[str, Any], tables: dict[str, Any], protocol: str, frame: str) -> None:
    rows = tables["planning_per_sample"]
    col, gt_col = STEPS[(protocol, frame)]
    assert first_sample(rows, "collision") == col, (protocol, frame)
    assert first_sample(rows, "gt_collision") == gt_col, (protocol, frame)
    np.testing.assert_allclose(first_sample(rows, "l2"), [1, 2, 3, 4, 5, 6], atol=1e-9)
    want_col, want_gt, want_l2 = REPORT[(protocol, frame)]
    p = report["planning"]
    keys = ("1s", "2s", "3s", "avg")
    assert [p["collision"][k] for k in keys] == pytest.approx(want_col, abs=1e-12), (protocol, frame)
    assert [p["gt_collision"][k] for k in keys] == pytest.approx(want_gt, abs=1e-12), (protocol, frame)
    assert [p["L2"][k] for k in keys] == pytest.approx([want_l2[k] for k in keys], abs=1e-9), (protocol, frame)
    # uniad counts every sample; the others only the sample at 0 s (the one at 3 s lacks 4 GT steps).
    assert p["n_samples"] == (2 if protocol == "uniad" else 1)
    if protocol == "uniad":  # the sample at 3 s: past the end from step 2 on, filled, so the GT collides there
        assert [float(rows[f"gt_collision_{j + 1}"][1]) for j in range(6)] == [0, 0, 1, 1, 1, 1]
        assert [float(rows[f"collision_{j + 1}"][1]) for j in range(6)] == ZERO


CLIPS = {
    "2hz": lambda: make_scripted_clip(TRACKS, clip_id="scripted-2hz"),
    "10hz": lambda: make_scripted_clip(TRACKS, keyframe_hz=10.0, clip_id="scripted-10hz"),
    "dropped": lambda: make_scripted_clip(TRACKS, drop_keyframes_s=(2.5,), clip_id="scripted-dropped"),
}


@pytest.mark.parametrize("frame", ["ego", "lidar"])
@pytest.mark.parametrize("protocol", ["sparsedrive", "stp3", "uniad", "bevplanner"])
@pytest.mark.parametrize("variant", list(CLIPS))
def test_hand_worked_scene(tmp_path_factory: pytest.TempPathFactory, variant: str, protocol: str,
                           frame: str) -> None:
    """The same answers at 2 Hz, at 10 Hz (steps at every 5th keyframe, by time) and with the 2.5 s keyframe
    missing (step 4 of the first sample interpolated along the tracks, which are linear: exact)."""
    report, tables = evaluate(tmp_path_factory.mktemp(variant), CLIPS[variant](), protocol, frame)
    check(report, tables, protocol, frame)
    if protocol != "stp3":
        obstacles = report["planning"]["obstacles"]
        # 12 steps: the first sample's 6 and the second's 2 inside the clip, 4 past its end
        assert obstacles["steps_past_end"] == 4
        assert obstacles["steps_interpolated"] == (1 if variant == "dropped" else 0)
        assert obstacles["steps_at_keyframes"] == (7 if variant == "dropped" else 8)


def test_unknown_and_zero_point_counts_are_counted(tmp_path: Path) -> None:
    """sparsedrive keeps A (count unknown: 6 boxes, one per step of the first sample) and drops C (0 points)."""
    report, _ = evaluate(tmp_path, CLIPS["2hz"](), "sparsedrive", "ego")
    ob = report["planning"]["obstacles"]
    # the first sample: A, E, F at each of its 6 steps and C at step 2; the second: no boxes in the clip
    assert (ob["boxes"], ob["unknown_lidar_pts_kept"], ob["zero_lidar_pts_dropped"]) == (18, 6, 1)
    assert any("6 of 18 obstacle boxes have an unknown lidar point count" in n for n in report["notes"])


@pytest.mark.parametrize("frame", ["ego", "lidar"])
def test_sparsedrive_heading_quirk_end_to_end(tmp_path: Path, frame: str) -> None:
    """A plan that stands still at (2, 0) for steps 1 ... 3: step 2's central difference p3 - p1 is zero.

    official: atan2(0, 0) in SparseDrive's lidar frame points the box to the ego's right (yaw -pi/2 here); its
    centre moves 0.5 m right to (2, -0.5) and it spans forward [1.075, 2.925], left [-2.542, 1.542]. G, a 1 x 1
    cone at (2, -2.2) seen only at 1.5 s (step 2; forward [1.5, 2.5], left [-2.7, -1.7]), touches it: collision
    at step 2 only -> 1 s: 0, 2 s: 1/4, 3 s: 1/6. corrected: the heading of step 1 (0) is kept; the box spans
    left [-0.925, 0.925] and misses G: no collision. The GT box at step 2 ([4.458, 8.542]) never meets G. In the
    lidar frame G is 1 m closer (forward [0.5, 1.5]) and still meets the official box ([1.075, 2.925]).
    """
    g = ScriptedTrack("G", "traffic_cone", "movable_object.trafficcone", (2.0, -2.2), (0.0, 0.0), 0.0, 1.0, 1.0,
                      1.5, 1.5, 10)
    clip = make_scripted_clip((g,), clip_id=f"quirk-{frame}")
    plan_fl = [(1.0, 0.0), (2.0, 0.0), (2.0, 0.0), (2.0, 0.0), (3.0, 0.0), (4.0, 0.0)]
    plan = [[0.0 - y, x] for x, y in plan_fl] if frame == "lidar" else [list(p) for p in plan_fl]
    want = {"official": ([0, 0, 1, 0, 0, 0], (0.0, 0.25, 1 / 6)), "corrected": (ZERO, (0.0, 0.0, 0.0))}
    for heading, (steps, horizons) in want.items():
        report, tables = evaluate(tmp_path, clip, "sparsedrive", frame, plan, (0.0,), heading=heading)
        assert first_sample(tables["planning_per_sample"], "collision") == steps, heading
        assert first_sample(tables["planning_per_sample"], "gt_collision") == ZERO
        assert [report["planning"]["collision"][k] for k in ("1s", "2s", "3s")] == pytest.approx(horizons)
        assert report["config"]["heading"] == heading


@pytest.mark.parametrize("protocol", ["sparsedrive", "stp3", "uniad", "bevplanner"])
def test_ros_log_clip(tmp_path: Path, protocol: str) -> None:
    """The 10 Hz scene written as a ROS 2 log and converted back (convert mcap --profile ros2): no lidar
    calibration (ego frame only) and no point counts (-1 everywhere). Every answer is the hand-worked one except
    sparsedrive's, where C's unknown count keeps it: the prediction meets C at step 2 ([2, 3] vs
    [1.458, 5.542]) and the GT does not ([4.458, ...]): reported [0, 0, 1, 0, 1, 0] -> 1 s: 0, 2 s: 1/4, 3 s: 1/3."""
    pytest.importorskip("rosbags")
    from hipad_data.converters.driver import run_conversion
    from hipad_data.converters.mcap import ros
    from hipad_data.converters.mcap.ros_profile import RosProfile
    from hipad_data.testing.ros_logs import write_ros_log

    log = write_ros_log(CLIPS["10hz"](), tmp_path / "log", "ros2", "mcap")
    run_conversion(ros.convert, ros.list_units([log], RosProfile(name="ros2")), tmp_path / "cache",
                   executor="serial")
    store = ClipStore(tmp_path / "cache")
    clip = store.read(store.clip_ids()[0])
    assert clip.ego_from_lidar is None and (clip.agents.num_lidar_pts == -1).all()
    pred = tmp_path / "pred.json"
    pred.write_text(json.dumps(plans_at(clip, SAMPLE_TIMES_S, PRED_EGO)))
    report, tables = evaluate_open_loop(tmp_path / "cache", pred, OpenLoopOptions(
        metrics=("planning",), protocol=protocol, allow_missing=True))
    rows = tables["planning_per_sample"]
    col, gt_col = STEPS[(protocol, "ego")]
    if protocol == "sparsedrive":
        col = [0, 0, 1, 0, 1, 0]
        assert [report["planning"]["collision"][k] for k in ("1s", "2s", "3s")] == pytest.approx([0, 0.25, 1 / 3])
        assert report["planning"]["obstacles"]["unknown_lidar_pts_kept"] == 19  # A, E, F x 6 and C
    assert first_sample(rows, "collision") == col
    assert first_sample(rows, "gt_collision") == gt_col
    np.testing.assert_allclose(first_sample(rows, "l2"), [1, 2, 3, 4, 5, 6], atol=1e-6)


STEP1 = [0, 1, 0, 0, 0, 0]
BAR = {  # (collision, GT collision) per step, module-style hand working in the test's docstring
    ("sparsedrive", "ego"): (ZERO, STEP1), ("sparsedrive", "lidar"): (ZERO, STEP1),
    ("uniad", "ego"): (ZERO, STEP1), ("uniad", "lidar"): (ZERO, STEP1),
    ("bevplanner", "ego"): (STEP1, STEP1), ("bevplanner", "lidar"): (STEP1, ZERO),
}


@pytest.mark.parametrize("frame", ["ego", "lidar"])
@pytest.mark.parametrize("protocol", ["sparsedrive", "uniad", "bevplanner"])
def test_obstacle_orientation_reaches_the_frame(tmp_path: Path, protocol: str, frame: str) -> None:
    """A 10 m x 0.5 m trailer across the road (yaw +pi/2 from the ego's heading, centre (4, 5): forward
    [3.75, 4.25], left [0, 10]; in the lidar frame forward [2.75, 3.25]), seen only at 1 s (step 1). At step 1
    the prediction is at p = 2, the GT at p = 4.
    - sparsedrive: GT box [2.458, 6.542] and prediction box [0.458, 4.542] both meet it (either frame): GT
      collision at step 1, nothing reported.
    - uniad: the trailer fills row round(107.5) = round(108.5) = 108 (lidar: round(105.5) = round(106.5) = 106);
      the GT covers rows 105 ... 112, the prediction 101 ... 108: both meet it, as above.
    - bevplanner: GT [3.444, 7.528], prediction [1.444, 5.528]: both meet it in the ego frame (reported = the
      prediction's collision); in the lidar frame the GT misses it (3.25 < 3.444), the prediction does not.
    Turned the wrong way (world yaw negated: 0.37 rad from the path) it would lie 3.2 ... 6.8 m to the left: no
    collision anywhere."""
    bar = ScriptedTrack("T", "trailer", "vehicle.trailer", (4.0, 5.0), (0.0, 0.0), HALF_PI, 10.0, 0.5, 1.0, 1.0, 20)
    clip = make_scripted_clip((bar,), clip_id=f"bar-{protocol}-{frame}")
    _, tables = evaluate(tmp_path, clip, protocol, frame, times_s=(0.0,))
    col, gt_col = BAR[(protocol, frame)]
    assert first_sample(tables["planning_per_sample"], "collision") == col
    assert first_sample(tables["planning_per_sample"], "gt_collision") == gt_col


def test_interpolated_obstacles() -> None:
    """Keyframes at 0, 1, 1.5, 2 ... s (the one at 0.5 s dropped): step 0 of the sample at 0 s (0.5 s) has no
    keyframe within the tolerance. P, seen at 0 s (centre (10, 0), yaw 3.0, 5 points) and 1 s ((12, 2), yaw -3.0,
    count unknown), is interpolated halfway: centre (11, 1), yaw 3.0 + 0.5 x wrap(-6.0) = 3.0 + 0.5 x 0.2832 = pi
    (the short way round, not 0), count unknown (-1). Q (seen at 0 s and 2 s: 2 s apart, over the 1 s gap) and R
    (seen only after) are left out. Step 1 (1 s) is the keyframe at 1 s: P and R."""
    from hipad_data._arrays import strings
    from hipad_data.clip import Agents
    from hipad_data.geometry import quat_from_yaw
    from hipad_data.metrics.planning.obstacles import FROM_KEYFRAME, INTERPOLATED, future_obstacles

    base = make_scripted_clip((), drop_keyframes_s=(0.5,))
    frame = np.array([0, 0, 1, 1, 3], np.int32)
    track = ["P", "Q", "P", "R", "Q"]
    center = np.array([[10.0, 0, 0], [0, 0, 0], [12, 2, 0], [5, 5, 0], [0, 0, 0]])
    yaw = np.array([3.0, 0.0, -3.0, 0.0, 0.0])
    pts = np.array([5, 3, -1, 4, 3], np.int32)
    agents = Agents(frame, strings(track), strings([f"a{i}" for i in range(5)]), strings(["car"] * 5),
                    strings(["vehicle.car"] * 5), center, np.tile([4.0, 2.0, 1.5], (5, 1)), yaw, quat_from_yaw(yaw),
                    np.zeros((5, 2)), pts, np.full(5, -1, np.int32), strings([""] * 5), strings([""] * 5))
    clip = type(base)(**{f: getattr(base, f) for f in base.__dataclass_fields__ if f != "agents"}, agents=agents)
    ob = future_obstacles([clip], np.array([0]), np.array([0]), 6)
    assert ob.step_source[0, :2].tolist() == [INTERPOLATED, FROM_KEYFRAME]
    at0 = ob.step == 0
    np.testing.assert_allclose(ob.center_m[at0], [[11.0, 1.0, 0.0]], atol=1e-12)
    np.testing.assert_allclose(np.cos(ob.yaw_rad[at0]), [-1.0], atol=1e-12)
    np.testing.assert_allclose(np.sin(ob.yaw_rad[at0]), [0.0], atol=1e-12)
    assert ob.num_lidar_pts[at0].tolist() == [-1] and (ob.length_m[at0], ob.width_m[at0]) == ([4.0], [2.0])
    np.testing.assert_array_equal(ob.center_m[ob.step == 1], center[[2, 3]])
