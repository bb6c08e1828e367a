"""``hipad-data demo`` runs end to end and leaves every promised output, with values checked against the
generator's own truth (its raw files and its analytic motion), not against the toolkit's outputs."""

from __future__ import annotations

import gzip
import json
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest
from typer.testing import CliRunner

from hipad_data.cli.data_app import app
from hipad_data.testing.nuscenes.generator import SynthConfig, generate

SCENES, SAMPLES = 2, 12


def _stationary_planning(tmp: Path) -> tuple[int, dict[str, float]]:
    """What the ``stationary`` baseline must score under the sparsedrive protocol, from the analytic motion.

    The plan is the origin, so its L2 at step j (j = 1..6, 0.5 s apart) is the straight-line distance the ego
    covers from the keyframe in 0.5 j s. A sample counts only when all 6 steps lie within the scene's LIDAR_TOP
    track (its last sweep); value@h = mean over steps 1..2h of the per-step means over the counted samples.
    """
    specs = generate(tmp, SynthConfig(n_scenes=SCENES, samples_per_scene=SAMPLES, seed=0))  # the demo's scenes
    per_sample = []
    for s in specs:
        for t0 in s.sample_us:
            t = t0 + 500_000 * np.arange(1, 7)
            if t[-1] > s.sweep_us[-1]:
                continue
            xy0, _ = s.motion.pose(s.t_s(np.array([t0])))
            xy, _ = s.motion.pose(s.t_s(t))
            per_sample.append(np.linalg.norm(xy - xy0, axis=1))
    step = np.mean(per_sample, axis=0)
    return len(per_sample), {"1s": step[:2].mean(), "2s": step[:4].mean(), "3s": step.mean()}


def _check_3d_scenes(folder: Path, anns: list[dict[str, str]]) -> None:
    """export-3d wrote the middle keyframe of one nuScenes and one Bench2Drive clip; the nuScenes scene has one box
    node per annotation of its sample in the generator's raw files, and the GT waypoints."""
    trimesh = pytest.importorskip("trimesh")
    glbs = sorted(folder.glob("*.glb"))
    assert [p.name.split("-")[0] for p in glbs] == ["b2d", "nuscenes"], glbs
    for p in glbs:
        scene = trimesh.load(p, file_type="glb")
        assert scene.metadata["clip_id"] == p.stem
        boxes = scene.graph.transforms.children["boxes"]
        if p.name.startswith("nuscenes"):
            assert len(boxes) == sum(a["sample_token"] == scene.metadata["token"] for a in anns) > 0
        assert "plan/gt/temporal_2hz" in scene.graph.transforms.children["plan"]


def test_demo_end_to_end(tmp_path: Path) -> None:
    out = tmp_path / "demo"
    r = CliRunner().invoke(app, ["demo", "--out", str(out), "--scenes", str(SCENES), "--samples-per-scene",
                                 str(SAMPLES), "--workers", "1"])
    assert r.exit_code == 0, r.output
    # 2 nuScenes scenes, 1 Bench2Drive clip, 1 MCAP clip (the first nuScenes scene through export-mcap)
    assert "[3/6] validated 4 clips: every check passes" in r.output
    assert all(f"│ {s}" in r.output for s in ("bench2drive", "mcap", "nuscenes")), r.output  # the info table
    gt = pq.read_table(out / "GT.parquet")
    n_keyframes = SCENES * SAMPLES + 40 + SAMPLES
    assert gt.num_rows == n_keyframes and "spatial_2m" in gt.column_names
    assert set(gt.column("source_command").to_pylist()) == {-1, 4}  # Bench2Drive keeps its own command
    assert len(list((out / "bev").glob("*.png"))) == 4
    assert len(list((out / "nuscenes" / "samples" / "CAM_FRONT").glob("*.jpg"))) == SCENES * SAMPLES

    # The stationary baseline against the analytic motion: n_samples exact, L2 to the interpolation error of the
    # 20 Hz ego track (linear between sweeps: under 0.1 mm on these turns).
    n_samples, l2 = _stationary_planning(tmp_path / "truth")
    planning = json.loads((out / "eval" / "stationary.report.json").read_text())["planning"]
    assert planning["n_samples"] == n_samples
    for h in ("1s", "2s", "3s"):
        assert abs(planning["L2"][h] - l2[h]) < 1e-4, (h, planning["L2"][h], l2[h])
    assert abs(planning["L2"]["avg"] - np.mean(list(l2.values()))) < 1e-4
    # gt-noise: NDS is the devkit's combination of mAP and the five TP errors (nuscenes-devkit 1.2.0,
    # DetectionMetrics.nd_score: (5 mAP + sum(1 - min(1, tp))) / 10).
    det = json.loads((out / "eval" / "gt-noise.report.json").read_text())["detection"]
    tp = [det[k] for k in ("mATE", "mASE", "mAOE", "mAVE", "mAAE")]
    assert det["NDS"] == pytest.approx((5 * det["mAP"] + sum(1 - min(1.0, e) for e in tp)) / 10)

    # Exported rows, counted in the generator's raw files: one frame per keyframe; one agent row per nuScenes
    # annotation, per Bench2Drive box (the first box of a frame is the ego), and again per annotation of the scene
    # that went through MCAP.
    anns = json.loads((out / "nuscenes" / "v1.0-mini" / "sample_annotation.json").read_text())
    samples = {s["token"]: s["scene_token"] for s in json.loads((out / "nuscenes" / "v1.0-mini" /
                                                                 "sample.json").read_text())}
    scenes = {s["token"]: s["name"] for s in json.loads((out / "nuscenes" / "v1.0-mini" / "scene.json").read_text())}
    (log,) = (out / "mcap").glob("*.mcap")
    mcap_scene = log.stem.removeprefix("nuscenes-")
    b2d = sum(len(json.loads(gzip.decompress(f.read_bytes()))["bounding_boxes"]) - 1
              for f in (out / "bench2drive").glob("*/anno/*.json.gz"))
    mcap = sum(scenes[samples[a["sample_token"]]] == mcap_scene for a in anns)
    assert pq.read_table(out / "frames.parquet").num_rows == n_keyframes
    assert pq.read_table(out / "agents.parquet").num_rows == len(anns) + b2d + mcap
    assert pq.read_table(out / "map.parquet").num_rows > 0
    assert (out / "eval" / "stationary.report.json").exists()
    _check_3d_scenes(out / "3d", anns)
    # A second run resumes: the converted clips are already complete.
    r = CliRunner().invoke(app, ["demo", "--out", str(out), "--scenes", str(SCENES), "--samples-per-scene",
                                 str(SAMPLES), "--workers", "1", "--no-with-images"])
    # nuScenes units are fingerprinted by content (unchanged: skipped); Bench2Drive ones by file size and mtime,
    # and the demo rewrites those files (reconverted).
    assert r.exit_code == 0 and "(2 already complete)" in r.output, r.output
