"""The ``hipad-model`` console script: ``info`` (parameters and GMAC of a config), ``train`` (a run folder of
checkpoints from a clip cache), ``predict`` (a checkpoint over a clip cache -> preds.json) and ``demo``. torch is
imported inside the commands, so ``--help`` stays fast."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated, Any

import typer
from rich.table import Table

from hipad_data.cli.common import check_input_dir, check_input_file, check_output_file, handle_errors, out, writing
from hipad_data.cli.model_demo import demo

app = typer.Typer(name="hipad-model", pretty_exceptions_enable=False, add_completion=False, no_args_is_help=True,
                  help="The reference HiP-AD model (plain PyTorch; the \\[model] extra).")


def _config(name: str) -> Any:
    from hipad_data.errors import HipadInputError
    from hipad_data.model.config import get_config

    try:
        return get_config(name)
    except ValueError as e:
        raise HipadInputError(str(e), field="--config") from None


@app.command()
@handle_errors
def info(config: Annotated[str, typer.Option("--config", help="paper-b2d | paper-nuscenes | tiny | tiny-b2d")]
         = "paper-b2d",
         as_json: Annotated[bool, typer.Option("--json", help="print JSON instead of a table")] = False) -> None:
    """Per-module parameter table (the model reference's §13.1 rows) and GMAC (§14 convention B: convolutions and
    linear layers incl. attention projections; no attention core, no deformable sum) at the config's input size,
    batch 1, first frame."""
    from hipad_data.model.hipad import HipAD
    from hipad_data.model.macs import config_macs
    from hipad_data.model.params import parameter_table, trainable_parameters

    cfg = _config(config)
    model = HipAD(cfg)
    table = parameter_table(model)
    macs = config_macs(cfg)
    total_macs = sum(macs.values())
    modules = {row: {**counts, "gmac": macs.get(row, 0) / 1e9} for row, counts in table.items()}
    if as_json:
        out.print_json(json.dumps({"config": cfg.name, "trainable_params": trainable_parameters(model),
                                   "all_params": sum(c["all"] for c in table.values()), "gmac": total_macs / 1e9,
                                   "input_hw": list(cfg.image_hw), "cameras": cfg.num_cams, "modules": modules}))
        return
    t = Table(title=f"{cfg.name}: {cfg.num_cams} x {cfg.image_hw[1]} x {cfg.image_hw[0]}")
    for col in ("module", "trainable", "all", "GMAC"):
        t.add_column(col, justify="left" if col == "module" else "right")
    for row, m in modules.items():
        t.add_row(row, f"{m['trainable']:,}", f"{m['all']:,}", f"{m['gmac']:.2f}")
    t.add_row("total", f"{trainable_parameters(model):,}", f"{sum(c['all'] for c in table.values()):,}",
              f"{total_macs / 1e9:.2f}", style="bold")
    out.print(t)


@app.command()
@handle_errors
def predict(cache: Annotated[Path, typer.Option("--cache", help="clip cache folder")],
            out_path: Annotated[Path, typer.Option("--out", help="preds.json to write")],
            ckpt: Annotated[Path | None, typer.Option("--ckpt", help="model.safetensors (+ model.json)")] = None,
            config: Annotated[str | None, typer.Option("--config", help="no checkpoint: a freshly initialised "
                                                       "model of this config (pipeline checks)")] = None,
            gt: Annotated[Path | None, typer.Option("--gt", help="GT.parquet (else computed from the clips)")] = None,
            image_root: Annotated[str, typer.Option("--image-root", help="folder of relative image paths")] = "",
            missing_black: Annotated[bool, typer.Option("--missing-images-black", help="a missing image is black "
                                                        "(counted) instead of an error")] = False,
            ) -> None:
    """Run every sequence of CACHE in time order (det memory carried) and write preds.json for ``hipad-eval``."""
    from rich.progress import Progress

    from hipad_data.errors import HipadInputError
    from hipad_data.model.checkpoint import load_checkpoint
    from hipad_data.model.hipad import HipAD
    from hipad_data.model.predict import predict_cache

    check_input_dir(cache, "--cache")
    if gt is not None:
        check_input_file(gt, "--gt")
    check_output_file(out_path, "--out")
    if (ckpt is None) == (config is None):
        raise HipadInputError("give exactly one of --ckpt FILE and --config NAME", field="--ckpt")
    if ckpt is not None:
        check_input_file(ckpt, "--ckpt")
        model = load_checkpoint(ckpt)
    else:
        model = HipAD(_config(str(config)))
    try:
        import hipad_data.loader  # noqa: F401
    except ImportError:
        raise HipadInputError("predict needs hipad_data.loader (issue 13), which this build lacks",
                              field="--cache") from None
    with Progress(transient=True) as bar:
        task = bar.add_task("predicting", total=None)

        def start(total: int) -> Any:
            bar.update(task, total=total)
            return lambda: bar.advance(task)

        with writing(out_path, "--out"):
            n = predict_cache(model, cache, out_path, gt, start, image_root, missing_black)
    out.print(f"{n} samples -> {out_path}")


@app.command()
@handle_errors
def anchors(cache: Annotated[Path, typer.Option("--cache", help="clip cache folder")],
            config: Annotated[str, typer.Option("--config", help="paper-b2d | paper-nuscenes | tiny")],
            out_path: Annotated[Path, typer.Option("--out", help="anchors.safetensors to write")],
            gt: Annotated[Path | None, typer.Option("--gt", help="GT.parquet with spatial_5m (else computed from "
                                                    "the clips)")] = None,
            seed: Annotated[int, typer.Option("--seed", min=0, help="k-means seed")] = 0,
            map_mode: Annotated[str, typer.Option("--map-mode", help="official (k-means of polyline centres + "
                                                  "straight segments, the released script) | polylines (k-means "
                                                  "of the GT polylines)")] = "official",
            ) -> None:
    """Cluster the config's anchors from every keyframe of CACHE (no images read): det (k-means of GT box centres),
    map, plan (cumulative spatial 5 m GT per command, and the 2 m anchors derived from it) and motion (agent-frame
    futures per class); seeded and deterministic. Load them with ``hipad_data.model.anchors.load_anchors`` /
    ``apply_anchors``."""
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

    from hipad_data._enums import parse_mode
    from hipad_data.model.anchors import MapMode, compute_anchors, save_anchors

    mode = parse_mode(MapMode, map_mode, "--map-mode")
    check_input_dir(cache, "--cache")
    if gt is not None:
        check_input_file(gt, "--gt")
    check_output_file(out_path, "--out")
    cfg = _config(config)
    columns = (TextColumn("clustering anchors: keyframes"), BarColumn(), MofNCompleteColumn(), TimeRemainingColumn())
    with Progress(*columns, transient=True) as bar:
        task = bar.add_task("keyframes", total=None)

        def start(total: int) -> Any:
            bar.update(task, total=total)
            return lambda: bar.advance(task)

        result = compute_anchors(cache, gt, cfg, seed, start, mode)
    with writing(out_path, "--out"):
        save_anchors(out_path, result, cfg)
    c = result.counts
    t = Table(title=f"anchors of {cfg.name} from {c['keyframes']} keyframes of {c['clips']} clips (seed {seed})")
    for col in ("set", "shape", "samples clustered"):
        t.add_column(col, justify="left" if col == "set" else "right")
    per_cmd = ", ".join(str(v) for v in c["plan_per_command"].values())
    per_cls = ", ".join(f"{k} {v}" for k, v in c["motion_per_class"].items())
    samples = {"det": f"{c['det']} box centres", "map": f"{c['map']} polylines ({c['map_mode']})",
               "plan": f"{c['plan']} spatial_5m ({per_cmd} per command)", "motion": f"{per_cls}"}
    for name, arr in result.items():
        t.add_row(name, " x ".join(map(str, arr.shape)), samples[name])
    out.print(t)
    for note in result.notes:
        out.print(f"note: {note}", markup=False)
    out.print(f"-> {out_path}")


@app.command()
@handle_errors
def train(
    cache: Annotated[Path, typer.Option("--cache", help="clip cache folder (with camera images)")],
    out_dir: Annotated[Path, typer.Option("--out", help="run folder: metrics.jsonl, checkpoints/, model.safetensors")],
    config: Annotated[str, typer.Option("--config", help="paper-b2d | paper-nuscenes | tiny | tiny-b2d")] = "tiny",
    gt: Annotated[Path | None, typer.Option("--gt", help="GT.parquet (else computed from the clips)")] = None,
    stage: Annotated[int, typer.Option("--stage", help="1: det, map, one temp-2 Hz plan group, no plan / ego / "
                                       "motion loss; 2: everything")] = 2,
    steps: Annotated[int | None, typer.Option("--steps", help="iterations (the cosine schedule's length)")] = None,
    init: Annotated[Path | None, typer.Option("--init", help="checkpoint loaded non-strictly (stage 2 from stage "
                                              "1); fresh tensors are logged")] = None,
    resume: Annotated[bool, typer.Option("--resume", help="continue the run in --out exactly where its last "
                                         "checkpoint stopped")] = False,
    anchors: Annotated[Path | None, typer.Option("--anchors", help="anchors.safetensors from `hipad-model "
                                                 "anchors`")] = None,
    split: Annotated[str | None, typer.Option("--split", help="train on the clips of this split only")] = None,
    val_cache: Annotated[Path | None, typer.Option("--val-cache", help="clip cache scored during training")] = None,
    val_gt: Annotated[Path | None, typer.Option("--val-gt", help="GT.parquet of --val-cache")] = None,
    val_every: Annotated[int | None, typer.Option("--val-every", help="validate every N steps (and at the end)")]
    = None,
    batch_size: Annotated[int | None, typer.Option("--batch-size", help="temporal batch slots")] = None,
    lr: Annotated[float | None, typer.Option("--lr", help="AdamW learning rate (backbone x 0.5)")] = None,
    ckpt_every: Annotated[int | None, typer.Option("--ckpt-every", help="checkpoint every N steps")] = None,
    workers: Annotated[int | None, typer.Option("--workers", help="DataLoader worker processes")] = None,
    seed: Annotated[int | None, typer.Option("--seed", help="parameters, dropout, data order, augmentation")] = None,
    device: Annotated[str | None, typer.Option("--device", help="cuda | cpu (default: cuda when available)")] = None,
    image_root: Annotated[str, typer.Option("--image-root", help="folder of relative image paths (the dataset "
                                            "root)")] = "",
    loss_weight: Annotated[list[str] | None, typer.Option("--loss-weight", help="NAME=WEIGHT over the config's "
                                                          "recipe, e.g. det_cls=2.0 (the paper's); repeatable")]
    = None,
    photometric: Annotated[bool | None, typer.Option("--photometric/--no-photometric", help="photometric "
                                                     "distortion in the training augmentation (default: the "
                                                     "config's recipe; tiny: off, the paper's: on)")] = None,
) -> None:
    """Train the reference model on CACHE: HiP-AD's losses and matching, AdamW with the backbone lr factor, warm-up
    and cosine schedule, gradient clipping, fp16 backbone on CUDA, a temporal batch sampler carrying the det cache.
    The recipe defaults are the paper's (per config: `tiny` trains on a CPU in minutes); the run's losses go to
    OUT/metrics.jsonl, checkpoints to OUT/checkpoints/, the final network to OUT/model.safetensors."""
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

    from hipad_data.model.train_config import train_preset
    from hipad_data.model.trainer import train as run_training

    check_input_dir(cache, "--cache")
    for path, name in ((gt, "--gt"), (init, "--init"), (anchors, "--anchors"), (val_gt, "--val-gt")):
        if path is not None:
            check_input_file(path, name)
    if val_cache is not None:
        check_input_dir(val_cache, "--val-cache")
    cfg = _config(config)
    tcfg = train_preset(cfg.name, stage=stage, steps=steps, batch_size=batch_size, lr=lr, ckpt_every=ckpt_every,
                        num_workers=workers, seed=seed, val_every=val_every, photometric=photometric,
                        loss_weights=_loss_weights(loss_weight or []))
    columns = (TextColumn("[bold]train"), BarColumn(), MofNCompleteColumn(), TimeRemainingColumn(),
               TextColumn("{task.fields[losses]}"))
    bar = Progress(*columns, console=out)  # started by the first step: the input checks print nothing else
    task = bar.add_task("train", total=tcfg.steps, losses="")

    def on_step(step: int, losses: dict[str, float]) -> None:
        if not bar.live.is_started:
            bar.start()
        shown = " ".join(f"{k} {v:.3f}" for k, v in losses.items() if k == "loss" or k.endswith(("_cls", "_reg")))
        bar.update(task, completed=step, losses=shown)

    try:
        result = run_training(cfg, tcfg, cache, out_dir, gt=gt, split=split, val_cache=val_cache, val_gt=val_gt,
                              init=init, anchors=anchors, resume=resume, device=device, image_root=image_root,
                              log=lambda m: out.print(m, markup=False), on_step=on_step)
    finally:
        bar.stop()
    out.print(f"{result.step} steps; loss {result.losses.get('loss', float('nan')):.4f}; "
              f"model -> {out_dir / 'model.safetensors'}", markup=False)


def _loss_weights(items: list[str]) -> dict[str, float]:
    """``--loss-weight NAME=WEIGHT`` options -> {name: weight}; a malformed one is a ``HipadInputError``."""
    from hipad_data.errors import HipadInputError

    weights: dict[str, float] = {}
    for item in items:
        name, _, value = (part.strip() for part in item.partition("="))
        try:
            weight = float(value)
        except ValueError:
            weight = None
        if not name or weight is None:
            raise HipadInputError(f"expected NAME=WEIGHT (e.g. det_cls=2.0), got {item!r}", field="--loss-weight")
        weights[name] = weight
    return weights


app.command(name="demo")(demo)


def main() -> None:
    """Entry point of ``hipad-model``."""
    app()


if __name__ == "__main__":
    main()
