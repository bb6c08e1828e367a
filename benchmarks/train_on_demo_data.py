"""Train ``tiny`` on the training split of an existing model demo folder (``hipad-model demo --out DIR``: its
caches, GT and anchors) with any :class:`~hipad_data.model.train_config.TrainConfig` fields overridden, then score
the model on both splits, training and validation (issue 15 diagnosis: does the demo's model fit its own training
scenes?). The numbers of BENCHMARKS.md ("The demo underfits") came from it.

    .venv/bin/python benchmarks/train_on_demo_data.py --demo /tmp/model-demo --work /tmp/run-a \\
        --set '{"photometric": true}'

Only the training split chooses a recipe; the validation columns are for reporting.
"""

from __future__ import annotations

import argparse
import json
import shutil
import time
from pathlib import Path

from hipad_data.model.checkpoint import load_checkpoint
from hipad_data.model.config import get_config
from hipad_data.model.train_config import train_preset
from hipad_data.model.trainer import train
from hipad_data.model.validation import validate


def main() -> None:
    """Parse the arguments, train into ``--work/run``, print each split's planning and detection scores."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--demo", type=Path, required=True, help="a `hipad-model demo --out` folder")
    ap.add_argument("--work", type=Path, required=True, help="folder for the run and the predictions")
    ap.add_argument("--set", default="{}", help="JSON object of TrainConfig fields over tiny's preset")
    args = ap.parse_args()
    demo = args.demo
    tcfg = train_preset("tiny", **{"steps": 1200, "seed": 0, "num_workers": 1, "val_every": 0,
                                   **json.loads(args.set)})
    run = args.work / "run"
    shutil.rmtree(run, ignore_errors=True)
    t0 = time.perf_counter()
    train(get_config("tiny"), tcfg, demo / "cache-mini_train", run, gt=demo / "GT-mini_train.parquet",
          anchors=demo / "anchors.safetensors", image_root=str(demo / "nuscenes"),
          on_step=lambda s, v: print(f"step {s} loss {v['loss']:.3f}", flush=True) if s % 100 == 0 else None)
    print(f"trained {tcfg.steps} steps in {time.perf_counter() - t0:.0f} s", flush=True)
    model = load_checkpoint(run / "model.safetensors")
    for split in ("mini_val", "mini_train"):
        v = validate(model, demo / f"cache-{split}", demo / f"GT-{split}.parquet", args.work / f"preds-{split}",
                     tcfg.steps, image_root=str(demo / "nuscenes"))
        print(f"{split}: L2 avg {v['L2_avg']:.3f} collision avg {100 * v['collision_avg']:.2f} % "
              f"mAP {v['mAP']:.4f} NDS {v['NDS']:.4f}", flush=True)


if __name__ == "__main__":
    main()
