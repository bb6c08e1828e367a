"""Motion GT (:class:`MotionGT`, from gen-gt's agent futures) and predicted forecasts (:class:`MotionPreds`)."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from hipad_data._arrow_numpy import arrow_strings
from hipad_data.clip import Clip
from hipad_data.errors import HipadInputError
from hipad_data.geometry import yaw_from_quat
from hipad_data.gt import GTConfig, GTInput
from hipad_data.gt.agent_futures import agent_futures
from hipad_data.gt.batch_steps import time_axis
from hipad_data.metrics.detection.config import CLASS_INDEX
from hipad_data.metrics.detection.ground_truth import point_counts

F64 = NDArray[np.float64]
I64 = NDArray[np.int64]
BOOL = NDArray[np.bool_]


@dataclass(frozen=True)
class MotionGT:
    """M GT agents of the detection classes at S samples, world frame (z up, metres).

    - ``sample``: (M,) int64 index into ``tokens``; ``cls``: (M,) :data:`CLASS_INDEX`;
    - ``center_m``: (M, 2) world x, y of the box centre; ``num_pts``: (M,) lidar + radar points (-1 unknown);
    - ``future_m``: (M, T, 2) world x, y of the centre at +1 .. +T steps (gen-gt's agent futures: interpolated
      by timestamp along the track, 2 Hz); ``valid``: (M, T) whether each step exists;
    - ``ego_xy_m``: (S, 2) and ``ego_yaw_rad``: (S,) the ego pose of each sample (ranges and regions);
    - ``tokens``: (S,) sample tokens.
    """

    sample: I64
    cls: I64
    center_m: F64
    num_pts: I64
    future_m: F64
    valid: BOOL
    ego_xy_m: F64
    ego_yaw_rad: F64
    tokens: list[str]

    def __len__(self) -> int:
        return int(self.sample.shape[0])


@dataclass(frozen=True)
class MotionPreds:
    """N predicted agents with K forecasts each, world frame (z up, metres).

    - ``sample``: (N,) int64 index into the evaluation's tokens; ``cls``: (N,) :data:`CLASS_INDEX`;
    - ``center_m``: (N, 2) world x, y of the box centre (matching); ``score``: (N,) detection score;
    - ``trajs_m``: (N, K, T, 2) world x, y of each mode's position at +1 .. +T steps (2 Hz). Mode scores are
      not used by any protocol (the minimum over modes is taken).
    """

    sample: I64
    cls: I64
    center_m: F64
    score: F64
    trajs_m: F64

    def __len__(self) -> int:
        return int(self.sample.shape[0])

    @staticmethod
    def from_arrays(*, sample: ArrayLike, cls: ArrayLike, center_m: ArrayLike, score: ArrayLike,
                    trajs_m: ArrayLike) -> MotionPreds:
        """Validated predictions: ``cls`` (N,) class names or :data:`CLASS_INDEX` indices; ``center_m`` (N, 2)
        or (N, 3) (z dropped); the other shapes as in the class docstring, all finite. Raises
        :class:`HipadInputError` naming the field."""
        s = np.asarray(sample)
        n = len(s) if s.ndim == 1 else -1
        if n < 0 or (n and s.dtype.kind not in "iu") or (n and s.min() < 0):
            raise HipadInputError("expected (N,) integer sample indices >= 0", field="MotionPreds.sample")
        c = np.asarray(cls)
        if c.dtype.kind in "USO":
            bad = [v for v in c.tolist() if v not in CLASS_INDEX]
            if bad:
                raise HipadInputError(f"unknown class {bad[0]!r}", field="MotionPreds.cls")
            c = np.array([CLASS_INDEX[v] for v in c.tolist()], np.int64)
        xy = np.asarray(center_m, np.float64)
        sc = np.asarray(score, np.float64)
        tr = np.asarray(trajs_m, np.float64)
        if tr.size == 0 and n == 0:
            tr = tr.reshape(0, 1, 1, 2)
        for name, arr, ok in (("cls", c, c.shape == (n,)), ("center_m", xy, xy.ndim == 2 and len(xy) == n and
                                                             xy.shape[1] in (2, 3)),
                              ("score", sc, sc.shape == (n,)),
                              ("trajs_m", tr, tr.ndim == 4 and len(tr) == n and tr.shape[3] == 2)):
            if not ok:
                raise HipadInputError(f"wrong shape {arr.shape}", field=f"MotionPreds.{name}")
            if arr.dtype.kind == "f" and not np.isfinite(arr).all():
                raise HipadInputError("NaN or infinite value", field=f"MotionPreds.{name}")
        return MotionPreds(s.astype(np.int64), c.astype(np.int64), xy[:, :2].copy(), sc, tr)


def motion_gt(clips: Sequence[Clip], steps: int = 12, hz: float = 2.0, max_gap_s: float = 1.0) -> MotionGT:
    """The motion GT of every keyframe of ``clips`` (clip, keyframe, box order): every box of a detection class
    with its future from gen-gt's agent futures (:func:`~hipad_data.gt.agent_futures.agent_futures` with
    ``steps`` steps at ``hz``, gaps over ``max_gap_s`` invalid), kept in the world frame."""
    cfg = GTConfig(agent_future_hz=hz, agent_future_steps=steps, agent_max_gap_s=max_gap_s)
    inputs = [GTInput.from_clip(c) for c in clips]
    n_kf = np.array([c.n_frames for c in clips], np.int64)
    tokens = [str(t) for c in clips for t in c.keyframes.token]
    ego_xy = np.concatenate([c.keyframes.ego_translation_m[:, :2] for c in clips]) if clips else np.zeros((0, 2))
    ego_yaw = np.concatenate([yaw_from_quat(c.keyframes.ego_rotation_wxyz) for c in clips]) if clips else np.zeros(0)
    if not clips or sum(len(c.agents) for c in clips) == 0:
        z = np.zeros(0, np.int64)
        return MotionGT(z, z, np.zeros((0, 2)), z, np.zeros((0, steps, 2)), np.zeros((0, steps), bool), ego_xy,
                        ego_yaw, tokens)
    axis = time_axis(inputs)
    eye = np.broadcast_to(np.eye(4), (int(n_kf.sum()), 4, 4))
    fut = agent_futures(inputs, np.ascontiguousarray(eye), axis.n_kf, axis.base_ns, axis.slot_ns,
                        arrow_strings([c.clip_id for c in clips]), cfg)
    offsets = np.concatenate([[0], np.cumsum(n_kf)[:-1]])
    sample = np.concatenate([c.agents.frame_index.astype(np.int64) + o for c, o in zip(clips, offsets, strict=True)])
    cat = np.concatenate([c.agents.category for c in clips])
    keep = np.isin(cat, list(CLASS_INDEX))
    cls = np.array([CLASS_INDEX[v] for v in cat[keep].tolist()], np.int64)
    center = np.concatenate([c.agents.center_m[:, :2] for c in clips])
    pts = np.concatenate([point_counts(c.agents.num_lidar_pts, c.agents.num_radar_pts) for c in clips])
    return MotionGT(sample[keep], cls, center[keep], pts[keep], fut["future_m"][keep], fut["valid"][keep], ego_xy,
                    ego_yaw, tokens)
