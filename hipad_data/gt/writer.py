"""``hipad-data gen-gt``: ground truth for every keyframe of a cache, written to parquet atomically.

``GT.parquet``: one row per keyframe. ``GT.agents.parquet``: one row per box per keyframe (agent futures).
The parquet metadata holds ``hipad.gt_config`` (the full configuration, JSON), ``hipad.gt_version`` and
``hipad.gt_columns`` (frame, units and the meaning of every column).
"""

from __future__ import annotations

import json
import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from hipad_data.cache.clip_file import read_columns
from hipad_data.cache.store import TMP_MARKER, ClipStore
from hipad_data.converters.executors import make_executor
from hipad_data.gt.clip_gt import GTBatch, GTInput, batch_ground_truth
from hipad_data.gt.config import GTConfig
from hipad_data.version import __version__


def _points(arr: np.ndarray) -> pa.Array:
    k, n = arr.shape[:2]
    inner = pa.FixedSizeListArray.from_arrays(pa.array(np.ascontiguousarray(arr).reshape(-1)), 2)
    return pa.ListArray.from_arrays(pa.array(np.arange(k + 1, dtype=np.int32) * n), inner)


def _bools(arr: np.ndarray) -> pa.Array:
    k, n = arr.shape
    return pa.ListArray.from_arrays(pa.array(np.arange(k + 1, dtype=np.int32) * n), pa.array(arr.reshape(-1)))


def frame_table(gt: GTBatch, cfg: GTConfig) -> pa.Table:
    cols: dict[str, Any] = {"clip_id": gt.clip_id, "frame_index": gt.frame_index,
                            "token": gt.token, "timestamp_ns": gt.timestamp_ns}
    for name in [s.name for s in cfg.temporal] + [s.name for s in cfg.spatial]:
        cols[name] = _points(gt.points[name])
        cols[f"{name}_valid"] = _bools(gt.valid[name])
    cols.update(style_label=gt.style_label.astype(np.int8), style_speed_mps=gt.style_speed_mps,
                command=pa.array(gt.command, pa.string()), source_command=gt.source_command,
                ego_speed_mps=gt.ego_speed_mps,
                ego_accel_mps2=gt.ego_accel_mps2, ego_yaw_rate_radps=gt.ego_yaw_rate_radps,
                style_active=_bools(gt.style_active))
    return pa.table(cols)


def agents_table(gt: GTBatch) -> pa.Table:
    f = gt.agents
    return pa.table({"clip_id": f["clip_id"], "frame_index": f["frame_index"], "token": f["token"],
                     "track_id": f["track_id"], "category": f["category"], "x_m": f["current"][:, 0],
                     "y_m": f["current"][:, 1], "future": _points(f["future"]), "future_valid": _bools(f["valid"])})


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
    frame = cfg.effective_frame
    axes = "x forward, y left" if frame == "ego" else "LIDAR_TOP origin, x right, y forward"
    kind = "per-step offsets (first from the origin)" if cfg.as_offsets else "positions"
    notes = {"frame": f"{frame} frame of each keyframe ({axes}), metres", "points": kind,
             "invalid_points": "0 (nearest-mode offsets: -1, as the official code)",
             "style_label": "index into style_names: " + ", ".join(
                 f"{i}={n} [{lo}, {hi})" for i, (n, lo, hi) in enumerate(
                     zip(cfg.style_names, cfg.style_bins_mps, cfg.style_bin_edges(), strict=True))),
             "style_active": "bin-major one-hot over (style bin x " + ", ".join(t.name for t in cfg.temporal) + ")",
             "command": "left / right / straight from the 3 s point of " + cfg.command_source,
             "source_command": "the source's own command (Bench2Drive command_near, CARLA RoadOption: "
                               "-1 VOID, 1 LEFT, 2 RIGHT, 3 STRAIGHT, 4 LANEFOLLOW, 5/6 CHANGELANE L/R); -1 if none",
             "ego_accel_mps2": "longitudinal (along the heading), signed"}
    for s in cfg.temporal:
        notes[s.name] = f"{s.n} points at {s.hz:g} Hz: " + ", ".join(f"{o:g}" for o in s.offsets_s) + " s"
    for sp in cfg.spatial:
        notes[sp.name] = f"{sp.n} points every {sp.spacing_m:g} m ({cfg.spatial_mode} mode)"
    if cfg.preset:
        notes["temporal_2hz"] = ("preset " + cfg.preset + ": LIDAR_TOP origin of the next 6 keyframes, by index, "
                                 "in the current LIDAR_TOP frame; past the end the last point repeats, mask 0")
    return notes


def _write(tables: Sequence[pa.Table], path: Path, meta: dict[bytes, bytes], empty: pa.Schema | None) -> int:
    tmp = path.with_name(f".{path.name}{TMP_MARKER}{os.getpid()}")
    try:
        table = pa.concat_tables(tables) if tables else (empty or pa.schema([])).empty_table()
        table = table.replace_schema_metadata({**(table.schema.metadata or {}), **meta})
        pq.write_table(table, tmp)
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)
    return int(table.num_rows)


def agents_path(out: Path) -> Path:
    return out.with_name(out.name.removesuffix(".parquet") + ".agents.parquet")


def generate_gt(cache: str | Path, out: str | Path, cfg: GTConfig, *, workers: int = 1,
                clip_ids: list[str] | None = None, with_agents: bool = True,
                progress: Callable[[int], None] | None = None) -> tuple[int, int]:
    """Write ``out`` (and ``<out stem>.agents.parquet`` unless ``with_agents`` is off); return the row counts.

    ``progress`` is called with the number of clips each finished batch held.
    """
    store = ClipStore(cache)
    rows = store.rows()
    ids = clip_ids if clip_ids is not None else store.clip_ids()
    paths = [str(store.root / rows[c].file) for c in ids]
    jobs = [_Job(tuple(paths[i:i + BATCH_CLIPS]), cfg, with_agents) for i in range(0, len(paths), BATCH_CLIPS)]
    ex = make_executor("process", workers)
    results: dict[int, tuple[bytes, bytes | None]] = {}
    try:
        for i, res in ex.map_unordered(_run, jobs):
            results[i] = res
            if progress is not None:
                progress(len(jobs[i].paths))
    finally:
        ex.close()
    meta = {b"hipad.gt_config": cfg.to_json().encode(), b"hipad.gt_version": __version__.encode(),
            b"hipad.gt_columns": json.dumps(column_notes(cfg)).encode()}
    out = Path(out)
    frames = [pa.ipc.open_stream(results[i][0]).read_all() for i in range(len(jobs))]
    empty = frame_table(batch_ground_truth([], cfg), cfg).schema
    n_frames = _write(frames, out, meta, empty)
    n_agents = 0
    if with_agents:
        agents = [pa.ipc.open_stream(results[i][1]).read_all() for i in range(len(jobs))]
        n_agents = _write(agents, agents_path(out), meta, agents_table(batch_ground_truth([], cfg)).schema)
    return n_frames, n_agents
