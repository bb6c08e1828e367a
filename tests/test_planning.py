"""Open-loop planning metrics: the reference test vector, geometry against loop references, the CLI."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from reference_planning import sparsedrive_collisions as ref_collisions
from reference_planning import sparsedrive_yaws, stp3_mean
from typer.testing import CliRunner

from hipad_data.cli.eval_app import app as eval_app
from hipad_data.metrics.planning import (
    Protocol,
    Raster,
    StepBoxes,
    aggregate,
    raster_collisions,
    sparsedrive_collisions,
    trajectory_yaw,
    unrotated_footprint,
)

E = np.array([[0.1, 0.2, 0.3, 0.4, 0.5, 0.6]])
C = np.array([[0, 0, 0, 1, 0, 0]], float)
TABLE = {  # reference/planning-metrics.md
    "uniad": ((0.2, 0.4, 0.6, 0.40), (0, 1, 0, 1 / 3)),
    "stp3": ((0.15, 0.25, 0.35, 0.25), (0, 0.25, 1 / 6, 0.1389)),
    "sparsedrive": ((0.15, 0.25, 0.35, 0.25), (0, 0.25, 1 / 6, 0.1389)),
    "bevplanner": ((0.15, 0.25, 0.35, 0.25), (0, 1, 1, 2 / 3)),
}


@pytest.mark.parametrize("protocol", list(TABLE))
def test_reference_test_vector(protocol: str) -> None:
    ok = np.ones((1, 6), bool)
    l2 = aggregate(E, ok, Protocol(protocol), "l2")
    col = aggregate(C, ok, Protocol(protocol), "collision")
    want_l2, want_col = TABLE[protocol]
    assert [l2[k] for k in ("1s", "2s", "3s", "avg")] == pytest.approx(want_l2, abs=1e-12)
    assert [col[k] for k in ("1s", "2s", "3s")] == pytest.approx(want_col[:3], abs=1e-12)
    assert col["avg"] == pytest.approx(want_col[3], abs=5e-5)


def test_stp3_mean_matches_loop_reference() -> None:
    rng = np.random.default_rng(0)
    v = rng.random((7, 6))
    got = aggregate(v, np.ones_like(v, bool), Protocol.STP3, "l2")
    for h in (1, 2, 3):
        assert got[f"{h}s"] == pytest.approx(stp3_mean(v.tolist(), 2 * h), abs=1e-12)


traj_st = st.lists(st.tuples(st.floats(-30, 30), st.floats(-30, 30)), min_size=6, max_size=6)


@settings(max_examples=60, deadline=None)
@given(traj=traj_st)
def test_trajectory_yaw_matches_reference(traj: list[tuple[float, float]]) -> None:
    got = trajectory_yaw(np.array([traj]))[0]
    np.testing.assert_allclose(np.cos(got), np.cos(sparsedrive_yaws(traj)), atol=1e-9)
    np.testing.assert_allclose(np.sin(got), np.sin(sparsedrive_yaws(traj)), atol=1e-9)


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 100_000))
def test_sparsedrive_collisions_match_shapely(seed: int) -> None:
    rng = np.random.default_rng(seed)
    s_count = 5
    traj = np.cumsum(rng.normal([2.0, 0.0], [1.0, 0.6], (s_count, 6, 2)), axis=1)
    n = 40
    sample, step = rng.integers(0, s_count, n), rng.integers(0, 6, n)
    center = traj[sample, step] + rng.normal(0, 3.0, (n, 2))
    length, width, yaw = rng.uniform(0.5, 8, n), rng.uniform(0.4, 3, n), rng.uniform(-3.2, 3.2, n)
    got = sparsedrive_collisions(traj, StepBoxes(sample, step, center, length, width, yaw))
    for s in range(s_count):
        per_step = [[(*center[i], length[i], width[i], yaw[i]) for i in range(n) if sample[i] == s and step[i] == j]
                    for j in range(6)]
        assert got[s].tolist() == ref_collisions([tuple(p) for p in traj[s]], per_step)


def test_touching_counts_as_collision() -> None:
    traj = np.array([[[10.0 * (k + 1), 0.0] for k in range(6)]])
    # ego box at step 0: centre (10.5, 0) heading 0, right edge y = -0.925; a box whose left edge is exactly there
    box = StepBoxes(np.array([0]), np.array([0]), np.array([[10.5, -0.925 - 1.0]]), np.array([4.0]),
                    np.array([2.0]), np.array([0.0]))
    assert sparsedrive_collisions(traj, box)[0, 0]


def test_raster_footprint_and_full_grid() -> None:
    foot = unrotated_footprint(0.5, 50.0)
    assert len(foot) == 32 and sorted(set(foot[:, 0].tolist())) == list(range(97, 105))
    traj = np.array([[[2.0 * (k + 1), 0.0] for k in range(6)]])
    box = StepBoxes(np.array([0]), np.array([2]), np.array([[6.5, 0.0]]), np.array([2.0]), np.array([2.0]),
                    np.array([0.0]))
    hit = raster_collisions(traj, box, Raster(0.5), rotated=False)
    assert hit[0].tolist() == [False, False, True, False, False, False]
    full = np.zeros((1, 6), bool)
    full[0, 5] = True
    assert raster_collisions(traj, box, Raster(0.5), rotated=False, full=full)[0, 5]
    far = StepBoxes(np.array([0]), np.array([2]), np.array([[6.5, 8.0]]), np.array([2.0]), np.array([2.0]),
                    np.array([0.0]))
    assert not raster_collisions(traj, far, Raster(0.1), rotated=True).any()
    assert raster_collisions(traj, box, Raster(0.1), rotated=True)[0, 2]


@pytest.fixture(scope="module")
def eval_setup(nuscenes_cache, tmp_path_factory):  # type: ignore[no-untyped-def]
    from hipad_data.gt import generate_gt, load_config
    from hipad_data.metrics.baselines import make_baseline

    tmp = tmp_path_factory.mktemp("eval")
    gt = tmp / "GT.parquet"
    generate_gt(nuscenes_cache.root, gt, load_config(None))
    preds = {k: tmp / f"{k}.json" for k in ("gt-noise", "stationary", "constant-velocity")}
    for k, p in preds.items():
        make_baseline(k, nuscenes_cache.root, p, str(gt))
    return tmp, gt, preds


def _run(*args: str):  # type: ignore[no-untyped-def]
    return CliRunner().invoke(eval_app, list(args))


def _gt_plans(gt: Path, shift: tuple[float, float] = (0.0, 0.0)) -> dict[str, object]:
    import pyarrow.parquet as pq

    rows = pq.read_table(gt).to_pylist()
    return {"results": {r["token"]: {"plan": {"temporal_2hz": (np.asarray(r["temporal_2hz"]) + shift).tolist()}}
                        for r in rows}}


@pytest.mark.parametrize("protocol", ["sparsedrive", "stp3", "uniad", "bevplanner"])
def test_gt_plans_on_the_cache(nuscenes_cache, eval_setup, protocol: str) -> None:  # type: ignore[no-untyped-def]
    """The GT moved 0.3 m forward scores L2 0.3 at every horizon (every valid step is 0.3 off); the GT itself
    collides exactly where the GT does: reported 0 where GT collisions are subtracted, and for bevplanner (which
    does not subtract) the reported rate equals the GT rate, step by step."""
    tmp, gt, _ = eval_setup
    for name, shift in (("shifted", (0.3, 0.0)), ("exact", (0.0, 0.0))):
        path = tmp / f"gt-{name}-{protocol}.json"
        path.write_text(json.dumps(_gt_plans(gt, shift)))
        out = tmp / f"report-{name}-{protocol}.json"
        r = _run("--pred", str(path), "--cache", str(nuscenes_cache.root), "--gt", str(gt), "--metrics", "planning",
                 "--protocol", protocol, "--out", str(out), "--csv", str(tmp / f"csv-{name}-{protocol}"))
        assert r.exit_code == 0, r.output
        rep = json.loads(out.read_text())["planning"]
        if name == "shifted":
            assert [rep["L2"][k] for k in ("1s", "2s", "3s", "avg")] == pytest.approx([0.3] * 4, abs=1e-9)
            continue
        import pandas as pd

        # Not vacuous: the generator's graze makes the GT itself collide (sparsedrive avg 1/69 on this cache).
        assert rep["gt_collision"]["avg"] > 0
        rows = pd.read_parquet(tmp / f"csv-{name}-{protocol}" / "planning_per_sample.parquet")
        for j in range(1, 7):
            if protocol == "bevplanner":
                assert (rows[f"collision_{j}"] == rows[f"gt_collision_{j}"]).all()
            else:
                assert (rows[f"collision_{j}"] == 0).all()
        if protocol == "bevplanner":
            assert rep["collision"] == rep["gt_collision"]


def test_lidar_frame_predictions(nuscenes_cache, eval_setup) -> None:  # type: ignore[no-untyped-def]
    """Plans in the LIDAR_TOP frame built by the loop reference of the converters' gt_ego_fut_trajs (from the
    keyframe poses, not from hipad_data's GT), moved 0.5 m along lidar x: L2 is 0.5 at every horizon only if
    the evaluator scores them against the preset's GT in the same frame."""
    from reference_hipad_gt import vad_ego_future

    from hipad_data.geometry import matrix_from_pose

    tmp, _, _ = eval_setup
    results = {}
    for c in nuscenes_cache.clip_ids():
        clip = nuscenes_cache.read(c)
        world_lidar = [matrix_from_pose(clip.keyframes.ego_translation_m[k], clip.keyframes.ego_rotation_wxyz[k])
                       @ clip.ego_from_lidar for k in range(clip.n_frames)]
        for k, tok in enumerate(clip.keyframes.token.tolist()):
            offsets, _ = vad_ego_future(world_lidar, k)
            moved = np.cumsum(offsets, axis=0) + np.array([0.5, 0.0])
            results[tok] = {"plan": {"temporal_2hz": moved.tolist()}}
    path = tmp / "lidar.json"
    path.write_text(json.dumps({"results": results}))
    for protocol in ("sparsedrive", "uniad"):
        out = tmp / f"lidar-report-{protocol}.json"
        r = _run("--pred", str(path), "--cache", str(nuscenes_cache.root), "--metrics", "planning", "--pred-frame",
                 "lidar", "--protocol", protocol, "--out", str(out))
        assert r.exit_code == 0, r.output
        rep = json.loads(out.read_text())
        assert [rep["planning"]["L2"][k] for k in ("1s", "2s", "3s", "avg")] == pytest.approx([0.5] * 4, abs=1e-9)
        assert rep["config"]["pred_frame"] == "lidar"


def test_baselines_order(nuscenes_cache, eval_setup) -> None:  # type: ignore[no-untyped-def]
    tmp, gt, preds = eval_setup
    l2 = {}
    for k, p in preds.items():
        out = tmp / f"b-{k}.json"
        r = _run("--pred", str(p), "--cache", str(nuscenes_cache.root), "--gt", str(gt), "--out", str(out),
                 "--csv", str(tmp / f"csv-{k}"))
        assert r.exit_code == 0, r.output
        l2[k] = json.loads(out.read_text())["planning"]["L2"]["avg"]
    assert l2["gt-noise"] < l2["constant-velocity"] < l2["stationary"]
    assert (tmp / "csv-gt-noise" / "planning_per_sample.parquet").exists()


def test_csv_detection_tables(nuscenes_cache, eval_setup) -> None:  # type: ignore[no-untyped-def]
    import pandas as pd

    tmp, gt, preds = eval_setup
    out = tmp / "csv-det"
    r = _run("--pred", str(preds["gt-noise"]), "--cache", str(nuscenes_cache.root), "--gt", str(gt), "--out",
             str(tmp / "det-report.json"), "--csv", str(out))
    assert r.exit_code == 0, r.output
    doc = json.loads(preds["gt-noise"].read_text())["results"]
    boxes = pd.read_parquet(out / "detection_boxes.parquet")
    assert len(boxes) == sum(len(v["boxes"]) for v in doc.values())
    for _, row in boxes.sample(20, random_state=0).iterrows():  # each row is the file's box it names
        src = doc[row["token"]]["boxes"][row["box"]]
        assert (src["detection_score"], src["detection_name"]) == (row["score"], row["class"])
    assert not boxes.loc[~boxes.kept, ["tp@0.5", "tp@1.0", "tp@2.0", "tp@4.0"]].any().any()
    assert boxes.loc[boxes["tp@2.0"], "trans_err"].between(0, 2).all()
    assert boxes.loc[~boxes["tp@2.0"], "trans_err"].isna().all()
    per = pd.read_parquet(out / "detection_per_sample.parquet")
    assert per["pred"].sum() == boxes.kept.sum() and (per["tp@2.0"] <= per["gt"]).all()
    assert per["tp@2.0"].sum() == boxes["tp@2.0"].sum()
    assert pd.read_csv(out / "detection_per_sample.csv").shape == per.shape
    assert (out / "planning_per_sample.parquet").exists() and not list(out.glob(".*tmp*"))


def test_scoring_does_not_import_pandas(nuscenes_cache, eval_setup) -> None:  # type: ignore[no-untyped-def]
    """pyarrow's pandas shim costs ~0.2 s per command; the scoring path builds and reads Arrow arrays without it."""
    import subprocess
    import sys

    _, _, preds = eval_setup
    code = ("import sys; from hipad_data.metrics.open_loop import OpenLoopOptions, evaluate_open_loop; "
            "from hipad_data.metrics.planning import Protocol; "
            "[evaluate_open_loop(sys.argv[1], sys.argv[2], OpenLoopOptions(protocol=p)) for p in Protocol]; "
            "print('pandas' in sys.modules)")
    r = subprocess.run([sys.executable, "-c", code, str(nuscenes_cache.root), str(preds["gt-noise"])],
                       capture_output=True, text=True, check=True)
    assert r.stdout.strip() == "False", r.stdout + r.stderr


def _bad(tmp: Path, results: dict, name: str) -> Path:  # type: ignore[type-arg]
    p = tmp / name
    p.write_text(json.dumps({"results": results}))
    return p


def test_bad_predictions_one_line_exit_2(nuscenes_cache, eval_setup) -> None:  # type: ignore[no-untyped-def]
    tmp, _, preds = eval_setup
    doc = json.loads(preds["gt-noise"].read_text())["results"]
    tok = next(t for t, v in doc.items() if v["boxes"])
    cases = {}
    cases["unknown token"] = ({**doc, "f" * 32: {"boxes": []}}, "f" * 32, "results")
    cases["missing token"] = ({k: v for k, v in doc.items() if k != tok}, tok, "results")
    broken = json.loads(json.dumps(doc))
    broken[tok]["boxes"][0]["translation"] = [1.0, 2.0]
    cases["wrong shape"] = (broken, tok, "boxes[0].translation")
    nan = json.loads(json.dumps(doc))
    nan[tok]["plan"]["temporal_2hz"][2] = [float("nan"), 0.0]
    cases["nan"] = (nan, tok, "plan.temporal_2hz[2]")
    cls = json.loads(json.dumps(doc))
    cls[tok]["boxes"][0]["detection_name"] = "spaceship"
    cases["unknown class"] = (cls, tok, "boxes[0].detection_name")
    many = json.loads(json.dumps(doc))
    many[tok]["boxes"] = many[tok]["boxes"][:1] * 501
    cases["too many boxes"] = (many, tok, "boxes")
    for name, (results, token, fld) in cases.items():
        path = _bad(tmp, results, name.replace(" ", "_") + ".json")
        r = _run("--pred", str(path), "--cache", str(nuscenes_cache.root))
        assert r.exit_code == 2, (name, r.output)
        lines = [ln for ln in r.output.splitlines() if ln.strip()]
        assert len(lines) == 1, (name, r.output)
        assert f"record {token}" in lines[0] and f"field {fld}" in lines[0], (name, lines[0])
    truncated = tmp / "truncated.json"
    truncated.write_text(preds["gt-noise"].read_text()[:1000])
    r = _run("--pred", str(truncated), "--cache", str(nuscenes_cache.root))
    assert r.exit_code == 2 and "truncated" in r.output
    ok = _bad(tmp, {k: v for k, v in doc.items() if k != tok}, "allow.json")
    r = _run("--pred", str(ok), "--cache", str(nuscenes_cache.root), "--allow-missing")
    assert r.exit_code == 0, r.output


@settings(max_examples=12, deadline=None)
@given(seed=st.integers(0, 100_000), rotated=st.booleans())
def test_raster_collisions_match_whole_grid_reference(seed: int, rotated: bool) -> None:
    from reference_planning import raster_collisions as ref_raster

    rng = np.random.default_rng(seed)
    traj = np.cumsum(rng.normal([2.0, 0.0], [1.0, 0.5], (2, 6, 2)), axis=1)
    n = 24
    sample, step = rng.integers(0, 2, n), rng.integers(0, 6, n)
    center = traj[sample, step] + rng.normal(0, 2.5, (n, 2))
    length, width, yaw = rng.uniform(0.5, 6, n), rng.uniform(0.4, 3, n), rng.uniform(-3.2, 3.2, n)
    res = 0.1 if rotated else 0.5
    got = raster_collisions(traj, StepBoxes(sample, step, center, length, width, yaw), Raster(res), rotated=rotated)
    for s in range(2):
        per_step = [[(*center[i], length[i], width[i], yaw[i]) for i in range(n) if sample[i] == s and step[i] == j]
                    for j in range(6)]
        assert got[s].tolist() == ref_raster([tuple(p) for p in traj[s]], per_step, res, rotated)


Q = np.pi / 4
HEADING_CASES = {  # forward-left plan -> (official, corrected) yaw per step, worked by hand from SparseDrive's get_yaw
    # |p5 - p0| = |(0.3, 0.2) - (0, 0)| = 0.36 < 0.5: every step "forward" (pi/2 in SparseDrive's lidar frame)
    "under 0.5 m": ([(0.0, 0.0), (0.1, 0.0), (0.2, 0.1), (0.1, 0.0), (0.2, 0.0), (0.3, 0.2)], [0.0] * 6, [0.0] * 6),
    # stands at (2, 0) for steps 1..3: p3 - p1 = 0 at step 2 -> lidar atan2(0, 0) = 0 = the ego's right
    "stop": ([(1.0, 0.0), (2.0, 0.0), (2.0, 0.0), (2.0, 0.0), (3.0, 0.0), (4.0, 0.0)],
             [0.0, 0.0, -np.pi / 2, 0.0, 0.0, 0.0], [0.0] * 6),
    # the last step uses p5 - p4 = 0 (one-sided): right; corrected keeps step 4's p5 - p3 = (1, 1): pi/4
    "last step": ([(1.0, 1.0), (2.0, 2.0), (3.0, 3.0), (4.0, 4.0), (5.0, 5.0), (5.0, 5.0)],
                  [Q, Q, Q, Q, Q, -np.pi / 2], [Q] * 6),
    # step 0 uses p1 - origin = 0: right; corrected has no earlier heading: forward. Step 1: p2 - p0 = (0.5, 0),
    # step 2: p3 - p1 = (2, 0), ...: forward
    "first step": ([(0.5, 0.0), (0.0, 0.0), (1.0, 0.0), (2.0, 0.0), (3.0, 0.0), (4.0, 0.0)],
                   [-np.pi / 2, 0.0, 0.0, 0.0, 0.0, 0.0], [0.0] * 6),
    # a left turn, then still for steps 2..4 (p4 - p2 = 0 at step 3): corrected keeps step 2's p3 - p1 = (0.5, 1)
    "turn then stop": ([(1.0, 0.0), (2.0, 0.5), (2.5, 1.5), (2.5, 1.5), (2.5, 1.5), (2.5, 2.5)],
                       [np.arctan2(0.5, 2.0), np.arctan2(1.5, 1.5), np.arctan2(1.0, 0.5), -np.pi / 2,
                        np.arctan2(1.0, 0.0), np.arctan2(1.0, 0.0)],
                       [np.arctan2(0.5, 2.0), np.arctan2(1.5, 1.5), np.arctan2(1.0, 0.5), np.arctan2(1.0, 0.5),
                        np.arctan2(1.0, 0.0), np.arctan2(1.0, 0.0)]),
}


@pytest.mark.parametrize("case", list(HEADING_CASES))
def test_sparsedrive_heading_quirk_hand_worked(case: str) -> None:
    from hipad_data.metrics.planning import Heading, forward_left

    plan, official, corrected = HEADING_CASES[case]
    fl = np.array([plan])
    lidar = np.array([[(0.0 - y, x) for x, y in plan]])  # the same plan as SparseDrive receives it
    for traj in (fl, forward_left(lidar, "lidar")):  # --pred-frame ego and lidar
        for heading, want in ((Heading.OFFICIAL, official), (Heading.CORRECTED, corrected)):
            got = trajectory_yaw(traj, heading)[0]
            np.testing.assert_allclose(np.cos(got), np.cos(want), atol=1e-12, err_msg=f"{case} {heading.value}")
            np.testing.assert_allclose(np.sin(got), np.sin(want), atol=1e-12, err_msg=f"{case} {heading.value}")


def test_heading_quirk_changes_the_collision() -> None:
    """The 'stop' plan at step 2: the official box points right (centre (2, -0.5), left [-2.542, 1.542]) and
    meets a 1 x 1 box at (2, -2.2) (left [-2.7, -1.7]); the corrected one (left [-0.925, 0.925]) does not."""
    from hipad_data.metrics.planning import Heading

    traj = np.array([HEADING_CASES["stop"][0]])
    box = StepBoxes(np.array([0]), np.array([2]), np.array([[2.0, -2.2]]), np.array([1.0]), np.array([1.0]),
                    np.array([0.0]))
    assert sparsedrive_collisions(traj, box, Heading.OFFICIAL)[0].tolist() == [0, 0, 1, 0, 0, 0]
    assert not sparsedrive_collisions(traj, box, Heading.CORRECTED).any()


def test_open_loop_options_validate() -> None:
    from hipad_data.errors import HipadInputError
    from hipad_data.metrics.modes import Heading, OpenLoopMetric, PredFrame
    from hipad_data.metrics.open_loop import OpenLoopOptions

    o = OpenLoopOptions(metrics=("planning",), protocol="uniad", pred_frame="lidar", heading="corrected")
    assert (o.metrics, o.protocol, o.pred_frame, o.heading) == ((OpenLoopMetric.PLANNING,), Protocol.UNIAD,
                                                                PredFrame.LIDAR, Heading.CORRECTED)
    bad = {"metrics": ("planning", "occupancy"), "protocol": "vad", "pred_frame": "camera", "heading": "up",
           "plan_key": "", "allow_missing": 1, "boundary": "yes", "tables": None, "gt_path": 3, "source": "",
           "detection": {}, "tracking": {}}
    for name, value in bad.items():
        with pytest.raises(HipadInputError) as e:
            OpenLoopOptions(**{name: value})
        assert e.value.field == ("metrics" if name == "metrics" else name), name
    for metrics in ((), "planning", None):
        with pytest.raises(HipadInputError):
            OpenLoopOptions(metrics=metrics)  # type: ignore[arg-type]


def test_heading_flag_and_bad_enum_on_the_cli(nuscenes_cache, eval_setup) -> None:  # type: ignore[no-untyped-def]
    tmp, gt, preds = eval_setup
    out = tmp / "corrected.json"
    r = _run("--pred", str(preds["gt-noise"]), "--cache", str(nuscenes_cache.root), "--gt", str(gt), "--metrics",
             "planning", "--heading", "corrected", "--out", str(out))
    assert r.exit_code == 0, r.output
    assert json.loads(out.read_text())["config"]["heading"] == "corrected"
    r = _run("--pred", str(preds["gt-noise"]), "--cache", str(nuscenes_cache.root), "--protocol", "vad")
    assert r.exit_code == 2 and "--protocol" in r.output


def test_gt_frame_mismatch_names_both_frames(nuscenes_cache, eval_setup) -> None:  # type: ignore[no-untyped-def]
    """An ego-frame GT file with --pred-frame lidar: one line naming both frames by their values (a mode printed
    as its enum member, 'PredFrame.LIDAR', is not what the user typed)."""
    _, gt, preds = eval_setup
    r = _run("--pred", str(preds["gt-noise"]), "--cache", str(nuscenes_cache.root), "--gt", str(gt), "--metrics",
             "planning", "--pred-frame", "lidar")
    lines = [ln for ln in r.output.splitlines() if ln.strip()]
    assert r.exit_code == 2 and len(lines) == 1, r.output
    assert "the GT file is in the ego frame but predictions are in the lidar frame" in lines[0], lines[0]


def test_modes_print_as_their_values() -> None:
    from hipad_data.gt.config import Frame
    from hipad_data.metrics.closed_loop.modes import ComfortMode
    from hipad_data.metrics.modes import Heading, OpenLoopMetric, PredFrame
    from hipad_data.parallel import ExecutorKind

    for mode in (Protocol.STP3, PredFrame.LIDAR, Heading.CORRECTED, OpenLoopMetric.DETECTION, Frame.LIDAR,
                 ComfortMode.CORRECTED, ExecutorKind.SERIAL):
        assert f"{mode}" == str(mode) == mode.value and mode == mode.value


def test_a_sample_with_boxes_but_no_plan_is_an_error(nuscenes_cache, eval_setup) -> None:  # type: ignore[no-untyped-def]
    tmp, gt, preds = eval_setup
    doc = json.loads(preds["gt-noise"].read_text())
    tok = next(iter(doc["results"]))
    del doc["results"][tok]["plan"]
    path = tmp / "no-plan.json"
    path.write_text(json.dumps(doc))
    r = _run("--pred", str(path), "--cache", str(nuscenes_cache.root), "--gt", str(gt))
    lines = [ln for ln in r.output.splitlines() if ln.strip()]
    assert r.exit_code == 2 and len(lines) == 1, r.output
    assert str(path) in lines[0] and f"record {tok}" in lines[0] and "field plan.temporal_2hz" in lines[0]
    out = tmp / "no-plan-report.json"
    r = _run("--pred", str(path), "--cache", str(nuscenes_cache.root), "--gt", str(gt), "--allow-missing",
             "--metrics", "planning", "--protocol", "uniad", "--out", str(out))
    assert r.exit_code == 0, r.output
    assert json.loads(out.read_text())["planning"]["n_samples"] == len(doc["results"]) - 1


def _scripted_cache(tmp: Path, duration_s: float) -> tuple[Path, Path]:
    from hipad_data.cache import ClipStore
    from hipad_data.testing.clips import make_scripted_clip

    clip = make_scripted_clip(duration_s=duration_s, clip_id=f"short-{duration_s}")
    store = ClipStore(tmp / f"cache-{duration_s}", create=True)
    store.commit([store.write_clip(clip, clip.clip_id)])
    pred = tmp / f"pred-{duration_s}.json"
    pred.write_text(json.dumps({"results": {str(t): {"plan": {"temporal_2hz": [[1.0 * (j + 1), 0.0]
                                                                              for j in range(6)]}}
                                            for t in clip.keyframes.token}}))
    return store.root, pred


def test_no_scorable_sample_is_an_error(tmp_path: Path) -> None:
    """A 2 s clip: no keyframe has 3 s of future, so no sample has 6 valid GT steps."""
    cache, pred = _scripted_cache(tmp_path, 2.0)
    r = _run("--pred", str(pred), "--cache", str(cache), "--metrics", "planning")
    lines = [ln for ln in r.output.splitlines() if ln.strip()]
    assert r.exit_code == 2 and len(lines) == 1, r.output
    assert str(cache) in lines[0] and "field temporal_2hz_valid" in lines[0] and "6 valid GT steps" in lines[0]


def test_nan_values_get_a_note(tmp_path: Path) -> None:
    """A 2.5 s clip under uniad (every sample counts): the keyframe at 0 s has GT up to 2.5 s (step 5), none has a
    3 s point, so L2 at 3 s (step 6) is NaN, and so is its mean; both are named in the notes, null in the file."""
    cache, pred = _scripted_cache(tmp_path, 2.5)
    out = tmp_path / "report.json"
    r = _run("--pred", str(pred), "--cache", str(cache), "--metrics", "planning", "--protocol", "uniad",
             "--out", str(out))
    assert r.exit_code == 0, r.output
    rep = json.loads(out.read_text())
    assert rep["planning"]["L2"]["3s"] is None and rep["planning"]["L2"]["avg"] is None
    # L2_j = |(j + 1) - 4 * 0.5 (j + 1)| = j + 1 at the valid steps; step 2 (1 s) and step 4 (2 s) are valid
    assert (rep["planning"]["L2"]["1s"], rep["planning"]["L2"]["2s"]) == pytest.approx((2.0, 4.0))
    assert rep["notes"] == ["planning.L2.3s is NaN: no scored sample has a valid GT point at step 6 (3.0 s)",
                            "planning.L2.avg is NaN: the mean of its horizons, one of which is NaN"]
