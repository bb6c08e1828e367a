"""The ``hipad-eval`` console script: ``hipad-eval open-loop`` and ``hipad-eval closed-loop``.

The forms of wave 1, ``hipad-eval --pred P --cache C ...`` and ``hipad-eval --closed-loop RESULTS ...``, keep working:
without a subcommand, ``--pred`` / ``--closed-loop`` choose the mode. Each command parses its options, builds a
config, calls one library function (:func:`~hipad_data.metrics.open_loop.evaluate_open_loop`,
:func:`~hipad_data.metrics.closed_loop.evaluate_closed_loop`) and prints; the library writes the report and the
tables (:mod:`hipad_data.metrics.report_files`)."""

from __future__ import annotations

import inspect
import math
from pathlib import Path
from typing import Annotated, Any

import typer
from rich.table import Table

from hipad_data.cli.common import (
    check_input_dir,
    check_input_file,
    check_output_dir,
    check_output_file,
    check_parquet,
    handle_errors,
    out,
    print_error,
    writing,
)
from hipad_data.metrics.closed_loop.modes import ComfortMode, Dedupe
from hipad_data.metrics.modes import Heading, MapVariant, MotionProtocol, OpenLoopMetric, PredFrame, Protocol

app = typer.Typer(name="hipad-eval", pretty_exceptions_enable=False, add_completion=False,
                  help="Score predictions: `hipad-eval open-loop` (planning and nuScenes detection against a clip "
                       "cache) or `hipad-eval closed-loop` (Bench2Drive result files). The forms `hipad-eval --pred "
                       "P --cache C ...` and `hipad-eval --closed-loop RESULTS ...` still work.")


def write_report(report: dict[str, Any], path: Path) -> None:
    """Write the report JSON (NaN -> null) atomically; an unwritable ``--out`` is one line naming it."""
    from hipad_data.metrics.report_files import write_report as write

    with writing(path, "--out"):
        write(report, path)


def write_tables(tables: dict[str, Any], folder: Path) -> None:
    """Write the ``--csv`` tables (parquet and CSV per table) atomically; an unwritable folder is one line."""
    from hipad_data.metrics.report_files import write_tables as write

    with writing(folder, "--csv"):
        write(tables, folder)


def _open_loop_tables(report: dict[str, Any]) -> list[Table]:
    tables = []
    if "planning" in report:
        p = report["planning"]
        t = Table(title=f"planning ({p['protocol']}, {p['n_samples']} samples)")
        for col in ("metric", "1s", "2s", "3s", "avg"):
            t.add_column(col, justify="right" if col != "metric" else "left")
        for name, scale, unit in (("L2", 1, " m"), ("collision", 100, " %"), ("gt_collision", 100, " %"),
                                  ("boundary", 100, " %")):
            if name in p:
                t.add_row(name + unit, *(f"{p[name][k] * scale:.4f}" for k in ("1s", "2s", "3s", "avg")))
        tables.append(t)
    if "detection" in report:
        d = report["detection"]
        t = Table(title=f"detection: mAP {d['mAP']:.4f}  NDS {d['NDS']:.4f}")
        cols = ("AP", "ATE", "ASE", "AOE", "AVE", "AAE")
        t.add_column("class")
        for c in cols:
            t.add_column(c, justify="right")
        for cls, row in d["per_class"].items():
            t.add_row(cls, *("nan" if math.isnan(row[c]) else f"{row[c]:.3f}" for c in cols))
        t.add_row("[bold]mean", f"{d['mAP']:.3f}", *(f"{d['m' + c]:.3f}" for c in cols[1:]))
        tables.append(t)
    if "tracking" in report:
        tables.append(_tracking_table(report["tracking"]))
    from hipad_data.cli.perception_tables import perception_tables

    return tables + perception_tables(report)


def _tracking_table(d: dict[str, Any]) -> Table:
    """The Rich table of ``report["tracking"]``: per class and over classes."""
    t = Table(title=f"tracking: AMOTA {d['amota']:.4f}  AMOTP {d['amotp']:.4f} m")
    cols = ("amota", "amotp", "mota", "motp", "recall", "ids", "frag", "tid", "lgd")
    t.add_column("class")
    for c in cols:
        t.add_column(c.upper(), justify="right")

    def fmt(v: float) -> str:
        return "nan" if math.isnan(v) else f"{v:.3f}"

    for cls, row in d["per_class"].items():
        t.add_row(cls, *(fmt(row[c]) for c in cols))
    t.add_row("[bold]all", *(fmt(d[c]) for c in cols))
    return t


# The options, once: the subcommands and the wave-1 form without a subcommand share them.
Pred = Annotated[Path | None, typer.Option(help="Predictions JSON (open loop); schema in the README.")]
Cache = Annotated[Path | None, typer.Option(help="Clip cache with the ground truth (open loop).")]
GTFile = Annotated[Path | None, typer.Option("--gt", help="GT.parquet from gen-gt (positions); computed when absent.")]
Metrics = Annotated[str, typer.Option(
    help="planning, detection, tracking (boxes with tracking_id), pdms (NAVSIM's PDM score of the plans), map "
         "(vector-map mAP), motion (minADE, minFDE, MR, EPA), comma-separated.")]
MapVariantOpt = Annotated[MapVariant, typer.Option(
    "--map-variant", help="--metrics map: maptr (MapTR / VAD / HiP-AD: 100 points, 2 m buffer gate, float32 AP) or "
                          "sparsedrive (200 points, no gate, GT simplified at 0.2 m).")]
MotionProtocolOpt = Annotated[MotionProtocol, typer.Option(
    "--motion-protocol", help="--metrics motion: sparsedrive (= UniAD, errors through the TP curve), vip3d or vad.")]
ProtocolOpt = Annotated[Protocol, typer.Option("--protocol", help="sparsedrive, stp3 (VAD), uniad or bevplanner.")]
PlanKey = Annotated[str, typer.Option(help="Granularity of the plan to score.")]
PredFrameOpt = Annotated[PredFrame, typer.Option(
    "--pred-frame", help="ego (x forward, y left) or lidar (nuScenes LIDAR_TOP, x right, y forward; scored against "
                         "the sparsedrive preset's GT).")]
HeadingOpt = Annotated[Heading, typer.Option(
    "--heading", help="sparsedrive ego heading: official (SparseDrive's get_yaw: a zero difference points the box to "
                      "the ego's right) or corrected (it keeps the previous heading).")]
AllowMissing = Annotated[bool, typer.Option(
    help="Score a missing token as 'no boxes, no plan'; a sample without the plan is left out of planning.")]
DetConfig = Annotated[Path | None, typer.Option("--config", help="A nuscenes-devkit detection config JSON.")]
Csv = Annotated[Path | None, typer.Option(help="Write per-sample values here (parquet and CSV).")]
Source = Annotated[str | None, typer.Option(
    help="Score only the clips of this source (nuscenes, bench2drive, ...); default: all.")]
Routes = Annotated[Path | None, typer.Option(
    help="Routes XML (closed loop): its route count is the DS / SR denominator (220 without it).")]
MetricDir = Annotated[Path | None, typer.Option(
    help="Folder of <save_name>/metric_info.json for comfortness (closed loop).")]
Comfort = Annotated[ComfortMode, typer.Option("--comfort", help="official (the script's quirks) or corrected.")]
Denominator = Annotated[int | None, typer.Option(
    help="Override the DS / SR denominator (at least the number of scored routes).", min=1)]
DedupeOpt = Annotated[Dedupe, typer.Option("--dedupe", help="What a duplicated route_id does: error, or keep the last "
                                                            "record.")]
Out = Annotated[Path | None, typer.Option("--out", help="Write the report JSON here.")]


@app.callback(invoke_without_command=True)
@handle_errors
def wave1_forms(
    ctx: typer.Context,
    pred: Pred = None, cache: Cache = None, gt: GTFile = None, metrics: Metrics = "planning,detection",
    protocol: ProtocolOpt = Protocol.SPARSEDRIVE, plan_key: PlanKey = "temporal_2hz",
    pred_frame: PredFrameOpt = PredFrame.EGO, heading: HeadingOpt = Heading.OFFICIAL,
    allow_missing: AllowMissing = False, config: DetConfig = None, csv: Csv = None, source: Source = None,
    map_variant: MapVariantOpt = MapVariant.MAPTR, motion_protocol: MotionProtocolOpt = MotionProtocol.SPARSEDRIVE,
    closed_loop: Annotated[Path | None, typer.Option(
        help="Bench2Drive merged results JSON, or a directory of per-route JSONs (closed loop; the same as "
             "`hipad-eval closed-loop RESULTS`).")] = None,
    routes: Routes = None, metric_dir: MetricDir = None, comfort: Comfort = ComfortMode.OFFICIAL,
    denominator: Denominator = None, dedupe: DedupeOpt = Dedupe.ERROR, out_path: Out = None,
) -> None:
    """Without a subcommand: ``--pred`` + ``--cache`` score open loop, ``--closed-loop`` scores closed loop."""
    given = {k: v for k, v in ctx.params.items() if k in _DEFAULTS and v != _DEFAULTS[k]}
    if ctx.invoked_subcommand is not None:
        if given:
            print_error(f"put the options after the subcommand: hipad-eval {ctx.invoked_subcommand} "
                        + " ".join("--" + k.replace("_", "-").replace("out-path", "out") for k in given))
            raise typer.Exit(2)
        return
    if closed_loop is not None:
        _closed_loop(closed_loop, routes, metric_dir, comfort, denominator, dedupe, csv, out_path)
        return
    if pred is None or cache is None:
        print_error("give --pred and --cache (open loop), or --closed-loop (Bench2Drive results); see --help")
        raise typer.Exit(2)
    _open_loop(pred, cache, gt, metrics, protocol, plan_key, pred_frame, heading, allow_missing, config, csv, source,
               out_path, map_variant, motion_protocol)


# What each option of the wave-1 form is when not given (to tell given options apart).
_DEFAULTS: dict[str, Any] = {n: p.default for n, p in inspect.signature(wave1_forms).parameters.items()
                             if p.default is not inspect.Parameter.empty}


@app.command("open-loop", help="Score a predictions JSON against a clip cache: open-loop planning (L2, collision "
                               "under a published protocol) and nuScenes detection (mAP, NDS).")
@handle_errors
def open_loop(
    pred: Annotated[Path, typer.Option(help="Predictions JSON; schema in the README.")],
    cache: Annotated[Path, typer.Option(help="Clip cache with the ground truth.")],
    gt: GTFile = None, metrics: Metrics = "planning,detection", protocol: ProtocolOpt = Protocol.SPARSEDRIVE,
    plan_key: PlanKey = "temporal_2hz", pred_frame: PredFrameOpt = PredFrame.EGO,
    heading: HeadingOpt = Heading.OFFICIAL, allow_missing: AllowMissing = False, config: DetConfig = None,
    csv: Csv = None, source: Source = None, out_path: Out = None, map_variant: MapVariantOpt = MapVariant.MAPTR,
    motion_protocol: MotionProtocolOpt = MotionProtocol.SPARSEDRIVE,
) -> None:
    """``hipad-eval open-loop --pred P --cache C ...``: see :func:`_open_loop`."""
    _open_loop(pred, cache, gt, metrics, protocol, plan_key, pred_frame, heading, allow_missing, config, csv, source,
               out_path, map_variant, motion_protocol)


@app.command("closed-loop", help="Score Bench2Drive closed-loop results: driving score, success rate, efficiency, "
                                 "comfortness and the multi-ability scores.")
@handle_errors
def closed_loop_command(
    results: Annotated[Path, typer.Argument(
        help="Bench2Drive merged results JSON, or a directory of per-route JSONs.")],
    routes: Routes = None, metric_dir: MetricDir = None, comfort: Comfort = ComfortMode.OFFICIAL,
    denominator: Denominator = None, dedupe: DedupeOpt = Dedupe.ERROR, csv: Csv = None, out_path: Out = None,
) -> None:
    """``hipad-eval closed-loop RESULTS ...``: see :func:`_closed_loop`."""
    _closed_loop(results, routes, metric_dir, comfort, denominator, dedupe, csv, out_path)


def _open_loop(pred: Path, cache: Path, gt: Path | None, metrics: str, protocol: Protocol, plan_key: str,
               pred_frame: PredFrame, heading: Heading, allow_missing: bool, config: Path | None, csv: Path | None,
               source: str | None, out_path: Path | None, map_variant: MapVariant = MapVariant.MAPTR,
               motion_protocol: MotionProtocol = MotionProtocol.SPARSEDRIVE) -> None:
    # Outputs are checked before anything is computed: a bad --out must not cost a whole evaluation.
    check_output_file(out_path, "--out", (pred, gt, config))
    check_output_dir(csv, "--csv")
    check_input_file(pred, "--pred")
    check_parquet(gt, "--gt")
    check_input_file(config, "--config")
    from hipad_data.metrics.detection.config import load_detection_config
    from hipad_data.metrics.open_loop import OpenLoopOptions, evaluate_open_loop

    chosen = tuple(m.strip() for m in metrics.split(",") if m.strip())
    if not chosen or set(chosen) - {m.value for m in OpenLoopMetric}:
        raise typer.BadParameter(f"choose from {', '.join(m.value for m in OpenLoopMetric)}", param_hint="--metrics")
    from hipad_data.metrics.map.config import MapConfig
    from hipad_data.metrics.motion.config import MotionConfig
    opts = OpenLoopOptions(metrics=tuple(OpenLoopMetric(m) for m in chosen), protocol=protocol, plan_key=plan_key,
                           pred_frame=pred_frame, heading=heading, allow_missing=allow_missing,
                           gt_path=str(gt) if gt else None, detection=load_detection_config(config), source=source,
                           tables=csv is not None, map=MapConfig.for_variant(map_variant),
                           motion=MotionConfig.for_protocol(motion_protocol))
    report, tables = evaluate_open_loop(cache, pred, opts)
    if "pdms" in chosen:
        _add_pdms(report, tables, cache, pred, opts)
    for t in _open_loop_tables(report):
        out.print(t)
    for note in report["notes"]:
        out.print(f"note: {note}", markup=False)
    if out_path is not None:
        write_report(report, out_path)
        out.print(f"report written to {out_path}", markup=False)
    if csv is not None and tables:
        write_tables(tables, csv)
        out.print(f"per-sample tables ({', '.join(tables)}) written to {csv}", markup=False)


def _add_pdms(report: dict[str, Any], tables: dict[str, Any], cache: Path, pred: Path, opts: Any) -> None:
    """The PDM score section (``report["pdms"]``, table ``pdms_per_sample``) from hipad_data.sim."""
    from hipad_data.cache.store import ClipStore
    from hipad_data.metrics.predictions import load_predictions
    from hipad_data.sim.pdm_eval import evaluate_pdms

    store = ClipStore(cache)
    ids = [c for c, r in store.rows().items() if opts.source is None or r.source == opts.source]
    section, table = evaluate_pdms([store.read(c) for c in sorted(ids)], load_predictions(pred), opts.plan_key,
                                   opts.pred_frame.value)
    report.update(section)
    report["notes"] = [*report["notes"], *(f"pdms: {n}" for n in section["pdms"]["notes"])]
    tables.update(table)
    t = Table(title=f"PDM score: PDMS {section['pdms']['pdms']:.4f}  EPDMS {section['pdms']['epdms']:.4f} "
                    f"({section['pdms']['n_samples']} samples)")
    for k in section["pdms"]["sub_metrics"]:
        t.add_column(k, justify="right")
    t.add_row(*("-" if v is None else f"{v:.3f}" for v in section["pdms"]["sub_metrics"].values()))
    out.print(t)


def _closed_loop(results: Path, routes: Path | None, metric_dir: Path | None, comfort: ComfortMode,
                 denominator: int | None, dedupe: Dedupe, csv: Path | None, out_path: Path | None) -> None:
    check_output_file(out_path, "--out", (results, routes))
    check_output_dir(csv, "--csv")
    check_input_file(routes, "--routes")
    check_input_dir(metric_dir, "--metric-dir")
    from hipad_data.metrics.closed_loop import ClosedLoopConfig, evaluate_closed_loop, load_records, load_routes

    records, notes = load_records(results, dedupe)
    route_info = load_routes(routes) if routes else None
    cfg = ClosedLoopConfig(denominator=denominator, comfort_mode=comfort,
                           metric_dir=str(metric_dir) if metric_dir else None)
    result = evaluate_closed_loop(records, route_info, cfg)
    report = result.to_report()
    cl = report["closed_loop"]
    cl["notes"] = notes + cl["notes"]
    t = Table(title=f"Bench2Drive closed loop: {cl['n_routes']} of {cl['n_expected']} routes")
    t.add_column("metric")
    t.add_column("value", justify="right")

    def fmt(v: Any) -> str:
        return "-" if v is None or (isinstance(v, float) and math.isnan(v)) else f"{v:.2f}"

    for key, label in (("driving_score", "Driving Score"), ("success_rate", "Success Rate (%)"),
                       ("efficiency", "Efficiency"), ("comfortness", f"Comfortness ({cl['comfort_mode']})")):
        t.add_row(label, fmt(cl[key]))
    for k, v in cl["abilities"].items():
        t.add_row(f"ability {k}" + (" (lower bound)" if k == "Traffic_Signs" and "lower" in cl["traffic_signs"]
                                    else ""), fmt(v))
    out.print(t)
    for note in cl["notes"]:
        out.print(f"note: {note}", markup=False)
    if out_path is not None:
        write_report(report, out_path)
        out.print(f"report written to {out_path}", markup=False)
    if csv is not None:
        write_tables({"closed_loop_per_route": result.per_route()}, csv)


def main() -> None:
    """Entry point of the ``hipad-eval`` console script."""
    app()


if __name__ == "__main__":
    main()
