"""The synthetic generators themselves: independent of the converters, CARLA's conventions as documented, and
traffic that keeps clear of the ego (so that GT collisions are rare and exactly where they are meant to be)."""

from __future__ import annotations

import ast
import math
from pathlib import Path

import numpy as np
import pytest
from shapely.geometry import Polygon

from hipad_data.testing import carla_world as cw
from hipad_data.testing.nuscenes.clearance import EGO_FORWARD_M, EGO_LENGTH_M, EGO_WIDTH_M
from hipad_data.testing.nuscenes.constants import CATEGORIES
from hipad_data.testing.nuscenes.generator import SynthConfig, generate
from hipad_data.testing.nuscenes.motion import SCENE_KINDS
from hipad_data.testing.nuscenes.scenes import CLEARANCE_M, GRAZE_M, NEAR_MISS_M, RUN_MPS, SceneSpec, Track

TESTING = Path(__file__).resolve().parents[1] / "hipad_data" / "testing"


def test_generators_import_no_converter_gt_or_metrics_code() -> None:
    """DESIGN.md: ``testing`` may use ``cache`` and ``clip`` but never a converter's internals (a generator must
    encode its source independently, or its round-trip test is circular); nor the GT or metrics it would test."""
    offenders = []
    for path in sorted(TESTING.rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text())):
            names = [a.name for a in node.names] if isinstance(node, ast.Import) else \
                [node.module or ""] if isinstance(node, ast.ImportFrom) else []
            offenders += [f"{path.relative_to(TESTING)}: {n}" for n in names
                          if n.startswith(("hipad_data.converters", "hipad_data.gt", "hipad_data.metrics"))]
    assert offenders == []


# --- CARLA's conventions ---------------------------------------------------------------------------------------

def test_elemental_rotations_move_the_axes_as_documented() -> None:
    """Hand-worked: yaw +90 turns x to +y (right), pitch +90 raises x to +z, roll +90 drops y (right) to -z."""
    np.testing.assert_allclose(cw.yaw_lh(90.0) @ [1, 0, 0], [0, 1, 0], atol=1e-15)
    np.testing.assert_allclose(cw.pitch_lh(90.0) @ [1, 0, 0], [0, 0, 1], atol=1e-15)
    np.testing.assert_allclose(cw.roll_lh(90.0) @ [0, 1, 0], [0, 0, -1], atol=1e-15)


def test_unreal_order_roll_then_pitch_then_yaw() -> None:
    """Hand-worked: Rotation(pitch=30, yaw=90): the nose points right and 30 degrees up, (0, cos 30, sin 30);
    yawing first and pitching about the world's y would leave it level, (0, 1, 0)."""
    fwd = cw.actor_matrix([0, 0, 0], 30.0, 90.0, 0.0)[:3, 0]
    np.testing.assert_allclose(fwd, [0.0, math.cos(math.radians(30)), 0.5], atol=1e-15)
    # Roll first: Rotation(pitch=30, roll=90): the right axis, dropped to -z by the roll, then pitched with the
    # body: (sin 30, 0, -cos 30).
    right = cw.actor_matrix([0, 0, 0], 30.0, 0.0, 90.0)[:3, 1]
    np.testing.assert_allclose(right, [0.5, 0.0, -math.cos(math.radians(30))], atol=1e-15)


@pytest.mark.parametrize(("loc", "pry", "want"), [
    # Golden values: Bench2Drive's ``tools/utils.py: get_matrix(location, rotation=[pitch, roll, yaw])`` (the
    # closed form of CARLA's Transform.get_matrix), Thinklab-SJTU/Bench2Drive 7ec25d1, evaluated with numpy 2.4.
    ([1.5, -2.0, 0.3], (10.0, -20.0, 35.0),
     [[0.806707284111599, -0.587635946793444, 0.062508813758225, 1.5],
      [0.564862521463623, 0.735685753034323, -0.373760357218471, -2.0],
      [0.17364817766693, 0.336824088833465, 0.925416578398323, 0.3], [0.0, 0.0, 0.0, 1.0]]),
    ([0.0, 0.0, 0.0], (-30.0, 45.0, 120.0),
     [[-0.433012701892219, -0.435595740399158, -0.789149130992431, 0.0],
      [0.75, -0.659739608441171, -0.047367172745376, 0.0],
      [-0.5, -0.612372435695794, 0.612372435695795, 0.0], [0.0, 0.0, 0.0, 1.0]]),
])
def test_actor_matrix_equals_bench2drive_get_matrix(loc: list[float], pry: tuple[float, float, float],
                                                   want: list[list[float]]) -> None:
    pitch, roll, yaw = pry
    np.testing.assert_allclose(cw.actor_matrix(loc, pitch, yaw, roll), want, atol=2e-15)


def test_attitude_on_plane_and_its_carla_angles() -> None:
    """A body on the plane z = 0.1 x (climbing along +x): heading 0 pitches the nose up by atan(0.1) with no
    roll; heading +90 deg (facing +y, the slope rising to its right) rolls right side up, i.e. CARLA roll < 0."""
    rot = cw.attitude_on_plane(0.0, (0.1, 0.0))
    np.testing.assert_allclose(np.linalg.det(rot), 1.0, atol=1e-15)
    np.testing.assert_allclose(rot[:, 2], np.array([-0.1, 0.0, 1.0]) / math.sqrt(1.01), atol=1e-15)
    pitch, yaw, roll = cw.carla_angles(rot)
    assert (pitch, yaw, roll) == pytest.approx((math.degrees(math.atan(0.1)), 0.0, 0.0), abs=1e-12)
    pitch, yaw, roll = cw.carla_angles(cw.attitude_on_plane(math.pi / 2, (0.1, 0.0)))
    assert (pitch, yaw) == pytest.approx((0.0, -90.0), abs=1e-12)  # CARLA yaw is clockwise
    assert roll == pytest.approx(-math.degrees(math.atan(0.1)), abs=1e-12)


# --- traffic that keeps clear of the ego ------------------------------------------------------------------------

def _footprint(xy: np.ndarray, yaw: float, length: float, width: float, grow: float = 0.0) -> Polygon:
    c, s = math.cos(yaw), math.sin(yaw)
    hx, hy = length / 2 + grow, width / 2 + grow
    return Polygon([(xy[0] + c * dx - s * dy, xy[1] + s * dx + c * dy)
                    for dx, dy in ((hx, hy), (hx, -hy), (-hx, -hy), (-hx, hy))])


def _gaps(spec: SceneSpec, tr: Track) -> np.ndarray:
    """Distance (shapely) from the ego's footprint to the box at each of the track's keyframes."""
    t = spec.t_s(spec.sample_us[tr.samples])
    exy, eyaw = spec.motion.pose(t)
    out = []
    for i, ti in enumerate(t):
        centre = exy[i] + EGO_FORWARD_M * np.array([math.cos(eyaw[i]), math.sin(eyaw[i])])
        ego = _footprint(centre, float(eyaw[i]), EGO_LENGTH_M, EGO_WIDTH_M)
        box = _footprint(tr.position(np.array([ti]))[0, :2], tr.yaw_rad, tr.size_wlh[1], tr.size_wlh[0])
        out.append(-1.0 if ego.intersects(box) else ego.distance(box))
    return np.array(out)


@pytest.fixture(scope="module")
def scenes(tmp_path_factory: pytest.TempPathFactory) -> list[SceneSpec]:
    return generate(tmp_path_factory.mktemp("clear"), SynthConfig(n_scenes=10, samples_per_scene=40, seed=5))


def test_traffic_keeps_clear_of_the_ego(scenes: list[SceneSpec]) -> None:
    """Every track is CLEARANCE_M or more from the ego's footprint at each of its keyframes (jittered ones: the
    margin was checked at nominal times), except the deliberate near miss (NEAR_MISS_M at its closest instant,
    which falls between keyframes) and the graze (inside the footprint at exactly one keyframe)."""
    kinds = {s.kind for s in scenes}
    assert kinds == set(SCENE_KINDS)
    for spec in scenes:
        roles = [tr.role for tr in spec.tracks]
        assert {"rack", "in_rack", "single", "gap"} <= set(roles)
        assert roles.count("graze") == (spec.index % 4 == 2)
        for tr in spec.tracks:
            gaps = _gaps(spec, tr)
            if tr.role == "graze":
                assert (gaps < 0).sum() == 1 and gaps[gaps >= 0].min() >= CLEARANCE_M - 0.05, gaps
            elif tr.role == "near_miss":
                assert gaps.min() >= NEAR_MISS_M - 0.05, gaps
            else:
                assert gaps.min() >= CLEARANCE_M - 0.05, (spec.kind, tr.category, tr.role, gaps.min())
    # What the tests rely on stays: every category, boxes without lidar points, linear motion (Track.position).
    assert {tr.category for s in scenes for tr in s.tracks} == set(CATEGORIES)
    assert any(0 in tr.num_lidar_pts for s in scenes for tr in s.tracks)


def test_the_near_miss_collides_with_obstacles_taken_one_keyframe_early(scenes: list[SceneSpec]) -> None:
    """The near-miss pedestrian has crossed the ego's path by the keyframe at which the ego reaches it; the same
    pedestrian half a second earlier (what obstacles one keyframe too early show) is inside the footprint."""
    found = 0
    for spec in scenes:
        for tr in (t for t in spec.tracks if t.role == "near_miss"):
            found += 1
            t = spec.t_s(spec.sample_us[tr.samples])
            exy, eyaw = spec.motion.pose(t)
            early = []
            for i in range(1, len(t)):
                centre = exy[i] + EGO_FORWARD_M * np.array([math.cos(eyaw[i]), math.sin(eyaw[i])])
                ego = _footprint(centre, float(eyaw[i]), EGO_LENGTH_M, EGO_WIDTH_M)
                box = _footprint(tr.position(t[i - 1:i])[0, :2], tr.yaw_rad, tr.size_wlh[1], tr.size_wlh[0])
                early.append(ego.intersects(box))
            assert sum(early) == 1
            assert np.linalg.norm(tr.velocity_xy) == pytest.approx(RUN_MPS)
    assert found >= 2


def test_graze_depth(scenes: list[SceneSpec]) -> None:
    """The graze reaches GRAZE_M into the footprint sideways: at its keyframe the motorcycle's centre is
    (1.85 + 0.8) / 2 - 0.3 = 1.025 m from the footprint's axis."""
    for spec in scenes:
        for tr in (t for t in spec.tracks if t.role == "graze"):
            gaps = _gaps(spec, tr)
            k = tr.samples[int(np.argmin(gaps))]
            exy, eyaw = spec.motion.pose(spec.t_s(spec.sample_us[k:k + 1]))
            d = tr.position(spec.t_s(spec.sample_us[k:k + 1]))[0, :2] - exy[0]
            lateral = -math.sin(eyaw[0]) * d[0] + math.cos(eyaw[0]) * d[1]
            assert lateral == pytest.approx(EGO_WIDTH_M / 2 + tr.size_wlh[0] / 2 - GRAZE_M, abs=0.05)


@pytest.mark.parametrize("protocol", ["sparsedrive", "uniad"])
def test_gt_collides_exactly_at_the_graze(nuscenes_cache, synth_nuscenes, tmp_path: Path,  # type: ignore[no-untyped-def]
                                          protocol: str) -> None:
    """End to end (convert, GT, hipad-eval): the GT trajectory "collides" exactly where the graze is, at the step
    whose time is the graze's keyframe, and nowhere else; UniAD also counts the steps past the scene's end as
    occupied (its rule), so there the GT collides too."""
    import pandas as pd
    from typer.testing import CliRunner

    from hipad_data.cli.eval_app import app as eval_app
    from hipad_data.metrics.baselines import make_baseline

    _, specs = synth_nuscenes
    preds = tmp_path / "gt.json"
    make_baseline("gt-noise", nuscenes_cache.root, preds, None, source="nuscenes")
    r = CliRunner().invoke(eval_app, ["--pred", str(preds), "--cache", str(nuscenes_cache.root), "--metrics",
                                      "planning", "--protocol", protocol, "--csv", str(tmp_path / "t")])
    assert r.exit_code == 0, r.output
    table = pd.read_parquet(tmp_path / "t" / "planning_per_sample.parquet")
    graze_at: dict[str, int] = {}  # sample token of the graze's keyframe
    expected: dict[str, list[float]] = {}
    store = nuscenes_cache
    for spec in specs:
        clip = next(store.read(c) for c in store.clip_ids() if store.read(c).provenance.scene_name == spec.name)
        tokens = clip.keyframes.token.tolist()
        k = None
        for tr in (t for t in spec.tracks if t.role == "graze"):
            k = tr.samples[int(np.argmin(_gaps(spec, tr)))]
            graze_at[spec.name] = k
        n = len(tokens)
        for i, tok in enumerate(tokens):
            expected[tok] = [float(i + 1 + j == k or (protocol == "uniad" and i + 1 + j >= n)) for j in range(6)]
    assert len(graze_at) == 1  # scene index 2 of the five
    table = table[table["counted"] > 0]
    got = {tok: [row[f"gt_collision_{j + 1}"] for j in range(6)] for tok, row in table.set_index("token").iterrows()}
    assert got == {tok: expected[tok] for tok in got}
    assert sum(map(sum, got.values())) >= (1 if protocol == "sparsedrive" else 6)


def test_bench2drive_boxes_keep_clear_of_the_ego(tmp_path: Path) -> None:
    """Every Bench2Drive box (traffic, the parked car, the traffic light and the stop sign) keeps CLEARANCE_M from
    the ego's footprint in every 10 Hz frame, except the deliberate near miss (NEAR_MISS_M)."""
    from hipad_data.converters import bench2drive
    from hipad_data.geometry import yaw_from_quat
    from hipad_data.testing.bench2drive import generate as generate_b2d

    specs = generate_b2d(tmp_path / "data", tmp_path / "maps", n_frames=60, seed=2, images=False)
    units = {u.clip_id: u for u in bench2drive.list_units(tmp_path / "data")}
    near_misses = 0
    for cs in specs:
        clip = bench2drive.convert(units[f"b2d-{cs.folder}"])
        roles = {str(2000 + k): tr.role for k, (tr, _, _) in enumerate(cs.boxes)}
        k, a = clip.keyframes, clip.agents
        yaw = yaw_from_quat(k.ego_rotation_wxyz)
        for r in range(len(a)):
            i = int(a.frame_index[r])
            centre = k.ego_translation_m[i, :2] + EGO_FORWARD_M * np.array([math.cos(yaw[i]), math.sin(yaw[i])])
            ego = _footprint(centre, float(yaw[i]), EGO_LENGTH_M, EGO_WIDTH_M)
            box = _footprint(a.center_m[r, :2], float(a.yaw_rad[r]), float(a.size_m[r, 0]), float(a.size_m[r, 1]))
            gap = -1.0 if ego.intersects(box) else ego.distance(box)
            role = roles.get(str(a.track_id[r]), "")
            near_misses += role == "near_miss"
            assert gap >= (NEAR_MISS_M if role == "near_miss" else CLEARANCE_M) - 0.05, (cs.folder, a.track_id[r])
        assert {"traffic_light", "traffic_sign", "car"} <= set(a.category.tolist())
    assert near_misses > 0
