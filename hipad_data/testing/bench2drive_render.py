"""The synthetic Bench2Drive cameras in 3-D on the clip's sloped ground: the drawing the generator makes its JPEGs
with (``bench2drive._render``) and, fed from the clip cache alone, the renderer of ``hipad-sim run --cameras
render`` for synthetic Bench2Drive clips (a :class:`~hipad_data.sim.cameras.CameraRenderer`).

Both draw with the nuScenes generator's :func:`~hipad_data.testing.nuscenes.render.draw_view` on a
:class:`~hipad_data.testing.nuscenes.render.GroundPlane` (road bands and lines on the plane, the sky above the
plane's vanishing line), with the road of the Bench2Drive HD map the generator writes (:data:`B2D_ROAD`: the ego
lane, the opposite lane, their Solid / Broken / SolidSolid lines) and boxes with their full 3-D attitude. The
generator feeds it its analytic truth (ego pose with pitch and roll, boxes standing on the plane); the renderer
feeds it the cache:

- the road's reference line is the ego lane's ``Center`` lane line (chained as the nuScenes renderer chains
  centre lines, joined by the circular arcs their vertex headings define), the ground plane a least-squares fit
  to every lane-line point (x, y, z) (refused when the lines are not on one plane within 1 cm);
- the boxes are the cache's annotations (centre with its z, ``rotation_wxyz`` with its pitch and roll),
  interpolated to the time (centre linear, rotation by slerp, present only where annotated at both keyframes),
  or where the simulator's actors are (x, y, yaw), each kept at its logged height and tilt above the plane;
  colours from the unified ``category``;
- the calibration is the cache's camera rig; :meth:`B2DCameraRenderer.ground_pose` puts the simulator's flat
  ego pose on the plane (as the generator's ego stands on it), so the cameras pitch and roll as in the log.

Only clips the generator wrote are drawn: the converter records its ``hipad_synthetic.json`` marker as
``provenance.attributes["synthetic_generator"]``; any other clip is refused with one error line.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from hipad_data.clip import Clip
from hipad_data.errors import HipadInputError
from hipad_data.geometry import invert_rigid, quat_slerp, quat_to_matrix, yaw_from_quat
from hipad_data.sim.cameras import TickActors
from hipad_data.testing.bench2drive import GENERATOR
from hipad_data.testing.carla_world import attitude_on_plane
from hipad_data.testing.nuscenes.constants import IMAGE_SIZE
from hipad_data.testing.nuscenes.render import (
    _COLORS,
    CLASS_COLORS,
    GroundPlane,
    PoseAtS,
    RoadLayout,
    WorldBox,
    corner_pixels,
    draw_view,
)
from hipad_data.testing.nuscenes.sim_render import PolylinePath, reference_line

F64 = NDArray[np.float64]
U8 = NDArray[np.uint8]
#: What the generator writes into its marker file (``hipad_synthetic.json``) and the converter records.
GENERATOR_NAME = GENERATOR
#: Lateral offsets (m, left positive) of the HD map's lines across the ego lane's Center line (``_write_hd_map``):
#: the shoulder's Solid line, the Broken divider and the opposite lane's SolidSolid line.
SOLID_M, BROKEN_M, SOLIDSOLID_M = -1.75, 1.75, 5.75
WHITE, YELLOW = (240, 240, 240), (0, 200, 255)
#: The synthetic Bench2Drive road: a 3-m verge, the road from the Solid to the SolidSolid line, the three lines.
B2D_ROAD = RoadLayout(bands=(((SOLID_M - 3.0, SOLIDSOLID_M + 3.0), (150, 150, 150)), ((SOLID_M, SOLIDSOLID_M),
                                                                                      (70, 70, 70))),
                      lines=((SOLID_M, WHITE), (BROKEN_M, WHITE), (SOLIDSOLID_M, YELLOW)))
PLANE_TOL_M = 0.01


def category_color(category: str) -> tuple[int, int, int]:
    """BGR edge colour of a box of unified ``category``: its detection class's (``CLASS_COLORS``), else static."""
    c = CLASS_COLORS.get(category, _COLORS["static"])
    return (int(c[0]), int(c[1]), int(c[2]))


def box_corners(center: F64, size_lwh: F64, rotation: F64) -> F64:
    """(8, 3) world corners of a box: centre (3,), full length / width / height (3,) along its own x / y / z,
    world_from_box rotation (3, 3); the corner order of the nuScenes generator (top face first)."""
    length, width, height = (float(v) for v in size_lwh)
    local = np.stack([np.array([1, 1, -1, -1, 1, 1, -1, -1]) * length / 2,
                      np.array([1, -1, -1, 1, 1, -1, -1, 1]) * width / 2,
                      np.array([1, 1, 1, 1, -1, -1, -1, -1]) * height / 2], axis=1)
    return np.asarray(local @ np.asarray(rotation).T + np.asarray(center))


def cam_from_world(world_from_ego: F64, ego_from_camera: F64) -> F64:
    """(..., 4, 4) camera (x right, y down, z forward) <- world for ego poses (..., 4, 4) and extrinsics."""
    return np.asarray(invert_rigid(np.asarray(world_from_ego, float) @ np.asarray(ego_from_camera, float)))


def draw_camera(pose_at_s: PoseAtS, s_now: float, cam_world: F64, k: F64, boxes: list[WorldBox],
                ground: GroundPlane) -> U8:
    """One synthetic Bench2Drive camera image (H, W, 3) BGR: :func:`draw_view` with :data:`B2D_ROAD` on
    ``ground``. pose_at_s: the reference line (``render.PoseAtS``); cam_world (4, 4); k (3, 3)."""
    return draw_view(pose_at_s, s_now, cam_world, k, boxes, layout=B2D_ROAD, ground=ground)


def fit_ground(clip: Clip) -> GroundPlane:
    """The plane z = z0 + gx x + gy y fitted (least squares) to every ``lane_line`` point of the clip's map;
    :class:`HipadInputError` when there are none or one lies more than ``PLANE_TOL_M`` off it."""
    m = clip.map
    pts = [m.points(k) for k in range(len(m)) if m.kind[k] == "lane_line"]
    where = {"file": clip.clip_id, "field": "map.lane_line"}
    if not pts:
        raise HipadInputError("no lane lines to lay the ground on", **where)
    p = np.concatenate(pts)
    centre = p.mean(axis=0)
    a = np.c_[np.ones(len(p)), p[:, 0] - centre[0], p[:, 1] - centre[1]]
    coef, *_ = np.linalg.lstsq(a, p[:, 2] - centre[2], rcond=None)
    off = float(np.abs(a @ coef - (p[:, 2] - centre[2])).max())
    if off > PLANE_TOL_M:
        raise HipadInputError(f"the lane lines are not on one plane ({off:.3f} m off the best fit): not the "
                              f"synthetic generator's ground", **where)
    gx, gy = float(coef[1]), float(coef[2])
    return GroundPlane(float(centre[2] + coef[0] - gx * centre[0] - gy * centre[1]), (gx, gy))


def _check_renderable(clip: Clip) -> None:
    where = {"file": clip.clip_id}
    gen = str(clip.provenance.attributes.get("synthetic_generator", ""))
    if clip.provenance.source != "bench2drive" or gen != GENERATOR_NAME:
        raise HipadInputError(
            f"--cameras render draws only synthetic nuScenes and Bench2Drive clips (hipad-data synth nuscenes / "
            f"bench2drive); this {clip.provenance.source} clip is not one (synthetic_generator "
            f"{gen or 'absent'}): use --cameras log", **where, field="provenance")
    rig = clip.cameras
    if len(rig.name) == 0:
        raise HipadInputError("no camera rig to re-render", **where, field="cameras")
    bad = [str(n) for n, s in zip(rig.name, rig.image_size, strict=True) if tuple(int(v) for v in s) != IMAGE_SIZE]
    if bad:
        raise HipadInputError(f"image size is not the generator's {IMAGE_SIZE[0]} x {IMAGE_SIZE[1]}: {bad}", **where,
                              field="cameras.image_size")


def _centre_lines(clip: Clip) -> list[F64]:
    m = clip.map
    return [m.points(k)[:, :2] for k in range(len(m))
            if m.kind[k] == "lane_line" and m.subtype[k] == "Center" and len(m.points(k)) >= 2]


class B2DCameraRenderer:
    """The six cameras of one converted synthetic Bench2Drive clip, drawn from any ego pose (see the module
    docstring). ``names``, ``intrinsics`` (C, 3, 3), ``ego_from_camera`` (C, 4, 4), ``image_size`` (W, H): the
    cache's rig, in its order; ``ground``: the fitted :class:`GroundPlane`."""

    def __init__(self, clip: Clip) -> None:
        """clip: a converted synthetic Bench2Drive clip; raises :class:`HipadInputError` for any other."""
        _check_renderable(clip)
        rig = clip.cameras
        self.names = tuple(str(n) for n in rig.name)
        self.intrinsics = np.asarray(rig.intrinsics, float)
        self.ego_from_camera = np.asarray(rig.ego_from_camera, float)
        self.image_size = IMAGE_SIZE
        self.ground = fit_ground(clip)
        self.path = PolylinePath(reference_line(clip, _centre_lines(clip)))
        ag = clip.agents
        t0 = int(clip.ego.timestamp_ns[0])
        self.t_s = np.asarray((clip.keyframes.timestamp_ns - t0) * 1e-9, float)
        self.ids, col = np.unique(ag.track_id, return_inverse=True)
        k, n = clip.n_frames, len(self.ids)
        self.center = np.zeros((k, n, 3))
        self.quat = np.tile([1.0, 0.0, 0.0, 0.0], (k, n, 1))
        self.size = np.ones((n, 3))  # length, width, height
        self.present = np.zeros((k, n), bool)
        fi = ag.frame_index
        self.center[fi, col] = ag.center_m
        self.quat[fi, col] = ag.rotation_wxyz
        self.size[col] = ag.size_m
        self.present[fi, col] = True
        self.colors = [(0, 0, 0)] * n
        for c, cat in zip(col, ag.category, strict=True):
            self.colors[int(c)] = category_color(str(cat))
        self._row = {str(i): r for r, i in enumerate(self.ids)}
        # each track's height above standing on the plane and its tilt relative to that, at its first keyframe
        first = np.argmax(self.present, axis=0)
        c0, q0 = self.center[first, np.arange(n)], self.quat[first, np.arange(n)]
        self.dz = c0[:, 2] - self._standing_z(c0[:, :2], self.size[:, 2])
        yaw0 = yaw_from_quat(q0) if n else np.zeros(0)
        self.tilt = np.stack([attitude_on_plane(float(y), self.ground.gradient).T @ r
                              for y, r in zip(yaw0, quat_to_matrix(q0), strict=True)]) if n else np.zeros((0, 3, 3))

    def ground_pose(self, world_from_ego: F64) -> F64:
        """(4, 4) the ego standing on the ground plane at the position (x, y) and heading of ``world_from_ego``
        (4, 4): origin on the plane, up along its normal, forward along the heading climbing the slope (the
        generator's ego; a logged pose is returned unchanged to rounding)."""
        m = np.asarray(world_from_ego, float)
        out = np.eye(4)
        out[:3, :3] = attitude_on_plane(math.atan2(m[1, 0], m[0, 0]), self.ground.gradient)
        out[:2, 3] = m[:2, 3]
        out[2, 3] = float(self.ground.z(m[:2, 3]))
        return out

    def _standing_z(self, xy: F64, height: F64) -> F64:
        """(N,) centre height of boxes of ``height`` (N,) standing on the plane with centre xy (N, 2)."""
        up = self.ground.up()
        return np.asarray(self.ground.z(xy - (height / 2)[:, None] * up[:2]) + height / 2 * up[2])

    def boxes_at(self, t_s: float, actors: TickActors | None = None) -> tuple[F64, F64, NDArray[np.bool_]]:
        """((N, 3) centres, (N, 3, 3) world_from_box rotations, (N,) presence) at time ``t_s`` (s since the first
        ego pose): the log interpolated, then the simulator's ``actors`` (x, y, yaw) where given, each at its
        height above the plane and tilt relative to standing on it at its first annotation."""
        t = self.t_s
        k = int(np.clip(np.searchsorted(t, t_s, side="right") - 1, 0, len(t) - 1))
        w = 0.0 if (k == len(t) - 1 or t_s <= t[0]) else (t_s - t[k]) / (t[k + 1] - t[k])
        if w < 1e-9:
            centre, quat, pres = self.center[k].copy(), self.quat[k].copy(), self.present[k].copy()
        else:
            both = self.present[k] & self.present[k + 1]
            centre = np.where(both[:, None], self.center[k] + w * (self.center[k + 1] - self.center[k]),
                              self.center[k])
            quat = np.where(both[:, None], quat_slerp(self.quat[k], self.quat[k + 1], np.full(len(both), w)),
                            self.quat[k])
            pres = both
        rot = quat_to_matrix(quat)
        if actors is not None:
            rows = np.array([self._row.get(str(i), -1) for i in actors.ids], dtype=np.int64)
            ok = (rows >= 0) & np.asarray(actors.present, bool)
            r, b = rows[ok], np.asarray(actors.boxes, float)[ok]
            for j, row in enumerate(r):
                rot[row] = attitude_on_plane(float(b[j, 2]), self.ground.gradient) @ self.tilt[row]
            centre[r, 0:2] = b[:, 0:2]
            centre[r, 2] = self._standing_z(b[:, 0:2], self.size[r, 2]) + self.dz[r]
            gone = rows[(rows >= 0) & ~np.asarray(actors.present, bool)]
            pres[r] = True
            pres[gone] = False
        return centre, rot, pres

    def _world_boxes(self, t_s: float, actors: TickActors | None) -> list[WorldBox]:
        centre, rot, pres = self.boxes_at(t_s, actors)
        return [(box_corners(centre[i], self.size[i], rot[i]), self.colors[i]) for i in np.flatnonzero(pres)]

    def render(self, t_s: float, world_from_ego: F64, actors: TickActors | None = None) -> U8:
        """(C, H, W, 3) RGB uint8: each camera c drawn from ego pose ``world_from_ego[c]`` (C, 4, 4) with the
        boxes at ``t_s`` (seconds since the clip's first ego pose)."""
        import cv2

        boxes = self._world_boxes(t_s, actors)
        cw = cam_from_world(world_from_ego, self.ego_from_camera)
        w, h = self.image_size
        out = np.empty((len(self.names), h, w, 3), np.uint8)
        for c in range(len(self.names)):
            s_now = self.path.project(np.asarray(world_from_ego[c][:2, 3], float))
            bgr = draw_camera(self.path.pose_at_s, s_now, cw[c], self.intrinsics[c], boxes, self.ground)
            cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB, dst=out[c])
        return out

    def box_corner_pixels(self, t_s: float, world_from_ego: F64) -> list[list[F64]]:
        """Per camera, the (8, 2) pixels at which :meth:`render` draws the corners of each box wholly in front of
        the camera and inside the image (quarter-pixel precision)."""
        boxes = self._world_boxes(t_s, None)
        cw = cam_from_world(world_from_ego, self.ego_from_camera)
        return [corner_pixels([c @ m[:3, :3].T + m[:3, 3] for c, _ in boxes], self.intrinsics[i])
                for i, m in enumerate(cw)]


def renderer_for_clip(clip: Clip) -> B2DCameraRenderer:
    """The :data:`~hipad_data.sim.cameras.RendererFactory` of ``hipad-sim run --cameras render`` for synthetic
    Bench2Drive clips."""
    return B2DCameraRenderer(clip)
