"""Per-tick cost of the reference model as a ``hipad-sim run`` planner (``--planner hipad``, issue 17 item 4).

On one synthetic nuScenes left-turn clip (six 1600 x 900 cameras) converted to a cache, for each model config
(random init, saved and loaded as a checkpoint): ``run_route`` with :class:`HipadModelPlanner` and the cameras
re-rendered at the simulated pose every 20 Hz tick, for ``--ticks`` ticks. Per tick: the whole tick, the
planner's input building (``network_inputs`` of the six images, progress, command), the network
(``RoundRobinPlanner.plan``: forward + decode) and the rest (render, controller, criteria).

Floor: the same network on the same inputs outside the loop - one forward + decode per frame with the det memory
carried, as ``hipad-model predict`` runs it open loop. The printed ratio is the closed-loop tick over that floor.
One core (``OMP_NUM_THREADS=1`` unless set): on this shared 2-core machine two torch threads ran the tiny network
10x slower than one. A 2-tick route first warms each model up.

    .venv/bin/python benchmarks/bench_sim_model_planner.py [--configs tiny,paper-nuscenes,paper-b2d] [--ticks 10]
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")  # one core (torch's intra-op threads follow it)


def main() -> None:
    """Build the clip, time each config, print ms per tick and the tick / floor ratio."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--configs", default="tiny,paper-nuscenes,paper-b2d")
    ap.add_argument("--ticks", type=int, default=10)
    args = ap.parse_args()
    import torch
    from bench_sim_cameras import left_turn_clip  # this folder: the clip the camera benchmark drives

    from hipad_data.model.checkpoint import save_checkpoint
    from hipad_data.model.config import get_config
    from hipad_data.model.decode import decode
    from hipad_data.model.hipad import HipAD
    from hipad_data.model_planner import HipadModelPlanner
    from hipad_data.sim.log_replay import SimConfig, run_route
    from hipad_data.testing.nuscenes.sim_render import renderer_for_clip

    print(f"torch {torch.__version__}, {torch.get_num_threads()} threads")
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        clip = left_turn_clip(root)
        for name in args.configs.split(","):
            torch.manual_seed(0)
            ckpt = root / f"{name}.safetensors"
            save_checkpoint(HipAD(get_config(name)), ckpt)
            planner = HipadModelPlanner(str(ckpt))
            seen: list[dict[str, object]] = []
            plan_inputs = planner.model_inputs

            def keep(obs: object, _f: object = plan_inputs, _seen: list[dict[str, object]] = seen
                     ) -> dict[str, object]:
                out = _f(obs)  # type: ignore[operator]
                _seen.append(out)
                return out  # type: ignore[no-any-return]

            run_route(clip, planner, SimConfig(max_ticks=2), renderer_for_clip(clip))  # warm-up
            planner.model_inputs = keep  # type: ignore[method-assign]
            c0 = time.perf_counter()
            run_route(clip, planner, SimConfig(max_ticks=args.ticks), renderer_for_clip(clip))
            wall = time.perf_counter() - c0
            n = planner.ticks
            model = planner.model
            # the floor: forward + decode of the same inputs, memory carried (the open-loop path)
            memory = None
            c0 = time.perf_counter()
            with torch.no_grad():
                for i, obs in enumerate(seen):
                    batch = {k: torch.as_tensor(obs[k])[None].float() for k in ("images", "image_from_ego",
                                                                                 "command")}
                    batch["target_point"] = torch.as_tensor(obs.get("target_point", [0.0, 0.0]))[None].float()
                    batch["timestamp_ns"] = torch.tensor([int(obs["timestamp_ns"])])  # type: ignore[call-overload]
                    batch["ego_from_prev_ego"] = torch.eye(4, dtype=torch.float64)[None]
                    batch["is_first"] = torch.tensor([i == 0])
                    out, memory = model(batch, memory)
                    decode(out, model.cfg)
            floor = (time.perf_counter() - c0) / len(seen)
            tick = wall / n
            rest = (wall - planner.inputs_s - planner.model_s) / n
            print(f"{name:15s} {model.cfg.image_hw[1]} x {model.cfg.image_hw[0]}: {n} ticks, "
                  f"{tick * 1e3:8.1f} ms per tick (inputs {planner.inputs_s / n * 1e3:6.1f}, network "
                  f"{planner.model_s / n * 1e3:8.1f}, render + rest {rest * 1e3:6.1f}); "
                  f"floor (forward + decode) {floor * 1e3:8.1f} ms; tick / floor {tick / floor:5.2f}x; "
                  f"{0.05 / tick:.3f}x real time")


if __name__ == "__main__":
    main()
