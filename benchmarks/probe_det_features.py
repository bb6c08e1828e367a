"""What the det queries of a trained model see (issue 15's diagnosis): a linear probe on their features.

Runs a checkpoint over every keyframe of a cache in time order (eval mode, the det memory carried), labels each det
query of the last layer "on an object" (its box centre within ``--near`` m of a GT box centre) or "background"
(farther than ``--far`` m from every one), drops the queries in between, and fits a logistic regression on half of
them (features standardised, Adam, 2000 steps) to predict the label from: the classifier's input feature, the last
det layer's aggregated image samples (before ``output_proj``) and the first det layer's. Prints the held-out AUC of
each probe next to the AUC of the model's own class score on the same queries. A probe well above the model's score
says the evidence is there and the classifier does not use it; a probe near 0.5 says the features lack it.

    .venv/bin/python benchmarks/probe_det_features.py --checkpoint RUN/model.safetensors --cache CACHE \
        --image-root DATA
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

import numpy as np
import torch


def _auc(score: np.ndarray, label: np.ndarray) -> float:
    """P(score of a random positive > score of a random negative)."""
    return float((score[label][:, None] > score[~label][None, :]).mean())


def _probe(x: np.ndarray, y: np.ndarray, seed: int = 0) -> tuple[float, np.ndarray]:
    """Held-out AUC of a logistic regression on half of (x, y), and the held-out indices."""
    xt, yt = torch.tensor(x, dtype=torch.float32), torch.tensor(y, dtype=torch.float32)
    idx = torch.randperm(len(yt), generator=torch.Generator().manual_seed(seed))
    tr, te = idx[: len(idx) // 2], idx[len(idx) // 2:]
    mu, sd = xt[tr].mean(0), xt[tr].std(0) + 1e-6
    torch.manual_seed(seed)
    lin = torch.nn.Linear(x.shape[1], 1)
    opt = torch.optim.Adam(lin.parameters(), 1e-2)
    for _ in range(2000):
        opt.zero_grad()
        torch.nn.functional.binary_cross_entropy_with_logits(lin((xt[tr] - mu) / sd)[:, 0], yt[tr]).backward()  # type: ignore[no-untyped-call]
        opt.step()
    with torch.no_grad():
        p = lin((xt[te] - mu) / sd)[:, 0].numpy()
    return _auc(p, y[te.numpy()]), te.numpy()


def main() -> None:
    """Run the model, label the queries, print the probes' AUCs."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--checkpoint", type=Path, required=True)
    ap.add_argument("--cache", type=Path, required=True)
    ap.add_argument("--image-root", default="")
    ap.add_argument("--near", type=float, default=1.0)
    ap.add_argument("--far", type=float, default=3.0)
    args = ap.parse_args()
    torch.set_num_threads(1)
    from hipad_data.model.checkpoint import load_checkpoint
    from hipad_data.model.decode import decode_boxes
    from hipad_data.model.predict import as_batch, loader_samples

    model = load_checkpoint(args.checkpoint)
    model.eval()
    taps: dict[str, list[Any]] = {"classifier input": [], "last layer samples": [], "first layer samples": []}
    head = model.head
    mods = (("classifier input", head.det_refine[-1].cls_layers),
            ("last layer samples", head.det_deformable[-1].output_proj),
            ("first layer samples", head.det_deformable[0].output_proj))
    for name, mod in mods:
        assert isinstance(mod, torch.nn.Module)
        mod.register_forward_hook(lambda m, i, o, name=name: taps[name].append(i[0].detach()[0].numpy()))
    _, samples = loader_samples(model, args.cache, None, image_root=args.image_root)
    rows: dict[str, list[np.ndarray]] = {k: [] for k in taps}
    dist, score = [], []
    memory = None
    with torch.no_grad():
        for sample, _ in samples:
            for v in taps.values():
                v.clear()
            out, memory = model(as_batch(sample, model), memory)
            gt = np.asarray(sample["gt_boxes"])
            if not len(gt):
                continue
            boxes = decode_boxes(out["det_anchor"][-1][0].numpy())
            n = len(boxes)
            for k, v in taps.items():
                rows[k].append(v[-1].reshape(n, -1))
            dist.append(np.linalg.norm(boxes[:, None, :2] - gt[None, :, :2], axis=-1).min(1))
            score.append(out["det_cls"][-1][0].sigmoid().max(-1).values.numpy())
    d, s = np.concatenate(dist), np.concatenate(score)
    keep = (d < args.near) | (d > args.far)
    y = d[keep] < args.near
    print(f"{len(d)} queries: {int((d < args.near).sum())} within {args.near} m of a GT box, "
          f"{int((d > args.far).sum())} farther than {args.far} m")
    for k, v in rows.items():
        auc, te = _probe(np.concatenate(v)[keep], y)
        print(f"probe on the {k:20s}: held-out AUC {auc:.3f}   (the model's class score on those: "
              f"{_auc(s[keep][te], y[te]):.3f})")


if __name__ == "__main__":
    main()
