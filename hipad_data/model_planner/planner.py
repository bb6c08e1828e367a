"""The reference HiP-AD model as a ``hipad-sim run`` planner (``--planner hipad --checkpoint model.safetensors``).

Each 20 Hz tick :class:`HipadModelPlanner` builds the model's inputs at the simulated pose and runs the model
through :class:`~hipad_data.model.closed_loop.RoundRobinPlanner` (10 round-robin det memories, so each memory
steps 0.5 s as in training):

- ``images`` (C, 3, H, W) float32 and ``image_from_ego`` (C, 4, 4): from the re-rendered cameras
  (``Observation.cameras``, ``--cameras render``) through ``network_inputs`` with the model's loader config
  (:func:`~hipad_data.model.inputs.model_loader_config`: HiP-AD's test resize and bottom crop), or, without them
  (``--cameras log``), the logged keyframe ``Observation.keyframe`` read by the loader's ``build_sample`` (the
  simulator's pose gate applies), its ``image_from_ego`` re-expressed in the simulated ego frame;
- ``command``: the 3-way gen-gt command or the logged 6-way one, and ``target_point`` (configs that read it), from
  the route at the simulated progress (:mod:`hipad_data.model_planner.route_inputs`);
- ``world_from_ego`` (4, 4) of the simulated pose (the log's height) and ``timestamp_ns`` of the tick on the
  clip's clock.

The decoded ``spatial_2m`` / ``style_5hz`` plans become the :class:`~hipad_data.sim.planners.PlannerOutput`
(:mod:`hipad_data.model_planner.plan_output`). CPU only.
"""

from __future__ import annotations

import functools
import time
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from hipad_data.clip import Clip
from hipad_data.errors import HipadInputError
from hipad_data.geometry import invert_rigid, matrix_from_pose
from hipad_data.gt.config import GTConfig
from hipad_data.loader.config import LoaderConfig
from hipad_data.loader.projection import image_from_ego as loader_image_from_ego
from hipad_data.model.checkpoint import load_checkpoint
from hipad_data.model.closed_loop import RoundRobinPlanner
from hipad_data.model.config import ModelConfig
from hipad_data.model.hipad import HipAD
from hipad_data.model.inputs import DEFAULT_SOURCE_WH, model_loader_config
from hipad_data.model_planner.plan_output import MODES, planner_output
from hipad_data.model_planner.route_inputs import (
    command_one_hot,
    nearest_keyframe,
    nuscenes_command,
    progress_time_ns,
    target_point_ego,
)
from hipad_data.sim.camera_inputs import network_inputs
from hipad_data.sim.cameras import CameraFrame, pose_matrix
from hipad_data.sim.planners import Observation, PlannerOutput

F64 = NDArray[np.float64]


@functools.lru_cache(maxsize=2)
def _load(path: str, mtime_ns: int, size: int, config_mtime_ns: int) -> HipAD:
    return load_checkpoint(path)


def load_model(checkpoint: str | Path) -> HipAD:
    """The model of ``checkpoint`` (safetensors + its JSON config), loaded once per process and file version.
    A missing file, a pickle format or an unreadable one is a :class:`HipadInputError` naming the file."""
    p = Path(checkpoint)
    if not p.is_file():
        raise HipadInputError("checkpoint not found (a safetensors file with its .json config beside it, as "
                              "hipad-model train writes)", file=str(p), field="--checkpoint")
    cfg_file = p.with_suffix(".json")
    cfg_mtime = cfg_file.stat().st_mtime_ns if cfg_file.is_file() else 0
    st = p.stat()
    return _load(str(p.resolve()), st.st_mtime_ns, st.st_size, cfg_mtime)


def check_rig(cfg: ModelConfig, clip: Clip, checkpoint: str = "") -> tuple[int, int]:
    """The cameras' full image size (W, H) pixels if ``clip``'s rig can feed ``cfg`` (the same camera count; one
    image size whose width-``W_model`` resize leaves at least ``H_model`` rows for HiP-AD's bottom crop); else a
    :class:`HipadInputError` naming the clip and the checkpoint."""
    rig = clip.cameras
    model = f"the model ({checkpoint or 'config'} {cfg.name!r})"
    if rig.n_cameras != cfg.num_cams:
        names = ", ".join(str(n) for n in rig.name) or "no cameras"
        raise HipadInputError(f"{model} reads {cfg.num_cams} cameras, the clip's rig has {rig.n_cameras} ({names})",
                              file=clip.clip_id, field="cameras")
    sizes = np.asarray(rig.image_size, np.int64).reshape(-1, 2)
    known = sizes[(sizes > 0).all(axis=1)]
    if len(known) and (known != known[0]).any():
        raise HipadInputError(f"the cameras have different image sizes ({', '.join(f'{w}x{h}' for w, h in known)})"
                              f"; {model} resizes them all alike", file=clip.clip_id, field="cameras.image_size")
    w_src, h_src = (int(known[0, 0]), int(known[0, 1])) if len(known) else DEFAULT_SOURCE_WH
    h, w = cfg.image_hw
    rows = round(h_src * w / w_src)
    if rows < h:
        raise HipadInputError(f"{model} reads {w} x {h} images; the cameras' {w_src} x {h_src} images resized to "
                              f"width {w} have {rows} rows, fewer than {h}", file=clip.clip_id,
                              field="cameras.image_size")
    return w_src, h_src


class HipadModelPlanner:
    """The reference model behind the sim :class:`~hipad_data.sim.planners.Planner` protocol (camera-based).

    checkpoint: a ``model.safetensors`` with ``model.json`` beside it. image_root: the folder the cache's relative
    image paths start from (the source data root; used without re-rendered cameras). longitudinal: ``official``
    (the ``style_5hz`` plan, HiP-AD's agent) or ``paper`` (see :mod:`~hipad_data.model_planner.plan_output`).
    ``ticks``, ``inputs_s``, ``model_s``: how many plans, and the wall seconds spent building inputs / in the model.
    """

    uses_cameras = True

    def __init__(self, checkpoint: str, image_root: str = "", longitudinal: str = "official") -> None:
        """Load ``checkpoint`` (errors: see :func:`load_model`)."""
        if longitudinal not in MODES:
            raise HipadInputError(f"unknown longitudinal plan {longitudinal!r} ({' or '.join(MODES)})",
                                  field="longitudinal")
        self.checkpoint = str(checkpoint)
        self.model = load_model(checkpoint)
        self.image_root = image_root
        self.longitudinal = longitudinal
        self.gt_config = GTConfig()
        self.round_robin = RoundRobinPlanner(self.model)
        self.ticks, self.inputs_s, self.model_s = 0, 0.0, 0.0
        self._clip: Clip | None = None
        self._loader_cfg: LoaderConfig | None = None
        self._source_wh = DEFAULT_SOURCE_WH
        self._logged: tuple[int, NDArray[Any], F64, F64] | None = None
        self._held: tuple[NDArray[Any], NDArray[Any], F64] | None = None
        self._gt: Any = None

    def reset(self) -> None:
        """Fresh round-robin memories, no clip (``prepare`` gives the next one)."""
        self.round_robin = RoundRobinPlanner(self.model)
        self._clip, self._logged, self._held, self._gt = None, None, None, None
        self.ticks, self.inputs_s, self.model_s = 0, 0.0, 0.0

    def prepare(self, clip: Clip) -> None:
        """Check that ``clip``'s rig can feed the model (:func:`check_rig`) and keep its log for the inputs."""
        self._source_wh = check_rig(self.model.cfg, clip, self.checkpoint)
        self._loader_cfg = model_loader_config(self.model.cfg, self._source_wh, image_root=self.image_root)
        self._clip = clip

    def _require_clip(self) -> Clip:
        if self._clip is None:
            raise HipadInputError("prepare(clip) was not called before plan()", field="planner")
        return self._clip

    def _logged_keyframe(self, k: int) -> tuple[NDArray[Any], F64, F64]:
        """(images, image_from_keyframe_ego, world_from_keyframe_ego) of keyframe ``k`` read by the loader."""
        if self._logged is None or self._logged[0] != k:
            from hipad_data.loader.gt_source import compute_clip_gt
            from hipad_data.loader.sample import build_sample

            clip = self._require_clip()
            if self._gt is None:
                self._gt = compute_clip_gt(clip, self.gt_config)
            s = build_sample(clip, k, self._gt, self._loader_cfg)
            kf = clip.keyframes
            self._logged = (k, s["images"], np.asarray(s["image_from_ego"], np.float64),
                            matrix_from_pose(kf.ego_translation_m[k], kf.ego_rotation_wxyz[k]))
        return self._logged[1], self._logged[2], self._logged[3]

    def _network_images(self, frame: CameraFrame) -> tuple[NDArray[Any], F64]:
        """(images (C, 3, H, W), augmented intrinsics (C, 3, 3)) of a frame through ``network_inputs``; images held
        from an earlier tick (``--camera-hz``; the same array) are not resized again."""
        if self._held is None or self._held[0] is not frame.images:
            net = network_inputs(frame, self._loader_cfg)
            self._held = (frame.images, net["images"], np.asarray(net["intrinsics"], np.float64))
        return self._held[1], self._held[2]

    def model_inputs(self, obs: Observation) -> dict[str, Any]:
        """The observation dict ``RoundRobinPlanner.plan`` reads at this tick: ``images``, ``image_from_ego``,
        ``command``, ``target_point`` (configs that use it), ``timestamp_ns``, ``world_from_ego``; plus
        ``progress_ns`` (the logged time at the simulated progress) and ``command_name``."""
        clip = self._require_clip()
        cfg = self.model.cfg
        ego = clip.ego
        t_log = ego.timestamp_ns
        t_ns = int(t_log[0]) + round(obs.t_s * 1e9)
        if obs.cameras is not None:
            world_from_ego = np.asarray(obs.cameras.world_from_ego, np.float64)
        else:
            z = float(np.interp(float(t_ns - int(t_log[0])), (t_log - t_log[0]).astype(np.float64),
                                ego.translation_m[:, 2]))
            world_from_ego = pose_matrix(float(obs.ego_xy[0]), float(obs.ego_xy[1]), z, float(obs.ego_yaw))
        ego_from_world = invert_rigid(world_from_ego)
        if obs.cameras is not None:
            h, w = obs.cameras.images.shape[1:3]
            if (w, h) != self._source_wh:
                raise HipadInputError(f"re-rendered images are {w} x {h}, the rig's {self._source_wh[0]} x "
                                      f"{self._source_wh[1]}", file=clip.clip_id, field="cameras")
            images, k_aug = self._network_images(obs.cameras)
            image_from_ego = loader_image_from_ego(k_aug, obs.cameras.camera_from_ego)
        else:
            images, ife_kf, world_from_kf = self._logged_keyframe(int(obs.keyframe))
            image_from_ego = ife_kf @ invert_rigid(world_from_kf) @ world_from_ego
        progress = progress_time_ns(t_log, ego.translation_m[:, :2], np.asarray(obs.ego_xy, np.float64), t_ns)
        kf = nearest_keyframe(clip.keyframes.timestamp_ns, progress)
        word = ""
        if cfg.num_commands == 3:
            word = nuscenes_command(t_log, ego.translation_m, progress, ego_from_world, self.gt_config)
        source = clip.keyframes.extra.get("command_near")
        src = int(source[kf]) if source is not None else -1
        out: dict[str, Any] = {"images": images, "image_from_ego": image_from_ego,
                               "command": command_one_hot(cfg.num_commands, word, src), "timestamp_ns": t_ns,
                               "world_from_ego": world_from_ego, "progress_ns": progress, "command_name": word}
        target = clip.keyframes.extra.get("target_near_xy")
        if cfg.use_target_point:
            out["target_point"] = np.zeros(2, np.float32) if target is None else target_point_ego(
                np.asarray(target[kf], np.float64), float(clip.keyframes.ego_translation_m[kf, 2]), ego_from_world)
        return out

    def plan(self, obs: Observation) -> PlannerOutput:
        """One tick: the model's inputs, one round-robin step, its plans as a :class:`PlannerOutput` (ego frame)."""
        t0 = time.perf_counter()
        inputs = self.model_inputs(obs)
        t1 = time.perf_counter()
        plans = self.round_robin.plan(inputs)
        self.model_s += time.perf_counter() - t1
        self.inputs_s += t1 - t0
        self.ticks += 1
        last = self.round_robin.last
        style_bin = last.style_bins.get("style_5hz", -1) if last is not None else -1
        return planner_output(plans, style_bin, self.longitudinal)
