"""Speed of the reference HiP-AD model (issue 14).

1. Forward latency of ``paper-b2d`` at batch 1 (6 x 640 x 352, first frame, eval, no grad) on CPU, with the
   deformable sum done two ways in the same run: ``grid_sample`` per level (the peer: what a plain-PyTorch port
   of the CUDA kernel usually does) and the fused ``embedding_bag`` (ours, the default); the ratio is printed.
   The backbone + FPN alone is the floor (dense convolutions every implementation pays).
2. The same on CUDA when a GPU exists, under fp16 and bf16 autocast, after warm-up (goal < 60 ms on an H100; the
   paper reports 138.9 ms on an RTX 3090 with flash-attention and the CUDA kernel).
3. Training steps per second of ``tiny`` on CPU (batch 2, AdamW, a surrogate loss over every layer's outputs, no
   data loading; the real recipe's rate with HiP-AD's losses is ``samples_per_s`` in ``hipad-model train``'s
   ``metrics.jsonl``).

    .venv/bin/python benchmarks/bench_model.py [--runs 3] [--skip-paper] [--skip-train]
"""

from __future__ import annotations

import argparse
import dataclasses
import statistics
import sys
import time
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
from model_batches import synthetic_batch

from hipad_data.model.config import get_config
from hipad_data.model.hipad import HipAD


def timed(fn, runs: int, warmup: int, sync=lambda: None) -> float:
    """Median seconds of ``fn()`` over ``runs`` after ``warmup`` calls."""
    for _ in range(warmup):
        fn()
    sync()
    times = []
    for _ in range(runs):
        t = time.perf_counter()
        fn()
        sync()
        times.append(time.perf_counter() - t)
    return statistics.median(times)


def cpu_latency(runs: int) -> None:
    cfg = get_config("paper-b2d")
    batch = synthetic_batch(cfg)
    torch.manual_seed(0)
    model = HipAD(cfg).eval()
    state = model.state_dict()
    result = {}
    with torch.no_grad():
        feats = model.extract_feat(batch["images"])
        result["floor: backbone + FPN"] = timed(lambda: model.extract_feat(batch["images"]), runs, 1)
        for impl in ("grid", "bag"):
            m = HipAD(dataclasses.replace(cfg, dfa_impl=impl)).eval()
            m.load_state_dict(state)
            result[f"full forward, DFA {impl}"] = timed(lambda m=m: m(batch), runs, 1)
        del feats
    print(f"paper-b2d CPU batch 1 ({torch.get_num_threads()} threads), median of {runs}:")
    for name, sec in result.items():
        print(f"  {name:28s} {sec * 1e3:9.1f} ms")
    grid, bag = result["full forward, DFA grid"], result["full forward, DFA bag"]
    floor = result["floor: backbone + FPN"]
    print(f"  ratio grid_sample / embedding_bag forward: {grid / bag:.2f}x; head share over the floor: "
          f"{(bag - floor) / bag:.0%}")


def gpu_latency(runs: int) -> None:
    if not torch.cuda.is_available():
        print("no CUDA device: GPU latency skipped")
        return
    cfg = get_config("paper-b2d")
    dev = torch.device("cuda")
    batch = {k: v.to(dev) for k, v in synthetic_batch(cfg).items()}
    print(f"paper-b2d {torch.cuda.get_device_name()} batch 1, median of {runs} after 5 warm-up runs:")
    for impl in ("bag", "grid"):
        model = HipAD(dataclasses.replace(cfg, dfa_impl=impl)).to(dev).eval()
        for dtype in (torch.float16, torch.bfloat16, None):
            def run(model=model, dtype=dtype):
                with torch.no_grad(), torch.autocast("cuda", dtype=dtype or torch.float32, enabled=dtype is not None):
                    model(batch)
            sec = timed(run, runs, 5, torch.cuda.synchronize)
            print(f"  DFA {impl:4s} {dtype or 'fp32'!s:15s} {sec * 1e3:8.1f} ms")


def tiny_train(steps: int) -> None:
    cfg = get_config("tiny")
    torch.manual_seed(0)
    model = HipAD(cfg).train()
    opt = torch.optim.AdamW(model.parameters(), lr=2e-4, weight_decay=1e-3)
    frames = [synthetic_batch(cfg, batch=2, t_s=0.5 * i, first=i == 0, seed=i) for i in range(steps + 1)]
    memory = None

    def step(i: int) -> None:
        nonlocal memory
        out, memory = model(frames[i], memory)
        loss = sum(x.float().abs().mean() for v in out.values() if isinstance(v, list) for x in v)
        opt.zero_grad()
        loss.backward()
        torch.nn.utils.clip_grad_norm_(model.parameters(), 25.0)
        opt.step()

    step(0)
    t = time.perf_counter()
    for i in range(1, steps + 1):
        step(i)
    sec = time.perf_counter() - t
    print(f"tiny training on CPU ({torch.get_num_threads()} threads, batch 2, {cfg.image_hw[1]}x{cfg.image_hw[0]} x "
          f"{cfg.num_cams} cams): {steps / sec:.2f} steps/s")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--train-steps", type=int, default=10)
    ap.add_argument("--skip-paper", action="store_true")
    ap.add_argument("--skip-train", action="store_true")
    args = ap.parse_args()
    if not args.skip_paper:
        cpu_latency(args.runs)
        gpu_latency(max(args.runs, 20))
    if not args.skip_train:
        tiny_train(args.train_steps)


if __name__ == "__main__":
    main()
