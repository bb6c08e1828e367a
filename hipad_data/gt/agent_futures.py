"""Agent futures: each box's centre along its track at fixed future times, in the frame of the box's keyframe."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
from numpy.typing import NDArray

from hipad_data._arrow_numpy import arrow_numbers, arrow_strings, buffer_values
from hipad_data.errors import HipadInputError
from hipad_data.gt.batch_steps import to_frame
from hipad_data.gt.config import GTConfig
from hipad_data.gt.inputs import GTInput

F64 = NDArray[np.float64]
I64 = NDArray[np.int64]


def concat_strings(parts: Sequence[Any]) -> pa.Array:
    """One Arrow string array from numpy str or Arrow string arrays, in order."""
    arrays = [p if isinstance(p, pa.Array) else arrow_strings(p) for p in parts]
    return pa.concat_arrays(arrays) if arrays else arrow_strings([])


def agent_futures(inputs: Sequence[GTInput], frame_from_world: F64, n_kf: I64, base_ns: I64, slot_ns: I64,
                  clip_ids: pa.Array, cfg: GTConfig) -> dict[str, Any]:
    """Each box's future centre at +1/hz ... +steps/hz seconds, interpolated by timestamp along its track (gaps
    over ``agent_max_gap_s`` are invalid), in the frame of the box's keyframe. Always positions: the masks of
    occluded steps are not a prefix, so per-step offsets would be ambiguous.

    inputs: the C clips (no boxes: pass [] to get the empty table); frame_from_world: (K, 4, 4) per keyframe of
    the batch; n_kf, base_ns, slot_ns: (C,) keyframes per clip, each clip's first timestamp and its slot on the
    shared time axis (ns, see ``gt.batch_steps.TimeAxis``); clip_ids: (C,) strings. Returns the ``GTBatch.agents``
    columns: M rows, ``future_m`` (M, steps, 2) and ``current_m`` (M, 2) in metres, ``valid`` (M, steps).
    """
    steps = cfg.agent_future_steps
    n_ag = np.array([len(x.agent_frame_index) for x in inputs], np.int64)
    m = int(n_ag.sum())
    kf_start = np.concatenate([[0], np.cumsum(n_kf)[:-1]]) if len(n_kf) else np.zeros(0, np.int64)
    empty = {"clip_id": arrow_strings([]), "frame_index": np.zeros(0, np.int32),
             "token": arrow_strings([]), "track_id": arrow_strings([]),
             "category": arrow_strings([]), "future_m": np.zeros((0, steps, 2)),
             "valid": np.zeros((0, steps), bool), "current_m": np.zeros((0, 2))}
    if m == 0:
        return empty
    clip_of_ag = np.repeat(np.arange(len(inputs)), n_ag)
    frame_local = np.concatenate([np.asarray(x.agent_frame_index, np.int64) for x in inputs])
    kf_global = kf_start[clip_of_ag] + frame_local
    kf_t = np.concatenate([x.kf_timestamp_ns - b + s for x, b, s in zip(inputs, base_ns, slot_ns, strict=True)])
    t_obs = kf_t[kf_global]
    tracks = concat_strings([x.agent_track_id for x in inputs])
    # Track codes, unique per clip: dictionary-encode each clip's ids in Arrow, offset by the previous clips'.
    codes, offset = [], 0
    for x in inputs:
        enc = pc.dictionary_encode(x.agent_track_id if isinstance(x.agent_track_id, pa.Array)
                                   else arrow_strings(x.agent_track_id))
        codes.append(buffer_values(enc.indices).astype(np.int64) + offset)
        offset += len(enc.dictionary)
    code = np.concatenate(codes)
    center = np.concatenate([x.agent_center_m for x in inputs])
    order = np.lexsort((t_obs, code))
    code_s, t_s, c_s = code[order], t_obs[order], center[order]
    dt = np.round(np.arange(1, steps + 1) / cfg.agent_future_hz * 1e9).astype(np.int64)
    q = t_obs[:, None] + dt[None, :]
    # Within a track the observation times are sorted: find the last one at or before q.
    track_start = np.searchsorted(code_s, code, side="left")
    track_end = np.searchsorted(code_s, code, side="right")
    # One sortable int64 key per (track, time): tracks are clip-local, so times relative to the clip's slot fit
    # in 42 bits and codes in the other 21 (a batch holds far fewer than 2 million tracks).
    if offset >= 1 << 20:
        raise HipadInputError("too many tracks in one ground-truth batch", field="agents.track_id")
    rel_s = t_s - slot_ns[clip_of_ag[order]]
    rel_q = q - slot_ns[clip_of_ag][:, None]
    key_s = (code_s << 42) + rel_s
    q_key = (code[:, None] << 42) + rel_q
    lo = np.searchsorted(key_s, q_key, side="right") - 1
    hi = lo + 1
    in_lo = lo >= track_start[:, None]
    in_hi = hi < track_end[:, None]
    lo_c, hi_c = np.clip(lo, 0, m - 1), np.clip(hi, 0, m - 1)
    exact = in_lo & (t_s[lo_c] == q)
    gap_ok = (t_s[hi_c] - t_s[lo_c]) <= round(cfg.agent_max_gap_s * 1e9)
    ok = exact | (in_lo & in_hi & gap_ok)
    span = np.maximum(t_s[hi_c] - t_s[lo_c], 1).astype(np.float64)
    frac = np.where(exact, 0.0, np.clip((q - t_s[lo_c]) / span, 0.0, 1.0))
    pos = c_s[lo_c] + frac[..., None] * (c_s[hi_c] - c_s[lo_c])
    ff = frame_from_world[kf_global]
    fut = to_frame(ff, pos)
    fut[~ok] = 0.0
    cur = to_frame(ff, center[:, None, :])[:, 0]
    tokens = concat_strings([x.kf_token for x in inputs])
    return {"clip_id": clip_ids.take(arrow_numbers(clip_of_ag)), "frame_index": frame_local.astype(np.int32),
            "token": tokens.take(arrow_numbers(kf_global)), "track_id": tracks,
            "category": concat_strings([x.agent_category for x in inputs]), "future_m": fut, "valid": ok,
            "current_m": cur}
