"""Camera images for camera-based planners in the log-replay loop: a renderer protocol and the per-tick schedule.

A :class:`CameraRenderer` draws the clip's cameras from any ego pose (the implementations for synthetic clips live
beside the synthetic generators, ``hipad_data.testing.nuscenes.sim_render`` and
``hipad_data.testing.bench2drive_render``; ``hipad-sim run --cameras render`` wires them through
``hipad_data.testing.synthetic_cameras``). :class:`CameraFeed` calls it at the simulated pose every tick (or at a
lower camera rate, holding the last images) and hands the planner a :class:`CameraFrame`: the images and their
``image_from_ego`` as the loader defines it (``hipad_data.loader.projection``: ``[u d, v d, d, 1] <- [x, y, z,
1]`` in the **current** simulated ego frame, so held images stay consistent with where the ego now is).

Frames: world right-handed, ego x forward / y left / z up, camera x right / y down / z forward; metres, seconds.
"""

from __future__ import annotations

import importlib
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np
from numpy.typing import NDArray

from hipad_data.clip import Clip
from hipad_data.errors import HipadInputError
from hipad_data.geometry import invert_rigid

F64 = NDArray[np.float64]
U8 = NDArray[np.uint8]
BOOL = NDArray[np.bool_]


@dataclass(frozen=True)
class TickActors:
    """The other actors of the simulator at one tick (world frame): ``ids`` (N,) track ids, ``boxes`` (N, 5)
    centre x, y, yaw (rad), length, width (m), ``present`` (N,). A renderer draws these where they are (log replay
    or IDM) and may draw tracks the simulator does not move (e.g. unclassified objects) from its own log."""

    ids: NDArray[np.str_]
    boxes: F64
    present: BOOL


@runtime_checkable
class CameraRenderer(Protocol):
    """Draws a clip's cameras from a given ego pose. ``names`` (C,) camera channels in the cache's order,
    ``intrinsics`` (C, 3, 3) pixels, ``ego_from_camera`` (C, 4, 4), ``image_size`` (W, H) pixels."""

    names: tuple[str, ...]
    intrinsics: F64
    ego_from_camera: F64
    image_size: tuple[int, int]

    def render(self, t_s: float, world_from_ego: F64, actors: TickActors | None) -> U8:
        """(C, H, W, 3) RGB uint8 images at time ``t_s`` (seconds since the clip's first ego pose) seen from
        ``world_from_ego`` (C, 4, 4): one ego pose per camera (the simulator passes the same pose C times).
        ``actors``: the simulator's actors at ``t_s`` (None: the log's).

        A renderer whose world has a ground that is not flat may also define ``ground_pose(world_from_ego (4, 4))
        -> (4, 4)``: the pose the car takes standing on that ground at the given position and heading (the
        synthetic Bench2Drive renderer's sloped plane). :class:`CameraFeed` then draws from, and expresses
        ``image_from_ego`` in, that pose (the simulator's own pose is flat: x, y, the log's z, yaw)."""
        ...


#: ``module:callable`` that turns a Clip into a CameraRenderer (raising HipadInputError when it cannot draw it).
RendererFactory = Callable[[Clip], CameraRenderer]


def load_renderer(spec: str, clip: Clip) -> CameraRenderer:
    """The renderer ``spec`` ('package.module:callable', called with ``clip``) makes for ``clip``."""
    mod, _, name = spec.partition(":")
    if not mod or not name:
        raise HipadInputError(f"expected package.module:callable, got {spec!r}", field="renderer")
    factory = getattr(importlib.import_module(mod), name)
    renderer = factory(clip)
    if not isinstance(renderer, CameraRenderer):
        raise HipadInputError(f"{spec} did not return a CameraRenderer", file=clip.clip_id, field="renderer")
    return renderer


@dataclass(frozen=True)
class CameraFrame:
    """What a camera-based planner sees at one tick.

    names (C,): channels in the cache's camera order. images (C, H, W, 3) RGB uint8. image_from_ego (C, 4, 4):
    ``[u d, v d, d, 1] <- [x, y, z, 1]`` from the current simulated ego frame (the loader's definition, no 2-D
    augmentation) = K_h @ camera_from_ego, camera_from_ego (C, 4, 4): camera <- current ego (the inverse
    extrinsic when the images were drawn this tick). intrinsics (C, 3, 3), ego_from_camera (C, 4, 4): the rig.
    rendered_t_s: when the images were drawn (= the tick's time unless the camera rate is below 20 Hz);
    world_from_ego (4, 4): the current pose (the renderer's ``ground_pose`` of the simulated one, where it has one).
    """

    names: tuple[str, ...]
    images: U8
    image_from_ego: F64
    camera_from_ego: F64
    intrinsics: F64
    ego_from_camera: F64
    rendered_t_s: float
    world_from_ego: F64


def pose_matrix(x: float, y: float, z: float, yaw: float) -> F64:
    """(4, 4) world_from_ego of a flat pose (x, y, z metres, yaw rad about z)."""
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, -s, 0.0, x], [s, c, 0.0, y], [0.0, 0.0, 1.0, z], [0.0, 0.0, 0.0, 1.0]])


def image_from_ego_matrices(intrinsics: F64, ego_from_camera: F64, world_from_render_ego: F64,
                            world_from_ego: F64) -> tuple[F64, F64]:
    """((C, 4, 4) image <- current ego, (C, 4, 4) camera <- current ego) for images drawn from ego pose
    ``world_from_render_ego`` (4, 4) seen now from ``world_from_ego`` (4, 4): K_h @ camera <- render ego <- world
    <- current ego (the loader's chain)."""
    k = np.zeros((len(intrinsics), 4, 4))
    k[:, :2, :3] = intrinsics[:, :2, :3]
    k[:, 2, 2] = 1.0
    k[:, 3, 3] = 1.0
    cam_from_now = np.asarray(invert_rigid(ego_from_camera) @ (invert_rigid(world_from_render_ego) @ world_from_ego))
    return np.asarray(k @ cam_from_now), cam_from_now


class CameraFeed:
    """Calls a :class:`CameraRenderer` at the simulated pose: every tick (``rate_hz`` None) or whenever a new
    period of ``1 / rate_hz`` seconds starts (the images are then held, their ``image_from_ego`` re-expressed in
    the current ego frame each tick)."""

    def __init__(self, renderer: CameraRenderer, rate_hz: float | None = None) -> None:
        """renderer: draws the cameras; rate_hz: re-render rate (None: every tick)."""
        if rate_hz is not None and not (rate_hz > 0 and math.isfinite(rate_hz)):
            raise HipadInputError(f"must be a positive rate in Hz, got {rate_hz}", field="--camera-hz")
        self.renderer = renderer
        self.rate_hz = rate_hz
        self.renders = 0
        self._period = -1
        self._images: U8 | None = None
        self._pose = np.eye(4)
        self._t = 0.0

    def frame(self, t_s: float, world_from_ego: F64, actors: TickActors | None) -> CameraFrame:
        """The :class:`CameraFrame` at tick time ``t_s`` (s) and simulated pose ``world_from_ego`` (4, 4)."""
        ground_pose = getattr(self.renderer, "ground_pose", None)
        if ground_pose is not None:  # the car standing on the renderer's ground (see CameraRenderer)
            world_from_ego = np.asarray(ground_pose(world_from_ego), np.float64)
        period = -2 if self.rate_hz is None else math.floor(t_s * self.rate_hz + 1e-9)
        if self._images is None or period == -2 or period != self._period:
            r = self.renderer
            images = np.asarray(r.render(t_s, np.broadcast_to(world_from_ego, (len(r.names), 4, 4)), actors))
            if images.dtype != np.uint8 or images.ndim != 4 or images.shape[0] != len(r.names) or \
                    images.shape[3] != 3:
                raise ValueError(f"render returned {images.dtype} {images.shape}, expected ({len(r.names)}, H, W, 3) "
                                 f"uint8")
            self._images = images
            self._pose, self._t, self._period = world_from_ego.copy(), t_s, period
            self.renders += 1
        r = self.renderer
        ife, cfe = image_from_ego_matrices(r.intrinsics, r.ego_from_camera, self._pose, world_from_ego)
        return CameraFrame(r.names, self._images, ife, cfe, r.intrinsics, r.ego_from_camera, self._t, world_from_ego)
