"""How close a model's boxes come to the GT (issue 15 diagnosis): for every GT box of a detection class within
``--range`` metres of the ego, the nearest predicted box of the same keyframe in ``preds.json`` (any class,
global frame, bird's-eye distance of the centres): the share within 0.5 / 1 / 2 / 4 m (nuScenes' match
thresholds), the share of those within 2 m whose class is right, and the spread of the scores. Where mAP is near
0, it tells localisation (no box near the objects) from classification (boxes near them, ranked or named wrong).

    .venv/bin/python benchmarks/probe_det_nearest.py --pred RUN/preds.json --cache CACHE
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from hipad_data.cache import ClipStore
from hipad_data.model.config import NUSCENES_DET_CLASSES


def main() -> None:
    """Match, count, print."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--pred", type=Path, required=True)
    ap.add_argument("--cache", type=Path, required=True)
    ap.add_argument("--range", type=float, default=50.0, help="GT boxes within this distance of the ego (m)")
    args = ap.parse_args()
    results = json.loads(args.pred.read_text())["results"]
    store = ClipStore(args.cache)
    dist, right, scores = [], [], []
    for cid in store.clip_ids():
        clip = store.open(cid)
        kf, ag = clip.keyframes, clip.agents
        for f, token in enumerate(kf.token):
            boxes = results.get(str(token), {}).get("boxes", [])
            if not boxes:
                continue
            centres = np.array([b["translation"][:2] for b in boxes])
            names = [b["detection_name"] for b in boxes]
            scores.extend(b["detection_score"] for b in boxes)
            rows = np.flatnonzero(np.asarray(ag.frame_index) == f)
            for r in rows:
                cat = str(ag.category[r])
                xy = np.asarray(ag.center_m[r, :2])
                if cat not in NUSCENES_DET_CLASSES or np.hypot(*(xy - kf.ego_translation_m[f, :2])) > args.range:
                    continue
                d = np.hypot(*(centres - xy).T)
                j = int(d.argmin())
                dist.append(d[j])
                right.append(names[j] == cat)
    dist_a, right_a = np.array(dist), np.array(right)
    print(f"{len(dist_a)} GT boxes within {args.range:.0f} m; nearest predicted box within "
          + ", ".join(f"{t} m: {100 * (dist_a < t).mean():.0f} %" for t in (0.5, 1.0, 2.0, 4.0)))
    near = dist_a < 2.0
    print(f"right class for {100 * right_a[near].mean():.0f} % of those within 2 m; scores 10th / 50th / 90th / "
          f"99th percentile: {' / '.join(f'{v:.3f}' for v in np.percentile(scores, [10, 50, 90, 99]))}")


if __name__ == "__main__":
    main()
