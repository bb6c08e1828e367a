"""Speed of the HiP-AD losses and matching (issue 15) at the released model's shapes, on CPU.

Synthetic ``paper-b2d`` outputs (6 layers, 900 det / 100 map / 480 plan queries, batch 6 as the official per-GPU
batch) with GT counts typical of Bench2Drive (40 boxes, 25 polylines of 20 points per sample). Timed in the same
run:

- ``HipadLoss`` forward (every term, 6 layers x 6 samples of det and map Hungarian matching) and its backward;
- the floor: ``scipy.optimize.linear_sum_assignment`` alone on the same 72 cost matrices (what any
  implementation pays, the official one included, since it solves on CPU with scipy too).

    .venv/bin/python benchmarks/bench_losses.py [--runs 3] [--batch 6]
"""

from __future__ import annotations

import argparse
import statistics
import time
from collections.abc import Callable

import torch
from scipy.optimize import linear_sum_assignment

from hipad_data.model.config import get_config
from hipad_data.model.losses import HipadLoss
from hipad_data.model.matching import det_match_cost, map_match_cost


def synthetic(batch: int, n_box: int, n_map: int, seed: int = 0) -> tuple[dict, dict]:
    """Random outputs shaped like HipAD's (leaf tensors needing grad) and a loader-like batch."""
    cfg = get_config("paper-b2d")
    g = torch.Generator().manual_seed(seed)
    nl, nd, nm, c = cfg.num_decoder_layers, cfg.num_det, cfg.num_map, len(cfg.det_classes)
    p, gm, t = cfg.map_points, len(cfg.plan_groups) * cfg.num_plan_modes, cfg.plan_steps

    def leaf(*shape: int, scale: float = 1.0) -> torch.Tensor:
        return (torch.randn(*shape, generator=g) * scale).requires_grad_()

    out = {"det_anchor": [leaf(batch, nd, 11, scale=10) for _ in range(nl)],
           "det_cls": [leaf(batch, nd, c) for _ in range(nl)], "det_quality": [leaf(batch, nd, 2) for _ in range(nl)],
           "map_anchor": [leaf(batch, nm, 2 * p, scale=10) for _ in range(nl)],
           "map_cls": [leaf(batch, nm, len(cfg.map_classes)) for _ in range(nl)],
           "motion_cls": [leaf(batch, nd, cfg.motion_modes) for _ in range(nl)],
           "motion_reg": [leaf(batch, nd, cfg.motion_modes, cfg.motion_steps, 2) for _ in range(nl)],
           "ego_status": [leaf(batch, 1, 6) for _ in range(nl)],
           "plan_anchor": [leaf(batch, gm, 2 * t, scale=5) for _ in range(nl)],
           "plan_score": [leaf(batch, gm) for _ in range(nl)]}
    boxes = []
    for _ in range(batch):
        b = torch.rand(n_box, 9, generator=g)
        b[:, :2] = b[:, :2] * 100 - 50
        b[:, 3:6] = b[:, 3:6] * 4 + 0.5
        boxes.append(b)
    data = {"gt_boxes": boxes, "gt_labels": [torch.randint(0, c, (n_box,), generator=g) for _ in range(batch)],
            "gt_agent_future": [torch.randn(n_box, 12, 2, generator=g).cumsum(1) for _ in range(batch)],
            "gt_agent_future_valid": [torch.rand(n_box, 12, generator=g) > 0.2 for _ in range(batch)],
            "gt_map_points": [torch.randn(n_map, p, 2, generator=g).cumsum(1) for _ in range(batch)],
            "gt_map_labels": [torch.randint(0, len(cfg.map_classes), (n_map,), generator=g) for _ in range(batch)],
            "ego_status": torch.randn(batch, 4, generator=g),
            "ego_status_valid": torch.ones(batch, 4, dtype=torch.bool)}
    for name in ("temporal_2hz", "temporal_5hz", "spatial_2m", "spatial_5m"):
        data[f"plan_{name}"] = torch.randn(batch, t, 2, generator=g).cumsum(1)
        data[f"plan_{name}_valid"] = torch.ones(batch, t, dtype=torch.bool)
    return out, data


def median_s(fn: Callable[[], object], runs: int) -> float:
    """Median wall seconds of ``fn()`` over ``runs`` calls after one warm-up."""
    fn()
    times = []
    for _ in range(runs):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def main() -> None:
    """Print the loss, backward and Hungarian-floor times and their ratio."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--batch", type=int, default=6)
    ap.add_argument("--boxes", type=int, default=40)
    ap.add_argument("--polylines", type=int, default=25)
    args = ap.parse_args()
    cfg = get_config("paper-b2d")
    out, data = synthetic(args.batch, args.boxes, args.polylines)
    loss = HipadLoss(cfg)
    costs = []
    for i in range(cfg.num_decoder_layers):
        for b in range(args.batch):
            costs.append(det_match_cost(out["det_cls"][i][b], out["det_anchor"][i][b], data["gt_boxes"][b],
                                        data["gt_labels"][b], loss.class_weights).numpy())
            costs.append(map_match_cost(out["map_cls"][i][b], out["map_anchor"][i][b], data["gt_map_points"][b],
                                        data["gt_map_labels"][b])[0].numpy())
    floor = median_s(lambda: [linear_sum_assignment(c) for c in costs], args.runs)
    fwd = median_s(lambda: loss(out, data), args.runs)

    def fwd_bwd() -> None:
        loss(out, data)["loss"].backward()

    both = median_s(fwd_bwd, args.runs)
    print(f"paper-b2d shapes, batch {args.batch}, {args.boxes} boxes + {args.polylines} polylines per sample, "
          f"{cfg.num_decoder_layers} layers, torch {torch.__version__}, {torch.get_num_threads()} threads")
    print(f"{'part':34s} {'median s':>9s} {'x floor':>8s}")
    print(f"{'floor: scipy LSA on 72 costs':34s} {floor:9.3f} {1.0:8.2f}")
    print(f"{'HipadLoss forward':34s} {fwd:9.3f} {fwd / floor:8.2f}")
    print(f"{'HipadLoss forward + backward':34s} {both:9.3f} {both / floor:8.2f}")


if __name__ == "__main__":
    main()
