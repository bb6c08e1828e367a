"""Camera-based planners in the closed loop (issue 17 item 5): the six synthetic cameras re-drawn from the cache at
the simulated pose.

(a) at the logged pose of a keyframe the re-render reproduces the generator's JPEG of every camera: its mean
    absolute difference to the JPEG is at most the JPEG's own coding noise (the generator's raw render against its
    JPEG, quality 88: 0.3-0.6 grey levels here) plus 0.05, and the box corner pixels match the generator's
    ``synth_render_truth.json`` to the quarter-pixel grid they are drawn on;
(b) 1 m to the left of the logged pose, each box is drawn where ``image_from_ego`` (the loader's definition) at
    the simulated pose puts it, and not where it was;
(c) a camera-based planner runs through ``hipad-sim run --cameras render`` past the 2 m gate without the pose-gate
    failure that ``--cameras log`` gives it;
(d) ``--cameras render`` on a clip the renderer cannot draw is one error line, exit 2, no results folder.
"""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from loader_fixtures import synthetic_nuscenes
from render_checks import check_boxes_drawn_where_projected
from typer.testing import CliRunner

from hipad_data.cache import ClipStore
from hipad_data.clip import Clip
from hipad_data.errors import HipadInputError
from hipad_data.geometry import matrix_from_pose
from hipad_data.loader.projection import image_from_ego
from hipad_data.sim.cameras import CameraFeed, TickActors
from hipad_data.sim.log_replay import SimConfig, run_route
from hipad_data.testing.camera_planner import CameraConstantVelocity

cv2 = pytest.importorskip("cv2")

#: mean |difference| allowed above the JPEG's own coding noise (grey levels, 0..255): the re-render differs from
#: the generator's raw render only where the cache's 1-m centre line meets a piece boundary of the path
#: (measured <= 0.02); a box or the road 0.2 m off moves the mean by several tenths.
EXTRA_MAD = 0.05


@pytest.fixture(scope="module")
def synth(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    root = tmp_path_factory.mktemp("simcam")
    specs, store = synthetic_nuscenes(root, n_scenes=2, samples=10, seed=3, tracks=12)
    clips = {store.read(c).provenance.scene_name: store.read(c) for c in store.clip_ids()}
    return {"root": root, "data": root / "data", "cache": root / "cache", "specs": {s.name: s for s in specs},
            "clips": clips, "kinds": {s.name: s.kind for s in specs}}


def _clip(synth: dict[str, Any], kind: str) -> Clip:
    name = next(n for n, k in synth["kinds"].items() if k == kind)
    return synth["clips"][name]


def _t(clip: Clip, k: int) -> float:
    return (int(clip.keyframes.timestamp_ns[k]) - int(clip.ego.timestamp_ns[0])) * 1e-9


@pytest.mark.parametrize("kind", ["straight", "left_turn"])
def test_render_at_logged_pose_reproduces_generator_jpegs(synth: dict[str, Any], kind: str) -> None:
    from hipad_data.testing.nuscenes.render import CameraShot, render_shot
    from hipad_data.testing.nuscenes.sim_render import renderer_for_clip

    clip = _clip(synth, kind)
    spec = synth["specs"][clip.provenance.scene_name]
    truth = json.loads((synth["data"] / "synth_render_truth.json").read_text())
    r = renderer_for_clip(clip)
    rig = clip.cameras
    n_boxes = 0
    for k in (0, 5, 9):
        poses = matrix_from_pose(rig.image_ego_translation_m[k], rig.image_ego_rotation_wxyz[k])  # (C, 4, 4)
        images = r.render(_t(clip, k), poses)
        corners = r.box_corner_pixels(_t(clip, k), poses)
        for c, name in enumerate(r.names):
            jpeg = cv2.imread(str(synth["data"] / rig.image_path[k, c]))[..., ::-1].astype(np.int16)
            # the JPEG's own coding noise: the generator's raw image of this very shot against its JPEG
            shot = CameraShot(Path("x.jpg"), int(rig.image_timestamp_ns[k, c]) // 1000, k, rig.ego_from_camera[c],
                              rig.intrinsics[c])
            noise = float(np.abs(render_shot(spec, shot)[..., ::-1].astype(np.int16) - jpeg).mean())
            mad = float(np.abs(images[c].astype(np.int16) - jpeg).mean())
            assert 0.2 < noise < 1.0 and mad <= noise + EXTRA_MAD, (k, name, mad, noise)
            want = sorted(truth[str(rig.image_path[k, c])])
            got = sorted(p.tolist() for p in corners[c])
            assert len(got) == len(want), (k, name)
            for g, w in zip(got, want, strict=True):
                np.testing.assert_allclose(g, w, atol=0.25)
            n_boxes += len(want)
    assert n_boxes >= 5  # the corner check saw boxes


def _box_corners_world(clip: Clip, k: int) -> list[tuple[str, np.ndarray]]:
    """(category, (8, 3) corners) of every box of keyframe k, written out here (x = length, y = width axes)."""
    ag = clip.agents
    out = []
    for i in np.flatnonzero(ag.frame_index == k):
        (x, y, z), (length, width, height), yaw = ag.center_m[i], ag.size_m[i], float(ag.yaw_rad[i])
        sx, sy, sz = np.meshgrid([-0.5, 0.5], [-0.5, 0.5], [-0.5, 0.5], indexing="ij")
        local = np.stack([sx.ravel() * length, sy.ravel() * width, sz.ravel() * height], -1)
        rot = np.array([[np.cos(yaw), -np.sin(yaw), 0.0], [np.sin(yaw), np.cos(yaw), 0.0], [0.0, 0.0, 1.0]])
        out.append((str(ag.source_category[i]), local @ rot.T + [x, y, z]))
    return out


def test_shifted_pose_moves_the_boxes_as_the_projection_predicts(synth: dict[str, Any]) -> None:
    from hipad_data.testing.nuscenes.render import box_color
    from hipad_data.testing.nuscenes.sim_render import renderer_for_clip

    checked = 0
    for kind in ("straight", "left_turn"):
        clip = _clip(synth, kind)
        r = renderer_for_clip(clip)
        for k in (2, 6):
            logged = matrix_from_pose(clip.keyframes.ego_translation_m[k], clip.keyframes.ego_rotation_wxyz[k])
            shifted = logged @ matrix_from_pose(np.array([0.0, 1.0, 0.0]), np.array([1.0, 0.0, 0.0, 0.0]))
            feed = CameraFeed(r)
            frame = feed.frame(_t(clip, k), shifted, None)
            # the loader's image_from_ego for images taken at the current pose (no time offset)
            want_ife = image_from_ego(r.intrinsics, np.linalg.inv(r.ego_from_camera))
            np.testing.assert_allclose(frame.image_from_ego, want_ife, atol=1e-9)
            boxes = _box_corners_world(clip, k)
            for c in range(len(r.names)):
                checked += check_boxes_drawn_where_projected(frame.images[c], frame.image_from_ego[c], shifted,
                                                             logged, boxes, box_color, (kind, k, c))
    assert checked >= 3


def test_held_frames_follow_the_ego() -> None:
    """At a camera rate below 20 Hz the images are held; their image_from_ego maps a world point fixed in the
    drawn image to the same pixel from every later pose (and the renderer is called once per period)."""

    class Fake:
        names = ("A", "B")
        intrinsics = np.array([[[1000.0, 0, 800], [0, 1000.0, 450], [0, 0, 1]]] * 2)
        ego_from_camera = np.stack([matrix_from_pose(np.array([1.5, 0.0, 1.5]),
                                                     np.array([0.5, -0.5, 0.5, -0.5]))] * 2)
        image_size = (1600, 900)

        def __init__(self) -> None:
            self.calls: list[float] = []

        def render(self, t_s: float, world_from_ego: np.ndarray, actors: TickActors | None) -> np.ndarray:
            self.calls.append(t_s)
            return np.zeros((2, 900, 1600, 3), np.uint8)

    fake = Fake()
    feed = CameraFeed(fake, rate_hz=4.0)
    from hipad_data.sim.cameras import pose_matrix

    point = np.array([20.0, 3.0, 0.5, 1.0])
    first = None
    for tick in range(11):
        t = tick * 0.05
        pose = pose_matrix(2.0 * t, 0.1 * t * t, 0.0, 0.05 * t)
        f = feed.frame(t, pose, None)
        p = f.image_from_ego[0] @ np.linalg.inv(pose) @ point
        uv = p[:2] / p[2]
        if tick < 5:
            first = uv if first is None else first
            np.testing.assert_allclose(uv, first, atol=1e-9)
            assert f.rendered_t_s == 0.0
    assert fake.calls == pytest.approx([0.0, 0.25, 0.5])


def test_camera_planner_passes_the_gate_with_render(synth: dict[str, Any], tmp_path: Path) -> None:
    from hipad_data.cli.sim_app import app as sim_app
    from hipad_data.testing.nuscenes.sim_render import renderer_for_clip

    clip = _clip(synth, "left_turn")
    gated = run_route(clip, CameraConstantVelocity(), SimConfig()).outcome
    assert gated.failure is not None and gated.failure.startswith("Pose gate")
    planner = CameraConstantVelocity()
    run = run_route(clip, planner, SimConfig(), renderer_for_clip(clip))  # the default: every 20 Hz tick
    assert run.outcome.failure == "Log ended" and planner.max_deviation_m > 2.0
    assert planner.frames == run.camera_renders == round(run.outcome.duration_game_s / 0.05)
    out = tmp_path / "res"
    args = ["run", "--cache", str(synth["cache"]), "--out", str(out), "--clips", clip.clip_id, "--planner",
            "hipad_data.testing.camera_planner:CameraConstantVelocity"]
    r = CliRunner().invoke(sim_app, [*args, "--cameras", "render", "--camera-hz", "2"])
    assert r.exit_code == 0, r.output
    rec = json.loads((out / "results.json").read_text())["_checkpoint"]["records"][0]
    assert "Pose gate" not in rec["status"] and rec["meta"]["duration_game"] == pytest.approx(
        run.outcome.duration_game_s)
    r = CliRunner().invoke(sim_app, [*args, "--cameras", "log"])
    assert r.exit_code == 0, r.output
    rec = json.loads((out / "results.json").read_text())["_checkpoint"]["records"][0]
    assert rec["status"].startswith("Failed - Pose gate")


def test_render_on_a_clip_it_cannot_draw_is_one_line(synth: dict[str, Any], tmp_path: Path) -> None:
    from hipad_data.cli.sim_app import app as sim_app
    from hipad_data.testing.nuscenes.sim_render import renderer_for_clip
    from hipad_data.testing.sim_clips import make_sim_clip

    real = replace(_clip(synth, "straight"), provenance=replace(
        _clip(synth, "straight").provenance, attributes={"description": "Wait at intersection, peds"}))
    with pytest.raises(HipadInputError, match="synthetic nuScenes"):
        renderer_for_clip(real)
    cache = tmp_path / "cache"
    store = ClipStore(cache, create=True)
    store.commit([store.write_clip(make_sim_clip("curve", duration_s=6.0))])
    out = tmp_path / "res"
    r = CliRunner().invoke(sim_app, ["run", "--cache", str(cache), "--out", str(out), "--cameras", "render",
                                     "--planner", "hipad_data.testing.camera_planner:CameraConstantVelocity"])
    assert r.exit_code == 2
    lines = [x for x in r.output.strip().splitlines() if x.startswith("error")]
    assert len(lines) == 1 and "SimClip0_curve" in lines[0] and "synthetic nuScenes" in lines[0], r.output
    assert not out.exists() and not [p for p in tmp_path.iterdir() if p.name.startswith(".res")]
    r = CliRunner().invoke(sim_app, ["run", "--cache", str(cache), "--out", str(out), "--cameras", "bogus"])
    assert r.exit_code == 2 and "--cameras" in r.output and not out.exists()
    r = CliRunner().invoke(sim_app, ["run", "--cache", str(cache), "--out", str(out), "--cameras", "render",
                                     "--camera-hz", "-1"])
    assert r.exit_code == 2 and "--camera-hz" in r.output and not out.exists()
    # a BEV planner ignores --cameras (no renderer is made for it)
    r = CliRunner().invoke(sim_app, ["run", "--cache", str(cache), "--out", str(out), "--cameras", "render",
                                     "--planner", "expert"])
    assert r.exit_code == 0, r.output


def test_simulator_actors_override_the_log(synth: dict[str, Any]) -> None:
    """Boxes the simulator moves (IDM) are drawn where it puts them; tracks it does not move (here every other
    track) keep the log's interpolation (centre linear between keyframes: exact for the generator's tracks)."""
    from hipad_data.testing.nuscenes.sim_render import renderer_for_clip

    clip = _clip(synth, "straight")
    r = renderer_for_clip(clip)
    t = 0.5 * (_t(clip, 3) + _t(clip, 4))
    log, pres = r.boxes_at(t)
    ag = clip.agents
    for i in np.flatnonzero(pres)[:5]:
        a = (ag.track_id == r.ids[i]) & (ag.frame_index == 3)
        b = (ag.track_id == r.ids[i]) & (ag.frame_index == 4)
        np.testing.assert_allclose(log[i, :3], 0.5 * (ag.center_m[a][0] + ag.center_m[b][0]), atol=1e-9)
    moved_id = r.ids[np.flatnonzero(pres)[0]]
    actors = TickActors(np.array([moved_id, "not-a-track"]), np.array([[1.0, 2.0, 0.3, 4.0, 2.0]] * 2),
                        np.array([True, True]))
    got, got_pres = r.boxes_at(t, actors)
    row = int(np.flatnonzero(r.ids == moved_id)[0])
    assert got[row, 0] == 1.0 and got[row, 1] == 2.0 and got[row, 3] == 0.3 and got_pres[row]
    others = np.arange(len(r.ids)) != row
    np.testing.assert_array_equal(got[others], log[others])
    np.testing.assert_array_equal(got_pres[others], pres[others])


def test_network_inputs_match_the_loader(synth: dict[str, Any]) -> None:
    """A frame of re-rendered cameras, through ``network_inputs``, gives the training loader's test-time images
    (as close as the generator's own pre-JPEG images through the same path, + 0.05 grey level) and exactly its
    augmented ``image_from_ego``."""
    from hipad_data.loader.config import LoaderConfig
    from hipad_data.loader.projection import camera_from_keyframe_ego
    from hipad_data.loader.sample import build_sample
    from hipad_data.sim.camera_inputs import network_inputs
    from hipad_data.sim.cameras import CameraFrame
    from hipad_data.testing.nuscenes.sim_render import renderer_for_clip

    clip = _clip(synth, "left_turn")
    r = renderer_for_clip(clip)
    k = 4
    rig = clip.cameras
    poses = matrix_from_pose(rig.image_ego_translation_m[k], rig.image_ego_rotation_wxyz[k])
    cam_from_ego = camera_from_keyframe_ego(clip, k)
    frame = CameraFrame(r.names, r.render(_t(clip, k), poses), image_from_ego(r.intrinsics, cam_from_ego),
                        cam_from_ego, r.intrinsics, r.ego_from_camera, _t(clip, k),
                        matrix_from_pose(clip.keyframes.ego_translation_m[k], clip.keyframes.ego_rotation_wxyz[k]))
    cfg = LoaderConfig(image_root=str(synth["data"]))
    got = network_inputs(frame, cfg)
    want = build_sample(clip, k, config=cfg)
    np.testing.assert_allclose(got["image_from_ego"], want["image_from_ego"], rtol=1e-12, atol=1e-9)
    assert got["images"].shape == want["images"].shape and got["images"].dtype == want["images"].dtype
    mad = np.abs(got["images"].astype(np.int16) - want["images"].astype(np.int16)).mean(axis=(1, 2, 3))
    # the floor: the generator's raw (pre-JPEG) images of these shots through network_inputs, against the loader
    # reading their JPEGs (JPEG noise, resized, and the loader's reduced decode)
    from hipad_data.testing.nuscenes.render import CameraShot, render_shot

    spec = synth["specs"][clip.provenance.scene_name]
    raw = np.stack([render_shot(spec, CameraShot(Path("x.jpg"), int(rig.image_timestamp_ns[k, c]) // 1000, k,
                                                 rig.ego_from_camera[c], rig.intrinsics[c]))[..., ::-1]
                    for c in range(len(r.names))])
    floor_in = network_inputs(replace(frame, images=raw), cfg)["images"]
    floor = np.abs(floor_in.astype(np.int16) - want["images"].astype(np.int16)).mean(axis=(1, 2, 3))
    assert (floor < 1.0).all() and (mad <= floor + 0.05).all(), (mad, floor)
    # a float32 config normalises the same pixels
    f32 = network_inputs(frame, LoaderConfig(image_root=str(synth["data"]), image_dtype="float32"))
    assert f32["images"].dtype == np.float32 and abs(float(f32["images"].mean())) < 3.0


class _BadRenderer:
    """A user renderer that fails on its third call (``mode`` "raise") or returns the wrong shape ("shape")."""

    names = ("CAM_FRONT",)
    intrinsics = np.array([[[500.0, 0.0, 320.0], [0.0, 500.0, 180.0], [0.0, 0.0, 1.0]]])
    ego_from_camera = np.array([[[0.0, 0.0, 1.0, 1.5], [-1.0, 0.0, 0.0, 0.0], [0.0, -1.0, 0.0, 1.5],
                                 [0.0, 0.0, 0.0, 1.0]]])  # optical frame looking forward, 1.5 m up
    image_size = (640, 360)

    def __init__(self, mode: str) -> None:
        self.mode, self.calls = mode, 0

    def render(self, t_s: float, world_from_ego: np.ndarray, actors: object) -> np.ndarray:
        self.calls += 1
        if self.mode == "raise" and self.calls == 3:
            raise RuntimeError("GPU lost")
        shape = (1, 360, 640, 3) if self.mode == "raise" else (360, 640, 3)
        return np.zeros(shape, np.uint8)


@pytest.mark.parametrize(("mode", "words"), [("raise", "renderer raised RuntimeError: GPU lost"),
                                             ("shape", "expected (1, H, W, 3) uint8")])
def test_a_failing_renderer_names_the_clip_and_tick(mode: str, words: str) -> None:
    from hipad_data.sim.log_replay import run_route
    from hipad_data.testing.camera_planner import CameraConstantVelocity
    from hipad_data.testing.sim_clips import make_sim_clip

    clip = make_sim_clip("straight", duration_s=4.0)
    with pytest.raises(HipadInputError) as err:
        run_route(clip, CameraConstantVelocity(), renderer=_BadRenderer(mode))
    msg = str(err.value)
    assert clip.clip_id in msg and words in msg and "field cameras" in msg
    assert ("tick 2" in msg) if mode == "raise" else ("tick 0" in msg)
