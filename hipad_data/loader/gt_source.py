"""The ground truth of one clip for the loader: planning granularities, style, command, ego state and agent
futures, from ``GT.parquet`` (+ ``GT.agents.parquet``) or computed with the ``gen-gt`` array API.

The loader needs positions in the ego frame of each keyframe: a GT file written in the LIDAR_TOP frame, as
offsets or with a preset is refused. A GT file is matched to the cache by clip id, frame index, keyframe token
and timestamp (and each agent row by frame and track id): rows missing for a clip, or rows that name other
tokens (a GT file of another cache), are a :class:`~hipad_data.errors.HipadInputError`.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
from numpy.typing import NDArray

from hipad_data._arrow_numpy import as_numpy
from hipad_data.clip import Clip
from hipad_data.errors import HipadInputError
from hipad_data.gt import GTConfig, clip_ground_truth
from hipad_data.gt.inputs import GTBatch
from hipad_data.gt.writer import agents_path, read_gt

F64 = NDArray[np.float64]


@dataclass(frozen=True)
class ClipGT:
    """One clip's ground truth (K keyframes, M boxes as in ``clip.agents``), positions in each keyframe's ego
    frame (x forward, y left), metres.

    points / valid: granularity name -> (K, n, 2) / (K, n); style_label (K,); command (K,) left / right /
    straight; source_command (K,) the source's own command (-1 where none); ego_speed_mps, ego_accel_mps2,
    ego_yaw_rate_radps (K,), NaN where unknown; future_m (M, steps, 2) positions in the box's keyframe frame and
    future_valid (M, steps); current_m (M, 2) the box centre in that frame.
    """

    names: tuple[str, ...]
    points: dict[str, F64]
    valid: dict[str, NDArray[np.bool_]]
    style_label: NDArray[np.int64]
    command: NDArray[np.str_]
    source_command: NDArray[np.int64]
    ego_speed_mps: F64
    ego_accel_mps2: F64
    ego_yaw_rate_radps: F64
    future_m: F64
    future_valid: NDArray[np.bool_]
    current_m: F64

    @classmethod
    def from_batch(cls, gt: GTBatch, cfg: GTConfig) -> ClipGT:
        """From the gen-gt array API's output for one clip."""
        names = tuple(s.name for s in cfg.temporal) + tuple(s.name for s in cfg.spatial)
        a = gt.agents
        return cls(names, gt.points_m, gt.valid, np.asarray(gt.style_label, np.int64), np.asarray(gt.command),
                   np.asarray(gt.source_command, np.int64), gt.ego_speed_mps, gt.ego_accel_mps2,
                   gt.ego_yaw_rate_radps, a["future_m"], a["valid"], a["current_m"])


def check_loader_gt_config(cfg: GTConfig, where: str = "") -> None:
    """Refuse a GT configuration whose points are not ego-frame positions (what the loader's keys are)."""
    if cfg.effective_frame != "ego" or cfg.as_offsets:
        raise HipadInputError("the loader needs ego-frame positions: regenerate GT without --frame lidar, "
                              "--as-offsets or a preset", file=where, field="hipad.gt_config")


def compute_clip_gt(clip: Clip, cfg: GTConfig | None = None) -> ClipGT:
    """The ground truth of ``clip`` computed with :func:`hipad_data.gt.clip_ground_truth` (default config)."""
    cfg = cfg if cfg is not None else GTConfig()
    check_loader_gt_config(cfg)
    return ClipGT.from_batch(clip_ground_truth(clip, cfg), cfg)


def _points(col: pa.ChunkedArray | pa.Array, k: int, n: int) -> F64:
    arr = col.combine_chunks() if isinstance(col, pa.ChunkedArray) else col
    flat = as_numpy(arr.flatten().flatten()) if k else np.zeros(0)
    return np.asarray(flat, np.float64).reshape(k, n, 2)


def _bools(col: pa.ChunkedArray | pa.Array, k: int, n: int) -> NDArray[np.bool_]:
    arr = col.combine_chunks() if isinstance(col, pa.ChunkedArray) else col
    return (as_numpy(arr.flatten()) if k else np.zeros(0, bool)).reshape(k, n)


def _ranges(ids: pa.ChunkedArray) -> dict[str, tuple[int, int]]:
    """clip_id -> (start, stop) of its rows; rows of a clip must be contiguous (gen-gt writes them so)."""
    values = ids.combine_chunks()
    if len(values) == 0:
        return {}
    enc = pc.run_end_encode(values)
    ends = as_numpy(enc.run_ends).astype(np.int64)
    names = enc.values.to_pylist()
    out: dict[str, tuple[int, int]] = {}
    start = 0
    for name, end in zip(names, ends, strict=True):
        if name in out:
            raise HipadInputError("rows of a clip are not contiguous", record=str(name), field="clip_id")
        out[str(name)] = (start, int(end))
        start = int(end)
    return out


class GTFile:
    """A ``GT.parquet`` (and its agents file) opened once; :meth:`clip_gt` cuts out one clip's rows."""

    def __init__(self, path: str | Path) -> None:
        """Read both files (checked to be one gen-gt run) and the configuration they were written with."""
        self.path = Path(path)
        self.frames, agents = read_gt(self.path, agents=True)
        if agents is None:  # read_gt(agents=True) always returns them; a guard that survives python -O
            raise HipadInputError("no agent futures beside the GT file", file=str(agents_path(self.path)))
        self.agents = agents
        meta = self.frames.schema.metadata or {}
        try:
            raw = json.loads(meta[b"hipad.gt_config"])
            self.cfg = _config_from_json(raw)
        except (KeyError, ValueError, TypeError) as e:
            raise HipadInputError(f"no readable gen-gt configuration ({e})", file=str(self.path),
                                  field="hipad.gt_config") from e
        check_loader_gt_config(self.cfg, str(self.path))
        self._frame_rows = _ranges(self.frames.column("clip_id"))
        self._agent_rows = _ranges(self.agents.column("clip_id"))

    def clip_gt(self, clip: Clip) -> ClipGT:
        """The rows of ``clip``, checked against it (count, frame index, token, timestamp, agent track ids)."""
        cid, n = clip.clip_id, clip.n_frames
        where = str(self.path)
        if cid not in self._frame_rows:
            raise HipadInputError("no GT rows for this clip (a GT file of another cache, or gen-gt run on a "
                                  "subset)", file=where, record=cid, field="clip_id")
        lo, hi = self._frame_rows[cid]
        if hi - lo != n:
            raise HipadInputError(f"{hi - lo} GT rows for a clip of {n} keyframes", file=where, record=cid,
                                  field="frame_index")
        t = self.frames.slice(lo, n)
        fi = as_numpy(t.column("frame_index").combine_chunks())
        if not np.array_equal(fi, np.arange(n)):
            raise HipadInputError("GT rows are not keyframes 0..K-1 in order", file=where, record=cid,
                                  field="frame_index")
        tokens = t.column("token").combine_chunks().to_pylist()
        ts = as_numpy(t.column("timestamp_ns").combine_chunks())
        bad = np.flatnonzero((np.array(tokens, dtype=str) != clip.keyframes.token) |
                             (ts != clip.keyframes.timestamp_ns))
        if bad.size:
            i = int(bad[0])
            raise HipadInputError(f"GT keyframe {i} has token {tokens[i]!r}, the cache {clip.keyframes.token[i]!r} "
                                  "(a GT file of another cache?)", file=where, record=cid, field="token")
        names = tuple(s.name for s in self.cfg.temporal) + tuple(s.name for s in self.cfg.spatial)
        sizes = {s.name: s.n for s in self.cfg.temporal} | {s.name: s.n for s in self.cfg.spatial}
        points = {k: _points(t.column(k), n, sizes[k]) for k in names}
        valid = {k: _bools(t.column(f"{k}_valid"), n, sizes[k]) for k in names}

        def num(name: str) -> F64:
            """A float column of this clip's rows (nulls -> NaN)."""
            return np.asarray(as_numpy(t.column(name).combine_chunks(), null=np.nan), np.float64)

        m = len(clip.agents)
        alo, ahi = self._agent_rows.get(cid, (0, 0))
        if ahi - alo != m:
            raise HipadInputError(f"{ahi - alo} agent rows for a clip of {m} boxes", file=str(agents_path(self.path)),
                                  record=cid, field="track_id")
        a = self.agents.slice(alo, m)
        steps = self.cfg.agent_future_steps
        if m:
            afi = as_numpy(a.column("frame_index").combine_chunks())
            tid = np.array(a.column("track_id").combine_chunks().to_pylist(), dtype=str)
            bad = np.flatnonzero((afi != clip.agents.frame_index) | (tid != clip.agents.track_id))
            if bad.size:
                i = int(bad[0])
                raise HipadInputError(f"agent row {i} is track {tid[i]!r} at frame {afi[i]}, the cache has "
                                      f"{clip.agents.track_id[i]!r} at {clip.agents.frame_index[i]}",
                                      file=str(agents_path(self.path)), record=cid, field="track_id")
            cur = np.stack([num_a(a, "x_m"), num_a(a, "y_m")], axis=1)
        else:
            cur = np.zeros((0, 2))
        return ClipGT(names, points, valid, as_numpy(t.column("style_label").combine_chunks()).astype(np.int64),
                      np.array(t.column("command").combine_chunks().to_pylist(), dtype=str),
                      as_numpy(t.column("source_command").combine_chunks()).astype(np.int64),
                      num("ego_speed_mps"), num("ego_accel_mps2"), num("ego_yaw_rate_radps"),
                      _points(a.column("future"), m, steps), _bools(a.column("future_valid"), m, steps), cur)


def num_a(table: pa.Table, name: str) -> F64:
    """A numeric column of ``table`` as float64 (nulls -> NaN)."""
    return np.asarray(as_numpy(table.column(name).combine_chunks(), null=np.nan), np.float64)


def _config_from_json(raw: dict[str, Any]) -> GTConfig:
    from hipad_data.gt import SpatialSpec, TemporalSpec

    kw = dict(raw)
    kw["temporal"] = tuple(TemporalSpec(**t) for t in kw.get("temporal", ()))
    kw["spatial"] = tuple(SpatialSpec(**s) for s in kw.get("spatial", ()))
    for key in ("style_bins_mps", "style_names"):
        if key in kw:
            kw[key] = tuple(kw[key])
    return GTConfig(**kw)
