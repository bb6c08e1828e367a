"""Detection through a cache of each source (nuScenes, Bench2Drive, MCAP), the config's key order, and the
invariance of a scene scored through its nuScenes clip and through its MCAP clip.

Perfect predictions (a copy of every GT box the devkit can score) have answers known by hand: AP 1 and TP errors 0
for a class with GT, AP 0 and TP errors 1 for a class without (the devkit's "no predictions" curves), AVE 1 and
AAE 1 for a class none of whose matches has a finite velocity / a GT attribute (the devkit's nan-aware running
mean of all-NaN is ones), NaN for the undefined ones (cones: AVE, AAE, AOE; barriers: AVE, AAE). Which GT boxes
the devkit scores is decided here by a loop of our own (:func:`_kept`), independent of hipad_data's filters.
"""

from __future__ import annotations

import dataclasses
import gzip
import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from typer.testing import CliRunner

from hipad_data._arrays import strings
from hipad_data.cache import ClipStore
from hipad_data.categories import DETECTION_CLASSES
from hipad_data.cli.eval_app import app as eval_app
from hipad_data.clip import Clip
from hipad_data.converters.driver import run_conversion
from hipad_data.metrics.baselines import make_baseline
from hipad_data.metrics.open_loop import OpenLoopOptions, evaluate_open_loop

runner = CliRunner()
#: nuscenes-devkit 1.2.0 eval/detection/configs/detection_cvpr_2019.json, as the devkit ships it.
DEVKIT_CVPR_2019: dict[str, Any] = {
    "class_range": {"car": 50, "truck": 50, "bus": 50, "trailer": 50, "construction_vehicle": 50, "pedestrian": 40,
                    "motorcycle": 40, "bicycle": 40, "traffic_cone": 30, "barrier": 30},
    "dist_fcn": "center_distance", "dist_ths": [0.5, 1.0, 2.0, 4.0], "dist_th_tp": 2.0, "min_recall": 0.1,
    "min_precision": 0.1, "max_boxes_per_sample": 500, "mean_ap_weight": 5}
UNDEFINED = {"traffic_cone": ("AAE", "AVE", "AOE"), "barrier": ("AAE", "AVE")}
RACK = "static_object.bicycle_rack"


# ---------------------------------------------------------------------------------------------------- fixtures
@pytest.fixture(scope="module")
def nuscenes_and_mcap(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """One cache holding 2 synthetic nuScenes scenes and the same scenes through export-mcap and convert mcap.
    Every annotation gets at least one lidar point, so that both sources score the same GT boxes (the MCAP
    layout carries no point counts; a nuScenes box without points is dropped, its MCAP twin kept)."""
    pytest.importorskip("mcap_protobuf")
    from hipad_data.converters import nuscenes
    from hipad_data.converters.mcap import nuscenes2mcap
    from hipad_data.export.mcap import write_clip_mcap
    from hipad_data.testing.nuscenes.generator import SynthConfig, generate

    root = tmp_path_factory.mktemp("det-sources")
    generate(root / "data", SynthConfig(n_scenes=2, samples_per_scene=16, seed=3))
    ann_path = root / "data" / "v1.0-mini" / "sample_annotation.json"
    anns = json.loads(ann_path.read_text())
    for a in anns:
        a["num_lidar_pts"] = max(1, a["num_lidar_pts"])
    ann_path.write_text(json.dumps(anns))
    cache = root / "cache"
    run_conversion(nuscenes.convert, nuscenes.list_units(root / "data", "v1.0-mini"), cache, executor="serial")
    store = ClipStore(cache)
    logs = []
    for c in store.clip_ids():
        log = root / "mcap" / f"{c}.mcap"
        log.parent.mkdir(parents=True, exist_ok=True)
        write_clip_mcap(store.read(c), log)
        logs.append(log)
    run_conversion(nuscenes2mcap.convert, nuscenes2mcap.list_units(logs), cache, executor="serial")
    return cache


@pytest.fixture(scope="module")
def bench2drive_cache(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """One synthetic Bench2Drive clip; the walkers' boxes lose ``num_points`` (as real Bench2Drive props may),
    so that they have no point count at all (lidar unknown, and Bench2Drive has no radar)."""
    from hipad_data.converters import bench2drive
    from hipad_data.testing.bench2drive import generate

    root = tmp_path_factory.mktemp("det-b2d")
    generate(root / "data", root / "data" / "maps", n_frames=30, n_clips=1, images=False)
    for f in sorted((root / "data").glob("*/anno/*.json.gz")):
        frame = json.loads(gzip.decompress(f.read_bytes()))
        for b in frame["bounding_boxes"]:
            if b["class"] == "walker":
                b.pop("num_points", None)
        f.write_bytes(gzip.compress(json.dumps(frame).encode()))
    cache = root / "cache"
    run_conversion(bench2drive.convert, bench2drive.list_units(root / "data", maps=root / "data" / "maps"), cache,
                   executor="serial")
    return cache


def _clips(cache: Path, source: str) -> list[Clip]:
    store = ClipStore(cache)
    return [store.read(c) for c, r in sorted(store.rows().items()) if r.source == source]


# ------------------------------------------------------------------------------------------- the reference
def _known_zero(lidar: int, radar: int) -> bool:
    """The box is known to hold no point: every known count is 0 and at least one is known."""
    known = [n for n in (lidar, radar) if n >= 0]
    return bool(known) and sum(known) == 0


def _in_box(p: np.ndarray, center: np.ndarray, lwh: np.ndarray, q: np.ndarray) -> bool:
    w, x, y, z = q / np.linalg.norm(q)
    rot = np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                    [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                    [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])
    local = rot.T @ (p - center)
    return bool((np.abs(local) <= lwh / 2 + 1e-9).all())


def _kept(clip: Clip) -> list[int]:
    """Agent rows the devkit scores: a detection class, within the class range of the keyframe's ego position
    (strict), not known to hold no point, no bicycle / motorcycle inside a bike rack of its keyframe."""
    a = clip.agents
    out = []
    for r in range(len(a)):
        name = str(a.category[r])
        if name not in DETECTION_CLASSES or _known_zero(int(a.num_lidar_pts[r]), int(a.num_radar_pts[r])):
            continue
        k = int(a.frame_index[r])
        if math.dist(a.center_m[r, :2], clip.keyframes.ego_translation_m[k, :2]) >= \
                DEVKIT_CVPR_2019["class_range"][name]:
            continue
        racks = [j for j in range(len(a)) if a.frame_index[j] == k and a.source_category[j] == RACK]
        if name in ("bicycle", "motorcycle") and any(
                _in_box(a.center_m[r], a.center_m[j], a.size_m[j], a.rotation_wxyz[j]) for j in racks):
            continue
        out.append(r)
    return out


def _perfect(clips: list[Clip], path: Path) -> dict[str, Any]:
    """A copy of every GT box of a detection class that is not known to hold no point, in file order by
    keyframe, with distinct scores (descending in file order): with equal scores the devkit's interpolation of the
    running mean at the confidences keeps only the first visited match's error, and a wrong error elsewhere would
    go unseen. The velocity is left out where the GT has none and on every other car (no velocity: NaN). Returns
    the expected counts and, per class, which facts decide the TP errors."""
    results: dict[str, list[dict[str, Any]]] = {}
    cars = no_velocity = n_boxes = 0
    kept_rows = {id(c): set(_kept(c)) for c in clips}
    facts = {c: {"gt": 0, "velocity": False, "attribute": False} for c in DETECTION_CLASSES}
    counts = {"gt_boxes": 0, "gt_boxes_unknown_points": 0, "gt_boxes_without_attribute": 0}
    for clip in clips:
        a = clip.agents
        for k, token in enumerate(clip.keyframes.token.tolist()):
            results[token] = []
            for r in range(clip.agents_at(k).start, clip.agents_at(k).stop):
                name = str(a.category[r])
                if name not in DETECTION_CLASSES or _known_zero(int(a.num_lidar_pts[r]), int(a.num_radar_pts[r])):
                    continue
                box = {"sample_token": token, "translation": a.center_m[r].tolist(),
                       "size": a.size_m[r][[1, 0, 2]].tolist(), "rotation": a.rotation_wxyz[r].tolist(),
                       "detection_name": name, "detection_score": 1.0 - 1e-5 * n_boxes,
                       "attribute_name": str(a.attribute[r])}
                n_boxes += 1
                has_v = bool(np.isfinite(a.velocity_mps[r]).all())
                if name == "car":
                    cars += 1
                    has_v = has_v and cars % 2 == 0
                if has_v:
                    box["velocity"] = a.velocity_mps[r].tolist()
                else:
                    no_velocity += 1
                results[token].append(box)
                if r in kept_rows[id(clip)]:
                    f = facts[name]
                    f["gt"] += 1
                    f["velocity"] = bool(f["velocity"] or has_v)
                    f["attribute"] = bool(f["attribute"] or a.attribute[r] != "")
                    counts["gt_boxes"] += 1
                    counts["gt_boxes_unknown_points"] += int(a.num_lidar_pts[r] < 0 and a.num_radar_pts[r] < 0)
                    counts["gt_boxes_without_attribute"] += int(a.attribute[r] == "" and name not in UNDEFINED)
    path.write_text(json.dumps({"meta": {"use_lidar": True}, "results": results}))
    return {"facts": facts, "counts": {**counts, "pred_boxes_without_velocity": no_velocity}}


def _expected(facts: dict[str, dict[str, Any]]) -> dict[str, Any]:
    per_class = {}
    for c, f in facts.items():
        has = f["gt"] > 0
        row = {"AP": float(has), **{f"AP@{th:.1f}": float(has) for th in DEVKIT_CVPR_2019["dist_ths"]},
               "ATE": 1 - has, "ASE": 1 - has, "AOE": 1 - has, "AVE": float(not (has and f["velocity"])),
               "AAE": float(not (has and f["attribute"]))}
        row.update({m: math.nan for m in UNDEFINED.get(c, ())})
        per_class[c] = row
    mean = {f"m{m}": float(np.nanmean([r[m] for r in per_class.values()])) for m in ("ATE", "ASE", "AOE", "AVE",
                                                                                    "AAE")}
    m_ap = float(np.mean([r["AP"] for r in per_class.values()]))
    nds = (5 * m_ap + sum(max(0.0, 1 - v) for v in mean.values())) / 10
    return {"mAP": m_ap, "NDS": nds, **mean, "per_class": per_class}


def _assert_report(got: dict[str, Any], want: dict[str, Any]) -> None:
    def same(a: float, b: float) -> bool:
        return (math.isnan(a) and math.isnan(b)) or abs(a - b) <= 1e-9

    bad = [k for k in ("mAP", "NDS", "mATE", "mASE", "mAOE", "mAVE", "mAAE") if not same(got[k], want[k])]
    bad += [f"{c}.{m}: {got['per_class'][c][m]} != {v}" for c, row in want["per_class"].items()
            for m, v in row.items() if not same(got["per_class"][c][m], v)]
    assert bad == []


@pytest.mark.parametrize("source", ["nuscenes", "mcap", "bench2drive"])
def test_each_metric_through_each_source(source: str, nuscenes_cache: ClipStore, nuscenes_and_mcap: Path,
                                         bench2drive_cache: Path, tmp_path: Path) -> None:
    """Perfect predictions through a cache of each source give the hand-known report, and the counts of what
    the devkit's rules could not see. nuScenes (tests/conftest.py): boxes with no lidar and no radar point are
    dropped. MCAP: no point counts (every box kept, counted as unknown) and no attributes (AAE 1 for every class
    with attributes, the devkit's rule for GT without one). Bench2Drive: CARLA's lidar count decides (a box with 0
    lidar points is dropped), walkers without a count are kept; no attributes either."""
    cache = {"nuscenes": Path(nuscenes_cache.root), "mcap": nuscenes_and_mcap,
             "bench2drive": bench2drive_cache}[source]
    clips = _clips(cache, source)
    preds = tmp_path / "perfect.json"
    want = _perfect(clips, preds)
    report, _ = evaluate_open_loop(cache, preds, OpenLoopOptions(metrics=("detection",), source=source))
    d = report["detection"]
    _assert_report(d, _expected(want["facts"]))
    assert {k: d[k] for k in want["counts"]} == want["counts"]
    c = want["counts"]
    assert len(d["notes"]) == sum(bool(c[k]) for k in ("gt_boxes_unknown_points", "gt_boxes_without_attribute",
                                                       "pred_boxes_without_velocity"))
    # What each source exercises (so that the test keeps meaning what it says):
    classes_with_gt = sum(f["gt"] > 0 for f in want["facts"].values())
    assert classes_with_gt >= 3 and c["pred_boxes_without_velocity"] > 0
    if source == "nuscenes":
        assert c["gt_boxes_unknown_points"] == 0 and c["gt_boxes_without_attribute"] == 0
        a = clips[0].agents
        assert ((a.num_lidar_pts + a.num_radar_pts) == 0).any()  # the known-zero boxes are there, and dropped
    elif source == "mcap":
        assert c["gt_boxes_unknown_points"] == c["gt_boxes"] and c["gt_boxes_without_attribute"] > 0
    else:
        a = clips[0].agents
        assert 0 < c["gt_boxes_unknown_points"] < c["gt_boxes"]
        assert ((a.num_lidar_pts == 0) & np.isin(a.category, DETECTION_CLASSES)).any()  # known zero: dropped


def _tokens_by_time(src: list[Clip], dst: list[Clip]) -> dict[str, str]:
    """nuScenes sample token -> the MCAP clip's keyframe token at the same timestamp."""
    at = {int(t): str(tok) for c in dst for t, tok in zip(c.keyframes.timestamp_ns, c.keyframes.token, strict=True)}
    return {str(tok): at[int(t)] for c in src for t, tok in zip(c.keyframes.timestamp_ns, c.keyframes.token,
                                                                 strict=True)}


def test_same_scene_through_nuscenes_and_mcap(nuscenes_and_mcap: Path, tmp_path: Path) -> None:
    """The same noisy predictions (gt-noise baseline), scored through the nuScenes clips and through their MCAP
    twins (tokens mapped by timestamp). mAP, every AP and mATE / mASE / mAOE are the same. What differs is what
    the MCAP layout does not carry, and only that: point counts (every box unknown, kept; here every nuScenes box
    has points, so the same boxes are scored), attributes (none: AAE 1.0 for every class with attributes) and
    velocities (recomputed by the MCAP converter by centred differences, without the devkit's gap rules). The
    nuScenes clips with exactly those three fields replaced by the MCAP clips' values (counts -1, attributes '',
    velocities matched by box token) give the MCAP report number for number."""
    cache = nuscenes_and_mcap
    nus, mc = _clips(cache, "nuscenes"), _clips(cache, "mcap")
    preds = tmp_path / "noisy.json"
    make_baseline("gt-noise", cache, preds, seed=1, source="nuscenes")
    doc = json.loads(preds.read_text())
    to_mcap = _tokens_by_time(nus, mc)
    twin = tmp_path / "noisy_mcap.json"
    twin.write_text(json.dumps({"results": {to_mcap[t]: [dict(b, sample_token=to_mcap[t]) for b in v["boxes"]]
                                            for t, v in doc["results"].items()}}))
    opts = OpenLoopOptions(metrics=("detection",))
    r_nus = evaluate_open_loop(cache, preds, dataclasses.replace(opts, source="nuscenes"))[0]["detection"]
    r_mc = evaluate_open_loop(cache, twin, dataclasses.replace(opts, source="mcap"))[0]["detection"]
    assert r_nus["mAP"] == r_mc["mAP"] and r_nus["gt_boxes"] == r_mc["gt_boxes"]
    for k in ("mATE", "mASE", "mAOE"):
        assert r_nus[k] == r_mc[k], k
    for c in DETECTION_CLASSES:
        for k in ("AP", "AP@0.5", "AP@1.0", "AP@2.0", "AP@4.0", "ATE", "ASE"):
            assert r_nus["per_class"][c][k] == r_mc["per_class"][c][k], (c, k)
        if c not in UNDEFINED:
            assert r_mc["per_class"][c]["AAE"] == 1.0 and r_nus["per_class"][c]["AAE"] < 1.0, c
    assert r_mc["mAAE"] == 1.0 and r_mc["gt_boxes_unknown_points"] == r_mc["gt_boxes"]
    assert r_nus["gt_boxes_unknown_points"] == 0 and r_mc["mAVE"] != r_nus["mAVE"]
    # The nuScenes clips stripped of what MCAP lacks: the MCAP report exactly.
    stripped = ClipStore(tmp_path / "stripped", create=True)
    rows = []
    for n_clip, m_clip in zip(nus, mc, strict=True):
        a, b = n_clip.agents, m_clip.agents
        vel = {str(t): v for t, v in zip(b.token, b.velocity_mps, strict=True)}
        m = len(a)
        agents = dataclasses.replace(a, num_lidar_pts=np.full(m, -1, np.int32), num_radar_pts=np.full(m, -1, np.int32),
                                     attribute=strings([""] * m),
                                     velocity_mps=np.array([vel[str(t)] for t in a.token]).reshape(m, 2))
        rows.append(stripped.write_clip(dataclasses.replace(n_clip, agents=agents), "stripped"))
    stripped.commit(rows)
    r_str = evaluate_open_loop(tmp_path / "stripped", preds, opts)[0]["detection"]
    assert json.dumps(r_str, sort_keys=True) == json.dumps(r_mc, sort_keys=True)


# ------------------------------------------------------------------------------------------- config order
def _eval_cli(cache: Path, preds: Path, config: Path | None, out: Path) -> tuple[bytes, dict[str, bytes]]:
    r = runner.invoke(eval_app, ["--pred", str(preds), "--cache", str(cache), "--metrics", "detection",
                                 *(["--config", str(config)] if config else []), "--csv", str(out / "csv"),
                                 "--out", str(out / "r.json")])
    assert r.exit_code == 0, r.output
    return (out / "r.json").read_bytes(), {p.name: p.read_bytes() for p in sorted((out / "csv").iterdir())}


def test_permuted_config_gives_identical_report(nuscenes_cache: ClipStore, tmp_path: Path) -> None:
    """The devkit's detection_cvpr_2019 config as shipped, with its keys sorted and reversed, and no --config at
    all (the built-in defaults are the same values): byte-identical report.json (config echo included) and --csv
    tables through hipad-eval. (Before the fix, class indices came from the key order: the sorted config turned
    mAP 0.75 into 0.16.)"""
    cache = Path(nuscenes_cache.root)
    preds = tmp_path / "p.json"
    make_baseline("gt-noise", cache, preds, seed=2)
    outs = []
    for name, order in (("devkit", list(DEVKIT_CVPR_2019["class_range"])),
                        ("sorted", sorted(DEVKIT_CVPR_2019["class_range"])),
                        ("reversed", list(reversed(DEVKIT_CVPR_2019["class_range"])))):
        cfg = {**DEVKIT_CVPR_2019, "class_range": {c: DEVKIT_CVPR_2019["class_range"][c] for c in order}}
        cfg = dict(reversed(list(cfg.items()))) if name == "reversed" else cfg  # top-level order too
        path = tmp_path / f"{name}.json"
        path.write_text(json.dumps(cfg, indent=2))
        (tmp_path / name).mkdir()
        outs.append(_eval_cli(cache, preds, path, tmp_path / name))
    (tmp_path / "default").mkdir()
    outs.append(_eval_cli(cache, preds, None, tmp_path / "default"))
    report, tables = outs[0]
    assert set(tables) == {f"detection_{t}.{e}" for t in ("boxes", "per_sample") for e in ("csv", "parquet")}
    for other in outs[1:]:
        assert other[0] == report
        assert other[1] == tables
    d = json.loads(report)
    assert list(d["config"]["detection"]["class_range"]) == list(DETECTION_CLASSES)
    assert list(d["detection"]["per_class"]) == list(DETECTION_CLASSES)
    # Not a vacuous comparison: the noisy copy of the GT scores well (the sorted config used to give 0.16).
    assert d["detection"]["mAP"] > 0.5


@pytest.mark.parametrize(("change", "field"), [
    ({"class_range": {k: v for k, v in DEVKIT_CVPR_2019["class_range"].items() if k != "barrier"}}, "class_range"),
    ({"class_range": {**DEVKIT_CVPR_2019["class_range"], "ufo": 10}}, "class_range"),
    ({"class_range": {**DEVKIT_CVPR_2019["class_range"], "car": "far"}}, "class_range.car"),
    ({"class_range": {**DEVKIT_CVPR_2019["class_range"], "car": 0}}, "class_range"),
    ({"dist_fcn": "iou"}, "dist_fcn"),
    ({"dist_ths": []}, "dist_ths"),
    ({"dist_th_tp": 3.0}, "dist_th_tp"),
    ({"min_recall": 1.5}, "min_recall"),
    ({"mean_ap_weight": 2.5}, "mean_ap_weight"),
    ({"max_boxes_per_sample": 0}, "max_boxes_per_sample"),
], ids=["class missing", "unknown class", "range not a number", "range zero", "dist_fcn", "no thresholds",
        "tp threshold", "min_recall", "weight", "max boxes"])
def test_bad_config_is_one_line(change: dict[str, Any], field: str, nuscenes_cache: ClipStore,
                                tmp_path: Path) -> None:
    """A devkit config with a bad field: exit 2, one line naming the config file and the field, no report."""
    path = tmp_path / "cfg.json"
    path.write_text(json.dumps({**DEVKIT_CVPR_2019, **change}))
    out = tmp_path / "r.json"
    pred = tmp_path / "preds.json"  # must exist: the CLI checks every input path before reading the config
    pred.write_text('{"results": {}}')
    r = runner.invoke(eval_app, ["--pred", str(pred), "--cache", str(nuscenes_cache.root),
                                 "--metrics", "detection", "--config", str(path), "--out", str(out)])
    assert r.exit_code == 2, r.output
    lines = [ln for ln in r.output.splitlines() if ln.strip()]
    assert len(lines) == 1 and str(path) in lines[0] and f"field {field}:" in lines[0], r.output
    assert not out.exists()
