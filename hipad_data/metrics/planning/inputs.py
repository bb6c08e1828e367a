"""The inputs of every planning protocol, built in memory from clips and arrays (no file is read here).

:func:`planning_inputs` takes the clips, the plans (S, 6, 2) in the ego frame (x forward, y left) or nuScenes'
LIDAR_TOP frame (x right, y forward), and which (clip, keyframe) each plan belongs to; it computes the GT
trajectories from the clips (or takes them), the obstacles of each step by time (:mod:`.obstacles`), the current
agents moved along their GT futures (VAD's occupancy) and the road boundaries, all moved into each sample's
forward-left frame. The result, :class:`PlanningInputs`, serves every protocol: the protocol's filters (classes,
lidar points) are applied when it is scored (:func:`~.evaluate.evaluate_planning`).
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from hipad_data._checks import require, require_finite_where, require_range
from hipad_data._enums import parse_mode
from hipad_data.clip import Clip
from hipad_data.errors import HipadInputError
from hipad_data.geometry import invert_rigid, matrix_from_pose
from hipad_data.gt import GTBatch, GTConfig, GTInput, batch_ground_truth, load_config
from hipad_data.metrics.modes import PredFrame, Protocol
from hipad_data.metrics.planning.boxes import StepBoxes
from hipad_data.metrics.planning.constants import N_STEPS, STP3_LATERAL_M, STP3_LONGITUDINAL_M
from hipad_data.metrics.planning.obstacles import PAST_END, expand_ranges, future_obstacles
from hipad_data.metrics.planning.protocols import PROTOCOLS, ObstacleSource

F64 = NDArray[np.float64]
I64 = NDArray[np.int64]
B = NDArray[np.bool_]


@dataclass(frozen=True, slots=True)
class PlanningInputs:
    """What the protocols score, for S samples, every array in each sample's forward-left frame (x forward, y left,
    metres) at the 2 Hz steps 0.5 ... 3 s after its keyframe. Validated on construction.

    ``token`` (S,) str: the sample's keyframe token; ``plan_m`` (S, 6, 2) float64: the predicted waypoints;
    ``gt_m`` (S, 6, 2) float64 and ``gt_valid`` (S, 6) bool: the GT waypoints and which exist (finite where
    valid); ``step_source`` (S, 6) int8: how each step's obstacles were found (:data:`~.obstacles.FROM_KEYFRAME`,
    :data:`~.obstacles.INTERPOLATED`, :data:`~.obstacles.PAST_END`); ``future_boxes``: the GT boxes at each step's
    time, with ``category`` and ``num_lidar_pts``; ``agent_boxes``: the current keyframe's agents inside VAD's
    window moved along their GT futures, with ``category`` (None when not built); ``boundaries_m``: per sample,
    the road-boundary polylines (P, 2) (None when no clip has one, or not asked for).
    """

    token: NDArray[np.str_]
    plan_m: F64
    gt_m: F64
    gt_valid: B
    step_source: NDArray[np.int8]
    future_boxes: StepBoxes
    agent_boxes: StepBoxes | None = None
    boundaries_m: list[list[F64]] | None = None

    def __post_init__(self) -> None:
        self.validate()

    @property
    def n_samples(self) -> int:
        """S."""
        return len(self.token)

    @property
    def beyond_end(self) -> B:
        """(S, 6) bool: the steps past the scene's last keyframe."""
        return np.asarray(self.step_source == PAST_END)

    def validate(self) -> None:
        """Shapes, dtypes, finite plans (and GT where valid), box indices inside (S, 6); a HipadInputError naming
        the field otherwise."""
        require("PlanningInputs.token", self.token, "U", (None,))
        s = len(self.token)
        require("PlanningInputs.plan_m", self.plan_m, "f8", (s, N_STEPS, 2), finite=True)
        require("PlanningInputs.gt_m", self.gt_m, "f8", (s, N_STEPS, 2))
        require("PlanningInputs.gt_valid", self.gt_valid, "b", (s, N_STEPS))
        require_finite_where("PlanningInputs.gt_m", self.gt_m, self.gt_valid)
        require("PlanningInputs.step_source", self.step_source, "i1", (s, N_STEPS))
        for name in ("future_boxes", "agent_boxes"):
            boxes = getattr(self, name)
            if boxes is None and name == "agent_boxes":
                continue
            if not isinstance(boxes, StepBoxes):
                raise HipadInputError(f"expected StepBoxes, got {type(boxes).__name__}", field=f"PlanningInputs.{name}")
            require_range(f"PlanningInputs.{name}.sample", boxes.sample, s)
            require_range(f"PlanningInputs.{name}.step", boxes.step, N_STEPS)
        if self.boundaries_m is not None:
            if not isinstance(self.boundaries_m, list) or len(self.boundaries_m) != s:
                raise HipadInputError(f"expected a list of {s} lists of polylines", field="PlanningInputs.boundaries_m")
            # One pass of cheap checks, the full check (and its message) only for a bad polyline.
            for i, lines in enumerate(self.boundaries_m):
                for j, line in enumerate(lines):
                    if not (isinstance(line, np.ndarray) and line.dtype == np.float64 and line.ndim == 2
                            and line.shape[1] == 2):
                        require(f"PlanningInputs.boundaries_m[{i}][{j}]", line, "f8", (None, 2))
            every = [line for lines in self.boundaries_m for line in lines]
            if every and not np.isfinite(np.concatenate(every)).all():
                i, j = next((i, j) for i, lines in enumerate(self.boundaries_m) for j, line in enumerate(lines)
                            if not np.isfinite(line).all())
                raise HipadInputError("non-finite point", field=f"PlanningInputs.boundaries_m[{i}][{j}]")

    def take(self, idx: I64) -> PlanningInputs:
        """The samples ``idx`` (K,) int64, in that order (a batch of a streaming evaluation); box ``sample`` indices
        are renumbered to the new order."""
        idx = np.asarray(idx, np.int64)
        require_range("idx", idx, self.n_samples)
        if len(np.unique(idx)) != len(idx):  # a sample taken twice would need its boxes twice
            raise HipadInputError("a sample is taken twice", field="idx")
        new_of_old = np.full(self.n_samples, -1, np.int64)
        new_of_old[idx] = np.arange(len(idx))

        def boxes(b: StepBoxes) -> StepBoxes:
            picked = b.take(np.nonzero(new_of_old[b.sample] >= 0)[0])
            order = np.argsort(new_of_old[picked.sample], kind="stable")
            moved = picked.take(order)
            return StepBoxes(new_of_old[moved.sample], moved.step, moved.center_m, moved.length_m, moved.width_m,
                             moved.yaw_rad, moved.category, moved.num_lidar_pts)

        return PlanningInputs(self.token[idx], self.plan_m[idx], self.gt_m[idx], self.gt_valid[idx],
                              self.step_source[idx], boxes(self.future_boxes),
                              None if self.agent_boxes is None else boxes(self.agent_boxes),
                              None if self.boundaries_m is None else [self.boundaries_m[i] for i in idx.tolist()])


def forward_left(xy: F64, frame: PredFrame | str) -> F64:
    """(..., 2) points of ``frame`` -> (forward, left): LIDAR_TOP axes (x right, y forward) are turned; ego points
    (x forward, y left) are returned as they are."""
    return np.stack([xy[..., 1], -xy[..., 0]], -1) if frame == PredFrame.LIDAR else xy


def gt_config(frame: PredFrame | str) -> GTConfig:
    """The GT the plans of ``frame`` are scored against: the default ego-frame GT, or for LIDAR_TOP plans the
    reference converters' ``gt_ego_fut_trajs`` (the sparsedrive preset)."""
    return load_config(None, preset="sparsedrive") if frame == PredFrame.LIDAR else GTConfig()


def _frame_from_world(clips: Sequence[Clip], frame: PredFrame) -> list[F64]:
    """Per clip, (K, 4, 4) transforms from the world into each keyframe's ego (or LIDAR_TOP) frame."""
    out = []
    for c in clips:
        world_from_ego = matrix_from_pose(c.keyframes.ego_translation_m, c.keyframes.ego_rotation_wxyz)
        if frame is PredFrame.LIDAR:
            if c.ego_from_lidar is None:
                raise HipadInputError("--pred-frame lidar needs the LIDAR_TOP calibration", record=c.clip_id,
                                      field="ego_from_lidar")
            world_from_ego = world_from_ego @ c.ego_from_lidar
        out.append(invert_rigid(world_from_ego))
    return out


def _indices(name: str, value: object, n: int | None = None) -> I64:
    arr = np.asarray(value)
    if arr.ndim != 1 or (arr.size and arr.dtype.kind not in "iu") or (n is not None and len(arr) != n):
        raise HipadInputError(f"expected ({'S' if n is None else n},) integer indices, got shape {arr.shape} "
                              f"{arr.dtype}", field=name)
    return arr.astype(np.int64)


def planning_inputs(clips: Sequence[Clip], plans_m: F64, sample_clip: I64, sample_frame: I64, *,
                    frame: PredFrame | str = PredFrame.EGO, gt_m: F64 | None = None, gt_valid: B | None = None,
                    plan_key: str = "temporal_2hz", boundaries: bool = True,
                    protocols: Iterable[Protocol | str] = tuple(Protocol)) -> PlanningInputs:
    """The :class:`PlanningInputs` of S plans.

    ``plans_m`` (S, 6, 2): waypoints 0.5 ... 3 s ahead in ``frame`` (``ego``: x forward, y left; ``lidar``:
    nuScenes LIDAR_TOP, x right, y forward) of the keyframe ``sample_frame[i]`` (S,) of clip
    ``clips[sample_clip[i]]`` (S,). ``gt_m`` (S, 6, 2) and ``gt_valid`` (S, 6), in the same frame, are computed
    from the clips when not given (``plan_key`` of :func:`gt_config`'s GT; one ``batch_ground_truth`` pass, which
    also yields the agent futures). The VAD agent occupancy is built only when one of ``protocols`` needs it;
    the road boundaries when ``boundaries``. Bad arrays raise a HipadInputError naming the argument.
    """
    frame = parse_mode(PredFrame, frame, "frame")
    need_agents = any(PROTOCOLS[parse_mode(Protocol, p, "protocols")].obstacles is ObstacleSource.CURRENT_AGENTS
                      for p in protocols)
    s_clip = _indices("sample_clip", sample_clip)
    s_kf = _indices("sample_frame", sample_frame, len(s_clip))
    require_range("sample_clip", s_clip, len(clips))
    n_kf = np.array([c.n_frames for c in clips], np.int64)
    if len(s_kf) and ((s_kf < 0) | (s_kf >= n_kf[s_clip])).any():
        i = int(np.argmax((s_kf < 0) | (s_kf >= n_kf[s_clip])))
        raise HipadInputError(f"keyframe {int(s_kf[i])} of sample {i} is outside its clip", field="sample_frame")
    plans = np.asarray(plans_m, np.float64)
    require("plans_m", plans, "f8", (len(s_clip), N_STEPS, 2), finite=True)
    rows = np.concatenate([[0], np.cumsum(n_kf)[:-1]]).astype(np.int64)[s_clip] + s_kf
    batch: GTBatch | None = None
    if gt_m is None:
        if gt_valid is not None:
            raise HipadInputError("gt_valid without gt_m", field="gt_valid")
        batch = batch_ground_truth([GTInput.from_clip(c) for c in clips], gt_config(frame), with_agents=need_agents)
        if plan_key not in batch.points_m:
            raise HipadInputError(f"the GT has no granularity {plan_key!r}", field="plan_key")
        gt_m, gt_valid = batch.points_m[plan_key][rows], batch.valid[plan_key][rows]
    elif gt_valid is None:
        raise HipadInputError("gt_m without gt_valid", field="gt_m")
    gt = np.asarray(gt_m, np.float64)
    require("gt_m", gt, "f8", (len(s_clip), N_STEPS, 2))
    require("gt_valid", gt_valid, "b", (len(s_clip), N_STEPS))

    frames = _frame_from_world(clips, frame)  # after the GT: a clip without calibration fails there first
    if need_agents and batch is None:  # GT given: one pass for the agent futures alone
        batch = batch_ground_truth([GTInput.from_clip(c) for c in clips], gt_config(frame))
    ff = np.stack([frames[c][k] for c, k in zip(s_clip.tolist(), s_kf.tolist(), strict=True)]) if len(s_clip) \
        else np.zeros((0, 4, 4))  # (S, 4, 4)
    yaw0 = np.arctan2(ff[:, 1, 0], ff[:, 0, 0])
    rot_fl = -np.pi / 2 if frame is PredFrame.LIDAR else 0.0

    # Future boxes at each step's time (by timestamp: .obstacles), moved into the sample's frame.
    ob = future_obstacles(clips, s_clip, s_kf, N_STEPS)
    m = ob.sample
    pts = np.einsum("nij,nj->ni", ff[m, :3, :3], ob.center_m) + ff[m, :3, 3]
    future = StepBoxes(m, ob.step, forward_left(pts[:, :2], frame), ob.length_m, ob.width_m,
                       ob.yaw_rad + yaw0[m] + rot_fl, ob.category, ob.num_lidar_pts)
    agents = _agent_boxes(clips, s_clip, s_kf, batch, yaw0, rot_fl, frame) if batch is not None and need_agents \
        else None
    lines: list[list[F64]] = []
    if boundaries:
        for si in range(len(s_clip)):
            c, f = clips[int(s_clip[si])], ff[si]
            mp = c.map
            lines.append([forward_left((mp.points(int(e)) @ f[:3, :3].T + f[:3, 3])[:, :2], frame)
                          for e in np.nonzero(mp.kind == "road_boundary")[0]])
    has_map = boundaries and any(len(c.map) and (c.map.kind == "road_boundary").any() for c in clips)
    token = np.array([str(clips[c].keyframes.token[k]) for c, k in zip(s_clip.tolist(), s_kf.tolist(), strict=True)],
                     dtype=np.str_)
    return PlanningInputs(token, forward_left(plans, frame),
                          forward_left(gt, frame), np.asarray(gt_valid), ob.step_source, future, agents,
                          lines if has_map else None)


def _agent_boxes(clips: Sequence[Clip], s_clip: I64, s_kf: I64, batch: GTBatch, yaw0: F64, rot_fl: float,
                 frame: PredFrame) -> StepBoxes:
    """VAD's occupancy: the agents of each sample's keyframe whose centre lies strictly inside its window, at each
    step where their GT future (by timestamp, gt.clip_gt) is valid. ``yaw0`` (S,) + ``rot_fl``: the rotation from
    world yaw to the sample's forward-left frame (added in that order, as the future boxes)."""
    agent_gt = batch.agents
    n_ag = np.array([len(c.agents) for c in clips], np.int64)
    ag_start = np.concatenate([[0], np.cumsum(n_ag)[:-1]]).astype(np.int64)
    size = np.concatenate([c.agents.size_m for c in clips])
    a_yaw = np.concatenate([c.agents.yaw_rad for c in clips])
    category = np.concatenate([c.agents.category for c in clips])
    slices = [clips[c].agents_at(k) for c, k in zip(s_clip.tolist(), s_kf.tolist(), strict=True)]
    bounds = np.array([[sl.start, sl.stop] for sl in slices], np.int64).reshape(-1, 2)
    owner, idx = expand_ranges(bounds[:, 0], bounds[:, 1])
    idx = idx + ag_start[s_clip[owner]]
    cur = forward_left(agent_gt["current_m"][idx], frame)
    near = (np.abs(cur[:, 1]) < STP3_LATERAL_M) & (np.abs(cur[:, 0]) < STP3_LONGITUDINAL_M)
    box, step = np.nonzero(near[:, None] & agent_gt["valid"][idx, :N_STEPS])
    parts: dict[str, Any] = {
        "sample": owner[box], "step": step, "center": forward_left(agent_gt["future_m"][idx[box], step], frame),
        "length": size[idx[box], 0], "width": size[idx[box], 1], "yaw": a_yaw[idx[box]] + yaw0[owner[box]] + rot_fl,
        "category": category[idx[box]]}
    return StepBoxes(parts["sample"].astype(np.int64), parts["step"].astype(np.int64),
                     np.asarray(parts["center"], np.float64).reshape(-1, 2), np.asarray(parts["length"], np.float64),
                     np.asarray(parts["width"], np.float64), np.asarray(parts["yaw"], np.float64),
                     np.asarray(parts["category"]).astype(np.str_))
