"""Synthetic Bench2Drive cameras re-drawn from the cache at the simulated pose (issue 17 item 5, b2drender).

The generator draws its JPEGs in 3-D on each clip's sloped ground plane (the ego with its pitch and roll, boxes
standing on the plane); ``bench2drive_render.B2DCameraRenderer`` draws the same scene from the cache alone.

(a) at the LOGGED pose of frames of every clip, the re-render reproduces the generator's JPEG of each camera: its
    mean absolute difference to the JPEG is at most the JPEG's own coding noise (the generator's raw image of that
    shot against its JPEG, quality 85: 0.35-0.75 grey levels here) plus ``EXTRA_MAD`` = 0.01 (the re-render is
    pixel-identical to the raw image when measured, so 0.01 only leaves room for a few anti-aliased edge pixels
    to round the other way); the same camera drawn with the pose made flat (no pitch / roll: what the previous
    generator did) is off by 0.3-17 grey levels above the noise (asserted > 10 x EXTRA_MAD), and a ground 5 cm
    too high or boxes without their pitch / roll by up to 3 (measured once), so the tolerance separates them. The
    road the renderer lays out lies on the cache's lane lines. Every box corner is drawn where the
    loader's ``image_from_ego`` (``camera_from_keyframe_ego``) puts the cache's box corners;
(b) at a pose 1 m to the left (handed to the feed flat, as the simulator does, and put on the ground by
    ``ground_pose``) each box is drawn where ``image_from_ego`` at that pose puts it, and not where it was;
(c) ``hipad-sim run --cameras render`` with the camera-based planner on a synthetic Bench2Drive cache runs past
    the 2 m gate (``--cameras log`` stops at it);
(d) a Bench2Drive clip without the generator's marker is refused with one line, exit 2, no results folder.
"""

from __future__ import annotations

import json
import shutil
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from loader_fixtures import quat_matrix_loop
from render_checks import check_boxes_drawn_where_projected
from typer.testing import CliRunner

from hipad_data.cache import ClipStore
from hipad_data.clip import Clip
from hipad_data.errors import HipadInputError
from hipad_data.geometry import matrix_from_pose
from hipad_data.loader.projection import camera_from_keyframe_ego, image_from_ego
from hipad_data.sim.cameras import CameraFeed, TickActors, pose_matrix
from hipad_data.sim.log_replay import SimConfig, run_route
from hipad_data.testing.camera_planner import CameraConstantVelocity

cv2 = pytest.importorskip("cv2")

EXTRA_MAD = 0.01


@pytest.fixture(scope="module")
def synth(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    from hipad_data.converters import bench2drive
    from hipad_data.converters.driver import run_conversion
    from hipad_data.testing.bench2drive import generate

    root = tmp_path_factory.mktemp("b2dcam")
    specs = generate(root / "data", root / "maps", n_frames=40, seed=5, images=True, n_clips=3)
    run_conversion(bench2drive.convert, bench2drive.list_units(root / "data", maps=root / "maps"), root / "cache",
                   executor="serial")
    store = ClipStore(root / "cache")
    clips = {store.read(c).provenance.scene_name: store.read(c) for c in store.clip_ids()}
    return {"root": root, "data": root / "data", "maps": root / "maps", "cache": root / "cache",
            "specs": {s.folder: s for s in specs}, "clips": clips}


def _clip(synth: dict[str, Any], kind: str) -> Clip:
    name = next(n for n, s in synth["specs"].items() if s.spec.kind == kind)
    return synth["clips"][name]


def _t(clip: Clip, k: int) -> float:
    return (int(clip.keyframes.timestamp_ns[k]) - int(clip.ego.timestamp_ns[0])) * 1e-9


def _corners(center: np.ndarray, size: np.ndarray, quat: np.ndarray) -> np.ndarray:
    """(8, 3) world corners of a cache box, written out here (x = length, y = width, z = height axes)."""
    sx, sy, sz = np.meshgrid([-0.5, 0.5], [-0.5, 0.5], [-0.5, 0.5], indexing="ij")
    local = np.stack([sx.ravel() * size[0], sy.ravel() * size[1], sz.ravel() * size[2]], -1)
    return np.asarray(local @ quat_matrix_loop(quat).T + center)


def _boxes(clip: Clip, k: int) -> list[tuple[str, np.ndarray]]:
    ag = clip.agents
    return [(str(ag.category[i]), _corners(ag.center_m[i], ag.size_m[i], ag.rotation_wxyz[i]))
            for i in np.flatnonzero(ag.frame_index == k)]


def _corner_gap(a: np.ndarray, b: np.ndarray) -> float:
    """Largest pixel offset between two (8, 2) corner sets matched as sets (either corner order)."""
    d = np.abs(a[:, None] - b[None]).max(-1)
    return float(max(d.min(0).max(), d.min(1).max()))


def test_clips_carry_the_generators_mark(synth: dict[str, Any]) -> None:
    from hipad_data.testing.bench2drive_render import GENERATOR_NAME

    assert GENERATOR_NAME == "hipad-data synth bench2drive"
    for clip in synth["clips"].values():
        assert clip.provenance.attributes["synthetic_generator"] == GENERATOR_NAME


def test_drawn_road_is_the_maps_road(synth: dict[str, Any]) -> None:
    """The lines the renderer lays across the ego lane's Center line lie where the cache's lane lines are (so a
    model sees the road its map targets describe), and the fitted ground is the generator's plane."""
    from hipad_data.testing.bench2drive_render import B2D_ROAD, renderer_for_clip

    want = {"Solid": -1.75, "Broken": 1.75, "SolidSolid": 5.75}
    assert sorted(d for d, _ in B2D_ROAD.lines) == sorted(want.values())
    for clip in synth["clips"].values():
        r = renderer_for_clip(clip)
        cs = synth["specs"][clip.provenance.scene_name]
        np.testing.assert_allclose(r.ground.gradient, cs.gradient, atol=1e-9)
        m = clip.map
        seen = set()
        for k in range(len(m)):
            if m.kind[k] != "lane_line" or str(m.subtype[k]) not in want:
                continue
            for p in m.points(k)[::10]:
                # the distance to the drawn reference curve (densely sampled near the point), signed left positive
                grid = r.path.project(p[:2]) + np.arange(-3.0, 3.0, 0.002)
                xy, h = r.path.pose_at_s(grid)
                i = int(np.argmin(np.hypot(*(xy - p[:2]).T)))
                offset = float((p[:2] - xy[i]) @ [-np.sin(h[i]), np.cos(h[i])])
                assert abs(offset - want[str(m.subtype[k])]) < 0.005, (clip.clip_id, m.subtype[k], offset)
                assert abs(p[2] - float(r.ground.z(p[:2]))) < 1e-6
            seen.add(str(m.subtype[k]))
        assert seen == set(want)


@pytest.mark.parametrize("kind", ["straight", "left_turn", "stop_and_go"])
def test_render_at_logged_pose_reproduces_generator_jpegs(synth: dict[str, Any], kind: str) -> None:
    from hipad_data.testing.bench2drive import render_cameras
    from hipad_data.testing.bench2drive_render import renderer_for_clip

    clip = _clip(synth, kind)
    cs = synth["specs"][clip.provenance.scene_name]
    r = renderer_for_clip(clip)
    rig = clip.cameras
    n_boxes = 0
    gaps: list[float] = []
    w, h = r.image_size
    for k in (0, 21, 39):
        poses = matrix_from_pose(rig.image_ego_translation_m[k], rig.image_ego_rotation_wxyz[k])  # (C, 4, 4)
        np.testing.assert_allclose(r.ground_pose(poses[0]), poses[0], atol=1e-9)  # the logged ego is on the plane
        images = r.render(_t(clip, k), poses)
        flat = poses.copy()  # the same position and heading, no pitch / roll
        yaw = np.arctan2(poses[0, 1, 0], poses[0, 0, 0])
        flat[:, :3, :3] = [[np.cos(yaw), -np.sin(yaw), 0.0], [np.sin(yaw), np.cos(yaw), 0.0], [0.0, 0.0, 1.0]]
        flat_images = r.render(_t(clip, k), flat)
        raw = render_cameras(cs, k)
        for c, name in enumerate(r.names):
            jpeg = cv2.imread(str(synth["data"] / rig.image_path[k, c]))[..., ::-1].astype(np.int16)
            noise = float(np.abs(raw[name][..., ::-1].astype(np.int16) - jpeg).mean())
            mad = float(np.abs(images[c].astype(np.int16) - jpeg).mean())
            assert 0.2 < noise < 1.0 and mad <= noise + EXTRA_MAD, (k, name, mad, noise)
            off = float(np.abs(flat_images[c].astype(np.int16) - jpeg).mean())
            gaps.append(off - noise)
        # the box corners: where the loader's image_from_ego puts the cache's boxes
        ife = image_from_ego(r.intrinsics, camera_from_keyframe_ego(clip, k))
        world_from_kf = matrix_from_pose(clip.keyframes.ego_translation_m[k], clip.keyframes.ego_rotation_wxyz[k])
        drawn = r.box_corner_pixels(_t(clip, k), poses)
        for c in range(len(r.names)):
            want = []
            for _, corners in _boxes(clip, k):
                p = (ife[c] @ np.linalg.inv(world_from_kf) @ np.c_[corners, np.ones(8)].T).T
                if (p[:, 2] >= 0.5).all():
                    uv = p[:, :2] / p[:, 2:3]
                    if ((uv >= 0.125) & (uv <= [w - 1.125, h - 1.125])).all():  # clear of the edge by the rounding
                        want.append(uv)
            got = drawn[c]
            assert len(got) >= len(want)
            for uv in want:  # each predicted box is drawn, its corners to the quarter-pixel grid
                assert min(_corner_gap(g, uv) for g in got) <= 0.125 + 1e-6
            n_boxes += len(want)
    assert n_boxes >= 10  # the corner check saw boxes
    # the tolerance tells the sloped drawing from a flat one (the ego's pitch / roll dropped), in every camera
    print(f"flat pose: {min(gaps):.3f}-{max(gaps):.3f} grey levels above the JPEG noise")
    assert min(gaps) > 10 * EXTRA_MAD, gaps


def test_shifted_pose_moves_the_boxes_as_the_projection_predicts(synth: dict[str, Any]) -> None:
    from hipad_data.testing.bench2drive_render import category_color, renderer_for_clip

    checked = 0
    for kind in ("straight", "left_turn"):
        clip = _clip(synth, kind)
        r = renderer_for_clip(clip)
        gx, gy = r.ground.gradient
        up = np.array([-gx, -gy, 1.0]) / np.sqrt(gx * gx + gy * gy + 1)
        for k in (8, 30):
            logged = matrix_from_pose(clip.keyframes.ego_translation_m[k], clip.keyframes.ego_rotation_wxyz[k])
            yaw = float(np.arctan2(logged[1, 0], logged[0, 0]))
            left = np.array([-np.sin(yaw), np.cos(yaw)])
            x, y = logged[:2, 3] + left
            sim_pose = pose_matrix(float(x), float(y), float(logged[2, 3]), yaw)  # flat, as the simulator's
            frame = CameraFeed(r).frame(_t(clip, k), sim_pose, None)
            now = frame.world_from_ego  # put on the ground: on the plane, up along its normal, same x, y, heading
            np.testing.assert_allclose(now[:2, 3], [x, y], atol=1e-12)
            np.testing.assert_allclose(now[:3, 2], up, atol=1e-12)
            np.testing.assert_allclose(now[2, 3], logged[2, 3] + gx * left[0] + gy * left[1], atol=1e-6)
            np.testing.assert_allclose(frame.image_from_ego, image_from_ego(r.intrinsics,
                                                                            np.linalg.inv(r.ego_from_camera)),
                                       atol=1e-9)
            boxes = _boxes(clip, k)
            for c in range(len(r.names)):
                checked += check_boxes_drawn_where_projected(frame.images[c], frame.image_from_ego[c], now, logged,
                                                             boxes, category_color, (kind, k, c))
    assert checked >= 3


def test_simulator_actors_stay_on_the_plane(synth: dict[str, Any]) -> None:
    """Actors at their logged x, y, yaw are drawn exactly as logged (z and tilt); moved 3 m and turned, a box
    standing on the plane keeps its bottom face on it and its up axis along the plane's normal."""
    from hipad_data.testing.bench2drive_render import renderer_for_clip

    clip = _clip(synth, "left_turn")
    r = renderer_for_clip(clip)
    k = 12
    t = _t(clip, k)
    centre, rot, pres = r.boxes_at(t)
    ag = clip.agents
    rows = [i for i in np.flatnonzero(pres) if not str(ag.category[ag.track_id == r.ids[i]][0]).startswith("traffic")]
    yaw = np.arctan2(rot[rows, 1, 0], rot[rows, 0, 0])
    boxes = np.c_[centre[rows, :2], yaw, r.size[rows, :2]]
    same = TickActors(r.ids[rows], boxes, np.ones(len(rows), bool))
    c2, r2, p2 = r.boxes_at(t, same)
    np.testing.assert_allclose(c2, centre, atol=1e-9)
    np.testing.assert_allclose(r2, rot, atol=1e-9)
    np.testing.assert_array_equal(p2, pres)
    moved = boxes.copy()
    moved[:, 0] += 3.0
    moved[:, 2] += 0.4
    c3, r3, _ = r.boxes_at(t, TickActors(r.ids[rows], moved, np.ones(len(rows), bool)))
    g = r.ground
    for i in rows:
        bottom = c3[i] - r.size[i, 2] / 2 * r3[i][:, 2]
        assert abs(bottom[2] - float(g.z(bottom[:2]))) < 1e-9
        np.testing.assert_allclose(r3[i][:, 2], g.up(), atol=1e-9)
        np.testing.assert_allclose(c3[i, 0], centre[i, 0] + 3.0, atol=1e-12)
    gone = TickActors(r.ids[rows[:1]], boxes[:1], np.array([False]))
    assert not r.boxes_at(t, gone)[2][rows[0]]


def test_camera_planner_passes_the_gate_with_render(synth: dict[str, Any], tmp_path: Path) -> None:
    from hipad_data.cli.sim_app import app as sim_app
    from hipad_data.testing.synthetic_cameras import renderer_for_clip

    clip = _clip(synth, "left_turn")
    gated = run_route(clip, CameraConstantVelocity(), SimConfig()).outcome
    assert gated.failure is not None and gated.failure.startswith("Pose gate")
    planner = CameraConstantVelocity()
    run = run_route(clip, planner, SimConfig(camera_hz=5.0), renderer_for_clip(clip))
    assert run.outcome.failure == "Log ended" and planner.max_deviation_m > 2.0
    assert run.camera_renders == pytest.approx(run.outcome.duration_game_s * 5.0, abs=1.0)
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


def test_a_clip_without_the_mark_is_one_line(synth: dict[str, Any], tmp_path: Path) -> None:
    from hipad_data.cli.sim_app import app as sim_app
    from hipad_data.testing.synthetic_cameras import renderer_for_clip

    clip = _clip(synth, "straight")
    attrs = {k: v for k, v in clip.provenance.attributes.items() if k != "synthetic_generator"}
    real = replace(clip, provenance=replace(clip.provenance, attributes=attrs))
    with pytest.raises(HipadInputError, match="synthetic nuScenes and Bench2Drive") as err:
        renderer_for_clip(real)
    assert clip.clip_id in str(err.value) and "\n" not in str(err.value)
    edited = replace(clip, provenance=replace(clip.provenance, attributes={**attrs, "synthetic_generator": "x"}))
    with pytest.raises(HipadInputError, match="synthetic_generator x"):
        renderer_for_clip(edited)
    cache = tmp_path / "cache"
    store = ClipStore(cache, create=True)
    store.commit([store.write_clip(real)])
    out = tmp_path / "res"
    r = CliRunner().invoke(sim_app, ["run", "--cache", str(cache), "--out", str(out), "--cameras", "render",
                                     "--planner", "hipad_data.testing.camera_planner:CameraConstantVelocity"])
    assert r.exit_code == 2
    lines = [x for x in r.output.strip().splitlines() if x.startswith("error")]
    assert len(lines) == 1 and clip.clip_id in lines[0] and "not one" in lines[0], r.output
    assert not out.exists() and not [p for p in tmp_path.iterdir() if p.name.startswith(".res")]


def test_the_converter_reads_the_mark(synth: dict[str, Any], tmp_path: Path) -> None:
    """No marker file: no synthetic_generator (a real clip); a malformed one: one error naming the file."""
    from hipad_data.converters import bench2drive
    from hipad_data.testing.bench2drive import SYNTHETIC_MARKER

    folder = next(iter(synth["specs"]))
    data = tmp_path / "data"
    shutil.copytree(synth["data"] / folder / "anno", data / folder / "anno")
    unit = bench2drive.list_units(data)[0]
    assert "synthetic_generator" not in bench2drive.convert(unit).provenance.attributes
    (data / folder / SYNTHETIC_MARKER).write_text(json.dumps({"generator": 3}))
    with pytest.raises(HipadInputError) as err:
        bench2drive.convert(bench2drive.list_units(data)[0])
    assert SYNTHETIC_MARKER in str(err.value) and "generator" in str(err.value)


def test_the_reference_model_sees_in_the_loop_what_the_loader_gave_it(synth: dict[str, Any], tmp_path: Path) -> None:
    """``--planner hipad`` on a re-rendered Bench2Drive clip: at a keyframe's logged position and heading (the
    simulator's flat pose, stood on the ground by the renderer) a ``tiny-b2d`` model gets the loader's
    ``image_from_ego``, command and target point for that keyframe, and images within the JPEG noise of the loader's;
    then the whole CLI run writes a record without the pose gate."""
    torch = pytest.importorskip("torch")
    from hipad_data.cli.sim_app import app as sim_app
    from hipad_data.geometry import yaw_from_quat
    from hipad_data.loader.sample import build_sample
    from hipad_data.model.checkpoint import save_checkpoint
    from hipad_data.model.config import get_config
    from hipad_data.model.hipad import HipAD
    from hipad_data.model.inputs import model_loader_config
    from hipad_data.model_planner import HipadModelPlanner
    from hipad_data.sim.planners import Observation
    from hipad_data.testing.bench2drive_render import renderer_for_clip

    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        torch.manual_seed(0)
        ckpt = tmp_path / "tiny-b2d.safetensors"
        save_checkpoint(HipAD(get_config("tiny-b2d")), ckpt)
        clip = _clip(synth, "left_turn")
        planner = HipadModelPlanner(str(ckpt), image_root=str(synth["data"]))
        planner.reset()
        planner.prepare(clip)
        w, h = (int(v) for v in clip.cameras.image_size[0])
        cfg = model_loader_config(planner.model.cfg, (w, h), image_root=str(synth["data"]))
        r = renderer_for_clip(clip)
        kf = clip.keyframes
        z2 = np.zeros((1, 2))
        for k in (5, 20, 33):
            yaw = float(yaw_from_quat(kf.ego_rotation_wxyz[k:k + 1])[0])
            x, y, z = (float(v) for v in kf.ego_translation_m[k])
            frame = CameraFeed(r).frame(_t(clip, k), pose_matrix(x, y, z, yaw), None)
            obs = Observation(_t(clip, k), np.array([x, y]), yaw, 0.0, z2, np.zeros((0, 5)), np.zeros(1), z2,
                              np.zeros(1), k, frame)
            got = planner.model_inputs(obs)
            want = build_sample(clip, k, None, cfg)
            np.testing.assert_allclose(got["image_from_ego"], want["image_from_ego"], atol=1e-6)
            np.testing.assert_array_equal(got["command"], want["command"])
            # the target is taken in the flat frame, the loader's in the sloped keyframe frame: a few cm at 6 %
            np.testing.assert_allclose(got["target_point"], want["target_point"], atol=0.1)
            grey = 1.0 / float(np.asarray(cfg.std).mean())  # one grey level in the normalised images
            # 1.7-1.9 grey levels: the loader decodes the JPEG at 1/8 size, the adapter resizes the full render
            assert np.abs(got["images"] - want["images"]).mean() < 3.0 * grey
        out = tmp_path / "res"
        res = CliRunner().invoke(sim_app, ["run", "--cache", str(synth["cache"]), "--out", str(out), "--clips",
                                           clip.clip_id, "--planner", "hipad", "--checkpoint", str(ckpt),
                                           "--cameras", "render", "--camera-hz", "2", "--max-ticks", "8"])
        assert res.exit_code == 0, res.output
        rec = json.loads((out / "results.json").read_text())["_checkpoint"]["records"][0]
        assert rec["status"] == "Failed - TickRuntime"  # the tick limit, not the pose gate
    finally:
        torch.set_num_threads(threads)
