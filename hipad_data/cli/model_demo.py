"""``hipad-model demo``: one reproducible result. Synthesise nuScenes-format training and validation scenes with
rendered cameras (and lidar sweeps where the generator has them), convert both, ``gen-gt``, cluster anchors, train
``tiny`` on the CPU, predict the validation split, score it with ``hipad-eval`` and print the table beside the
``stationary`` and ``constant-velocity`` baselines. Every step is skipped when its output exists, so a demo that was
interrupted continues (training resumes from its last checkpoint)."""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Annotated, Any

import typer
from rich.table import Table

from hipad_data.cli.common import handle_errors, out

#: Columns of the result table: (header, report path, format).
COLUMNS: tuple[tuple[str, tuple[str, ...], str], ...] = (
    ("L2 1s", ("planning", "L2", "1s"), "{:.2f}"), ("L2 2s", ("planning", "L2", "2s"), "{:.2f}"),
    ("L2 3s", ("planning", "L2", "3s"), "{:.2f}"), ("L2 avg", ("planning", "L2", "avg"), "{:.2f}"),
    ("coll. % avg", ("planning", "collision", "avg"), "pct"), ("mAP", ("detection", "mAP"), "{:.3f}"),
    ("NDS", ("detection", "NDS"), "{:.3f}"), ("AMOTA", ("tracking", "amota"), "{:.3f}"),
    ("map mAP", ("map", "mAP"), "{:.3f}"), ("minADE", ("motion", "minADE"), "{:.2f}"),
)


def result_cells(report: dict[str, Any]) -> list[str]:
    """The :data:`COLUMNS` of one open-loop report as text; '-' where a metric is absent."""
    from hipad_data.model.validation import report_value

    cells = []
    for _, path, fmt in COLUMNS:
        v = report_value(report, path)
        cells.append("-" if v is None else (f"{100 * v:.2f}" if fmt == "pct" else fmt.format(v)))
    return cells


def result_table(rows: dict[str, dict[str, Any]], title: str) -> Table:
    """The Rich table of :data:`COLUMNS` for each (name -> open-loop report)."""
    table = Table(title=title)
    table.add_column("predictions", no_wrap=True)
    for head, _, _ in COLUMNS:
        table.add_column(head, justify="right", no_wrap=True)
    for name, report in rows.items():
        table.add_row(name, *result_cells(report))
    return table


def markdown_table(rows: dict[str, dict[str, Any]]) -> str:
    """The same table in Markdown (for README / BENCHMARKS.md)."""
    lines = ["| predictions | " + " | ".join(h for h, _, _ in COLUMNS) + " |",
             "|---|" + "---:|" * len(COLUMNS)]
    lines += [f"| {name} | " + " | ".join(result_cells(report)) + " |" for name, report in rows.items()]
    return "\n".join(lines)


@handle_errors
def demo(
    out_dir: Annotated[Path, typer.Option("--out", help="folder for the data, caches, run and reports")] = Path(
        "model-demo-out"),
    steps: Annotated[int, typer.Option("--steps", help="training iterations of tiny")] = 1200,
    scenes: Annotated[int, typer.Option("--scenes", help="synthetic scenes (v1.0-mini: 2 go to mini_val, the "
                                        "rest to mini_train)", min=3, max=10)] = 10,
    samples_per_scene: Annotated[int, typer.Option("--samples-per-scene", help="2 Hz keyframes per scene",
                                                   min=8)] = 20,
    workers: Annotated[int, typer.Option("--workers", help="DataLoader worker processes", min=0)] = 1,
    seed: Annotated[int, typer.Option("--seed", help="data, parameters and training")] = 0,
) -> None:
    """Synthesise, convert, gen-gt, cluster anchors, train `tiny` on the CPU, predict the validation split and
    score it next to the stationary and constant-velocity baselines (reports in OUT/eval, the table in
    OUT/results.md)."""
    run_model_demo(out_dir, steps, scenes, samples_per_scene, workers, seed)


def run_model_demo(out_dir: Path, steps: int, scenes: int, samples_per_scene: int, workers: int, seed: int) -> None:
    """The steps of :func:`demo` (see its help)."""
    from hipad_data.cli.eval_app import write_report
    from hipad_data.converters.driver import run_conversion
    from hipad_data.converters.registry import CONVERTERS
    from hipad_data.gt import generate_gt, load_config
    from hipad_data.metrics.baselines import make_baseline
    from hipad_data.metrics.modes import OpenLoopMetric
    from hipad_data.metrics.open_loop import OpenLoopOptions, evaluate_open_loop
    from hipad_data.model.anchors import compute_anchors, save_anchors
    from hipad_data.model.checkpoint import load_checkpoint
    from hipad_data.model.config import get_config
    from hipad_data.model.predict import predict_cache
    from hipad_data.model.train_config import train_preset
    from hipad_data.model.train_state import latest_checkpoint
    from hipad_data.model.trainer import train
    from hipad_data.testing.nuscenes.generator import SynthConfig, generate

    t0 = time.perf_counter()
    out_dir.mkdir(parents=True, exist_ok=True)
    data = out_dir / "nuscenes"
    synth = SynthConfig(n_scenes=scenes, samples_per_scene=samples_per_scene, seed=seed, with_images=True,
                        with_lidar=True)
    if not (data / "v1.0-mini" / "sample.json").is_file():
        generate(data, synth)
    out.print(f"[1/7] synthetic nuScenes (v1.0-mini, {scenes} scenes x {samples_per_scene} keyframes, rendered "
              f"cameras, lidar sweeps) in {data}", markup=False)
    nus = CONVERTERS["nuscenes"]
    caches = {}
    for split in ("mini_train", "mini_val"):
        caches[split] = out_dir / f"cache-{split}"
        run_conversion(nus.convert, nus.list_units(data, "v1.0-mini", split=split), caches[split], workers=1)
    out.print(f"[2/7] converted: {caches['mini_train']} (training), {caches['mini_val']} (validation)", markup=False)
    gts = {}
    for split, cache in caches.items():
        gts[split] = out_dir / f"GT-{split}.parquet"
        if not gts[split].is_file():
            generate_gt(cache, gts[split], load_config(None))
    out.print(f"[3/7] ground truth: {gts['mini_train']}, {gts['mini_val']}", markup=False)
    cfg = get_config("tiny")
    anchors = out_dir / "anchors.safetensors"
    if not anchors.is_file():
        save_anchors(anchors, compute_anchors(caches["mini_train"], gts["mini_train"], cfg, seed=seed), cfg)
    out.print(f"[4/7] anchors (k-means of the training GT) -> {anchors}", markup=False)
    run = out_dir / "run"
    tcfg = train_preset(cfg.name, steps=steps, seed=seed, num_workers=workers, val_every=0)
    t_train = time.perf_counter()
    if not (run / "model.safetensors").is_file() or json.loads((run / "run.json").read_text())["train_config"][
            "steps"] != steps:
        result = train(cfg, tcfg, caches["mini_train"], run, gt=gts["mini_train"], anchors=anchors,
                       resume=latest_checkpoint(run) is not None, image_root=str(data),
                       log=lambda m: out.print(m, markup=False),
                       on_step=lambda s, v: out.print(f"  step {s}/{steps} loss {v['loss']:.3f}", markup=False)
                       if s % 100 == 0 else None)
        out.print(f"[5/7] trained tiny for {result.step} steps in {time.perf_counter() - t_train:.0f} s -> "
                  f"{run / 'model.safetensors'}", markup=False)
    else:
        out.print(f"[5/7] trained tiny: {run / 'model.safetensors'} (exists)", markup=False)
    preds = out_dir / "eval" / "tiny.json"
    preds.parent.mkdir(parents=True, exist_ok=True)
    n = predict_cache(load_checkpoint(run / "model.safetensors"), caches["mini_val"], preds, gts["mini_val"],
                      image_root=str(data))
    out.print(f"[6/7] predicted {n} validation keyframes -> {preds}", markup=False)
    rows: dict[str, dict[str, Any]] = {}
    everything = tuple(OpenLoopMetric(m) for m in ("planning", "detection", "tracking", "map", "motion"))
    for name in ("stationary", "constant-velocity", "tiny"):
        path = preds if name == "tiny" else out_dir / "eval" / f"{name}.json"
        if name != "tiny":
            make_baseline(name, caches["mini_val"], path, str(gts["mini_val"]))
        metrics = everything if name == "tiny" else (OpenLoopMetric.PLANNING,)
        report, _ = evaluate_open_loop(caches["mini_val"], path, OpenLoopOptions(metrics=metrics,
                                                                                gt_path=str(gts["mini_val"])))
        write_report(report, out_dir / "eval" / f"{name}.report.json")
        rows[name] = report
    title = f"validation split ({n} keyframes, sparsedrive protocol, detection_cvpr_2019)"
    out.print(f"[7/7] scored with hipad-eval; reports in {out_dir / 'eval'}", markup=False)
    out.print(result_table(rows, title))
    (out_dir / "results.md").write_text(f"{title}\n\n{markdown_table(rows)}\n")
    out.print(f"model demo finished in {time.perf_counter() - t0:.0f} s; table in {out_dir / 'results.md'}",
              markup=False)
