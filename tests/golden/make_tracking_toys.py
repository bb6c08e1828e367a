"""Writes tests/golden/tracking_toys_devkit.json: nuscenes-devkit's own tracking code on the small cases.

Run it with the devkit's interpreter, never the project's (the devkit is not a project dependency):

    /work/devkit-venv/bin/python tests/golden/make_tracking_toys.py

Each case (one class ``car``, one scene, samples 0.5 s apart; the rows below are literal) goes through the
devkit's per-track mean score (as ``create_tracks`` computes it), ``interpolate_tracks`` and
``TrackingEvaluation.accumulate``; AMOTA / AMOTP and the best-MOTA values are read as ``TrackingEval.evaluate``
reads them. This bypasses only the loading of a dataset (the filters), so the cases need no nuScenes tables.
(nuscenes-devkit 1.2.0, motmetrics 1.4.0, numpy 1.26.4 produced the stored file; versions recorded in it.)
"""

from __future__ import annotations

import json
from collections import defaultdict
from importlib.metadata import version
from pathlib import Path
from typing import Any

import numpy as np
from nuscenes.eval.common.config import config_factory
from nuscenes.eval.common.utils import center_distance
from nuscenes.eval.tracking.algo import TrackingEvaluation
from nuscenes.eval.tracking.data_classes import TrackingBox
from nuscenes.eval.tracking.loaders import interpolate_tracks

A4 = [[k, "A", 0.0] for k in range(4)]
B4 = [[k, "B", 20.0] for k in range(4)]
#: name -> (samples, GT rows [sample, id, x], prediction rows [sample, id, x, score]); y = 0 everywhere.
CASES: dict[str, Any] = {
    "T1": (4, A4, [[k, "a", 0.5, 0.9] for k in range(4)]),
    "T2": (4, A4, [[0, "p1", 0, .8], [1, "p1", 0, .8], [2, "p2", 0, .8], [3, "p2", 0, .8], [0, "p3", 10, .3]]),
    "T3": (4, A4 + B4, [[k, "a", 0, .9] for k in range(4)] + [[0, "f", 45, .95], [1, "f", 45, .95]]),
    "T4": (4, A4 + B4, [[k, "a", 0, .9] for k in range(4)] + [[k, "b", 21, .6] for k in range(4)]),
    "T5": (6, [[k, "A", 0.0] for k in range(6)], [[k, "a", 0, .7] for k in (1, 2, 4)]),
    "frag": (6, [[k, "A", 0.0] for k in range(6)], [[k, "a", 0, .7] for k in (0, 1)] + [[k, "b", 0, .7]
                                                                                          for k in (4, 5)]),
    "gaps": (8, [[k, "A", 0.3 * k] for k in (0, 3, 4, 7)] + [[k, "B", 5.0] for k in range(8)],
             [[k, "a", 0.3 * k + 0.4, 0.5 + 0.01 * k] for k in (0, 2, 5, 7)] + [[k, "b", 5.5, 0.6] for k in (1, 6)]),
}
METRICS = ("mota", "motp", "recall", "motar", "frag", "tid", "lgd", "ids", "tp", "fn", "fp", "faf", "mt", "ml", "gt")


def _tracks(rows: list[list[Any]], n: int, gt: bool) -> dict[str, Any]:
    t: dict[int, list[TrackingBox]] = defaultdict(list)
    for k in range(n):
        t[k * 500000] = []
    for r in rows:
        t[r[0] * 500000].append(TrackingBox(sample_token=str(r[0]), translation=(float(r[2]), 0.0, 0.0),
                                            size=(1, 1, 1), rotation=(1, 0, 0, 0), velocity=(0, 0),
                                            tracking_id=str(r[1]), tracking_name="car",
                                            tracking_score=-1.0 if gt else float(r[3])))
    if not gt:
        scores: dict[str, list[float]] = defaultdict(list)
        for boxes in t.values():
            for b in boxes:
                scores[b.tracking_id].append(b.tracking_score)
        for boxes in t.values():
            for b in boxes:
                b.tracking_score = np.mean(scores[b.tracking_id])
    return {"scene": interpolate_tracks(t)}


def _run(n: int, gt: list[list[Any]], pred: list[list[Any]]) -> dict[str, float]:
    cfg = config_factory("tracking_nips_2019")
    ev = TrackingEvaluation(_tracks(gt, n, True), _tracks(pred, n, False), "car", center_distance, cfg.dist_th_tp,
                            cfg.min_recall, 40, cfg.metric_worst, verbose=False)
    md = ev.accumulate()
    best = int(np.nanargmax(md.mota))
    out = {m: float(md.get_metric(m)[best]) for m in METRICS}
    for name, src in (("amota", "motar"), ("amotp", "motp")):
        v = np.array(md.get_metric(src))
        v[np.isnan(v)] = cfg.metric_worst[name]
        out[name] = float(np.nanmean(v))
    return out


def main() -> None:
    out = {"_source": "nuscenes-devkit TrackingEvaluation on literal cases: "
                      "`/work/devkit-venv/bin/python tests/golden/make_tracking_toys.py`",
           "versions": {p: version(p) for p in ("nuscenes-devkit", "motmetrics", "numpy", "pandas", "scipy")},
           "cases": {k: {"samples": v[0], "gt": v[1], "pred": v[2], "devkit": _run(*v)} for k, v in CASES.items()}}
    path = Path(__file__).with_name("tracking_toys_devkit.json")
    path.write_text(json.dumps(out, indent=1, allow_nan=True) + "\n")
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
