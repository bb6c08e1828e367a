"""Reference check: ``hipad-eval --metrics tracking`` equals nuscenes-devkit 1.2.0 ``TrackingEval`` to 1e-9.

    python benchmarks/tracking_reference_check.py [--venv /work/devkit-venv] [--write-golden]

Synthesises a v1.0-mini dataset (seed 7, 10 scenes x 30 samples), converts its mini_train scenes (8), builds
four nuScenes tracking submissions (``prediction_sets``): ``noisy`` (the ``gt-noise`` baseline: position noise,
10 % misses, identity switches, one-frame false tracks; detection fields removed, so the file is a plain
tracking submission), ``perfect`` (every GT box of the tracking classes, zero-point ones included, its
instance token as id, all scores 1.0), ``hard`` (gaps of 1-3 frames inside tracks, position noise up to beyond
the 2 m gate, swapped ids between neighbouring tracks, persistent false tracks, scores rounded to 0.1 so that
thresholds tie) and ``partial`` (``hard`` without trucks and bicycles and with pedestrians' scores below every
other's: classes without a match). The devkit's ``TrackingEval`` (``tracking_nips_2019``) runs on each in its
own virtual environment (nuscenes-devkit 1.2.0, numpy<2, pandas<3, motmetrics 1.4.0; scipy as motmetrics' LAP
solver), ``hipad-eval``'s evaluation here, and every reported number (the 17 metrics over classes and per class)
is compared. ``--write-golden`` stores the devkit's numbers in tests/golden/tracking_devkit.json, which the
test suite checks without the devkit.
"""

from __future__ import annotations

import argparse
import json
import math
import subprocess
import sys
import tempfile
import textwrap
import time
from pathlib import Path
from typing import Any

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(Path(__file__).resolve().parent))
from nuscenes_reference_check import ensure_venv  # noqa: E402

GOLDEN = REPO / "tests" / "golden" / "tracking_devkit.json"
SYNTH = {"version": "v1.0-mini", "scenes": 10, "samples": 30, "seed": 7, "split": "mini_train"}
META = {"use_camera": False, "use_lidar": True, "use_radar": False, "use_map": False, "use_external": False}
DEVKIT_SIDE = textwrap.dedent('''
    import json, sys, time
    from nuscenes.eval.common.config import config_factory
    from nuscenes.eval.tracking.evaluate import TrackingEval
    dataroot, split, out = sys.argv[1], sys.argv[2], sys.argv[3]
    res = {}
    for path in sys.argv[4:]:
        t0 = time.time()
        ev = TrackingEval(config_factory("tracking_nips_2019"), path, split, out, "v1.0-mini", dataroot,
                          verbose=False)
        metrics, _ = ev.evaluate()
        m = metrics.serialize()
        m["_seconds"] = time.time() - t0
        res[path.rsplit("/", 1)[-1]] = m
    json.dump(res, open(out + "/devkit.json", "w"))
''')


def _box(token: str, xyz: Any, wlh: Any, q: Any, tid: str, name: str, score: float) -> dict[str, Any]:
    return {"sample_token": token, "translation": [float(v) for v in xyz], "size": [float(v) for v in wlh],
            "rotation": [float(v) for v in q], "velocity": [0.0, 0.0], "tracking_id": tid, "tracking_name": name,
            "tracking_score": float(score)}


def _gt_rows(cache: Path) -> list[tuple[str, list[str], Any]]:
    from hipad_data.cache import ClipStore

    store = ClipStore(cache)
    return [(c, [str(t) for t in store.read(c).keyframes.token], store.read(c)) for c in store.clip_ids()]


def prediction_sets(cache: Path, out_dir: Path) -> list[Path]:
    """The four deterministic tracking submissions of the module docstring, for the cache's keyframes."""
    from hipad_data.metrics.baselines import make_baseline
    from hipad_data.metrics.tracking import TRACKING_CLASSES

    paths = []
    noisy = out_dir / "noisy.json"
    make_baseline("gt-noise", cache, noisy, seed=1)
    doc = json.loads(noisy.read_text())
    keep = ("sample_token", "translation", "size", "rotation", "velocity", "tracking_id", "tracking_name",
            "tracking_score")
    noisy.write_text(json.dumps({"meta": META, "results": {
        t: [{k: b[k] for k in keep} for b in v["boxes"] if "tracking_id" in b] for t, v in doc["results"].items()}}))
    paths.append(noisy)
    perfect: dict[str, list[dict[str, Any]]] = {}
    hard: dict[str, list[dict[str, Any]]] = {}
    rng = np.random.default_rng(5)
    for clip_id, tokens, clip in _gt_rows(cache):
        a = clip.agents
        tracked = np.isin(a.category, TRACKING_CLASSES)
        for tok in tokens:
            perfect[tok], hard[tok] = [], []
        ids = np.unique(a.track_id[tracked])
        # pairs of tracks exchange their ids over a random span of frames (identity switches, ids stay unique)
        partner = {t: t for t in ids}
        span: dict[str, tuple[int, int]] = {}
        for i in range(0, len(ids) - 1, 2):
            partner[ids[i]], partner[ids[i + 1]] = ids[i + 1], ids[i]
            lo = int(rng.integers(0, len(tokens)))
            span[ids[i]] = span[ids[i + 1]] = (lo, lo + int(rng.integers(1, 10)))
        score = {t: round(float(rng.uniform(0.05, 1.0)), 1) for t in ids}
        drop = {t: set(rng.choice(len(tokens), size=int(rng.integers(0, 4)), replace=False).tolist()) for t in ids}
        for r in np.flatnonzero(tracked):
            k, tid, name = int(a.frame_index[r]), str(a.track_id[r]), str(a.category[r])
            tok = tokens[k]
            wlh, q = a.size_m[r][[1, 0, 2]], a.rotation_wxyz[r]
            perfect[tok].append(_box(tok, a.center_m[r], wlh, q, tid, name, 1.0))
            if k in drop[tid]:
                continue
            xyz = a.center_m[r] + np.append(rng.normal(0, 0.7, 2), 0.0)
            lo, hi = span.get(tid, (0, 0))
            out_id = f"{clip_id}-{partner[tid] if lo <= k < hi else tid}"
            s = score[tid] if rng.random() < 0.8 else round(float(rng.uniform(0, 1)), 2)
            hard[tok].append(_box(tok, xyz, wlh, q, out_id, name, s))
        ego = clip.keyframes.ego_translation_m
        for f in range(int(rng.integers(3, 7))):  # persistent false tracks
            start = int(rng.integers(0, len(tokens) - 2))
            length = int(rng.integers(2, 12))
            p0 = ego[start] + np.append(rng.uniform(-35, 35, 2), 1.0)
            v = rng.normal(0, 1.0, 3) * [1, 1, 0]
            name = TRACKING_CLASSES[int(rng.integers(0, len(TRACKING_CLASSES)))]
            s = round(float(rng.uniform(0.05, 0.9)), 1)
            for k in range(start, min(start + length, len(tokens))):
                hard[tokens[k]].append(_box(tokens[k], p0 + v * (k - start), [2, 4.5, 1.6], [1, 0, 0, 0],
                                            f"{clip_id}-false{f}", name, s))
    for name, res in (("perfect", perfect), ("hard", hard)):
        p = out_dir / f"{name}.json"
        p.write_text(json.dumps({"meta": META, "results": res}))
        paths.append(p)
    partial = {t: [dict(b, tracking_score=b["tracking_score"] * 0.01 if b["tracking_name"] == "pedestrian"
                        else b["tracking_score"]) for b in v if b["tracking_name"] not in ("truck", "bicycle")]
               for t, v in hard.items()}
    p = out_dir / "partial.json"
    p.write_text(json.dumps({"meta": META, "results": partial}))
    paths.append(p)
    return paths


def ours(cache: Path, pred: Path) -> dict[str, Any]:
    """``report["tracking"]`` of ``hipad-eval --metrics tracking`` on the cache and the file."""
    from hipad_data.metrics.open_loop import OpenLoopOptions, evaluate_open_loop

    report, _ = evaluate_open_loop(cache, pred, OpenLoopOptions(metrics=("tracking",)))
    return dict(report["tracking"])


def devkit_flat(m: dict[str, Any]) -> dict[str, float]:
    """The devkit's serialized TrackingMetrics -> flat names (``amota``, ``car.amota``, ...)."""
    from hipad_data.metrics.tracking import TRACKING_METRICS

    flat = {k: float("nan") if m[k] is None else float(m[k]) for k in TRACKING_METRICS}
    for k in TRACKING_METRICS:
        for cls, v in m["label_metrics"][k].items():
            flat[f"{cls}.{k}"] = float("nan") if v is None else float(v)
    return flat


def ours_flat(d: dict[str, Any]) -> dict[str, float]:
    """``report["tracking"]`` -> the same flat names."""
    from hipad_data.metrics.tracking import TRACKING_METRICS

    flat = {k: float(d[k]) for k in TRACKING_METRICS}
    for cls, row in d["per_class"].items():
        flat.update({f"{cls}.{k}": float(v) for k, v in row.items()})
    return flat


def compare(want: dict[str, float], got: dict[str, float], tol: float = 1e-9) -> list[str]:
    """Every number of ``want`` that ``got`` lacks or differs from by more than ``tol`` (NaN equals NaN)."""
    bad = []
    for k, v in want.items():
        g = got.get(k)
        if g is None or (math.isnan(v) != math.isnan(g)) or (not math.isnan(v) and abs(v - g) > tol):
            bad.append(f"{k}: devkit {v!r}, hipad-eval {g!r}")
    return bad


def build(tmp: Path) -> tuple[Path, Path, list[Path]]:
    """Synthesise, convert and write the prediction sets under ``tmp``: (dataroot, cache, prediction files)."""
    data, cache = tmp / "data", tmp / "cache"
    hd = [sys.executable, "-m", "hipad_data.cli.data_app"]
    subprocess.run([*hd, "synth", "nuscenes", "--out", str(data), "--version", SYNTH["version"], "--scenes",
                    str(SYNTH["scenes"]), "--samples-per-scene", str(SYNTH["samples"]), "--seed", str(SYNTH["seed"])],
                   check=True, capture_output=True)
    subprocess.run([*hd, "convert", "nuscenes", "--dataroot", str(data), "--version", "v1.0-mini", "--split",
                    str(SYNTH["split"]), "--out", str(cache)], check=True, capture_output=True)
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
        proc = subprocess.run([str(python), str(script), str(data), str(SYNTH["split"]), str(tmp / "devkit"),
                               *map(str, preds)], capture_output=True, text=True)
        if proc.returncode:
            print(proc.stdout, proc.stderr)
            return 1
        dev = json.loads((tmp / "devkit" / "devkit.json").read_text())
        failures = 0
        golden = {"_source": "nuscenes-devkit 1.2.0 TrackingEval (tracking_nips_2019, mini_train; motmetrics 1.4.0 "
                             "with scipy as its LAP solver, numpy 1.26.4, pandas 2.3.3), produced by "
                             "`python benchmarks/tracking_reference_check.py --venv /work/devkit-venv "
                             "--write-golden`", "synth": SYNTH, "sets": {}}
        for p in preds:
            want = devkit_flat(dev[p.name])
            t0 = time.perf_counter()
            got = ours_flat(ours(cache, p))
            ours_s = time.perf_counter() - t0
            bad = compare(want, got)
            failures += bool(bad)
            print(f"{p.stem:8s} devkit AMOTA {want['amota']:.6f} AMOTP {want['amotp']:.6f} MOTA {want['mota']:.6f} "
                  f"IDS {want['ids']:.0f} ({dev[p.name]['_seconds']:.1f} s) | hipad-eval AMOTA {got['amota']:.6f} "
                  f"({ours_s:.2f} s) | {len(want)} numbers, {len(bad)} differ")
            for b in bad[:12]:
                print("   ", b)
            golden["sets"][p.stem] = want
    if args.write_golden and not failures:
        GOLDEN.parent.mkdir(parents=True, exist_ok=True)
        GOLDEN.write_text(json.dumps(golden, indent=1, sort_keys=True, allow_nan=True))
        print(f"golden values written to {GOLDEN}")
    print("tracking reference check:", "FAILED" if failures else "passed")
    return 1 if failures else 0


if __name__ == "__main__":
    raise SystemExit(main())
