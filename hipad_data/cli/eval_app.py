"""The ``hipad-eval`` console script: one command, the mode chosen by ``--pred`` or ``--closed-loop``."""

from __future__ import annotations

import json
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

app = typer.Typer(name="hipad-eval", pretty_exceptions_enable=False, add_completion=False)


def _clean(x: Any) -> Any:
    if isinstance(x, float):
        return None if math.isnan(x) else x
    if isinstance(x, dict):
        return {str(k): _clean(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_clean(v) for v in x]
    return x


def write_report(report: dict[str, Any], path: Path) -> None:
    """JSON (NaN -> null), written atomically."""
    from hipad_data.cache.store import atomic_write_bytes

    with writing(path, "--out"):
        atomic_write_bytes(path, json.dumps(_clean(report), indent=2, sort_keys=False).encode())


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
    from hipad_data.cli.perception_tables import perception_tables

    return tables + perception_tables(report)


@app.command(help="Score predictions: open-loop planning and nuScenes detection against a cache, or Bench2Drive "
                  "closed-loop result files.")
@handle_errors
def evaluate(
    pred: Annotated[Path | None, typer.Option(help="Predictions JSON (open loop); schema in the README.")] = None,
    cache: Annotated[Path | None, typer.Option(help="Clip cache with the ground truth (open loop).")] = None,
    gt: Annotated[Path | None, typer.Option(help="GT.parquet from gen-gt (positions); computed when absent.")] = None,
    metrics: Annotated[str, typer.Option(
        help="planning, detection, map, motion (comma-separated).")] = "planning,detection",
    protocol: Annotated[Protocol, typer.Option(help="sparsedrive, stp3 (VAD), uniad or bevplanner.")] = (
        Protocol.SPARSEDRIVE),
    plan_key: Annotated[str, typer.Option(help="Granularity of the plan to score.")] = "temporal_2hz",
    pred_frame: Annotated[PredFrame, typer.Option(
        help="ego (x forward, y left) or lidar (nuScenes LIDAR_TOP, x right, y forward; scored against the "
             "sparsedrive preset's GT).")] = PredFrame.EGO,
    heading: Annotated[Heading, typer.Option(
        help="sparsedrive ego heading: official (SparseDrive's get_yaw: a zero difference points the box to the "
             "ego's right) or corrected (it keeps the previous heading).")] = Heading.OFFICIAL,
    allow_missing: Annotated[bool, typer.Option(
        help="Score a missing token as 'no boxes, no plan'; a sample without the plan is left out of planning.")
    ] = False,
    config: Annotated[Path | None, typer.Option(help="A nuscenes-devkit detection config JSON.")] = None,
    map_variant: Annotated[MapVariant, typer.Option(
        help="--metrics map: maptr (MapTR / VAD / HiP-AD: 100 points, 2 m buffer gate, float32 AP) or sparsedrive "
             "(200 points, no gate, GT simplified at 0.2 m).")] = MapVariant.MAPTR,
    motion_protocol: Annotated[MotionProtocol, typer.Option(
        help="--metrics motion: sparsedrive (= UniAD, errors through the TP curve), vip3d or vad.")] = (
        MotionProtocol.SPARSEDRIVE),
    csv: Annotated[Path | None, typer.Option(help="Write per-sample values here (parquet and CSV).")] = None,
    source: Annotated[str | None, typer.Option(
        help="Score only the clips of this source (nuscenes, bench2drive, ...); default: all.")] = None,
    closed_loop: Annotated[Path | None, typer.Option(
        help="Bench2Drive merged results JSON, or a directory of per-route JSONs (closed loop).")] = None,
    routes: Annotated[Path | None, typer.Option(
        help="Routes XML (closed loop): its route count is the DS / SR denominator (220 without it).")] = None,
    metric_dir: Annotated[Path | None, typer.Option(
        help="Folder of <save_name>/metric_info.json for comfortness (closed loop).")] = None,
    comfort: Annotated[ComfortMode, typer.Option(
        help="official (the script's quirks) or corrected.")] = ComfortMode.OFFICIAL,
    denominator: Annotated[int | None, typer.Option(
        help="Override the DS / SR denominator (at least the number of scored routes).", min=1)] = None,
    dedupe: Annotated[Dedupe, typer.Option(help="What a duplicated route_id does: error, or keep the last record.")]
    = Dedupe.ERROR,
    out_path: Annotated[Path | None, typer.Option("--out", help="Write the report JSON here.")] = None,
) -> None:
    # Outputs are checked before anything is computed: a bad --out must not cost a whole evaluation.
    check_output_file(out_path, "--out", (pred, gt, config, closed_loop, routes))
    check_output_dir(csv, "--csv")
    if closed_loop is not None:
        _closed_loop(closed_loop, routes, metric_dir, comfort, denominator, dedupe, csv, out_path)
        return
    if pred is None or cache is None:
        print_error("give --pred and --cache (open loop), or --closed-loop (Bench2Drive results); see --help")
        raise typer.Exit(2)
    check_input_file(pred, "--pred")
    check_parquet(gt, "--gt")
    check_input_file(config, "--config")
    from hipad_data.metrics.detection.config import load_detection_config
    from hipad_data.metrics.open_loop import OpenLoopOptions, evaluate_open_loop

    chosen = tuple(m.strip() for m in metrics.split(",") if m.strip())
    if not chosen or set(chosen) - {m.value for m in OpenLoopMetric}:
        raise typer.BadParameter("choose among planning, detection, map, motion", param_hint="--metrics")
    from hipad_data.metrics.map.config import MapConfig
    from hipad_data.metrics.motion.config import MotionConfig

    opts = OpenLoopOptions(metrics=tuple(OpenLoopMetric(m) for m in chosen), protocol=protocol, plan_key=plan_key,
                           pred_frame=pred_frame, heading=heading, allow_missing=allow_missing,
                           gt_path=str(gt) if gt else None, detection=load_detection_config(config), source=source,
                           tables=csv is not None, map=MapConfig.for_variant(map_variant),
                           motion=MotionConfig.for_protocol(motion_protocol))
    report, tables = evaluate_open_loop(cache, pred, opts)
    for t in _open_loop_tables(report):
        out.print(t)
    for note in report["notes"]:
        out.print(f"note: {note}", markup=False)
    if out_path is not None:
        write_report(report, out_path)
        out.print(f"report written to {out_path}", markup=False)
    if csv is not None and tables:
        import pandas as pd

        for name, columns in tables.items():
            _write_table(pd.DataFrame(columns), csv / name)
        out.print(f"per-sample tables ({', '.join(tables)}) written to {csv}", markup=False)


def _write_table(df: Any, stem: Path) -> None:
    """``stem``.parquet and ``stem``.csv, each written atomically."""
    import io

    from hipad_data.cache.store import atomic_write_bytes

    buf = io.BytesIO()
    df.to_parquet(buf, index=False)
    with writing(stem.parent, "--csv"):
        stem.parent.mkdir(parents=True, exist_ok=True)
        atomic_write_bytes(stem.with_suffix(".parquet"), buf.getvalue())
        atomic_write_bytes(stem.with_suffix(".csv"), df.to_csv(index=False).encode())


def _closed_loop(results: Path, routes: Path | None, metric_dir: Path | None, comfort: ComfortMode,
                 denominator: int | None, dedupe: Dedupe, csv: Path | None, out_path: Path | None) -> None:
    from hipad_data.metrics.closed_loop import ClosedLoopConfig, load_records, load_routes, score_closed_loop

    check_input_file(routes, "--routes")
    check_input_dir(metric_dir, "--metric-dir")
    records, notes = load_records(results, dedupe)
    route_info = load_routes(routes) if routes else None
    cfg = ClosedLoopConfig(denominator=denominator, comfort_mode=comfort,
                           metric_dir=str(metric_dir) if metric_dir else None)
    report, per_route = score_closed_loop(records, route_info, cfg)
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
        import pandas as pd

        _write_table(pd.DataFrame(per_route), csv / "closed_loop_per_route")


def main() -> None:
    app()


if __name__ == "__main__":
    main()
