"""``hipad-data export-3d``: one keyframe of a clip (or every keyframe) as a glTF scene (GLB) for any glTF viewer."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

from hipad_data.cli.common import (
    check_input_file,
    check_output_dir,
    check_output_file,
    check_parquet,
    err,
    handle_errors,
    out,
    writing,
)
from hipad_data.errors import HipadInputError
from hipad_data.metrics.modes import PredFrame


@handle_errors
def export_3d(
    cache: Annotated[Path, typer.Argument(help="Clip cache.", show_default=False)],
    clip_id: Annotated[str, typer.Option("--clip", help="Clip id (see `hipad-data info`).", show_default=False)],
    out_path: Annotated[Path | None, typer.Option("--out", help="The .glb file of one keyframe.")] = None,
    frame: Annotated[int | None, typer.Option(help="Keyframe index (default: the middle one, n_frames // 2).")]
    = None,
    all_frames: Annotated[Path | None, typer.Option(
        "--all-frames", help="Instead of --out: a folder for one GLB per keyframe, <clip_id>-<frame:04d>.glb.")] = None,
    gt: Annotated[Path | None, typer.Option(help="GT.parquet (gen-gt defaults): every granularity as plan/gt/<name>.")]
    = None,
    pred: Annotated[Path | None, typer.Option(help="preds.json: its plans as plan/pred/<name>.")] = None,
    pred_frame: Annotated[PredFrame, typer.Option(help="Frame of the predicted plans (lidar: nuScenes LIDAR_TOP axes, "
                                                       "turned as hipad-eval --pred-frame lidar does).")]
    = PredFrame.EGO,
    cameras: Annotated[bool, typer.Option("--cameras/--no-cameras", help="Camera frustums from the calibration.")]
    = False,
    past_s: Annotated[float, typer.Option(help="Seconds of ego past path.", min=0.0)] = 3.0,
    y_up: Annotated[bool, typer.Option("--y-up/--z-up", help="Root node turns the ego frame into glTF's y-up "
                                                              "convention (children stay in the ego frame).")] = False,
) -> None:
    """A keyframe in its ego frame (x forward, y left, z up, metres): agent boxes coloured by unified class (one
    node <category>/<track_id> each), the ego box, traffic lights and signs, map layers (map/<kind>), the ego's past
    path, GT and predicted waypoints and optional camera frustums; scene extras name the clip, token, timestamp and
    toolkit version. Needs the [3d] extra (trimesh)."""
    from hipad_data.cache.store import ClipStore
    from hipad_data.cli.plan_inputs import PlansByToken, merge, read_gt_plans, read_pred_plans, require_tokens
    from hipad_data.export.gltf import (
        SceneOptions,
        check_frame,
        middle_frame,
        trimesh_module,
        write_all_frames,
        write_keyframe_glb,
    )

    if (out_path is None) == (all_frames is None):
        raise HipadInputError("give exactly one of --out FILE.glb and --all-frames DIR", field="--out")
    if all_frames is not None and frame is not None:
        raise HipadInputError("--frame picks one keyframe; --all-frames writes them all", field="--frame")
    trimesh_module(field="--out" if out_path is not None else "--all-frames")  # the [3d] extra, before any work
    check_output_file(out_path, "--out", (gt, pred))
    check_output_dir(all_frames, "--all-frames")
    check_parquet(gt, "--gt")
    check_input_file(pred, "--pred")
    clip = ClipStore(cache).read(clip_id)
    frames = list(range(clip.n_frames)) if all_frames is not None else [
        middle_frame(clip) if frame is None else frame]
    for f in frames:
        check_frame(clip, f)
    tokens = [str(clip.keyframes.token[f]) for f in frames]
    parts: list[PlansByToken] = []
    if gt is not None:
        parts.append(read_gt_plans(gt, clip_id))
        require_tokens(parts[-1], tokens, gt, "--gt")
    if pred is not None:
        parts.append(read_pred_plans(pred, pred_frame == PredFrame.LIDAR))
        require_tokens(parts[-1], tokens, pred, "--pred")
    plans = merge(*parts)
    options = SceneOptions(cameras=cameras, past_s=past_s, y_up=y_up)
    if all_frames is None:
        if out_path is None:  # checked above; narrows the type
            raise HipadInputError("give --out FILE.glb", field="--out")
        with writing(out_path, "--out"):
            write_keyframe_glb(clip, frames[0], out_path, plans.get(tokens[0]), options)
        out.print(f"wrote keyframe {frames[0]} ({tokens[0]}) of {clip_id} to {out_path}", markup=False)
        return
    progress = Progress(TextColumn("[bold]export-3d"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(),
                        console=err, disable=not err.is_terminal)
    with progress, writing(all_frames, "--all-frames"):
        bar = progress.add_task("export-3d", total=len(frames))
        files = write_all_frames(clip, all_frames, plans, options, progress=lambda n: progress.advance(bar, n))
    out.print(f"wrote {len(files)} GLB files of {clip_id} to {all_frames}", markup=False)
