"""``hipad-data gen-gt``: ground truth for every keyframe of a cache, written to parquet atomically.

``GT.parquet``: one row per keyframe. ``GT.agents.parquet``: one row per box per keyframe (agent futures).
The parquet metadata holds ``hipad.gt_config`` (the full configuration, JSON), ``hipad.gt_version``,
``hipad.gt_columns`` (frame, units and the meaning of every column) and ``hipad.gt_run_id`` (one id per gen-gt
run, the same in both files: :func:`read_gt` refuses a pair whose ids differ).
"""

from __future__ import annotations

import json
import uuid
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from hipad_data._atomic import atomic_paths, check_folder
from hipad_data.cache.clip_file import read_columns
from hipad_data.cache.store import ClipStore
from hipad_data.errors import HipadInputError
from hipad_data.gt.clip_gt import batch_ground_truth
from hipad_data.gt.config import GTConfig
from hipad_data.gt.inputs import GTBatch, GTInput
from hipad_data.parallel import ExecutorKind, check_executor, make_executor
from hipad_data.version import __version__


def _points(arr: np.ndarray) -> pa.Array:
    k, n = arr.shape[:2]
    inner = pa.FixedSizeListArray.from_arrays(pa.array(np.ascontiguousarray(arr).reshape(-1)), 2)
    return pa.ListArray.from_arrays(pa.array(np.arange(k + 1, dtype=np.int32) * n), inner)


def _bools(arr: np.ndarray) -> pa.Array:
    k, n = arr.shape
    return pa.ListArray.from_arrays(pa.array(np.arange(k + 1, dtype=np.int32) * n), pa.array(arr.reshape(-1)))


def frame_table(gt: GTBatch, cfg: GTConfig) -> pa.Table:
    """``GT.parquet``'s rows for a batch (K rows): ids, timestamp (ns), each granularity's (n, 2) points (metres,
    keyframe frame) and mask, style, command, ego state."""
    cols: dict[str, Any] = {"clip_id": gt.clip_id, "frame_index": gt.frame_index,
                            "token": gt.token, "timestamp_ns": gt.timestamp_ns}
    for name in [s.name for s in cfg.temporal] + [s.name for s in cfg.spatial]:
        cols[name] = _points(gt.points_m[name])
        cols[f"{name}_valid"] = _bools(gt.valid[name])
    cols.update(style_label=gt.style_label.astype(np.int8), style_speed_mps=gt.style_speed_mps,
                command=pa.array(gt.command, pa.string()), source_command=gt.source_command,
                ego_speed_mps=gt.ego_speed_mps,
                ego_accel_mps2=gt.ego_accel_mps2, ego_yaw_rate_radps=gt.ego_yaw_rate_radps,
                style_active=_bools(gt.style_active))
    return pa.table(cols)


def agents_table(gt: GTBatch) -> pa.Table:
    """``GT.agents.parquet``'s rows for a batch (M rows): the box now (``x_m``, ``y_m``) and its future points
    with their mask, in the frame of its keyframe (metres)."""
    f = gt.agents
    return pa.table({"clip_id": f["clip_id"], "frame_index": f["frame_index"], "token": f["token"],
                     "track_id": f["track_id"], "category": f["category"], "x_m": f["current_m"][:, 0],
                     "y_m": f["current_m"][:, 1], "future": _points(f["future_m"]), "future_valid": _bools(f["valid"])})


META_RUN_ID = b"hipad.gt_run_id"

#: Clips per vectorised batch (bounds a worker's memory; a batch of 64 nuScenes scenes is ~90k boxes).
BATCH_CLIPS = 64


@dataclass(frozen=True)
class _Job:
    paths: tuple[str, ...]
    cfg: GTConfig
    with_agents: bool


def _ipc(table: pa.Table) -> bytes:
    sink = pa.BufferOutputStream()
    with pa.ipc.new_stream(sink, table.schema) as w:
        w.write_table(table)
    return bytes(sink.getvalue().to_pybytes())


def _run(job: _Job) -> tuple[bytes, bytes | None]:
    names = list(GTInput.COLUMNS) + (list(GTInput.AGENT_COLUMNS) if job.with_agents else [])
    inputs = [GTInput.from_columns(*read_columns(Path(p), names + list(GTInput.OPTIONAL_COLUMNS),
                                                 optional=GTInput.OPTIONAL_COLUMNS)) for p in job.paths]
    gt = batch_ground_truth(inputs, job.cfg, with_agents=job.with_agents)
    return _ipc(frame_table(gt, job.cfg)), _ipc(agents_table(gt)) if job.with_agents else None


def column_notes(cfg: GTConfig) -> dict[str, str]:
    """Column -> its frame, units and meaning under ``cfg`` (written as ``hipad.gt_columns``)."""
    frame = cfg.effective_frame
    axes = "x forward, y left" if frame == "ego" else "LIDAR_TOP origin, x right, y forward"
    kind = "per-step offsets (first from the origin)" if cfg.as_offsets else "positions"
    notes = {"frame": f"{frame} frame of each keyframe ({axes}), metres", "points": kind,
             "invalid_points": "0 (nearest-mode offsets: -1, as the official code)",
             "style_label": "index into style_names: " + ", ".join(
                 f"{i}={n} [{lo}, {hi})" for i, (n, lo, hi) in enumerate(
                     zip(cfg.style_names, cfg.style_bins_mps, cfg.style_bin_edges(), strict=True))),
             "style_active": "bin-major one-hot over (style bin x " + ", ".join(t.name for t in cfg.temporal) + ")",
             "command": "left / right / straight from the last valid point of " + cfg.command_source,
             "source_command": "the source's own command (Bench2Drive command_near, CARLA RoadOption: "
                               "-1 VOID, 1 LEFT, 2 RIGHT, 3 STRAIGHT, 4 LANEFOLLOW, 5/6 CHANGELANE L/R); -1 if none",
             "ego_accel_mps2": "longitudinal (along the heading), signed"}
    for s in cfg.temporal:
        notes[s.name] = f"{s.n} points at {s.hz:g} Hz: " + ", ".join(f"{o:g}" for o in s.offsets_s) + " s"
    for sp in cfg.spatial:
        notes[sp.name] = f"{sp.n} points every {sp.spacing_m:g} m ({cfg.spatial_mode} mode)"
    if cfg.preset:
        notes["temporal_2hz"] = ("preset " + cfg.preset + ": LIDAR_TOP origin 0.5, 1.0, ... 3.0 s ahead (the "
                                 "keyframe at that time, else interpolated on the ego track), in the current "
                                 "LIDAR_TOP frame; past the end the last point repeats, mask 0")
    return notes


def _table(tables: Sequence[pa.Table], meta: dict[bytes, bytes], empty: pa.Schema) -> pa.Table:
    table = pa.concat_tables(tables) if tables else empty.empty_table()
    return table.replace_schema_metadata({**(table.schema.metadata or {}), **meta})


def agents_path(out: Path) -> Path:
    """``GT.agents.parquet`` beside ``GT.parquet`` (any stem)."""
    return out.with_name(out.name.removesuffix(".parquet") + ".agents.parquet")


def generate_gt(cache: str | Path, out: str | Path, cfg: GTConfig, *, workers: int = 1,
                clip_ids: list[str] | None = None, with_agents: bool = True,
                progress: Callable[[int], None] | None = None,
                executor: ExecutorKind | str = ExecutorKind.PROCESS,
                ray_address: str | None = None) -> tuple[int, int]:
    """Write ``out`` (and ``<out stem>.agents.parquet`` unless ``with_agents`` is off); return the row counts.

    ``executor``: ``process`` (``workers`` processes), ``serial`` or ``ray`` (a local Ray with ``workers`` CPUs,
    or the cluster at ``ray_address``, whose nodes must all see the cache at the same path; ``out`` is written
    by this process only).

    ``progress`` is called with the number of clips each finished batch held. Both files carry the same
    ``hipad.gt_run_id``; read them with :func:`read_gt`.
    """
    executor = check_executor(executor, ray_address)
    out = Path(out)
    check_folder(out)  # before the computation; the agents file goes into the same folder
    store = ClipStore(cache)
    rows = store.rows()
    ids = clip_ids if clip_ids is not None else store.clip_ids()
    paths = [str(store.root.absolute() / rows[c].file) for c in ids]
    jobs = [_Job(tuple(paths[i:i + BATCH_CLIPS]), cfg, with_agents) for i in range(0, len(paths), BATCH_CLIPS)]
    ex = make_executor(executor, workers, ray_address=ray_address, shared_path=store.index_path.absolute())
    results: dict[int, tuple[bytes, bytes | None]] = {}
    try:
        for i, res in ex.map_unordered(_run, jobs):
            results[i] = res
            if progress is not None:
                progress(len(jobs[i].paths))
    finally:
        ex.close()
    run_id = uuid.uuid4().hex
    meta = {b"hipad.gt_config": cfg.to_json().encode(), b"hipad.gt_version": __version__.encode(),
            b"hipad.gt_columns": json.dumps(column_notes(cfg)).encode(), META_RUN_ID: run_id.encode()}
    frames = _table([pa.ipc.open_stream(results[i][0]).read_all() for i in range(len(jobs))], meta,
                    frame_table(batch_ground_truth([], cfg), cfg).schema)
    if not with_agents:
        with atomic_paths([out]) as (tmp,):
            pq.write_table(frames, tmp)
        return int(frames.num_rows), 0
    agents = _table([pa.ipc.open_stream(results[i][1]).read_all() for i in range(len(jobs))], meta,
                    agents_table(batch_ground_truth([], cfg)).schema)
    # Both temp files are complete and fsynced before either final name changes; GT.parquet is renamed last
    # (the commit point). A crash between the two renames leaves files with different run ids: read_gt refuses
    # to pair them.
    with atomic_paths([agents_path(out), out]) as (tmp_agents, tmp_frames):
        pq.write_table(agents, tmp_agents)
        pq.write_table(frames, tmp_frames)
    return int(frames.num_rows), int(agents.num_rows)


def _run_id(table: pa.Table, path: Path) -> str:
    run_id = str((table.schema.metadata or {}).get(META_RUN_ID, b"").decode())
    if not run_id:
        raise HipadInputError("not a gen-gt output of this version (no run id): rerun gen-gt", file=str(path),
                              field=META_RUN_ID.decode())
    return run_id


def read_gt(path: str | Path, *, agents: bool = True) -> tuple[pa.Table, pa.Table | None]:
    """``GT.parquet`` and (``agents``) its ``GT.agents.parquet``, checked to come from the same gen-gt run.

    Every reader of the pair goes through here: a new ``GT.parquet`` beside a stale agents file (left by a crash
    between the two renames, or by a later ``--no-agents`` run) is an error, never a silent mix.
    """
    path = Path(path)
    try:
        frames = pq.ParquetFile(path).read()  # ParquetFile: read_table imports pyarrow.dataset
    except (OSError, pa.ArrowInvalid) as e:
        raise HipadInputError(f"unreadable GT file ({e})", file=str(path)) from e
    run_id = _run_id(frames, path)
    if not agents:
        return frames, None
    apath = agents_path(path)
    try:
        table = pq.ParquetFile(apath).read()
    except (OSError, pa.ArrowInvalid) as e:
        raise HipadInputError(f"unreadable agent futures ({e}); gen-gt without --no-agents writes them",
                              file=str(apath)) from e
    other = _run_id(table, apath)
    if other != run_id:
        raise HipadInputError(f"written by another gen-gt run than {path.name} (run {other} vs {run_id}): "
                              "rerun gen-gt", file=str(apath), field=META_RUN_ID.decode())
    return frames, table
