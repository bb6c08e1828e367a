"""Decoding the last decoder layer to the toolkit's conventions (ego frame, metres; official post-processing).

- det: sigmoid, max over classes, top ``num_det_out`` (300), score x sigmoid(centerness), re-sorted; the bank's
  tracking ids; boxes ``[x, y, z, length, width, height, yaw, vx, vy, vz]``;
- map: the top ``num_map_out`` (query, class) pairs by sigmoid (a polyline may appear with several classes);
- motion: per kept det, ``cumsum(offsets) + centre`` per mode, sigmoid mode scores;
- plan: the mode is the argmax of the spatial-2 m scores, applied to every granularity; per driving-style
  frequency the bin with the best score after collision rescoring (every bin colliding: the plan is zeroed).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
import torch
from numpy.typing import NDArray

from hipad_data.model.collision import plan_collides
from hipad_data.model.config import GROUP_GRANULARITY, ModelConfig

F64 = NDArray[np.float64]
I64 = NDArray[np.int64]
#: Score given to a colliding speed bin (official).
COLLISION_SCORE = -999.0


@dataclass(frozen=True)
class DecodedFrame:
    """One sample's decoded outputs, ego frame (x forward, y left, z up), metres, seconds, radians.

    ``boxes`` (K, 10) ``x, y, z, length, width, height, yaw, vx, vy, vz``; ``scores`` (K,); ``labels`` (K,)
    indices into ``cfg.det_classes``; ``track_ids`` (K,); ``map_points`` (Q, S, 2), ``map_scores`` (Q,),
    ``map_labels`` (Q,); ``motion`` (K, M, T, 2) positions, ``motion_scores`` (K, M); ``plans``: granularity
    (``temporal_2hz``, ``spatial_2m``, ... , ``style_5hz``, ``style_2hz``) -> (T, 2) cumulative positions;
    ``plan_mode``; ``style_bins`` frequency -> chosen bin (-1: every bin collided, plan zeroed); ``ego_status`` (6,).
    """

    boxes: F64
    scores: F64
    labels: I64
    track_ids: I64
    map_points: F64
    map_scores: F64
    map_labels: I64
    motion: F64
    motion_scores: F64
    plans: dict[str, F64] = field(default_factory=dict)
    plan_mode: int = 0
    style_bins: dict[str, int] = field(default_factory=dict)
    ego_status: F64 = field(default_factory=lambda: np.zeros(6))


def decode_boxes(anchor: F64) -> F64:
    """(..., 11) box states -> (..., 10) ``x, y, z, length, width, height, yaw, vx, vy, vz``."""
    return np.concatenate((anchor[..., 0:3], np.exp(anchor[..., 3:6]),
                           np.arctan2(anchor[..., 6], anchor[..., 7])[..., None], anchor[..., 8:11]), axis=-1)


def _np(x: torch.Tensor) -> Any:
    return x.detach().to(torch.float64).cpu().numpy()


def decode(outputs: dict[str, Any], cfg: ModelConfig, rescore: bool = True) -> list[DecodedFrame]:
    """The head's outputs (:meth:`HipadHead.forward`) -> one :class:`DecodedFrame` per batch sample.
    ``rescore``: the collision rescoring of the speed bins (official default on)."""
    last = {k: _np(v[-1]) for k, v in outputs.items() if isinstance(v, list)}
    ids_all = outputs["instance_id"].detach().cpu().numpy()
    frames = []
    for b in range(ids_all.shape[0]):
        prob = 1 / (1 + np.exp(-last["det_cls"][b]))
        score, label = prob.max(-1), prob.argmax(-1)
        keep = np.argsort(-score, kind="stable")[: cfg.num_det_out]
        centerness = 1 / (1 + np.exp(-last["det_quality"][b, keep, 0]))
        s = score[keep] * centerness
        order = np.argsort(-s, kind="stable")
        keep, s = keep[order], s[order]
        boxes = decode_boxes(last["det_anchor"][b, keep])
        m_off = last["motion_reg"][b, keep]
        m_scores = 1 / (1 + np.exp(-last["motion_cls"][b, keep]))
        motion = np.cumsum(m_off, axis=2) + boxes[:, None, None, 0:2]
        mp = 1 / (1 + np.exp(-last["map_cls"][b]))
        flat = np.argsort(-mp.ravel(), kind="stable")[: cfg.num_map_out]
        q, c = np.divmod(flat, mp.shape[1])
        map_points = last["map_anchor"][b, q].reshape(len(q), -1, 2)
        plans, mode, bins = decode_plan(last["plan_anchor"][b], last["plan_score"][b], cfg, boxes, s, m_off,
                                        m_scores, rescore)
        frames.append(DecodedFrame(boxes, s, label[keep].astype(np.int64), ids_all[b, keep].astype(np.int64),
                                   map_points, mp.ravel()[flat], c.astype(np.int64), motion, m_scores, plans, mode,
                                   bins, last["ego_status"][b, 0]))
    return frames


def decode_plan(anchor: F64, score: F64, cfg: ModelConfig, boxes: F64, det_scores: F64, motion_offsets: F64,
                motion_scores: F64, rescore: bool) -> tuple[dict[str, F64], int, dict[str, int]]:
    """``anchor`` (G M, 2 T) cumulative, ``score`` (G M) logits -> (granularity -> (T, 2), mode, style bins)."""
    g, m = len(cfg.plan_groups), cfg.num_plan_modes
    traj = anchor.reshape(g, m, -1, 2)
    scores = score.reshape(g, m)
    names = [n for n, _ in cfg.plan_groups]
    mode_group = names.index("spat_2m") if "spat_2m" in names else 0
    mode = int(np.argmax(scores[mode_group]))
    plans = {GROUP_GRANULARITY[n]: traj[i, mode] for i, (n, kind) in enumerate(cfg.plan_groups) if kind == "align"}
    speed = {n: [i for i, (nm, kind) in enumerate(cfg.plan_groups) if nm == n and kind == "speed"]
             for n, kind in cfg.plan_groups if kind == "speed"}
    bins: dict[str, int] = {}
    if not speed:
        return plans, mode, bins
    idx_5hz = speed.get("speed_5hz", next(iter(speed.values())))
    bin_scores = scores[idx_5hz, mode].copy()
    if rescore:
        length, width = cfg.ego_size_lwh_m[0], cfg.ego_size_lwh_m[1]
        col = plan_collides(traj[idx_5hz, mode], (length, width), boxes[:, 0:2], boxes[:, 3:5], boxes[:, 6],
                            det_scores, motion_offsets, motion_scores, cfg.collision_score_thresh)
    else:
        col = np.zeros(len(idx_5hz), bool)
    all_col = bool(col.all())
    if not all_col:
        bin_scores[col] = COLLISION_SCORE
    chosen = int(np.argmax(bin_scores))
    for name, idx in speed.items():
        plan = traj[idx[chosen], mode]
        plans[GROUP_GRANULARITY[name]] = plan * 0.0 if all_col else plan
        bins[GROUP_GRANULARITY[name]] = -1 if all_col else chosen
    return plans, mode, bins
