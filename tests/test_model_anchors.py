"""Anchors (issue 15 item 1): the seeded k-means, the 2 m derivation, compute / save / load / apply on a synthetic
Bench2Drive cache, the wrong-shape error and ``hipad-model anchors`` end to end.

Golden values are analytic: the k-means optimum of well-separated blobs is each blob's sample mean; the 2 m anchors
of hand-worked 5 m anchors; agent-frame rotations by quarter turns."""

from __future__ import annotations

import hashlib
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from cli_checks import assert_nothing_written, assert_one_error_line, files_under
from loader_fixtures import bench2drive_cache
from typer.testing import CliRunner

from hipad_data.cache import ClipStore
from hipad_data.errors import HipadInputError
from hipad_data.gt import GTConfig, SpatialSpec
from hipad_data.gt.writer import generate_gt
from hipad_data.model.anchors import (
    anchor_loader_config,
    compute_anchors,
    derive_2m,
    expected_shapes,
    load_anchors,
    plan_anchor,
    rotate_to_agent,
    save_anchors,
)
from hipad_data.model.config import TINY_B2D as TINY
from hipad_data.model.config import get_config
from hipad_data.model.kmeans import kmeans

runner = CliRunner()
BLOB_CENTRES = np.array([[0.0, 0.0, 0.0], [20.0, 0.0, 1.0], [0.0, -20.0, 2.0], [15.0, 15.0, -1.0]])


def _match(found: np.ndarray, truth: np.ndarray) -> np.ndarray:
    """``found`` reordered to the nearest row of ``truth`` (each used once)."""
    order = [int(np.argmin(((found - t) ** 2).sum(axis=1))) for t in truth]
    assert sorted(order) == list(range(len(truth)))
    return found[order]


def test_kmeans_recovers_blob_means_order_independent() -> None:
    rng = np.random.default_rng(3)
    labels = np.repeat(np.arange(4), 60)
    x = BLOB_CENTRES[labels] + rng.normal(0.0, 0.3, (len(labels), 3))
    means = np.stack([x[labels == c].mean(axis=0) for c in range(4)])
    for seed in (0, 1, 7):
        for perm in (np.arange(len(x)), rng.permutation(len(x))):
            res = kmeans(x[perm], 4, seed)
            np.testing.assert_allclose(_match(res.centers, means), means, atol=1e-9)
            assert res.warnings == ()
            assert res.inertia == pytest.approx(sum(((x[labels == c] - means[c]) ** 2).sum() for c in range(4)))


def _digest(seed: int) -> str:
    rng = np.random.default_rng(11)
    x = rng.normal(0.0, 5.0, (3000, 12))
    res = kmeans(x, 37, seed)
    return hashlib.sha256(res.centers.tobytes() + res.labels.tobytes()).hexdigest()


def test_kmeans_identical_across_runs_and_thread_counts() -> None:
    here = _digest(5)
    assert _digest(5) == here
    assert _digest(6) != here
    code = ("import sys; sys.path.insert(0, 'tests'); from test_model_anchors import _digest; print(_digest(5))")
    root = Path(__file__).resolve().parent.parent
    for threads in ("1", "2"):
        env = {**os.environ, "OMP_NUM_THREADS": threads, "OPENBLAS_NUM_THREADS": threads, "MKL_NUM_THREADS": threads}
        got = subprocess.run([sys.executable, "-c", code], cwd=root, env=env, capture_output=True, text=True,
                             check=True).stdout.strip()
        assert got == here, threads


def test_kmeans_fewer_samples_than_clusters_repeats_with_jitter_and_warns() -> None:
    x = np.array([[1.0, 2.0], [3.0, -4.0], [0.0, 10.0]])
    res = kmeans(x, 5, 0)
    np.testing.assert_array_equal(res.centers[:3], x)
    assert np.abs(res.centers[3:] - x[:2]).max() < 0.1
    assert not np.array_equal(res.centers[3:], x[:2])
    assert res.warnings and "3 samples for 5 clusters" in res.warnings[0]
    np.testing.assert_array_equal(kmeans(x, 5, 0).centers, res.centers)


def test_kmeans_duplicates_and_empty_clusters() -> None:
    same = np.full((10, 2), 4.0)
    np.testing.assert_array_equal(kmeans(same, 3, 0).centers, np.full((3, 2), 4.0))
    # two tight pairs and one outlier, three clusters: every cluster ends with a member
    x = np.array([[0.0, 0.0], [0.1, 0.0], [10.0, 0.0], [10.1, 0.0], [50.0, 0.0]])
    res = kmeans(x, 3, 2)
    np.testing.assert_allclose(np.sort(res.centers[:, 0]), [0.05, 10.05, 50.0])
    assert np.bincount(res.labels, minlength=3).min() >= 1
    with pytest.raises(ValueError):
        kmeans(np.zeros((0, 2)), 2)


def test_2m_anchor_of_a_straight_5m_anchor() -> None:
    straight = np.array([[[5.0, 0.0], [10.0, 0.0], [15.0, 0.0], [20.0, 0.0], [25.0, 0.0], [30.0, 0.0]]])
    want = np.array([[[5 / 6, 0.0], [10 / 6, 0.0], [2.5, 0.0], [20 / 6, 0.0], [25 / 6, 0.0], [5.0, 0.0]]])
    np.testing.assert_allclose(derive_2m(straight), want, atol=1e-12)


def test_2m_anchor_of_an_l_shaped_5m_anchor_uses_the_first_segment_only() -> None:
    # first point (3, 4) at 5 m, then a left turn: the 2 m anchor is the first segment cut into 6 equal parts
    ell = np.array([[[3.0, 4.0], [3.0, 9.0], [3.0, 14.0], [8.0, 14.0], [13.0, 14.0], [18.0, 14.0]]])
    want = np.array([[[0.5, 2 / 3], [1.0, 4 / 3], [1.5, 2.0], [2.0, 8 / 3], [2.5, 10 / 3], [3.0, 4.0]]])
    got = derive_2m(ell)
    np.testing.assert_allclose(got, want, atol=1e-12)
    np.testing.assert_allclose(np.hypot(got[0, :, 0], got[0, :, 1]), np.arange(1, 7) * 5 / 6, atol=1e-12)


def test_plan_anchor_groups_take_the_2m_or_5m_set() -> None:
    five = np.arange(TINY.num_plan_modes * 12, dtype=np.float64).reshape(TINY.num_plan_modes, 6, 2) + 1.0
    full = plan_anchor(five, TINY.plan_groups).reshape(len(TINY.plan_groups), TINY.num_plan_modes, 6, 2)
    two = derive_2m(five)
    kinds = ["2m", "2m", "5m", "5m", "2m", "2m", "2m", "5m", "5m", "5m"]  # hipad-model.md §8.5 table
    for g, kind in enumerate(kinds):
        np.testing.assert_array_equal(full[g], two if kind == "2m" else five)


def test_rotate_to_agent_quarter_turns() -> None:
    fut = np.array([[[0.0, 1.0], [0.0, 2.0]], [[-1.0, 0.0], [-3.0, 0.0]]])
    got = rotate_to_agent(fut, np.array([np.pi / 2, np.pi]))
    np.testing.assert_allclose(got, [[[1.0, 0.0], [2.0, 0.0]], [[1.0, 0.0], [3.0, 0.0]]], atol=1e-12)


@pytest.fixture(scope="module")
def b2d(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("anchors_b2d")
    _, store = bench2drive_cache(root, n_frames=61, n_clips=2)
    return store.root


def _gt_samples(cache: Path) -> dict[str, np.ndarray]:
    """Every keyframe's GT box centres within 55 m and map points, read through the loader."""
    from hipad_data.loader.gt_source import compute_clip_gt
    from hipad_data.loader.sample import build_sample

    store = ClipStore(cache)
    cfg = anchor_loader_config(TINY)
    centres, points = [], []
    for cid in store.clip_ids():
        clip = store.open(cid)
        cgt = compute_clip_gt(clip)
        for k in range(clip.n_frames):
            s = build_sample(clip, k, cgt, cfg)
            b = s["gt_boxes"]
            centres.append(b[np.hypot(b[:, 0], b[:, 1]) < 55, :3])
            points.append(s["gt_map_points"].reshape(-1, 2))
    return {"centres": np.concatenate(centres), "points": np.concatenate(points)}


def test_compute_anchors_shapes_and_ranges(b2d: Path) -> None:
    a = compute_anchors(b2d, None, TINY, seed=0)
    assert {k: v.shape for k, v in a.items()} == expected_shapes(TINY)
    assert all(v.dtype == np.float32 for v in a.values())
    gt = _gt_samples(b2d)
    lo, hi = gt["centres"].min(axis=0), gt["centres"].max(axis=0)
    det = a["det"].astype(np.float64)
    assert (det[:, :3] >= lo - 1e-4).all() and (det[:, :3] <= hi + 1e-4).all()
    np.testing.assert_array_equal(det[:, 3:], np.tile([1, 1, 1, 0, 1, 0, 0, 0], (TINY.num_det, 1)))
    assert len(np.unique(det[:, :3], axis=0)) == TINY.num_det
    # official map mode: straight axis-aligned segments of 8..20 m through centres inside the GT points' box
    seg = a["map"].reshape(TINY.num_map, TINY.map_points, 2).astype(np.float64)
    length = np.hypot(*(seg[:, -1] - seg[:, 0]).T)
    assert ((length >= 8 - 1e-4) & (length <= 20 + 1e-4)).all()
    assert ((np.ptp(seg[..., 0], axis=1) < 1e-4) | (np.ptp(seg[..., 1], axis=1) < 1e-4)).all()
    mid = seg.mean(axis=1)
    plo, phi = gt["points"].min(axis=0), gt["points"].max(axis=0)
    assert (mid >= plo - 1e-4).all() and (mid <= phi + 1e-4).all()
    # plan: the 5 m groups hold cumulative paths ~30 m long, the 2 m groups the first segment in six parts
    plan = a["plan"].reshape(len(TINY.plan_groups), TINY.num_plan_modes, 6, 2).astype(np.float64)
    np.testing.assert_allclose(plan[1], derive_2m(plan[3]), atol=1e-5)
    assert (np.hypot(*plan[3][:, -1].T) > 20).all()
    assert a["motion"].shape == (9, 6, 6, 2)
    assert any("van" in n for n in a.notes) and any("do not divide" in n for n in a.notes)
    assert a.counts["keyframes"] == 122 and a.counts["plan"] > 0


def test_compute_anchors_deterministic_seeded_and_gt_file_equal(b2d: Path, tmp_path: Path) -> None:
    a = compute_anchors(b2d, None, TINY, seed=0)
    b = compute_anchors(b2d, None, TINY, seed=0)
    for k in a:
        np.testing.assert_array_equal(a[k], b[k])
    c = compute_anchors(b2d, None, TINY, seed=1)
    assert not np.array_equal(a["det"], c["det"])
    gt = tmp_path / "GT.parquet"
    generate_gt(b2d, gt, GTConfig(), executor="serial")
    d = compute_anchors(b2d, gt, TINY, seed=0)
    for k in a:  # the GT file's positions round-trip through parquet: equal up to float noise
        np.testing.assert_allclose(a[k], d[k], atol=1e-4)
    poly = compute_anchors(b2d, None, TINY, seed=0, map_mode="polylines")
    gp = _gt_samples(b2d)["points"]
    pts = poly["map"].reshape(-1, 2)
    assert (pts >= gp.min(axis=0) - 1e-4).all() and (pts <= gp.max(axis=0) + 1e-4).all()


def test_per_command_plan_clusters_fall_back_for_absent_commands(b2d: Path) -> None:
    cfg = get_config("paper-b2d")  # 48 modes / 6 commands = 8 per command; the synthetic clips only LANEFOLLOW
    a = compute_anchors(b2d, None, cfg, seed=0)
    five = a["plan"][3 * 48:4 * 48].reshape(6, 8, 12)
    for c in (0, 1, 2, 4, 5):
        np.testing.assert_array_equal(five[c], five[0])
    assert not np.array_equal(five[3], five[0])
    assert sum("no sample of command" in n for n in a.notes) == 5


def test_save_load_apply_round_trip(b2d: Path, tmp_path: Path) -> None:
    import torch

    from hipad_data.model.anchors import apply_anchors
    from hipad_data.model.hipad import HipAD

    a = compute_anchors(b2d, None, TINY, seed=4)
    path = tmp_path / "anchors.safetensors"
    save_anchors(path, a, TINY)
    back = load_anchors(path)
    assert back.seed == 4 and back.config == "tiny-b2d" and back.notes == a.notes and back.path == str(path)
    for k in a:
        np.testing.assert_array_equal(back[k], a[k])
    model = HipAD(TINY)
    apply_anchors(model, back)
    head = model.head
    got = {"det": head.det_instance_bank.anchor, "map": head.map_instance_bank.anchor,
           "plan": head.plan_instance_bank.anchor, "motion": head.motion_anchor}
    for k, p in got.items():
        assert torch.equal(p.detach(), torch.from_numpy(a[k]))
    assert head.det_instance_bank.anchor.requires_grad and not head.motion_anchor.requires_grad
    assert [p.name for p in tmp_path.iterdir()] == ["anchors.safetensors"]


def test_wrong_shape_names_file_and_tensor(b2d: Path, tmp_path: Path) -> None:
    from safetensors.numpy import save_file

    from hipad_data.model.anchors import apply_anchors
    from hipad_data.model.hipad import HipAD

    a = compute_anchors(b2d, None, TINY, seed=0)
    bad = {k: np.asarray(v) for k, v in a.items()}
    bad["plan"] = np.zeros((48, 12), np.float32)
    path = tmp_path / "anchors.safetensors"
    save_file(bad, str(path))
    with pytest.raises(HipadInputError) as e:
        apply_anchors(HipAD(TINY), load_anchors(path))
    assert str(e.value) == f"{path}: field plan: shape (48, 12) != (40, 12) expected by config 'tiny-b2d'"
    assert "\n" not in str(e.value)
    with pytest.raises(HipadInputError, match="field plan: shape"):
        save_anchors(tmp_path / "x.safetensors", bad, TINY)
    assert not (tmp_path / "x.safetensors").exists()
    bad["plan"] = np.asarray(a["plan"])
    del bad["motion"]
    with pytest.raises(HipadInputError, match="field motion: tensor missing"):
        apply_anchors(HipAD(TINY), bad)


def test_cli_anchors_end_to_end(b2d: Path, tmp_path: Path) -> None:
    from hipad_data.cli.model_app import app

    out = tmp_path / "anchors.safetensors"
    res = runner.invoke(app, ["anchors", "--cache", str(b2d), "--config", "tiny-b2d", "--out", str(out), "--seed", "3"])
    assert res.exit_code == 0, res.output
    assert "det" in res.output and "200 x 11" in res.output and "911 box centres" not in res.stderr
    back = load_anchors(out)
    assert back.seed == 3 and back.config == "tiny-b2d"
    ref = compute_anchors(b2d, None, TINY, seed=3)
    for k in ref:
        np.testing.assert_array_equal(back[k], ref[k])


def test_cli_anchors_bad_inputs_exit_2_and_write_nothing(b2d: Path, tmp_path: Path) -> None:
    from hipad_data.cli.model_app import app

    empty = tmp_path / "empty"
    ClipStore(empty, create=True).write_index({})
    gt = tmp_path / "GT2m.parquet"
    generate_gt(b2d, gt, GTConfig(spatial=(SpatialSpec("spatial_2m", 2.0, 6),)), executor="serial")
    out = tmp_path / "anchors.safetensors"
    cases = [
        (["--cache", str(empty), "--config", "tiny-b2d"], ("no clips in the cache",), str(empty), None),
        (["--cache", str(b2d), "--gt", str(gt), "--config", "tiny-b2d"], ("no GT granularity spatial_5m",), str(gt),
         "spatial_5m"),
        (["--cache", str(b2d), "--config", "paper-nuscenes"], ("no GT map polyline of the config's map classes",
                                                               "divider"), str(b2d), "gt_map_points"),
        (["--cache", str(b2d), "--config", "huge"], ("unknown model config 'huge'",), None, "--config"),
        (["--cache", str(b2d), "--config", "tiny-b2d", "--map-mode", "both"], ("must be one of official, polylines",),
         None, "--map-mode"),
        (["--cache", str(tmp_path / "nope"), "--config", "tiny-b2d"], ("no such folder",), None, "--cache"),
    ]
    before = files_under(tmp_path, b2d)
    for args, words, file, field in cases:
        res = runner.invoke(app, ["anchors", *args, "--out", str(out)])
        assert_one_error_line(res, *words, file=file, field=field)
    assert_nothing_written(before, tmp_path, b2d, absent=(out,))
