"""``hipad-data convert <source>``: build or resume a clip cache."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Annotated, Any

import typer

from hipad_data.cli.common import check_input_dir, check_output_dir, err, handle_errors, out, writing
from hipad_data.converters.driver import ConversionReport, run_conversion
from hipad_data.errors import HipadInputError
from hipad_data.parallel import ExecutorKind, check_executor

app = typer.Typer(no_args_is_help=True, help="Convert a dataset into a clip cache (resumable, parallel).")

OutOpt = Annotated[Path, typer.Option("--out", help="Cache directory to create or resume.")]
WorkersOpt = Annotated[int, typer.Option(help="Worker processes (1 converts in this process).", min=1)]
OverwriteOpt = Annotated[bool, typer.Option(help="Reconvert clips that are already complete.")]
KeepGoingOpt = Annotated[bool, typer.Option(
    help="Skip clips that fail and report them at the end (default: stop at the first, exit 2).")]
ExecutorOpt = Annotated[ExecutorKind, typer.Option(
    help="process (a pool of --workers), serial (in-process, for debugging) or ray (Ray tasks: a local Ray with "
         "--workers CPUs, or the cluster at --ray-address; needs the ray extra: pip install hipad-data\\[ray]).")]
RayAddressOpt = Annotated[str | None, typer.Option(
    help="With --executor ray: the cluster to run on (auto, host:port or ray://host:port); the cache and the "
         "inputs must be on storage every node mounts at the same path. Default: start Ray on this machine.")]


def run_and_report(convert: Callable[[Any], Any], units: Sequence[Any], out_dir: Path, workers: int,
                   overwrite: bool, keep_going: bool, executor: ExecutorKind,
                   ray_address: str | None = None) -> ConversionReport:
    """Run one conversion into ``out_dir`` and print its one-line summary and each failure; exit 2 if any unit
    failed."""
    with writing(out_dir, "--out"):
        report = run_conversion(convert, units, out_dir, workers=workers, overwrite=overwrite,
                                keep_going=keep_going, executor=executor, console=err,
                                ray_address=ray_address)
    out.print(f"{out_dir}: {len(report.converted)} converted, {len(report.skipped)} already complete, "
              f"{len(report.failed)} failed ({report.seconds:.1f} s)", markup=False)
    for f in report.failed:
        err.print(f"failed {f.clip_id}: {f.message}", markup=False, soft_wrap=True)
    if report.failed:
        raise typer.Exit(2)
    return report


@app.command("nuscenes")
@handle_errors
def nuscenes(
    dataroot: Annotated[Path, typer.Option(help="nuScenes root (holds <version>/, maps/, samples/, can_bus/).")],
    out_dir: OutOpt,
    version: Annotated[str, typer.Option(help="v1.0-mini, v1.0-trainval or v1.0-test.")] = "v1.0-trainval",
    split: Annotated[str | None, typer.Option(
        help="Official split (train, val, test, mini_train, mini_val, ...) or a name from <version>/splits.json."
    )] = None,
    scenes: Annotated[str | None, typer.Option(help="Comma-separated scene names, e.g. scene-0061,scene-0103.")] = None,
    map_margin: Annotated[float, typer.Option(
        help="Crop map elements to the driven area plus this margin (m).")] = 60.0,
    with_map: Annotated[bool, typer.Option("--map/--no-map", help="Read maps/expansion/<location>.json.")] = True,
    workers: WorkersOpt = 1,
    overwrite: OverwriteOpt = False,
    keep_going: KeepGoingOpt = False,
    executor: ExecutorOpt = ExecutorKind.PROCESS,
    ray_address: RayAddressOpt = None,
) -> None:
    """nuScenes JSON tables -> one clip per scene (keyframes, 20 Hz ego track, boxes, cameras, lidar, map, CAN)."""
    check_executor(executor, ray_address)  # before reading the inputs or touching the cache
    from hipad_data.converters.registry import converter

    check_output_dir(out_dir, "--out")  # before reading the tables, which takes minutes on v1.0-trainval
    source = converter("nuscenes")
    names = [s.strip() for s in scenes.split(",") if s.strip()] if scenes else None
    with err.status(f"reading {dataroot / version} ..."):
        units = source.list_units(dataroot, version, split=split, scenes=names, map_margin_m=map_margin,
                                  with_map=with_map)
    if not units:
        raise HipadInputError("no scene matches the selection", file=str(dataroot / version / "scene.json"),
                              field="--split/--scenes")
    run_and_report(source.convert, units, out_dir, workers, overwrite, keep_going, executor, ray_address)


@app.command("bench2drive")
@handle_errors
def bench2drive(
    root: Annotated[Path, typer.Option(help="Folder of Bench2Drive clip folders (base, mini or your own).")],
    out_dir: OutOpt,
    maps: Annotated[Path | None, typer.Option(help="Folder with Town<NN>_HD_map.npz files.")] = None,
    clips: Annotated[str, typer.Option(help="Glob on the clip folder names.")] = "*",
    map_margin: Annotated[float, typer.Option(help="Keep map elements near the driven area (m).")] = 60.0,
    workers: WorkersOpt = 1,
    overwrite: OverwriteOpt = False,
    keep_going: KeepGoingOpt = False,
    executor: ExecutorOpt = ExecutorKind.PROCESS,
    ray_address: RayAddressOpt = None,
) -> None:
    """Bench2Drive clips -> one clip each, a keyframe per 10 Hz frame, in the right-handed world."""
    check_executor(executor, ray_address)  # before reading the inputs or touching the cache
    from hipad_data.converters.registry import converter

    check_output_dir(out_dir, "--out")
    check_input_dir(maps, "--maps")
    source = converter("bench2drive")
    units = source.list_units(root, clips, maps, map_margin)
    if not units:
        raise HipadInputError(f"no clip folder (with anno/) matches {clips!r}", file=str(root), field="--clips")
    run_and_report(source.convert, units, out_dir, workers, overwrite, keep_going, executor, ray_address)


@app.command("mcap")
@handle_errors
def mcap(
    input_paths: Annotated[list[Path], typer.Option(
        "--input", help="Log(s): .mcap files, rosbag2 directories, ROS 1 .bag files, or folders of them (repeat).")],
    out_dir: OutOpt,
    profile: Annotated[str, typer.Option(
        help="nuscenes2mcap (foxglove protobuf, foxglove's nuScenes layout), ros2, ros1, or a TOML profile file.")]
    = "nuscenes2mcap",
    extract_images: Annotated[Path | None, typer.Option(
        help="Write the referenced images as JPEGs under DIR/<clip>/<camera>/<ns>.jpg (default: keep them in "
             "the log, referenced as file#topic@time).")] = None,
    workers: WorkersOpt = 1,
    overwrite: OverwriteOpt = False,
    keep_going: KeepGoingOpt = False,
    executor: ExecutorOpt = ExecutorKind.PROCESS,
    ray_address: RayAddressOpt = None,
) -> None:
    """MCAP / ROS logs -> one clip per log (topic mapping by profile; see the README for the TOML keys)."""
    check_executor(executor, ray_address)  # before reading the inputs or touching the cache
    check_output_dir(out_dir, "--out")
    check_output_dir(extract_images, "--extract-images")
    images = str(extract_images.resolve()) if extract_images else ""
    from hipad_data.converters.mcap.ros_profile import BUILTIN, load_profile
    from hipad_data.converters.registry import converter

    if profile == "nuscenes2mcap":
        source = converter("mcap")
        run_and_report(source.convert, source.list_units(list(input_paths), images), out_dir, workers, overwrite,
                       keep_going, executor, ray_address)
        return

    if profile not in BUILTIN and not Path(profile).is_file():
        raise typer.BadParameter(f"expected nuscenes2mcap, {', '.join(BUILTIN)} or a TOML file, got {profile!r}",
                                 param_hint="--profile")
    source = converter("ros")
    units = source.list_units(list(input_paths), load_profile(profile), images)
    run_and_report(source.convert, units, out_dir, workers, overwrite, keep_going, executor, ray_address)
