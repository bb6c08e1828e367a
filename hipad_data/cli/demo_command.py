"""``hipad-data demo``: the end-to-end showcase on generated data, growing with every feature."""

from __future__ import annotations

import time
from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import pyarrow.parquet as pq
import typer
from rich.table import Table

from hipad_data.cli.common import check_output_dir, handle_errors, out, writing

if TYPE_CHECKING:
    from hipad_data.cache.store import ClipStore


@handle_errors
def demo(
    out_dir: Annotated[Path, typer.Option("--out", help="Folder for the synthetic data, the cache and outputs.")],
    scenes: Annotated[int, typer.Option(help="Synthetic nuScenes scenes.", min=1)] = 4,
    samples_per_scene: Annotated[int, typer.Option(help="Keyframes per scene.", min=2)] = 20,
    with_images: Annotated[bool, typer.Option(help="Render camera JPEGs (needs OpenCV).")] = True,
    workers: Annotated[int, typer.Option(help="Conversion workers.", min=1)] = 2,
) -> None:
    """Synthesise nuScenes-format data, convert it into a cache, validate it, generate the planning ground truth,
    draw one BEV PNG per scene, export tables, score the baselines and print the summary."""
    from hipad_data._optional import has_module

    check_output_dir(out_dir, "--out")
    with_images = with_images and has_module("cv2")  # a core install runs the demo without images
    with writing(out_dir, "--out"):
        _run_demo(out_dir, scenes, samples_per_scene, with_images, workers)


def _run_demo(out_dir: Path, scenes: int, samples_per_scene: int, with_images: bool, workers: int) -> None:
    from hipad_data.cache.store import ClipStore
    from hipad_data.cache.validate import validate_cache
    from hipad_data.cli.cache_commands import info_tables
    from hipad_data.converters.driver import run_conversion
    from hipad_data.converters.registry import CONVERTERS
    from hipad_data.export.tables import export_table
    from hipad_data.gt import generate_gt, load_config
    from hipad_data.gt.writer import agents_path
    from hipad_data.testing.bench2drive import generate as generate_b2d
    from hipad_data.testing.nuscenes.generator import SynthConfig, generate

    t0 = time.perf_counter()
    data, cache = out_dir / "nuscenes", out_dir / "cache"
    specs = generate(data, SynthConfig(n_scenes=scenes, samples_per_scene=samples_per_scene, seed=0,
                                       with_images=with_images))
    out.print(f"[1/6] synthesised {len(specs)} nuScenes-format scenes in {data} "
              f"({', '.join(s.kind for s in specs)}{'; camera JPEGs rendered' if with_images else ''})")
    nuscenes, bench2drive = CONVERTERS["nuscenes"], CONVERTERS["bench2drive"]
    units = nuscenes.list_units(data, "v1.0-mini")
    report = run_conversion(nuscenes.convert, units, cache, workers=workers)
    b2d_data = out_dir / "bench2drive"
    generate_b2d(b2d_data, b2d_data / "maps", n_frames=40, n_clips=1, images=with_images)
    b2d = run_conversion(bench2drive.convert, bench2drive.list_units(b2d_data, maps=b2d_data / "maps"), cache,
                         workers=1)
    mcap_note = ""
    try:  # the [mcap] extra: one nuScenes clip through export-mcap and back through convert mcap
        from hipad_data.export.mcap import write_clip_mcap

        log = out_dir / "mcap" / f"{units[0].clip_id}.mcap"
        log.parent.mkdir(parents=True, exist_ok=True)
        if not log.exists():
            write_clip_mcap(ClipStore(cache).read(units[0].clip_id), log, source_root=data, id_chars=4)
        mcap = CONVERTERS["mcap"]
        mc = run_conversion(mcap.convert, mcap.list_units([log]), cache, workers=1)
        mcap_note = f", {len(mc.converted) + len(mc.skipped)} MCAP clip (from {log})"
    except ImportError:
        mcap_note = " (no MCAP clip: install the \\[mcap] extra)"  # escaped: Rich would read [mcap] as markup
    out.print(f"[2/6] converted {len(report.converted)} nuScenes and {len(b2d.converted)} Bench2Drive clips"
              f"{mcap_note} into {cache} ({len(report.skipped) + len(b2d.skipped)} already complete)")
    findings, n = validate_cache(str(cache))
    if findings:
        for f in findings:
            out.print(str(f), markup=False)
        raise typer.Exit(1)
    out.print(f"[3/6] validated {n} clips: every check passes")
    store = ClipStore(cache)
    gt_path = out_dir / "GT.parquet"
    n_kf, n_ag = generate_gt(cache, gt_path, load_config(None), workers=workers)
    msg = f"[4/6] ground truth: {n_kf} keyframes -> {gt_path}, {n_ag} agent futures -> {agents_path(gt_path)}"
    if with_images:
        from hipad_data.gt.bev import write_bev_pngs

        pngs = write_bev_pngs([store.read(c) for c in store.clip_ids()], pq.read_table(gt_path), out_dir / "bev")
        msg += f"; {len(pngs)} BEV PNGs in {out_dir / 'bev'}"
    out.print(msg)
    n_rows = {t: export_table(store, t, out_dir / f"{t}.parquet") for t in ("frames", "agents", "map")}
    out.print("[5/6] exported " + ", ".join(f"{t}.parquet ({r} rows)" for t, r in n_rows.items())
              + _export_3d(store, gt_path, out_dir))
    scores = _score_baselines(cache, gt_path, out_dir)
    out.print(f"[6/6] scored the baselines with hipad-eval (sparsedrive protocol, detection_cvpr_2019); reports in "
              f"{out_dir / 'eval'}")
    out.print(scores)
    gt = pq.read_table(gt_path, columns=["style_label", "command"]).to_pandas()
    out.print("style labels: " + ", ".join(f"{k}: {v}" for k, v in sorted(gt.style_label.value_counts().items()))
              + "; commands: " + ", ".join(f"{k}: {v}" for k, v in sorted(gt.command.value_counts().items())))
    for table in info_tables(store):
        out.print(table)
    out.print(f"demo finished in {time.perf_counter() - t0:.1f} s; outputs in {out_dir}")


def _export_3d(store: ClipStore, gt_path: Path, out_dir: Path) -> str:
    """The middle keyframe of the first nuScenes and the first Bench2Drive clip as GLB scenes (export-3d, with
    the GT waypoints and the camera frustums), or a note when the [3d] extra is missing."""
    from hipad_data._optional import has_module

    if not has_module("trimesh"):
        return " (no 3-D scenes: install the \\[3d] extra)"  # escaped: Rich would read [3d] as markup
    from hipad_data.cli.plan_inputs import read_gt_plans
    from hipad_data.export.gltf import SceneOptions, middle_frame, write_keyframe_glb

    rows = store.rows()
    written = []
    for source in ("nuscenes", "bench2drive"):
        ids = sorted(c for c, r in rows.items() if r.source == source)
        if not ids:
            continue
        clip = store.read(ids[0])
        frame = middle_frame(clip)
        plans = read_gt_plans(gt_path, clip.clip_id).get(str(clip.keyframes.token[frame]))
        path = out_dir / "3d" / f"{clip.clip_id}.glb"
        path.parent.mkdir(parents=True, exist_ok=True)
        written.append(write_keyframe_glb(clip, frame, path, plans, SceneOptions(cameras=True)))
    return f"; {len(written)} 3-D scenes (GLB) in {out_dir / '3d'}"


def _score_baselines(cache: Path, gt_path: Path, out_dir: Path) -> Table:
    from hipad_data.cli.eval_app import write_report
    from hipad_data.metrics.baselines import make_baseline
    from hipad_data.metrics.modes import OpenLoopMetric
    from hipad_data.metrics.open_loop import OpenLoopOptions, evaluate_open_loop

    eval_dir = out_dir / "eval"
    eval_dir.mkdir(parents=True, exist_ok=True)
    table = Table(title="baselines on the nuScenes clips (ego frame, sparsedrive protocol)")
    for col in ("baseline", "L2 1s", "L2 2s", "L2 3s", "L2 avg", "coll. %", "mAP", "NDS", "AMOTA", "map mAP", "minADE"):
        table.add_column(col, justify="left" if col == "baseline" else "right", no_wrap=True)
    for kind in ("stationary", "constant-velocity", "gt-noise"):
        preds = eval_dir / f"{kind}.json"
        make_baseline(kind, cache, preds, str(gt_path), source="nuscenes")
        metrics = (OpenLoopMetric.PLANNING, OpenLoopMetric.DETECTION, OpenLoopMetric.TRACKING, OpenLoopMetric.MAP,
                   OpenLoopMetric.MOTION) if kind == "gt-noise" else (OpenLoopMetric.PLANNING,)
        report, _ = evaluate_open_loop(cache, preds, OpenLoopOptions(metrics=metrics, gt_path=str(gt_path),
                                                                     source="nuscenes"))
        write_report(report, eval_dir / f"{kind}.report.json")
        p = report["planning"]
        d = report.get("detection")
        table.add_row(kind, *(f"{p['L2'][k]:.2f}" for k in ("1s", "2s", "3s", "avg")),
                      f"{100 * p['collision']['avg']:.2f}", f"{d['mAP']:.3f}" if d else "-",
                      f"{d['NDS']:.3f}" if d else "-",
                      f"{report['tracking']['amota']:.3f}" if "tracking" in report else "-",
                      f"{report['map']['mAP']:.3f}" if "map" in report else "-",
                      f"{report['motion']['minADE']:.3f}" if "motion" in report else "-")
    return table
