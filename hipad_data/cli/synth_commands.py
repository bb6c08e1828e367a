"""``hipad-data synth <source>``: synthetic data in a source's real on-disk format."""

from __future__ import annotations

from collections import Counter
from pathlib import Path
from typing import Annotated

import typer

from hipad_data.cli.common import check_output_dir, handle_errors, out, writing

app = typer.Typer(no_args_is_help=True, help="Write synthetic data in a source's real format (for tests and demos).")


@app.command("nuscenes")
@handle_errors
def nuscenes(
    out_dir: Annotated[Path, typer.Option("--out", help="Dataset root to write.")],
    scenes: Annotated[int, typer.Option(help="Number of scenes (official names are used).", min=1)] = 4,
    samples_per_scene: Annotated[int, typer.Option(help="Keyframes (2 Hz) per scene.", min=2)] = 40,
    seed: Annotated[int, typer.Option(help="Random seed.")] = 0,
    version: Annotated[str, typer.Option(help="v1.0-mini, v1.0-trainval or v1.0-test.")] = "v1.0-mini",
    tracks_per_scene: Annotated[int, typer.Option(help="Object tracks per scene (plus 4 special ones).")] = 30,
    with_images: Annotated[bool, typer.Option(help="Render the six keyframe camera JPEGs (needs OpenCV).")] = False,
    sensor_sweeps: Annotated[bool, typer.Option(
        help="Also write camera (12 Hz) and radar (13 Hz) sweeps, as the real tables have.")] = False,
    with_lidar: Annotated[bool, typer.Option(
        help="Write the LIDAR_TOP keyframe point clouds (samples/LIDAR_TOP/*.pcd.bin, 32-beam rays cast against "
             "the ground and the boxes) for the loader's depth targets.")] = False,
) -> None:
    """Synthetic nuScenes: all 13 tables, splits.json, map masks, map expansion and CAN bus, in the real layout."""
    from hipad_data.testing.nuscenes.generator import SynthConfig, generate

    check_output_dir(out_dir, "--out")
    try:
        specs = generate(out_dir, SynthConfig(version=version, n_scenes=scenes, samples_per_scene=samples_per_scene,
                                              seed=seed, tracks_per_scene=tracks_per_scene, with_images=with_images,
                                              sensor_sweeps=sensor_sweeps, with_lidar=with_lidar))
    except ValueError as e:
        raise typer.BadParameter(str(e)) from e
    kinds = Counter(s.kind for s in specs)
    out.print(f"wrote {len(specs)} scenes ({', '.join(f'{n} {k}' for k, n in kinds.items())}) to {out_dir}",
              markup=False)


@app.command("bench2drive")
@handle_errors
def bench2drive(
    out_dir: Annotated[Path, typer.Option("--out", help="Folder for the clip folders.")],
    maps: Annotated[Path | None, typer.Option(help="Folder for the HD maps (default: <out>/maps).")] = None,
    clips: Annotated[int, typer.Option(help="Number of clips (at most 3).", min=1, max=3)] = 3,
    frames: Annotated[int, typer.Option(help="Frames per clip (10 Hz).", min=10)] = 30,
    seed: Annotated[int, typer.Option(help="Random seed.")] = 0,
    images: Annotated[bool, typer.Option("--images/--no-images", help="Render the camera JPEGs.")] = True,
) -> None:
    """Synthetic Bench2Drive clips in the real layout: anno/*.json.gz, camera JPEGs, HD-map .npz."""
    from hipad_data.testing.bench2drive import generate

    check_output_dir(out_dir, "--out")
    check_output_dir(maps, "--maps")
    specs = generate(out_dir, maps or out_dir / "maps", n_frames=frames, seed=seed, images=images, n_clips=clips)
    out.print(f"wrote {len(specs)} clips ({', '.join(s.folder for s in specs)}) to {out_dir}", markup=False)


@app.command("mcap")
@handle_errors
def mcap(
    out_dir: Annotated[Path, typer.Option("--out", help="Folder for the logs.")],
    profile: Annotated[str, typer.Option(
        help="nuscenes2mcap (foxglove protobuf MCAP), ros2 (rosbag2) or ros1 (.bag).")] = "nuscenes2mcap",
    scenes: Annotated[int, typer.Option(help="Synthetic nuScenes scenes to write as logs.", min=1)] = 2,
    samples_per_scene: Annotated[int, typer.Option(help="Keyframes per scene.", min=2)] = 20,
    seed: Annotated[int, typer.Option(help="Random seed.")] = 0,
    uppercase: Annotated[bool, typer.Option(help="nuscenes2mcap: the older UPPERCASE topic style.")] = False,
    short_ids: Annotated[bool, typer.Option(
        help="nuscenes2mcap: 4-character entity ids, as foxglove's converter writes them (they collide).")] = True,
    storage: Annotated[str, typer.Option(help="ros2: mcap, sqlite3 (rosbag2 directories) or bare-mcap (a "
                                              "single .mcap file).")] = "mcap",
    boxes: Annotated[str, typer.Option(help="ros1/ros2: detections (vision_msgs/Detection3DArray; ROS 1 with "
                                            "integer class ids, mapped by the ros1_labels.toml profile written "
                                            "beside the logs) or markers (visualization_msgs/MarkerArray).")
                     ] = "detections",
    untracked: Annotated[bool, typer.Option(help="ros1/ros2 detections: leave the track ids empty.")] = False,
    ego: Annotated[str, typer.Option(help="ros1/ros2: odometry (/odom) or tf (/tf map -> base_link; the matching "
                                          "profile <flavour>_tf.toml is written beside the logs).")] = "odometry",
    box_frame: Annotated[str, typer.Option(help="ros1/ros2: frame of the boxes, map or base_link.")] = "map",
    images: Annotated[bool, typer.Option(help="Render camera JPEGs and embed them in the logs.")] = False,
) -> None:
    """Synthetic logs from synthetic nuScenes scenes: foxglove protobuf MCAP in the layout of foxglove's nuScenes
    converter (profile nuscenes2mcap), or ROS 2 / ROS 1 logs written with rosbags (profiles ros2 / ros1)."""
    import tempfile

    from hipad_data.cache.store import ClipStore
    from hipad_data.converters.driver import run_conversion
    from hipad_data.converters.registry import CONVERTERS
    from hipad_data.export.mcap import export_mcap
    from hipad_data.testing.nuscenes.generator import SynthConfig, generate
    from hipad_data.testing.ros_logs import matching_profile

    choices = {"profile": (profile, ("nuscenes2mcap", "ros2", "ros1")),
               "storage": (storage, ("mcap", "sqlite3", "bare-mcap")), "boxes": (boxes, ("detections", "markers")),
               "ego": (ego, ("odometry", "tf")), "box-frame": (box_frame, ("map", "base_link"))}
    for name, (value, allowed) in choices.items():
        if value not in allowed:
            raise typer.BadParameter(f"expected one of {', '.join(allowed)}", param_hint=f"--{name}")
    check_output_dir(out_dir, "--out")
    with tempfile.TemporaryDirectory() as tmp, writing(out_dir, "--out"):
        data, cache = Path(tmp) / "data", Path(tmp) / "cache"
        generate(data, SynthConfig(n_scenes=scenes, samples_per_scene=samples_per_scene, seed=seed,
                                   with_images=images))
        nuscenes = CONVERTERS["nuscenes"]
        run_conversion(nuscenes.convert, nuscenes.list_units(data, "v1.0-mini"), cache, executor="serial")
        if profile == "nuscenes2mcap":
            files = export_mcap(cache, out_dir, source_root=data, id_chars=4 if short_ids else None,
                                uppercase=uppercase)
        else:
            from hipad_data.testing.ros_logs import write_ros_log

            out_dir.mkdir(parents=True, exist_ok=True)
            store = ClipStore(cache)
            files = [write_ros_log(store.read(c), out_dir / c, profile, storage, boxes, ego, box_frame, data,
                                   tracked=not untracked) for c in store.clip_ids()]
    out.print(f"wrote {len(files)} {profile} logs to {out_dir}", markup=False)
    matching = matching_profile(profile, ego, boxes) if profile != "nuscenes2mcap" else None
    if matching is not None:  # the built-in profile cannot read these logs: write the one that can, beside them
        from hipad_data.cache.store import atomic_write_bytes

        name, text = matching
        path = out_dir / name
        atomic_write_bytes(path, text.encode())
        why = "ROS 1 class ids are integers" if name == "ros1_labels.toml" else "the ego poses are on /tf"
        out.print(f"{why}: convert with --profile {path}", markup=False)
