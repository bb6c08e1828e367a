"""``hipad-data gen-gt``: HiP-AD multi-granularity planning ground truth for every keyframe of a cache."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

from hipad_data.cli.common import check_input_file, check_output_file, err, handle_errors, out, writing
from hipad_data.gt.config import Frame, Preset, SpatialMode
from hipad_data.parallel import ExecutorKind


@handle_errors
def gen_gt(
    cache: Annotated[Path, typer.Option(help="Clip cache.")],
    out_path: Annotated[Path, typer.Option("--out", help="GT.parquet (agent futures go to GT.agents.parquet).")],
    config: Annotated[Path | None, typer.Option(help="TOML configuration (see the README).")] = None,
    spatial_mode: Annotated[SpatialMode | None, typer.Option(
        help="arc (paper: arc-length resampling of the future path) or nearest (official HiP-AD code).")] = None,
    frame: Annotated[Frame | None, typer.Option(
        help="ego (x forward, y left) or lidar (LIDAR_TOP origin, x right, y forward).")] = None,
    as_offsets: Annotated[bool | None, typer.Option(
        "--as-offsets/--as-positions", help="Per-step offsets (as HiP-AD / VAD store them) or positions.")] = None,
    preset: Annotated[Preset | None, typer.Option(
        help="sparsedrive (aliases vad, uniad): temporal_2hz = the reference converters' gt_ego_fut_trajs, the "
             "LIDAR_TOP origin 0.5 ... 3 s ahead (chosen by timestamp) in the LIDAR_TOP frame.")] = None,
    workers: Annotated[int, typer.Option(help="Worker processes.", min=1)] = 1,
    agents: Annotated[bool, typer.Option("--agents/--no-agents", help="Also write agent futures.")] = True,
    executor: Annotated[ExecutorKind, typer.Option(
        help="process (a pool of --workers), serial, or ray (a local Ray with --workers CPUs, or the cluster at "
             "--ray-address; needs the ray extra: pip install hipad-data\\[ray]).")] = ExecutorKind.PROCESS,
    ray_address: Annotated[str | None, typer.Option(
        help="With --executor ray: the cluster (auto, host:port or ray://host:port); the cache must be on storage "
             "every node mounts at the same path. Default: start Ray on this machine.")] = None,
) -> None:
    """Temporal (2 Hz, 5 Hz), spatial (2 m, 5 m) and driving-style ground truth, driving command, ego state and
    agent futures; one row per keyframe, in the keyframe's frame."""
    from hipad_data.cache.store import ClipStore
    from hipad_data.gt import generate_gt, load_config
    from hipad_data.gt.writer import agents_path
    from hipad_data.parallel import check_executor

    check_executor(executor, ray_address)
    check_input_file(config, "--config")
    check_output_file(out_path, "--out", (config,))
    cfg = load_config(config, spatial_mode=spatial_mode, frame=frame, as_offsets=as_offsets, preset=preset)
    n_clips = len(ClipStore(cache).clip_ids())
    progress = Progress(TextColumn("[bold]gen-gt"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(),
                        console=err, disable=not err.is_terminal)
    with progress, writing(out_path, "--out"):
        bar = progress.add_task("gen-gt", total=n_clips)
        n_frames, n_agents = generate_gt(cache, out_path, cfg, workers=workers, with_agents=agents,
                                         progress=lambda n: progress.advance(bar, n), executor=executor,
                                         ray_address=ray_address)
    where = f" and {n_agents} agent futures to {agents_path(out_path)}" if agents else ""
    out.print(f"wrote {n_frames} keyframes to {out_path}{where} "
              f"({cfg.effective_frame} frame, {'offsets' if cfg.as_offsets else 'positions'}, "
              f"spatial {cfg.spatial_mode}{', preset ' + cfg.preset if cfg.preset else ''})", markup=False)
