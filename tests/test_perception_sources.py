"""Map and motion through ``hipad-eval`` on caches of each source (nuScenes 2 Hz and Bench2Drive 10 Hz
synthetic caches), the gt-noise baseline scoring every column, and the one-line errors of bad map / motion
input (file, token, field; exit 2; no report)."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from typer.testing import CliRunner

from hipad_data.cache import ClipStore
from hipad_data.categories import DETECTION_CLASSES
from hipad_data.cli.eval_app import app as eval_app
from hipad_data.clip import Clip
from hipad_data.converters.driver import run_conversion
from hipad_data.metrics.baselines import make_baseline
from hipad_data.metrics.map import MAP_CLASSES, MapConfig, map_gt
from hipad_data.metrics.motion import motion_gt
from tests.cli_checks import assert_one_error_line

runner = CliRunner()


@pytest.fixture(scope="module")
def bench2drive_cache(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """One synthetic Bench2Drive clip (10 Hz frames) with its HD map (lane lines)."""
    from hipad_data.converters import bench2drive
    from hipad_data.testing.bench2drive import generate

    root = tmp_path_factory.mktemp("mm-b2d")
    generate(root / "data", root / "data" / "maps", n_frames=30, n_clips=1, images=False)
    cache = root / "cache"
    run_conversion(bench2drive.convert, bench2drive.list_units(root / "data", maps=root / "data" / "maps"), cache,
                   executor="serial")
    return cache


def _clips(cache: Path) -> list[Clip]:
    store = ClipStore(cache)
    return [store.read(c) for c in sorted(store.clip_ids())]


def _perfect(clips: list[Clip], path: Path, frame: str = "ego") -> dict[str, Any]:
    """Predictions equal to the GT: every GT map line (distinct scores) and every box of a detection class that
    the metric scores (not known to hold zero points) with its GT future as all six modes (a step without GT
    holds the last known position)."""
    lines, tokens = map_gt(clips, MapConfig(), frame)
    results: dict[str, Any] = {t: {"boxes": [], "map": []} for t in tokens}
    for i in range(len(lines)):
        results[tokens[int(lines.sample[i])]]["map"].append(
            {"points": lines.line(i).tolist(), "label": MAP_CLASSES[int(lines.cls[i])],
             "score": 1 - i / (len(lines) + 1)})
    n_box = 0
    offset = 0
    for clip in clips:
        gt = motion_gt([clip])
        a = clip.agents
        rows = np.flatnonzero(np.isin(a.category, DETECTION_CLASSES))
        known_empty = (np.maximum(a.num_lidar_pts, 0) + np.maximum(a.num_radar_pts, 0) == 0) & (
            (a.num_lidar_pts >= 0) | (a.num_radar_pts >= 0))
        for m, r in enumerate(rows.tolist()):
            if known_empty[r]:  # the GT the metric drops: a copy would be a false positive near other GT
                continue
            fut = gt.future_m[m].copy()
            last = a.center_m[r, :2]
            for k in range(fut.shape[0]):
                last = fut[k] if gt.valid[m, k] else last
                fut[k] = last
            token = tokens[offset + int(a.frame_index[r])]
            n_box += 1
            results[token]["boxes"].append({
                "sample_token": token, "translation": a.center_m[r].tolist(), "size": a.size_m[r][[1, 0, 2]].tolist(),
                "rotation": a.rotation_wxyz[r].tolist(), "detection_name": str(a.category[r]),
                "detection_score": 1 - n_box * 1e-5, "trajs": np.repeat(fut[None], 6, axis=0).tolist()})
        offset += clip.n_frames
    path.write_text(json.dumps({"results": results}))
    return {"n_gt": {c: int((lines.cls == i).sum()) for i, c in enumerate(MAP_CLASSES)}}


def _eval(cache: Path, preds: Path, out: Path, *extra: str) -> dict[str, Any]:
    r = runner.invoke(eval_app, ["--pred", str(preds), "--cache", str(cache), "--metrics", "map,motion",
                                 "--out", str(out), "--csv", str(out.parent / "csv"), *extra])
    assert r.exit_code == 0, r.output
    return dict(json.loads(out.read_text()))


@pytest.mark.parametrize("source", ["nuscenes", "bench2drive"])
@pytest.mark.parametrize("variant", ["maptr", "sparsedrive"])
def test_perfect_predictions_through_each_source(source: str, variant: str, nuscenes_cache: ClipStore,
                                                 bench2drive_cache: Path, tmp_path: Path) -> None:
    """A copy of the GT through the CLI: AP 1 for each class with GT (0 for the others, which count in mAP),
    minADE / minFDE / MR 0 for each motion class with GT. nuScenes maps hold all three classes; Bench2Drive HD
    maps lane lines only (dividers), and its agents move at 10 Hz (futures still at 2 Hz)."""
    cache = Path(nuscenes_cache.root) if source == "nuscenes" else bench2drive_cache
    facts = _perfect(_clips(cache), tmp_path / "p.json")
    report = _eval(cache, tmp_path / "p.json", tmp_path / "r.json", "--map-variant", variant)
    m = report["map"]
    n_gt = facts["n_gt"]
    assert n_gt["divider"] > 0
    if source == "nuscenes":
        assert n_gt["ped_crossing"] > 0 and n_gt["boundary"] > 0
    else:
        assert n_gt["ped_crossing"] == 0 and n_gt["boundary"] == 0
    for c in MAP_CLASSES:
        want = 1.0 if n_gt[c] else 0.0
        # float64 VOC sums of n steps of 1/n may end a last bit below 1 (sparsedrive), as the reference's do
        assert m["per_class"][c]["AP"] == pytest.approx(want, abs=1e-12), (c, m["per_class"][c])
        assert m["per_class"][c]["n_gt"] == n_gt[c]
    assert m["mAP"] == pytest.approx(sum(1.0 for c in MAP_CLASSES if n_gt[c]) / 3)
    mo = report["motion"]
    scored = [c for c, v in mo["per_class"].items() if v["n_gt"]]
    assert "car" in scored
    for c in scored:
        assert mo["per_class"][c]["minADE"] == 0.0 and mo["per_class"][c]["MR"] == 0.0, c
    csv = tmp_path / "csv"
    assert {p.name for p in csv.iterdir()} >= {f"{t}.{e}" for t in ("map_lines", "map_per_sample", "motion_agents")
                                                for e in ("csv", "parquet")}


def test_lidar_frame_map_predictions(nuscenes_cache: ClipStore, tmp_path: Path) -> None:
    """Map lines in the LIDAR_TOP frame (x right, y forward, MapTR's 30 x 60 m patch) with --pred-frame lidar."""
    cache = Path(nuscenes_cache.root)
    clips = _clips(cache)
    _perfect(clips, tmp_path / "p.json", frame="lidar")
    ego, _ = map_gt(clips, MapConfig(), "ego")
    lidar, _ = map_gt(clips, MapConfig(), "lidar")
    assert np.abs(lidar.points_m[:, 0]).max() <= 15 + 0.2 + 1e-9 and np.abs(lidar.points_m[:, 1]).max() > 15
    assert np.abs(ego.points_m[:, 1]).max() <= 15 + 0.2 + 1e-9
    r = runner.invoke(eval_app, ["--pred", str(tmp_path / "p.json"), "--cache", str(cache), "--metrics", "map",
                                 "--pred-frame", "lidar", "--out", str(tmp_path / "r.json")])
    assert r.exit_code == 0, r.output
    m = json.loads((tmp_path / "r.json").read_text())["map"]
    assert all(v["AP"] == 1.0 for v in m["per_class"].values())  # float32 (maptr): exactly 1


@pytest.mark.parametrize("protocol", ["sparsedrive", "vip3d", "vad"])
def test_gt_noise_baseline_scores_every_column(protocol: str, nuscenes_cache: ClipStore, tmp_path: Path) -> None:
    """The gt-noise baseline has map lines and forecasts: every map and motion value is a number, and between
    perfect and useless (noise 0.15 m on map vertices, up to 0.5 m on forecasts, misses and false boxes)."""
    cache = Path(nuscenes_cache.root)
    make_baseline("gt-noise", cache, tmp_path / "p.json", seed=3)
    report = _eval(cache, tmp_path / "p.json", tmp_path / "r.json", "--motion-protocol", protocol)
    assert 0.5 < report["map"]["mAP"] < 1.0
    for c, row in report["map"]["per_class"].items():
        assert 0.3 < row["AP"] < 1.0, c
    mo = report["motion"]
    assert mo["protocol"] == protocol
    assert 0.0 < mo["minADE"] < 1.0 and 0.0 < mo["minFDE"] < 2.0 and 0.0 <= mo["MR"] < 0.5
    if protocol == "vip3d":  # every unmatched prediction costs 0.5, over the GT with a 12th step only (few in
        assert 0.0 <= mo["EPA"] < 1.0  # 10 s scenes): clamped at 0 here, as ViP3D clamps
    else:
        assert 0.05 < mo["EPA"] < 1.0
    assert not any(isinstance(v, float) and math.isnan(v) for v in (mo["minADE"], mo["EPA"]))


# ----------------------------------------------------------------------------------------------- bad input
def _box(token: str, **extra: Any) -> dict[str, Any]:
    return {"sample_token": token, "translation": [0.0, 0.0, 0.0], "size": [2.0, 4.0, 1.5],
            "rotation": [1.0, 0.0, 0.0, 0.0], "detection_name": "car", "detection_score": 0.5, **extra}


TRAJ = [[[0.0, 0.0]] * 12] * 6


@pytest.mark.parametrize(("entry", "field", "words"), [
    ({"map": [{"points": [[0, 0], [1, 1]], "label": "divider", "score": 0.5},
              {"points": [[0, 0]], "label": "divider", "score": 0.5}]}, "map[1].points", "at least 2 points"),
    ({"map": [{"points": [[0, 0], [1, 1]], "label": "lane_divider", "score": 0.5}]}, "map[0].label",
     "unknown map label"),
    ({"boxes": [_box("T", trajs=TRAJ), _box("T", trajs=[[[0.0, 0.0]] * 11 + [[float("nan"), 0.0]]] * 6)]},
     "boxes[1].trajs", "NaN"),
    ({"boxes": [_box("T", trajs=[[0.0, 0.0]] * 12)]}, "boxes[0].trajs", "K x T x 2"),
    ({"boxes": [_box("T", trajs=TRAJ), _box("T", trajs=[[[0.0, 0.0]] * 6] * 6)]}, "boxes[1].trajs", "earlier"),
    ({"boxes": [_box("T", trajs=TRAJ, traj_type="relative")]}, "boxes[0].traj_type", "global"),
], ids=["short polyline", "unknown label", "NaN trajectory", "trajs 12 x 2", "trajs of another shape",
        "unknown traj_type"])
def test_bad_map_or_motion_input_is_one_line(entry: dict[str, Any], field: str, words: str,
                                             nuscenes_cache: ClipStore, tmp_path: Path) -> None:
    cache = Path(nuscenes_cache.root)
    token = str(_clips(cache)[0].keyframes.token[1])
    doc = {"results": {token: {k: [dict(b, sample_token=token) if k == "boxes" else b for b in v]
                               for k, v in entry.items()}}}
    pred = tmp_path / "bad.json"
    pred.write_text(json.dumps(doc))
    out = tmp_path / "r.json"
    r = runner.invoke(eval_app, ["--pred", str(pred), "--cache", str(cache), "--metrics", "map,motion",
                                 "--allow-missing", "--out", str(out)])
    assert_one_error_line(r, words, file=pred, record=token, field=field)
    assert not out.exists()


def test_fast_reader_reads_forecasts_as_the_slow_reader(nuscenes_cache: ClipStore, tmp_path: Path) -> None:
    """Boxes with ``trajs`` (global and offset, with and without mode scores) go through the columnar reader,
    which gives the record-by-record reader's arrays; a file with ``map`` lines goes record by record."""
    from hipad_data.metrics.prediction_scan import scan_boxes
    from hipad_data.metrics.predictions import _validate_slowly, load_predictions

    path = tmp_path / "p.json"
    make_baseline("gt-noise", Path(nuscenes_cache.root), path, seed=4)
    doc = json.loads(path.read_text())
    assert scan_boxes(path, 500) is None  # it has map lines
    plain: dict[str, Any] = {"results": {}}
    for k, (t, v) in enumerate(doc["results"].items()):
        boxes = []
        for j, b in enumerate(v["boxes"]):
            b = dict(b)
            if (k + j) % 2:  # every other box as offsets from its centre, with mode scores
                b["trajs"] = (np.asarray(b["trajs"]) - np.asarray(b["translation"][:2])).tolist()
                b["traj_type"], b["traj_scores"] = "offset", [0.5] * len(b["trajs"])
            else:
                b["traj_type"] = "global"
            boxes.append(b)
        plain["results"][t] = boxes
    for v in plain["results"].values():
        for b in v:
            b.setdefault("traj_scores", [0.1] * len(b["trajs"]))
    path.write_text(json.dumps(plain))
    fast = scan_boxes(path, 500)
    assert fast is not None and fast["trajs_m"].shape[1:] == (6, 12, 2)
    slow = _validate_slowly(plain, path, 500)
    assert slow.trajs_m is not None and slow.traj_scores is not None
    np.testing.assert_allclose(fast["trajs_m"], slow.trajs_m, rtol=0, atol=1e-9)  # offsets + centre: same sums
    assert np.array_equal(fast["traj_scores"], slow.traj_scores)
    loaded = load_predictions(path)
    assert loaded.trajs_m is not None and np.array_equal(loaded.trajs_m, fast["trajs_m"])
