"""Camera JPEGs for the synthetic nuScenes data: sky, ground, road, lane lines and boxes, drawn with OpenCV.

Geometry is projected with the real calibration the tables hold (ego pose at the image timestamp, camera
extrinsics and intrinsics), with near-plane clipping, so that a model trained on these images sees objects
exactly where their boxes are.
"""

from __future__ import annotations

import functools
import json
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from hipad_data.categories import NUSCENES_TO_UNIFIED
from hipad_data.geometry import invert_rigid, matrix_from_pose, quat_from_yaw
from hipad_data.testing.nuscenes.constants import CATEGORIES, IMAGE_SIZE
from hipad_data.testing.nuscenes.map_writer import LANE_W, ROAD
from hipad_data.testing.nuscenes.scenes import SceneSpec

NEAR_M = 0.5
F64 = NDArray[np.float64]
#: BGR edge colour of each coarse class (vehicle, cycle, ped, static): the boxes of categories that no benchmark
#: scores (``ignore`` in the unified taxonomy: animals, strollers, emergency vehicles, debris, ...).
_COLORS = {"vehicle": (40, 40, 150), "cycle": (30, 130, 160), "ped": (40, 110, 40), "static": (160, 90, 90)}
#: BGR edge colour of each unified detection class. Real classes differ in shape and texture (a bus is not a
#: large car); the synthetic cuboids of a coarse class differ only in size, so each class has its own colour, as
#: a class's appearance is its own in real images.
CLASS_COLORS: dict[str, tuple[int, int, int]] = {
    "car": (60, 60, 220), "truck": (0, 140, 255), "construction_vehicle": (40, 100, 150), "bus": (200, 60, 200),
    "trailer": (170, 40, 100), "barrier": (200, 140, 40), "traffic_cone": (190, 120, 255),
    "motorcycle": (40, 200, 240), "bicycle": (170, 200, 0), "pedestrian": (60, 200, 60)}


@dataclass(frozen=True)
class CameraShot:
    """One keyframe image to render."""

    path: Path
    timestamp_us: int
    sample_index: int
    ego_from_camera: F64  # (4, 4)
    intrinsic: F64  # (3, 3)


def _clip_polygon(p: F64) -> F64:
    """Sutherland-Hodgman against the plane z = NEAR_M (camera frame), for a convex polygon (n, 3)."""
    out = []
    n = len(p)
    for i in range(n):
        a, b = p[i], p[(i + 1) % n]
        ina, inb = a[2] >= NEAR_M, b[2] >= NEAR_M
        if ina:
            out.append(a)
        if ina != inb:
            t = (NEAR_M - a[2]) / (b[2] - a[2])
            out.append(a + t * (b - a))
    return np.array(out) if out else np.zeros((0, 3))


def _clip_segment(a: F64, b: F64) -> tuple[F64, F64] | None:
    if a[2] < NEAR_M and b[2] < NEAR_M:
        return None
    if a[2] < NEAR_M:
        a = a + (NEAR_M - a[2]) / (b[2] - a[2]) * (b - a)
    elif b[2] < NEAR_M:
        b = b + (NEAR_M - b[2]) / (a[2] - b[2]) * (a - b)
    return a, b


def _project(k: F64, p: F64) -> NDArray[np.int32]:
    uv = (p @ k.T)[:, :2] / p[:, 2:3]
    return np.clip(np.round(uv * 4), -(2**28), 2**28).astype(np.int32)  # 2 fractional bits for cv2 shift=2


#: Pose of the road's reference line (the ego path) at arc lengths s: ((n, 2) world xy, (n,) heading rad).
PoseAtS = Callable[[F64], tuple[F64, F64]]
#: One box to draw: (8, 3) world corners (``_box_corners`` order) and its BGR edge colour.
WorldBox = tuple[F64, tuple[int, int, int]]


_SKY, _GROUND = (235, 206, 135), (90, 120, 100)  # BGR


@functools.lru_cache(maxsize=8)
def _background(horizon: int) -> NDArray[np.uint8]:
    """(H, W, 3) BGR: sky above row ``horizon``, ground from it on (cached; callers copy it)."""
    w, h = IMAGE_SIZE
    img = np.empty((h, w, 3), np.uint8)
    img[:horizon] = _SKY
    img[horizon:] = _GROUND
    img.flags.writeable = False
    return img


def _off_image(uv: NDArray[np.int32], margin_px: int) -> NDArray[np.bool_]:
    """(...) whether the quarter-pixel points (..., n, 2) of each shape all lie beyond one edge of the image by
    more than ``margin_px`` (so drawing the shape, anti-aliased, touches no pixel)."""
    w, h = IMAGE_SIZE
    m = 4 * margin_px
    x, y = uv[..., 0], uv[..., 1]
    return np.asarray((x < -m).all(-1) | (x > 4 * w + m).all(-1) | (y < -m).all(-1) | (y > 4 * h + m).all(-1))


def _band(pose_at_s: PoseAtS, s0: float, s1: float, d0: float, d1: float, step: float = 2.0) -> list[F64]:
    s = np.arange(s0, s1 + step, step)
    xy, h = pose_at_s(s)
    n = np.stack([-np.sin(h), np.cos(h)], axis=-1)
    right, left = xy + d0 * n, xy + d1 * n
    quads = []
    for i in range(len(s) - 1):
        q = np.array([right[i], right[i + 1], left[i + 1], left[i]])
        quads.append(np.concatenate([q, np.zeros((4, 1))], axis=1))
    return quads


def _line(pose_at_s: PoseAtS, s0: float, s1: float, d: float, step: float = 2.0) -> F64:
    s = np.arange(s0, s1 + step, step)
    xy, h = pose_at_s(s)
    pts = xy + d * np.stack([-np.sin(h), np.cos(h)], axis=-1)
    return np.concatenate([pts, np.zeros((len(s), 1))], axis=1)


def _box_corners(center: F64, wlh: tuple[float, float, float], yaw: float) -> F64:
    w, length, h = wlh
    x = np.array([1, 1, -1, -1, 1, 1, -1, -1]) * length / 2
    y = np.array([1, -1, -1, 1, 1, -1, -1, 1]) * w / 2
    z = np.array([1, 1, 1, 1, -1, -1, -1, -1]) * h / 2
    c, s = np.cos(yaw), np.sin(yaw)
    return np.stack([center[0] + c * x - s * y, center[1] + s * x + c * y, center[2] + z], axis=1)


_FACES = ((4, 5, 6, 7), (0, 1, 5, 4), (1, 2, 6, 5), (2, 3, 7, 6), (3, 0, 4, 7), (0, 1, 2, 3))
_EDGES = ((0, 1), (1, 2), (2, 3), (3, 0), (4, 5), (5, 6), (6, 7), (7, 4), (0, 4), (1, 5), (2, 6), (3, 7))


def _cam_from_world(spec: SceneSpec, shot: CameraShot) -> F64:
    """Camera <- world at the image's own timestamp (the ego pose then, not at the keyframe)."""
    xy, yaw = spec.motion.pose(spec.t_s(np.array([shot.timestamp_us])))
    world_from_ego = matrix_from_pose(np.array([xy[0, 0], xy[0, 1], 0.0]), quat_from_yaw(yaw[0]))
    return invert_rigid(world_from_ego @ shot.ego_from_camera)


def _boxes_in_camera(spec: SceneSpec, shot: CameraShot, cam_from_world: F64) -> list[tuple[Any, F64]]:
    """(track, (8, 3) corners in the camera frame) of every box annotated at the shot's keyframe (the box where
    the keyframe's annotation puts it)."""
    t_s = spec.t_s(np.array([spec.sample_us[shot.sample_index]]))
    out = []
    for tr in spec.tracks:
        if shot.sample_index in tr.samples:
            corners = _box_corners(tr.position(t_s)[0], tr.size_wlh, tr.yaw_rad)
            out.append((tr, corners @ cam_from_world[:3, :3].T + cam_from_world[:3, 3]))
    return out


def box_corner_pixels(spec: SceneSpec, shot: CameraShot) -> list[F64]:
    """(8, 2) pixel positions (OpenCV convention, quarter-pixel precision) at which :func:`render_shot` draws the
    corners of each box that lies wholly in front of the camera and inside the image (no near-plane clipping)."""
    return corner_pixels([c for _, c in _boxes_in_camera(spec, shot, _cam_from_world(spec, shot))], shot.intrinsic)


def box_color(category: str) -> tuple[int, int, int]:
    """BGR edge colour of a box of nuScenes ``category`` (its faces are drawn at 0.7 of it)."""
    c = CLASS_COLORS.get(NUSCENES_TO_UNIFIED.get(category, ""), _COLORS[CATEGORIES[category][1]])
    return (int(c[0]), int(c[1]), int(c[2]))


def render_shot(spec: SceneSpec, shot: CameraShot) -> NDArray[np.uint8]:
    """One keyframe camera image (H, W, 3) BGR: sky, ground, road, lane lines and the annotated boxes."""
    t_s = spec.t_s(np.array([spec.sample_us[shot.sample_index]]))
    boxes = [(_box_corners(tr.position(t_s)[0], tr.size_wlh, tr.yaw_rad), box_color(tr.category))
             for tr in spec.tracks if shot.sample_index in tr.samples]
    s_now = float(spec.motion.arc_length(spec.t_s(np.array([shot.timestamp_us])))[0])
    return draw_view(spec.motion.pose_at_s, s_now, _cam_from_world(spec, shot), shot.intrinsic, boxes)


@dataclass(frozen=True)
class RoadLayout:
    """The road :func:`draw_view` lays out across its reference line: ``bands`` ((d0, d1) lateral offsets in
    metres, left positive, BGR colour) filled in order, then ``lines`` (offset m, BGR colour) 3 px wide."""

    bands: tuple[tuple[tuple[float, float], tuple[int, int, int]], ...]
    lines: tuple[tuple[float, tuple[int, int, int]], ...]


#: The synthetic nuScenes road (``map_writer``): verge, road, and its four lane lines (the road divider yellow).
NUSCENES_ROAD = RoadLayout(
    bands=(((ROAD[0] - 3.0, ROAD[1] + 3.0), (150, 150, 150)), (ROAD, (70, 70, 70))),
    lines=((ROAD[0], (240, 240, 240)), (LANE_W / 2, (240, 240, 240)), (1.5 * LANE_W, (0, 200, 255)),
           (ROAD[1], (240, 240, 240))))


@dataclass(frozen=True)
class GroundPlane:
    """The ground z = ``z0`` + gx x + gy y (world, metres; ``gradient`` = (gx, gy) rise per metre)."""

    z0: float
    gradient: tuple[float, float]

    def z(self, xy: F64) -> F64:
        """(...,) ground height at world points ``xy`` (..., 2), metres."""
        xy = np.asarray(xy, np.float64)
        return np.asarray(self.z0 + xy[..., 0] * self.gradient[0] + xy[..., 1] * self.gradient[1])

    def up(self) -> F64:
        """(3,) the plane's unit upward normal (world)."""
        gx, gy = self.gradient
        return np.asarray(np.array([-gx, -gy, 1.0]) / float(np.sqrt(gx * gx + gy * gy + 1.0)))



def _sky_over_plane(k: F64, cam_from_world: F64, up_world: F64) -> NDArray[np.uint8]:
    """(H, W, 3) BGR: ground, and sky where a pixel's ray points above the ground plane (normal ``up_world``,
    (3,)): beyond the plane's vanishing line l = K^-T R n (pixel p is sky where l . [u, v, 1] > 0), so the horizon
    tilts and moves with the camera's pitch and roll."""
    import cv2

    w, h = IMAGE_SIZE
    img = _background(0).copy()  # all ground
    line = np.linalg.inv(k).T @ (cam_from_world[:3, :3] @ up_world)
    rect = np.array([[-0.5, -0.5], [w - 0.5, -0.5], [w - 0.5, h - 0.5], [-0.5, h - 0.5]])
    f = rect @ line[:2] + line[2]
    poly = []
    for i in range(4):  # Sutherland-Hodgman of the image rectangle against l . p >= 0
        a, b, fa, fb = rect[i], rect[(i + 1) % 4], f[i], f[(i + 1) % 4]
        if fa >= 0:
            poly.append(a)
        if (fa >= 0) != (fb >= 0):
            poly.append(a + fa / (fa - fb) * (b - a))
    if len(poly) >= 3:
        cv2.fillConvexPoly(img, np.round(np.array(poly) * 4).astype(np.int32), _SKY, cv2.LINE_AA, shift=2)
    return img


def draw_view(pose_at_s: PoseAtS, s_now: float, cam_from_world: F64, k: F64,
              boxes: list[WorldBox], *, layout: RoadLayout = NUSCENES_ROAD,
              ground: GroundPlane | None = None) -> NDArray[np.uint8]:
    """The synthetic scene seen by one camera, (H, W, 3) BGR uint8 at ``IMAGE_SIZE``: sky and ground, the bands
    and lane lines of ``layout`` (offsets from the reference line ``pose_at_s``, drawn from ``s_now - 60`` to
    ``s_now + 120`` m in 2-m steps) and ``boxes`` far to near. cam_from_world (4, 4): camera (x right, y down,
    z forward) <- world; k (3, 3). ``ground`` None: the road at z = 0 and the sky above the row of the principal
    point (the synthetic nuScenes images); a :class:`GroundPlane`: the road on the plane and the sky above its
    vanishing line (the synthetic Bench2Drive images, whose ground slopes)."""
    import cv2

    if ground is None:
        img = _background(round(float(k[1, 2]))).copy()
    else:
        img = _sky_over_plane(k, cam_from_world, ground.up())

    def to_cam(p: F64) -> F64:
        if ground is not None:
            p = np.concatenate([p[..., :2], ground.z(p[..., :2])[..., None]], axis=-1)
        return np.asarray(p @ cam_from_world[:3, :3].T + cam_from_world[:3, 3])

    def to_cam_box(p: F64) -> F64:
        return np.asarray(p @ cam_from_world[:3, :3].T + cam_from_world[:3, 3])

    s0, s1 = s_now - 60.0, s_now + 120.0
    for (d0, d1), color in layout.bands:
        quads = _band(pose_at_s, s0, s1, d0, d1)
        if not quads:
            continue
        cam = to_cam(np.concatenate(quads)).reshape(-1, 4, 3)
        front = cam[:, :, 2] >= NEAR_M
        whole = np.asarray(front.all(axis=1))
        uv_all = _project(k, cam.reshape(-1, 3)).reshape(-1, 4, 2)
        skip = np.asarray(np.where(whole, _off_image(uv_all, 8), ~front.any(axis=1)))  # off the image / behind
        for q in np.flatnonzero(~skip):
            if whole[q]:
                uv = uv_all[q]
            else:
                poly = _clip_polygon(cam[q])
                if len(poly) < 3:
                    continue
                uv = _project(k, poly)
            cv2.fillConvexPoly(img, uv, color, cv2.LINE_AA, shift=2)
    for d, color in layout.lines:
        pts = to_cam(_line(pose_at_s, s0, s1, d))
        front = pts[:, 2] >= NEAR_M
        uv_pts = _project(k, pts)
        both = front[:-1] & front[1:]
        pairs = np.stack([uv_pts[:-1], uv_pts[1:]], axis=1)
        keep = ~np.where(both, _off_image(pairs, 12), ~(front[:-1] | front[1:]))
        for n in np.flatnonzero(keep):
            if both[n]:
                uv = pairs[n]
            else:
                seg = _clip_segment(pts[n], pts[n + 1])
                if seg is None:
                    continue
                uv = _project(k, np.stack(seg))
            cv2.line(img, tuple(uv[0]), tuple(uv[1]), color, 3, cv2.LINE_AA, shift=2)
    cam_boxes = [(corners, to_cam_box(corners), color) for corners, color in boxes]
    drawn = [(float(np.mean(cc[:, 2])), cc, color) for _, cc, color in cam_boxes]
    for _, corners, color in sorted(drawn, key=lambda b: -b[0]):  # far to near
        if (corners[:, 2] < NEAR_M).all():
            continue
        face_color = tuple(int(c * 0.7) for c in color)
        if (corners[:, 2] >= NEAR_M).all():  # wholly in front: no clipping, project the corners once
            uv8 = _project(k, corners)
            if _off_image(uv8, 8):
                continue
            for face in _FACES:
                cv2.fillConvexPoly(img, uv8[list(face)], face_color, cv2.LINE_AA, shift=2)
            for a, b in _EDGES:
                cv2.line(img, tuple(uv8[a]), tuple(uv8[b]), color, 2, cv2.LINE_AA, shift=2)
            continue
        for face in _FACES:
            poly = _clip_polygon(corners[list(face)])
            if len(poly) >= 3:
                cv2.fillConvexPoly(img, _project(k, poly), face_color, cv2.LINE_AA, shift=2)
        for i, j in _EDGES:
            seg = _clip_segment(corners[i], corners[j])
            if seg is not None:
                uv = _project(k, np.stack(seg))
                cv2.line(img, tuple(uv[0]), tuple(uv[1]), color, 2, cv2.LINE_AA, shift=2)
    return img


def corner_pixels(cam_corners: list[F64], k: F64) -> list[F64]:
    """(8, 2) pixel positions (quarter-pixel precision) at which :func:`draw_view` draws the corners of each box
    (given as (8, 3) camera-frame corners) that lies wholly in front of the camera and inside the image."""
    w, h = IMAGE_SIZE
    out = []
    for corners in cam_corners:
        if (corners[:, 2] >= NEAR_M).all():
            uv = _project(k, corners) / 4.0
            if ((uv >= 0) & (uv <= [w - 1, h - 1])).all():
                out.append(uv)
    return out


#: Beside the images: image path -> the (8, 2) corner pixels of every box drawn whole (``box_corner_pixels``).
RENDER_TRUTH_FILE = "synth_render_truth.json"


def render_images(root: Path, specs: list[SceneSpec], shots: dict[int, list[CameraShot]]) -> int:
    """Write every keyframe camera image and ``RENDER_TRUTH_FILE``; return how many images."""
    try:
        import cv2
    except ImportError as e:  # pragma: no cover - depends on the environment
        raise RuntimeError("--with-images needs OpenCV: pip install 'hipad-data[images]'") from e
    n = 0
    truth: dict[str, list[list[list[float]]]] = {}
    for spec in specs:
        for shot in shots.get(spec.index, []):
            img = render_shot(spec, shot)
            path = root / shot.path
            path.parent.mkdir(parents=True, exist_ok=True)
            ok, buf = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, 88])
            if not ok:  # pragma: no cover
                raise RuntimeError(f"JPEG encoding failed for {path}")
            path.write_bytes(buf.tobytes())
            truth[str(shot.path)] = [c.tolist() for c in box_corner_pixels(spec, shot)]
            n += 1
    (root / RENDER_TRUTH_FILE).write_text(json.dumps(truth))
    return n
