"""Reference check: ``hipad-eval --metrics detection`` equals nuscenes-devkit 1.2.0 ``DetectionEval`` to 1e-9.

    python benchmarks/detection_reference_check.py [--venv .venv-devkit] [--write-golden]

Synthesises a v1.0-mini dataset (seed 11, 6 scenes x 30 samples), converts its mini_val scenes, builds five
prediction sets (``prediction_sets``: a perfect copy of every GT box including the zero-point ones, with equal
scores; GT with noise, misses and false positives; the same with whole classes absent; false positives only; the
noisy set with every third box's velocity left out), runs the devkit's ``DetectionEval`` on each in its own
virtual environment and ``hipad-eval`` here, and compares every reported number (mAP, NDS, the five mTP errors,
per-class AP at each threshold, per-class TP errors). The devkit rejects a box without velocity (KeyError), so it
reads a copy where those velocities are NaN (``devkit_inputs``), which is what hipad-eval reads them as. Every
set is scored here twice more, with the devkit config's ``class_range`` keys sorted and reversed: the numbers
must not move.
``--write-golden`` stores the devkit's numbers in tests/golden/detection_devkit.json, which the test suite
checks without the devkit.
"""

from __future__ import annotations

import argparse
import json
import math
import subprocess
import sys
import tempfile
import textwrap
from pathlib import Path
from typing import Any

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(Path(__file__).resolve().parent))
from nuscenes_reference_check import ensure_venv  # noqa: E402

GOLDEN = REPO / "tests" / "golden" / "detection_devkit.json"
SYNTH = {"version": "v1.0-mini", "scenes": 6, "samples": 30, "seed": 11}
DEVKIT_SIDE = textwrap.dedent('''
    import json, sys
    from nuscenes.nuscenes import NuScenes
    from nuscenes.eval.detection.config import config_factory
    from nuscenes.eval.detection.evaluate import DetectionEval
    dataroot, out = sys.argv[1], sys.argv[2]
    nusc = NuScenes("v1.0-mini", dataroot, verbose=False)
    res = {}
    for path in sys.argv[3:]:
        ev = DetectionEval(nusc, config_factory("detection_cvpr_2019"), path, "mini_val", out, verbose=False)
        metrics, _ = ev.evaluate()
        res[path.rsplit("/", 1)[-1]] = metrics.serialize()
    json.dump(res, open(out + "/devkit.json", "w"))
''')


def prediction_sets(cache: Path, out_dir: Path) -> list[Path]:
    """Four deterministic prediction files for the cache's keyframes."""
    from hipad_data.cache import ClipStore
    from hipad_data.categories import DETECTION_CLASSES
    from hipad_data.metrics.baselines import make_baseline

    store = ClipStore(cache)
    perfect: dict[str, Any] = {}
    for c in store.clip_ids():
        clip = store.read(c)
        a = clip.agents
        for k, token in enumerate(clip.keyframes.token.tolist()):
            sl = clip.agents_at(k)
            perfect[token] = [
                {"sample_token": token, "translation": a.center_m[r].tolist(), "size": a.size_m[r][[1, 0, 2]].tolist(),
                 "rotation": a.rotation_wxyz[r].tolist(), "velocity": np.nan_to_num(a.velocity_mps[r]).tolist(),
                 "detection_name": str(a.category[r]), "detection_score": 1.0, "attribute_name": str(a.attribute[r])}
                for r in range(sl.start, sl.stop) if a.category[r] in DETECTION_CLASSES]
    meta = {"use_camera": False, "use_lidar": True, "use_radar": False, "use_map": False, "use_external": False}
    paths = []
    p = out_dir / "perfect.json"
    p.write_text(json.dumps({"meta": meta, "results": perfect}))
    paths.append(p)
    noisy = out_dir / "noisy.json"
    make_baseline("gt-noise", cache, noisy, seed=1)
    doc = json.loads(noisy.read_text())
    nuscenes_doc = {"meta": meta, "results": {t: v["boxes"] for t, v in doc["results"].items()}}
    noisy.write_text(json.dumps(nuscenes_doc))
    paths.append(noisy)
    partial = out_dir / "missing_classes.json"
    drop = {"truck", "bicycle", "barrier"}
    partial.write_text(json.dumps({"meta": meta, "results": {
        t: [b for b in v if b["detection_name"] not in drop] for t, v in nuscenes_doc["results"].items()}}))
    paths.append(partial)
    fps = out_dir / "false_positives.json"
    fps.write_text(json.dumps({"meta": meta, "results": {
        t: [b for b in v if b["detection_score"] < 0.5] for t, v in nuscenes_doc["results"].items()}}))
    paths.append(fps)
    no_vel = out_dir / "no_velocity.json"
    results = {t: [dict(b) for b in v] for t, v in nuscenes_doc["results"].items()}
    for i, b in enumerate(b for v in results.values() for b in v):
        if i % 3 == 0:
            del b["velocity"]
    no_vel.write_text(json.dumps({"meta": meta, "results": results}))
    paths.append(no_vel)
    return paths


def devkit_inputs(preds: list[Path], out_dir: Path) -> list[Path]:
    """The files as the devkit must read them (same names, in ``out_dir``): a box without velocity gets NaN."""
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = []
    for p in preds:
        doc = json.loads(p.read_text())
        for boxes in doc["results"].values():
            for b in boxes:
                b.setdefault("velocity", [math.nan, math.nan])
        q = out_dir / p.name
        q.write_text(json.dumps(doc))
        paths.append(q)
    return paths


def permuted_configs(out_dir: Path) -> list[Path]:
    """The devkit's detection_cvpr_2019 config with its class_range keys sorted, and reversed."""
    from hipad_data.metrics.detection.config import DetectionConfig

    base = DetectionConfig().to_dict()
    paths = []
    for name, key in (("sorted", sorted), ("reversed", lambda ks: list(reversed(list(ks))))):
        cfg = {**base, "class_range": {k: base["class_range"][k] for k in key(base["class_range"])}}
        p = out_dir / f"config_{name}.json"
        p.write_text(json.dumps(cfg))
        paths.append(p)
    return paths


def ours(cache: Path, pred: Path, config: Path | None = None) -> dict[str, Any]:
    from hipad_data.metrics.detection.config import load_detection_config
    from hipad_data.metrics.open_loop import OpenLoopOptions, evaluate_open_loop

    opts = OpenLoopOptions(metrics=("detection",), detection=load_detection_config(config))
    report, _ = evaluate_open_loop(cache, pred, opts)
    return dict(report["detection"])


def devkit_flat(m: dict[str, Any]) -> dict[str, float]:
    """The devkit's serialized metrics -> the names hipad-eval reports."""
    short = {"trans_err": "ATE", "scale_err": "ASE", "orient_err": "AOE", "vel_err": "AVE", "attr_err": "AAE"}
    flat = {"mAP": m["mean_ap"], "NDS": m["nd_score"]}
    flat.update({f"m{short[k]}": v for k, v in m["tp_errors"].items()})
    for cls, aps in m["label_aps"].items():
        flat[f"{cls}.AP"] = m["mean_dist_aps"][cls]
        for th, v in aps.items():
            flat[f"{cls}.AP@{float(th):.1f}"] = v
        for k, v in m["label_tp_errors"][cls].items():
            flat[f"{cls}.{short[k]}"] = v
    return flat


def ours_flat(d: dict[str, Any]) -> dict[str, float]:
    flat = {k: v for k, v in d.items() if k != "per_class"}
    for cls, row in d["per_class"].items():
        flat.update({f"{cls}.{k}": v for k, v in row.items()})
    return flat


def compare(want: dict[str, float], got: dict[str, float], tol: float = 1e-9) -> list[str]:
    bad = []
    for k, v in want.items():
        g = got.get(k)
        if g is None or (math.isnan(v) != math.isnan(g)) or (not math.isnan(v) and abs(v - g) > tol):
            bad.append(f"{k}: devkit {v!r}, hipad-eval {g!r}")
    return bad


def build(tmp: Path) -> tuple[Path, Path, list[Path]]:
    data, cache = tmp / "data", tmp / "cache"
    hd = [sys.executable, "-m", "hipad_data.cli.data_app"]
    subprocess.run([*hd, "synth", "nuscenes", "--out", str(data), "--version", SYNTH["version"], "--scenes",
                    str(SYNTH["scenes"]), "--samples-per-scene", str(SYNTH["samples"]), "--seed", str(SYNTH["seed"])],
                   check=True, capture_output=True)
    subprocess.run([*hd, "convert", "nuscenes", "--dataroot", str(data), "--version", "v1.0-mini", "--split",
                    "mini_val", "--out", str(cache)], check=True, capture_output=True)
    (tmp / "preds").mkdir()
    return data, cache, prediction_sets(cache, tmp / "preds")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--venv", type=Path, default=REPO / ".venv-devkit")
    ap.add_argument("--write-golden", action="store_true")
    args = ap.parse_args()
    python = ensure_venv(args.venv)
    with tempfile.TemporaryDirectory() as t:
        tmp = Path(t)
        data, cache, preds = build(tmp)
        script = tmp / "devkit_side.py"
        script.write_text(DEVKIT_SIDE)
        (tmp / "devkit").mkdir()
        dev_preds = devkit_inputs(preds, tmp / "preds_devkit")
        proc = subprocess.run([str(python), str(script), str(data), str(tmp / "devkit"), *map(str, dev_preds)],
                              capture_output=True, text=True)
        if proc.returncode:
            print(proc.stdout, proc.stderr)
            return 1
        dev = json.loads((tmp / "devkit" / "devkit.json").read_text())
        failures = 0
        golden = {"_source": "nuscenes-devkit 1.2.0 DetectionEval (detection_cvpr_2019, mini_val), produced by "
                             "`python benchmarks/detection_reference_check.py --write-golden`",
                  "synth": SYNTH, "sets": {}}
        for p in preds:
            want = devkit_flat(dev[p.name])
            got = ours_flat(ours(cache, p))
            bad = compare(want, got)
            failures += bool(bad)
            print(f"{p.stem:16s} devkit mAP {want['mAP']:.6f} NDS {want['NDS']:.6f} | hipad-eval mAP "
                  f"{got['mAP']:.6f} NDS {got['NDS']:.6f} | {len(want)} numbers, {len(bad)} differ")
            for b in bad[:10]:
                print("   ", b)
            for cfg in permuted_configs(tmp):
                bad_p = compare(want, ours_flat(ours(cache, p, cfg)))
                failures += bool(bad_p)
                print(f"{'':16s} {cfg.stem}: {len(bad_p)} differ")
            golden["sets"][p.stem] = want
    if args.write_golden and not failures:
        GOLDEN.parent.mkdir(parents=True, exist_ok=True)
        GOLDEN.write_text(json.dumps(golden, indent=1, sort_keys=True, allow_nan=True))
        print(f"golden values written to {GOLDEN}")
    print("detection reference check:", "FAILED" if failures else "passed")
    return 1 if failures else 0


if __name__ == "__main__":
    raise SystemExit(main())
