"""The reference HiP-AD model as a ``hipad-sim run`` planner (issue 17 item 4, ``hipad_data.model_planner``).

(a) at the logged pose of a keyframe the adapter feeds the model what the training loader's ``build_sample`` gives
    for that keyframe: with the logged images (``--cameras log``) exactly; with re-rendered cameras the same
    ``image_from_ego`` (1e-6) and the images within the re-render's JPEG noise; the command equals the keyframe's
    GT command (left on the turn) and the timestamp the keyframe's;
(b) hand-made decoded plans -> the expected ``PlannerOutput`` (``spatial_2m`` path, ``style_5hz`` speed points; the
    paper's style check; ``temporal_2hz`` resampled for a config without styles);
(c) the command rule on hand-made routes (left / right / straight, the 2 m threshold, the simulated pose's frame,
    the log's end) and the progress time (a stop in the log);
(d) ``hipad-sim run --planner hipad --checkpoint ... --cameras render`` writes records ``hipad-eval closed-loop``
    reads; ``--cameras log`` stops at the pose gate;
(e) bad input: one line, exit 2, no results folder;
and ``--max-ticks`` / ``--speed-limit-kmh`` of ``hipad-sim run``.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from loader_fixtures import synthetic_nuscenes
from typer.testing import CliRunner

from hipad_data.cache import ClipStore
from hipad_data.clip import Clip
from hipad_data.errors import HipadInputError
from hipad_data.geometry import matrix_from_pose, yaw_from_quat
from hipad_data.sim.planners import Observation

torch = pytest.importorskip("torch")
pytest.importorskip("safetensors")
cv2 = pytest.importorskip("cv2")

#: normalised-image units per grey level (HiP-AD's std is 57.1 .. 58.4)
GREY = 1.0 / 57.12


@pytest.fixture(scope="module", autouse=True)
def one_torch_thread() -> Any:
    """One intra-op thread while this module runs: on a shared 2-core machine two threads ran the tiny network
    about 10x slower than one."""
    old = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(old)


@pytest.fixture(scope="module")
def synth(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    from hipad_data.model.checkpoint import save_checkpoint
    from hipad_data.model.config import TINY
    from hipad_data.model.hipad import HipAD

    root = tmp_path_factory.mktemp("simmodel")
    specs, store = synthetic_nuscenes(root, n_scenes=2, samples=10, seed=3, tracks=6)
    clips = {store.read(c).provenance.scene_name: store.read(c) for c in store.clip_ids()}
    torch.manual_seed(0)
    ckpt = root / "tiny.safetensors"
    save_checkpoint(HipAD(TINY), ckpt)
    return {"root": root, "data": root / "data", "cache": root / "cache", "specs": {s.name: s for s in specs},
            "clips": clips, "kinds": {s.name: s.kind for s in specs}, "ckpt": ckpt}


def _clip(synth: dict[str, Any], kind: str) -> Clip:
    return synth["clips"][next(n for n, k in synth["kinds"].items() if k == kind)]


def _t(clip: Clip, k: int) -> float:
    return (int(clip.keyframes.timestamp_ns[k]) - int(clip.ego.timestamp_ns[0])) * 1e-9


def _obs_at_keyframe(clip: Clip, k: int, cameras: Any = None) -> Observation:
    kf = clip.keyframes
    yaw = float(yaw_from_quat(kf.ego_rotation_wxyz[k:k + 1])[0])
    z2 = np.zeros((1, 2))
    return Observation(_t(clip, k), kf.ego_translation_m[k, :2].copy(), yaw, 0.0, z2, np.zeros((0, 5)),
                       np.zeros(1), z2, np.zeros(1), k, cameras)


# (a) ------------------------------------------------------------------------------------------------------------

def test_inputs_at_the_logged_pose_equal_the_loader(synth: dict[str, Any]) -> None:
    from hipad_data.loader.projection import camera_from_keyframe_ego, image_from_ego
    from hipad_data.loader.sample import build_sample
    from hipad_data.model.inputs import model_loader_config
    from hipad_data.model_planner import HipadModelPlanner
    from hipad_data.sim.cameras import CameraFrame
    from hipad_data.testing.nuscenes.render import CameraShot, render_shot
    from hipad_data.testing.nuscenes.sim_render import renderer_for_clip

    clip = _clip(synth, "left_turn")
    planner = HipadModelPlanner(str(synth["ckpt"]), image_root=str(synth["data"]))
    planner.reset()
    planner.prepare(clip)
    cfg = model_loader_config(planner.model.cfg, (1600, 900), image_root=str(synth["data"]))
    words = []
    for k in range(clip.n_frames):  # --cameras log: the loader's own arrays
        got = planner.model_inputs(_obs_at_keyframe(clip, k))
        want = build_sample(clip, k, None, cfg)
        np.testing.assert_array_equal(got["images"], want["images"])
        assert got["images"].shape == (6, 3, 64, 128) and got["images"].dtype == np.float32
        np.testing.assert_allclose(got["image_from_ego"], want["image_from_ego"], atol=1e-6)
        np.testing.assert_array_equal(got["command"], want["command"])
        assert got["timestamp_ns"] == int(want["timestamp_ns"])
        words.append(got["command_name"])
    assert "left" in words and "straight" in words  # the turn is seen, so the command check means something
    # re-rendered cameras at the logged poses of the images (as the loader's chain defines them)
    r = renderer_for_clip(clip)
    rig = clip.cameras
    spec = synth["specs"][clip.provenance.scene_name]
    for k in (2, 6):
        poses = matrix_from_pose(rig.image_ego_translation_m[k], rig.image_ego_rotation_wxyz[k])
        cam_from_ego = camera_from_keyframe_ego(clip, k)
        world_from_ego = matrix_from_pose(clip.keyframes.ego_translation_m[k], clip.keyframes.ego_rotation_wxyz[k])
        frame = CameraFrame(r.names, r.render(_t(clip, k), poses), image_from_ego(r.intrinsics, cam_from_ego),
                            cam_from_ego, r.intrinsics, r.ego_from_camera, _t(clip, k), world_from_ego)
        got = planner.model_inputs(_obs_at_keyframe(clip, k, frame))
        want = build_sample(clip, k, None, cfg)
        np.testing.assert_allclose(got["image_from_ego"], want["image_from_ego"], atol=1e-6)
        np.testing.assert_array_equal(got["command"], want["command"])
        mad = np.abs(got["images"] - want["images"]).mean(axis=(1, 2, 3))
        # the floor: the generator's raw (pre-JPEG) images of these shots through the same adapter
        raw = np.stack([render_shot(spec, CameraShot(Path("x.jpg"), int(rig.image_timestamp_ns[k, c]) // 1000, k,
                                                     rig.ego_from_camera[c], rig.intrinsics[c]))[..., ::-1]
                        for c in range(len(r.names))])
        floor_in = planner.model_inputs(_obs_at_keyframe(clip, k, dataclasses.replace(frame, images=raw)))
        floor = np.abs(floor_in["images"] - want["images"]).mean(axis=(1, 2, 3))
        # at the tiny model's 128 x 64 the loader's reduced JPEG decode (1/8 scale) against a resize of the full
        # image is most of the floor: 1 - 4.3 grey levels here
        assert (floor < 6.0 * GREY).all() and (mad <= floor + 0.05 * GREY).all(), (mad / GREY, floor / GREY)
    # held images (a lower camera rate): the same array seen from a later pose is not resized again, and its
    # image_from_ego follows the frame's camera_from_ego
    later = np.linalg.inv(frame.ego_from_camera) @ np.linalg.inv(matrix_from_pose(
        np.array([1.0, 0.2, 0.0]), np.array([np.cos(0.05), 0.0, 0.0, np.sin(0.05)])))
    held = dataclasses.replace(frame, camera_from_ego=later, image_from_ego=image_from_ego(r.intrinsics, later))
    first = planner.model_inputs(_obs_at_keyframe(clip, 6, frame))
    got_held = planner.model_inputs(_obs_at_keyframe(clip, 6, held))
    assert got_held["images"] is first["images"]  # held: not resized again
    from hipad_data.sim.camera_inputs import network_inputs

    want_held = network_inputs(held, cfg)
    np.testing.assert_allclose(got_held["image_from_ego"], want_held["image_from_ego"], atol=1e-9)
    np.testing.assert_array_equal(got_held["images"], want_held["images"])
    # a pose 1 m to the left: the logged keyframe's images, their image_from_ego re-expressed in the new frame
    obs = _obs_at_keyframe(clip, 4)
    c, s = np.cos(obs.ego_yaw), np.sin(obs.ego_yaw)
    moved = dataclasses.replace(obs, ego_xy=obs.ego_xy + np.array([-s, c]))
    got = planner.model_inputs(moved)
    want = build_sample(clip, 4, None, cfg)
    np.testing.assert_allclose(got["image_from_ego"] @ [0.0, -1.0, 0.0, 1.0], want["image_from_ego"] @
                               [0.0, 0.0, 0.0, 1.0], atol=1e-6)


def test_bench2drive_command_and_target_equal_the_loader(synth: dict[str, Any], tmp_path: Path) -> None:
    """A 6-command, target-point model (``tiny-b2d``) on a clip carrying Bench2Drive's ``command_near`` and
    ``target_near_xy`` extras: at each keyframe's logged pose the loader's one-hot (a negative or 0 command is
    LANEFOLLOW) and ego-frame target; 1 m to the left the target moves 1 m to the right."""
    from hipad_data.loader.sample import build_sample
    from hipad_data.model.inputs import model_loader_config
    from hipad_data.model_planner import HipadModelPlanner

    clip = _clip(synth, "left_turn")
    k_n = clip.n_frames
    commands = np.array([1, 2, 3, 4, 5, 6, -1, 0, 2, 1][:k_n], np.int64)
    targets = clip.keyframes.ego_translation_m[:, :2] + np.array([30.0, -7.0])
    kf = dataclasses.replace(clip.keyframes, extra={**clip.keyframes.extra, "command_near": commands,
                                                    "target_near_xy": targets})
    clip = dataclasses.replace(clip, keyframes=kf)
    ckpt = _save_variant(tmp_path / "b2d.safetensors", base="tiny-b2d")
    planner = HipadModelPlanner(str(ckpt), image_root=str(synth["data"]))
    planner.reset()
    planner.prepare(clip)
    cfg = model_loader_config(planner.model.cfg, (1600, 900), image_root=str(synth["data"]))
    for k in range(k_n):
        got = planner.model_inputs(_obs_at_keyframe(clip, k))
        want = build_sample(clip, k, None, cfg)
        np.testing.assert_array_equal(got["command"], want["command"])
        np.testing.assert_allclose(got["target_point"], want["target_point"], atol=1e-5)
    assert int(np.argmax(got["command"])) == 0 and int(np.argmax(
        planner.model_inputs(_obs_at_keyframe(clip, 6))["command"])) == 3
    obs = _obs_at_keyframe(clip, 2)
    left = np.array([-np.sin(obs.ego_yaw), np.cos(obs.ego_yaw)])
    moved = planner.model_inputs(dataclasses.replace(obs, ego_xy=obs.ego_xy + left))
    np.testing.assert_allclose(moved["target_point"], planner.model_inputs(obs)["target_point"] - [0.0, 1.0],
                               atol=1e-5)
    assert planner.plan(obs).path_points.shape == (6, 2)


# (b) ------------------------------------------------------------------------------------------------------------

class _FakeRoundRobin:
    """Returns fixed plans, as ``RoundRobinPlanner.plan`` does (``last.style_bins`` too)."""

    def __init__(self, plans: dict[str, np.ndarray], style_bin: int) -> None:
        self.plans = plans
        self.last = type("Last", (), {"style_bins": {"style_5hz": style_bin}})()
        self.seen: list[dict[str, Any]] = []

    def plan(self, observation: dict[str, Any]) -> dict[str, np.ndarray]:
        self.seen.append(observation)
        return self.plans


def test_plan_conversion_on_hand_made_model_output(synth: dict[str, Any]) -> None:
    from hipad_data.model_planner import HipadModelPlanner
    from hipad_data.model_planner.plan_output import planner_output

    k = np.arange(1.0, 7.0)
    spatial = np.stack([2.0 * k, 0.1 * k**2], -1)  # 2 m steps bending left
    style = np.stack([0.4 * k, np.zeros(6)], -1)  # 2 m/s: the "low speed" bin [0.4, 3)
    temporal_5hz = np.stack([1.0 * k, np.zeros(6)], -1)  # 5 m/s
    plans = {"spatial_2m": spatial, "style_5hz": style, "temporal_5hz": temporal_5hz,
             "temporal_2hz": np.stack([5.0 * k, np.zeros(6)], -1)}
    clip = _clip(synth, "straight")
    planner = HipadModelPlanner(str(synth["ckpt"]), image_root=str(synth["data"]))
    planner.reset()
    planner.prepare(clip)
    fake = _FakeRoundRobin(plans, style_bin=1)
    planner.round_robin = fake  # type: ignore[assignment]
    out = planner.plan(_obs_at_keyframe(clip, 3))
    np.testing.assert_array_equal(out.path_points, spatial)
    np.testing.assert_array_equal(out.speed_points, style)
    assert {"images", "image_from_ego", "command", "timestamp_ns", "world_from_ego"} <= set(fake.seen[0])
    # the paper's rule: the style plan when its speed lies in the chosen bin, else the 5 Hz temporal plan
    np.testing.assert_array_equal(planner_output(plans, 1, "paper").speed_points, style)
    np.testing.assert_array_equal(planner_output(plans, 2, "paper").speed_points, temporal_5hz)
    np.testing.assert_array_equal(planner_output(plans, 2, "official").speed_points, style)
    # every bin collided: the zeroed style plan is kept (the controller brakes)
    np.testing.assert_array_equal(planner_output({**plans, "style_5hz": 0 * style}, -1, "paper").speed_points,
                                  0 * style)
    # paper-nuscenes (temporal 2 Hz + spatial 2 m only): 10 m/s at 0.5 s steps -> 2 m per 0.2 s
    two = planner_output({"spatial_2m": spatial, "temporal_2hz": plans["temporal_2hz"]})
    np.testing.assert_allclose(two.speed_points, np.stack([2.0 * k, np.zeros(6)], -1), atol=1e-12)
    with pytest.raises(ValueError, match="spatial_2m"):
        planner_output({"style_5hz": style})


def test_decoded_plans_hold_what_the_conversion_expects(synth: dict[str, Any]) -> None:
    """The real model's decode gives (6, 2) ``spatial_2m`` and ``style_5hz`` for the tiny config, and the planner
    passes them through unchanged."""
    from hipad_data.model_planner import HipadModelPlanner

    clip = _clip(synth, "straight")
    planner = HipadModelPlanner(str(synth["ckpt"]), image_root=str(synth["data"]))
    planner.reset()
    planner.prepare(clip)
    out = planner.plan(_obs_at_keyframe(clip, 0))
    plans = planner.round_robin.last.plans  # type: ignore[union-attr]
    assert plans["spatial_2m"].shape == (6, 2) and plans["style_5hz"].shape == (6, 2)
    np.testing.assert_array_equal(out.path_points, plans["spatial_2m"])
    np.testing.assert_array_equal(out.speed_points, plans["style_5hz"])
    assert planner.round_robin.tick == 1


# (c) ------------------------------------------------------------------------------------------------------------

def _arc_log(curvature: float, v: float = 10.0, duration_s: float = 8.0, hz: float = 10.0) -> tuple[Any, Any]:
    """(t_ns (T,), xyz (T, 3)) of a constant-speed arc from the origin heading +x (curvature > 0: left)."""
    t = np.arange(round(duration_s * hz) + 1) / hz
    s = v * t
    if curvature == 0:
        xy = np.stack([s, np.zeros_like(s)], -1)
    else:
        xy = np.stack([np.sin(curvature * s) / curvature, (1 - np.cos(curvature * s)) / curvature], -1)
    return np.round(t * 1e9).astype(np.int64), np.concatenate([xy, np.zeros((len(t), 1))], 1)


def _ego_from_world(x: float, y: float, yaw: float) -> np.ndarray:
    from hipad_data.sim.cameras import pose_matrix

    return np.linalg.inv(pose_matrix(x, y, 0.0, yaw))


@pytest.mark.parametrize(("curvature", "want"), [(0.0, "straight"), (0.01, "left"), (-0.01, "right"),
                                                 (0.001, "straight")], ids=["straight", "left", "right", "gentle"])
def test_command_on_hand_made_routes(curvature: float, want: str) -> None:
    from hipad_data.model_planner import nuscenes_command

    t, xyz = _arc_log(curvature)
    # 3 s at 10 m/s along the arc: lateral (1 - cos(0.3)) / 0.01 = 4.47 m; the gentle one 0.45 m
    assert nuscenes_command(t, xyz, 0, _ego_from_world(0.0, 0.0, 0.0)) == want


def test_command_threshold_frame_and_log_end() -> None:
    from hipad_data.model_planner import command_one_hot, nuscenes_command

    t, xyz = _arc_log(0.0)
    # straight log; the simulated ego 2.1 m right of it sees the logged point 30 m ahead 2.1 m to its left
    assert nuscenes_command(t, xyz, 0, _ego_from_world(0.0, -2.1, 0.0)) == "left"
    assert nuscenes_command(t, xyz, 0, _ego_from_world(0.0, -1.9, 0.0)) == "straight"
    # heading 10 deg left of the log: the point 30 m ahead lies 30 sin(10 deg) = 5.2 m to the right
    assert nuscenes_command(t, xyz, 0, _ego_from_world(0.0, 0.0, np.radians(10))) == "right"
    # 1.2 s before the log's end the last valid point is 1 s ahead (10 m): 10 sin(10 deg) = 1.7 m -> straight
    origin = int(t[-1] - 1_200_000_000)
    x0 = float(np.interp(origin, t, xyz[:, 0]))
    assert nuscenes_command(t, xyz, origin, _ego_from_world(x0, 0.0, np.radians(10))) == "straight"
    assert nuscenes_command(t, xyz, origin, _ego_from_world(x0, 0.0, np.radians(20))) == "right"
    # the loader's one-hot orders
    np.testing.assert_array_equal(command_one_hot(3, "right", -1), [0, 1, 0])
    np.testing.assert_array_equal(command_one_hot(6, "", 2), [0, 1, 0, 0, 0, 0])
    np.testing.assert_array_equal(command_one_hot(6, "", -1), [0, 0, 0, 1, 0, 0])


def test_progress_time_projects_and_breaks_ties_by_time() -> None:
    from hipad_data.model_planner import progress_time_ns

    t = np.arange(0, 11) * 1_000_000_000  # 1 Hz
    x = np.array([0, 5, 10, 10, 10, 10, 10, 15, 20, 25, 30], float)  # stopped at x = 10 from 2 s to 6 s
    xy = np.stack([x, np.zeros_like(x)], -1)
    assert progress_time_ns(t, xy, np.array([7.5, 1.0]), 0) == 1_500_000_000  # projection, 1 m off the path
    assert progress_time_ns(t, xy, np.array([10.0, 0.0]), 3_200_000_000) == 3_200_000_000  # inside the stop
    assert progress_time_ns(t, xy, np.array([10.0, 0.0]), 9_000_000_000) == 6_000_000_000  # the stop's latest
    assert progress_time_ns(t, xy, np.array([10.0, 0.0]), 0) == 2_000_000_000  # ... or its earliest
    assert progress_time_ns(t, xy, np.array([40.0, 0.0]), 0) == 10_000_000_000  # past the end: the end


# (d) ------------------------------------------------------------------------------------------------------------

def test_cli_run_with_the_model_writes_scoreable_records(synth: dict[str, Any], tmp_path: Path) -> None:
    from hipad_data.cli.eval_app import app as eval_app
    from hipad_data.cli.sim_app import app as sim_app

    clip = _clip(synth, "left_turn")
    out = tmp_path / "res"
    args = ["run", "--cache", str(synth["cache"]), "--out", str(out), "--clips", clip.clip_id, "--planner", "hipad",
            "--checkpoint", str(synth["ckpt"])]
    r = CliRunner().invoke(sim_app, [*args, "--cameras", "render", "--camera-hz", "2", "--max-ticks", "12"])
    assert r.exit_code == 0, r.output
    doc = json.loads((out / "results.json").read_text())
    rec = doc["_checkpoint"]["records"][0]
    assert rec["status"] == "Failed - TickRuntime"  # 12 ticks, then the tick limit; no pose gate with render
    assert rec["meta"]["duration_game"] == pytest.approx(0.6, abs=1e-9)
    assert rec["route_id"] == json.loads(next((out / "routes").iterdir()).read_text())["_checkpoint"]["records"][0][
        "route_id"]
    assert 0.0 <= rec["scores"]["score_route"] < 100.0 and rec["scores"]["score_penalty"] <= 1.0
    info = json.loads((out / "metric" / rec["save_name"] / "metric_info.json").read_text())
    assert len(info) >= 12
    report = tmp_path / "report.json"
    r = CliRunner().invoke(eval_app, ["closed-loop", str(out / "results.json"), "--metric-dir", str(out / "metric"),
                                      "--denominator", "1", "--out", str(report)])
    assert r.exit_code == 0, r.output
    cl = json.loads(report.read_text())["closed_loop"]
    assert cl["driving_score"] == pytest.approx(rec["scores"]["score_composed"]) and cl["success_rate"] == 0.0
    # --cameras log: the logged keyframes' images, so the pose gate may stop the run; the images are read from
    # --image-root
    r = CliRunner().invoke(sim_app, [*args, "--cameras", "log", "--image-root", str(synth["data"]),
                                     "--max-ticks", "6"])
    assert r.exit_code == 0, r.output
    rec = json.loads((out / "results.json").read_text())["_checkpoint"]["records"][0]
    assert rec["status"] in ("Failed - TickRuntime",) or rec["status"].startswith("Failed - Pose gate")


# (e) ------------------------------------------------------------------------------------------------------------

def _bad_run(synth: dict[str, Any], tmp_path: Path, *extra: str, cache: Path | None = None,
             cameras: str = "render") -> str:
    from hipad_data.cli.sim_app import app as sim_app

    out = tmp_path / "res"
    r = CliRunner().invoke(sim_app, ["run", "--cache", str(cache or synth["cache"]), "--out", str(out),
                                     "--cameras", cameras, "--max-ticks", "3", *extra])
    assert r.exit_code == 2, r.output
    lines = [x for x in r.output.strip().splitlines() if x.startswith("error")]
    assert len(lines) == 1, r.output
    assert not out.exists() and not [p for p in tmp_path.iterdir() if p.name.startswith(".res")]
    return lines[0]


def _save_variant(path: Path, base: str = "tiny", **changes: Any) -> Path:
    from hipad_data.model.checkpoint import save_checkpoint
    from hipad_data.model.config import get_config
    from hipad_data.model.hipad import HipAD

    save_checkpoint(HipAD(dataclasses.replace(get_config(base), **changes)), path)
    return path


def test_bad_checkpoints_and_options(synth: dict[str, Any], tmp_path: Path) -> None:
    line = _bad_run(synth, tmp_path, "--planner", "hipad")
    assert "--checkpoint" in line and "needs" in line
    line = _bad_run(synth, tmp_path, "--planner", "expert", "--checkpoint", str(synth["ckpt"]))
    assert "--checkpoint" in line and "only --planner hipad" in line
    line = _bad_run(synth, tmp_path, "--planner", "hipad", "--checkpoint", str(tmp_path / "nope.safetensors"))
    assert "nope.safetensors" in line and "not found" in line
    pth = tmp_path / "model.pth"
    pth.write_bytes(b"\x80\x04not really")
    line = _bad_run(synth, tmp_path, "--planner", "hipad", "--checkpoint", str(pth))
    assert "model.pth" in line and "pickle" in line
    fake = tmp_path / "fake.safetensors"
    fake.write_text("not a tensor file")
    (tmp_path / "fake.json").write_text((synth["ckpt"].with_suffix(".json")).read_text())
    line = _bad_run(synth, tmp_path, "--planner", "hipad", "--checkpoint", str(fake))
    assert "fake.safetensors" in line and "safetensors" in line
    for opt, value in (("--max-ticks", "0"), ("--speed-limit-kmh", "-5"), ("--speed-limit-kmh", "nan")):
        line = _bad_run(synth, tmp_path, "--planner", "expert", opt, value)
        assert opt in line


def test_rig_mismatches(synth: dict[str, Any], tmp_path: Path) -> None:
    from hipad_data.model_planner import HipadModelPlanner
    from hipad_data.testing.sim_clips import make_sim_clip

    clip = _clip(synth, "straight")
    five = _save_variant(tmp_path / "five.safetensors", num_cams=5)
    line = _bad_run(synth, tmp_path, "--planner", "hipad", "--checkpoint", str(five), "--clips", clip.clip_id)
    assert clip.clip_id in line and "reads 5 cameras" in line and "has 6" in line
    tall = _save_variant(tmp_path / "tall.safetensors", image_hw=(128, 128))
    line = _bad_run(synth, tmp_path, "--planner", "hipad", "--checkpoint", str(tall), "--clips", clip.clip_id)
    assert clip.clip_id in line and "1600 x 900" in line and "72 rows, fewer than 128" in line
    # a clip without cameras (a BEV-only route clip)
    cache = tmp_path / "bev"
    store = ClipStore(cache, create=True)
    store.commit([store.write_clip(make_sim_clip("straight", duration_s=3.0))])
    line = _bad_run(synth, tmp_path, "--planner", "hipad", "--checkpoint", str(synth["ckpt"]), cache=cache,
                    cameras="log")
    assert "SimClip0_straight" in line and "has 0" in line
    # plan() before prepare() is a clear error, not a crash inside
    p = HipadModelPlanner(str(synth["ckpt"]))
    with pytest.raises(HipadInputError, match="prepare"):
        p.plan(_obs_at_keyframe(clip, 0))


# --max-ticks / --speed-limit-kmh ----------------------------------------------------------------------------------

def test_max_ticks_and_speed_limit_options(tmp_path: Path) -> None:
    """A 310-s straight route with the expert: --max-ticks 20 stops it after 1 s; --max-ticks 7000 lets it run to
    the log's end; with --speed-limit-kmh 1e6 the route timeout (300 s + metres / (10 % of the limit)) fires just
    after 300 s instead (at CARLA's default 30 km/h it grows 1.2 s per metre and never does)."""
    from hipad_data.cli.sim_app import app as sim_app
    from hipad_data.testing.sim_clips import make_sim_clip

    cache = tmp_path / "cache"
    store = ClipStore(cache, create=True)
    store.commit([store.write_clip(make_sim_clip("straight", duration_s=310.0))])
    out = tmp_path / "res"

    def run(*extra: str) -> dict[str, Any]:
        r = CliRunner().invoke(sim_app, ["run", "--cache", str(cache), "--out", str(out), "--planner", "expert",
                                         *extra])
        assert r.exit_code == 0, r.output
        rec: dict[str, Any] = json.loads((out / "results.json").read_text())["_checkpoint"]["records"][0]
        return rec

    rec = run("--max-ticks", "20")
    assert rec["status"] == "Failed - TickRuntime" and rec["meta"]["duration_game"] == pytest.approx(1.0)
    rec = run("--max-ticks", "7000")
    assert rec["status"] != "Failed - Agent timed out" and rec["meta"]["duration_game"] > 300.5
    rec = run("--max-ticks", "7000", "--speed-limit-kmh", "1e6")
    assert rec["status"] == "Failed - Agent timed out"
    assert rec["meta"]["duration_game"] == pytest.approx(300.05, abs=0.06)
    assert rec["infractions"]["route_timeout"] == ["Route timeout."]
