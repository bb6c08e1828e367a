"""The synthetic nuScenes cameras re-drawn from any ego pose, from what the clip cache holds: the renderer of
``hipad-sim run --cameras render`` (a :class:`~hipad_data.sim.cameras.CameraRenderer`).

It draws with the generator's own :func:`~hipad_data.testing.nuscenes.render.draw_view`, fed from the cache
instead of the generator's scene specification:

- the road's reference line (the generator lays the road out as offsets from the ego path) is the ego lane's
  ``lane_centerline`` elements (the converter's discretised arcline paths, on the path itself), chained end to
  start and extended straight past both ends (every synthetic path starts and ends straight);
- the boxes are the cache's annotations, interpolated to the time (centre linear, yaw along the shortest arc,
  present only where annotated at both keyframes: the simulator's log-replay rule), or where the simulator's
  actors put them (log or IDM); colours come from ``source_category``;
- the calibration is the cache's camera rig.

So a clip the generator did not make (a real nuScenes or Bench2Drive clip) is refused with one error line.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from hipad_data.clip import Clip
from hipad_data.errors import HipadInputError
from hipad_data.geometry import invert_rigid, wrap_angle, yaw_from_quat
from hipad_data.sim.cameras import TickActors
from hipad_data.testing.nuscenes.constants import CATEGORIES, IMAGE_SIZE
from hipad_data.testing.nuscenes.render import WorldBox, _box_corners, box_color, corner_pixels, draw_view

F64 = NDArray[np.float64]
U8 = NDArray[np.uint8]
#: The generator's scene descriptions start so (``generator.py``: "synthetic <kind>, <location>").
SYNTHETIC_MARK = "synthetic "
_JOIN_M = 0.05


def _check_renderable(clip: Clip) -> None:
    where = {"file": clip.clip_id}
    desc = str(clip.provenance.attributes.get("description", ""))
    if clip.provenance.source != "nuscenes" or not desc.startswith(SYNTHETIC_MARK):
        raise HipadInputError(
            f"--cameras render draws only synthetic nuScenes and Bench2Drive clips (hipad-data synth nuscenes / "
            f"bench2drive); this is a "
            f"{clip.provenance.source} clip ({desc or 'no scene description'}): use --cameras log",
            **where, field="provenance")
    rig = clip.cameras
    if len(rig.name) == 0:
        raise HipadInputError("no camera rig to re-render", **where, field="cameras")
    bad = [str(n) for n, s in zip(rig.name, rig.image_size, strict=True) if tuple(int(v) for v in s) != IMAGE_SIZE]
    if bad:
        raise HipadInputError(f"image size is not the generator's {IMAGE_SIZE[0]} x {IMAGE_SIZE[1]}: {bad}", **where,
                              field="cameras.image_size")
    unknown = sorted({str(c) for c in clip.agents.source_category} - set(CATEGORIES))
    if unknown:
        raise HipadInputError(f"categories the synthetic renderer does not draw: {unknown}", **where,
                              field="agents.source_category")


def _nearest(line: F64, p: F64) -> tuple[float, float, F64]:
    """(distance m, arc length along ``line`` (P, 2), unit direction (2,)) of the point of ``line`` nearest p."""
    a, b = line[:-1], line[1:]
    d = b - a
    n2 = np.maximum((d * d).sum(1), 1e-18)
    u = np.clip(((p - a) * d).sum(1) / n2, 0.0, 1.0)
    q = a + u[:, None] * d
    dist = np.hypot(*(q - p).T)
    i = int(np.argmin(dist))
    seg = np.sqrt(n2)
    s = float(np.concatenate([[0.0], np.cumsum(seg)])[i] + u[i] * seg[i])
    return float(dist[i]), s, d[i] / seg[i]


def reference_line(clip: Clip, lines: list[F64] | None = None) -> F64:
    """(P, 2) the road's reference line in the world: the centre line under the first logged ego pose (within
    0.5 m, heading within 25 deg), chained forward and backward through the centre lines that start (end) within
    5 cm of its end (start) in the same direction. ``lines``: the candidate centre lines ((P_i, 2) world xy;
    None: the clip's ``lane_centerline`` elements)."""
    m = clip.map
    if lines is None:
        lines = [m.points(k)[:, :2] for k in range(len(m))
                 if m.kind[k] == "lane_centerline" and len(m.points(k)) >= 2]
    p0 = clip.ego.translation_m[0, :2]
    h0 = float(yaw_from_quat(clip.ego.rotation_wxyz[:1])[0])
    heading = np.array([np.cos(h0), np.sin(h0)])
    best, best_d = -1, 0.5
    for i, ln in enumerate(lines):
        dist, _, u = _nearest(ln, p0)
        if dist < best_d and float(u @ heading) > np.cos(np.radians(25.0)):
            best, best_d = i, dist
    if best < 0:
        raise HipadInputError("no lane centre line under the first logged ego pose (the synthetic road is laid "
                              "out along it)", file=clip.clip_id, field="map.lane_centerline")
    chain = [lines[best]]
    used = {best}
    for forward in (True, False):
        while True:
            end = chain[-1] if forward else chain[0]
            tip, tip_dir = (end[-1], end[-1] - end[-2]) if forward else (end[0], end[1] - end[0])
            tip_dir = tip_dir / max(float(np.hypot(*tip_dir)), 1e-12)
            nxt = -1
            for i, ln in enumerate(lines):
                if i in used:
                    continue
                joint, d = (ln[0], ln[1] - ln[0]) if forward else (ln[-1], ln[-1] - ln[-2])
                if np.hypot(*(joint - tip)) < _JOIN_M and float(d @ tip_dir) > 0.99 * float(np.hypot(*d)):
                    nxt = i
                    break
            if nxt < 0:
                break
            used.add(nxt)
            if forward:
                chain.append(lines[nxt][1:])
            else:
                chain.insert(0, lines[nxt][:-1])
    return np.concatenate(chain)


class PolylinePath:
    """Arc-length parametrisation of a polyline (P, 2) sampled on a path of piecewise-constant curvature (the
    converter discretises arcline paths so): each vertex gets the mean heading of its two chords (the exact tangent
    for equal chords on a circle) and consecutive vertices are joined by the circular arc those headings define
    (exact on arcs and straights); straight past both ends."""

    def __init__(self, xy: F64) -> None:
        """xy: (P >= 2, 2) world points, metres."""
        keep = np.concatenate([[True], np.hypot(*np.diff(xy, axis=0).T) > 1e-6])
        self.xy = np.asarray(xy[keep], float)
        d = np.diff(self.xy, axis=0)
        chord = np.hypot(*d.T)
        h = np.unwrap(np.arctan2(d[:, 1], d[:, 0]))
        self.h = np.concatenate([[h[0]], (h[:-1] + h[1:]) / 2, [h[-1]]])
        self.dh = np.diff(self.h)
        half = self.dh / 2
        ratio = np.where(np.abs(half) > 1e-9, half / np.where(np.abs(half) > 1e-9, np.sin(half), 1.0), 1.0)
        self.length = chord * ratio
        self.s = np.concatenate([[0.0], np.cumsum(self.length)])

    def pose_at_s(self, s: F64) -> tuple[F64, F64]:
        """((n, 2) xy, (n,) heading rad) at arc lengths s (n,) from the first point (extrapolated straight)."""
        s = np.asarray(s, float)
        i = np.clip(np.searchsorted(self.s, s, side="right") - 1, 0, len(self.length) - 1)
        sig = np.clip(s - self.s[i], 0.0, self.length[i])
        h0, dh, ln = self.h[i], self.dh[i], self.length[i]
        h = h0 + dh * sig / ln
        curved = np.abs(dh) > 1e-9
        r = np.where(curved, ln / np.where(curved, dh, 1.0), 0.0)
        dx = np.where(curved, r * (np.sin(h) - np.sin(h0)), sig * np.cos(h0))
        dy = np.where(curved, -r * (np.cos(h) - np.cos(h0)), sig * np.sin(h0))
        xy = self.xy[i] + np.stack([dx, dy], -1)
        for m, end, hh, s_end in ((s < 0, 0, self.h[0], 0.0), (s > self.s[-1], -1, self.h[-1], self.s[-1])):
            if m.any():
                ds = s[m] - s_end
                xy[m] = self.xy[end] + ds[:, None] * np.array([np.cos(hh), np.sin(hh)])
                h[m] = hh
        return xy, h

    def project(self, p: F64) -> float:
        """Arc length of the point of the path nearest p (2,) (the nearest chord's point, mapped onto its arc)."""
        _, sc, _ = _nearest(self.xy, p)
        chord_s = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(self.xy, axis=0).T))])
        i = int(np.clip(np.searchsorted(chord_s, sc, side="right") - 1, 0, len(self.length) - 1))
        u = (sc - chord_s[i]) / max(chord_s[i + 1] - chord_s[i], 1e-12)
        return float(self.s[i] + u * self.length[i])


class SyntheticCameraRenderer:
    """The six synthetic cameras of one converted synthetic nuScenes clip, drawn from any ego pose (see the
    module docstring). ``names``, ``intrinsics`` (C, 3, 3), ``ego_from_camera`` (C, 4, 4), ``image_size`` (W, H):
    the cache's rig, in its order."""

    def __init__(self, clip: Clip) -> None:
        """clip: a converted synthetic nuScenes clip; raises :class:`HipadInputError` for any other."""
        _check_renderable(clip)
        rig = clip.cameras
        self.names = tuple(str(n) for n in rig.name)
        self.intrinsics = np.asarray(rig.intrinsics, float)
        self.ego_from_camera = np.asarray(rig.ego_from_camera, float)
        self.image_size = IMAGE_SIZE
        self.path = PolylinePath(reference_line(clip))
        ag = clip.agents
        t0 = int(clip.ego.timestamp_ns[0])
        self.t_s = np.asarray((clip.keyframes.timestamp_ns - t0) * 1e-9, float)
        self.ids, col = np.unique(ag.track_id, return_inverse=True)
        k, n = clip.n_frames, len(self.ids)
        self.boxes = np.zeros((k, n, 7))  # x, y, z, yaw, length, width, height
        self.present = np.zeros((k, n), bool)
        fi = ag.frame_index
        self.boxes[fi, col, 0:3] = ag.center_m
        self.boxes[fi, col, 3] = ag.yaw_rad
        self.boxes[fi, col, 4:7] = ag.size_m
        self.present[fi, col] = True
        self.colors = [(0, 0, 0)] * n
        for c, cat in zip(col, ag.source_category, strict=True):
            self.colors[int(c)] = box_color(str(cat))
        self._row = {str(i): r for r, i in enumerate(self.ids)}

    def boxes_at(self, t_s: float, actors: TickActors | None = None) -> tuple[F64, NDArray[np.bool_]]:
        """(N, 7) boxes x, y, z, yaw, length, width, height (world) and presence (N,) at time t_s (s since the
        first ego pose): the log interpolated, then the simulator's ``actors`` where they are given."""
        t = self.t_s
        k = int(np.clip(np.searchsorted(t, t_s, side="right") - 1, 0, len(t) - 1))
        if k == len(t) - 1 or t_s <= t[0]:
            out, pres = self.boxes[k].copy(), self.present[k].copy()
        else:
            w = (t_s - t[k]) / (t[k + 1] - t[k])
            a, b = self.boxes[k], self.boxes[k + 1]
            if w < 1e-9:
                out, pres = a.copy(), self.present[k].copy()
            else:
                both = self.present[k] & self.present[k + 1]
                mid = a + w * (b - a)
                mid[:, 3] = a[:, 3] + w * wrap_angle(b[:, 3] - a[:, 3])
                out, pres = np.where(both[:, None], mid, a), both
        if actors is not None:
            rows = np.array([self._row.get(str(i), -1) for i in actors.ids], dtype=np.int64)
            ok = rows >= 0
            out[rows[ok], 0:2] = actors.boxes[ok, 0:2]
            out[rows[ok], 3] = actors.boxes[ok, 2]
            pres[rows[ok]] = actors.present[ok]
        return out, pres

    def _world_boxes(self, t_s: float, actors: TickActors | None) -> list[WorldBox]:
        b, pres = self.boxes_at(t_s, actors)
        return [(_box_corners(b[i, 0:3], (b[i, 5], b[i, 4], b[i, 6]), float(b[i, 3])), self.colors[i])
                for i in np.flatnonzero(pres)]

    def _cam_from_world(self, world_from_ego: F64) -> F64:
        return np.asarray(invert_rigid(np.asarray(world_from_ego, float) @ self.ego_from_camera))

    def render(self, t_s: float, world_from_ego: F64, actors: TickActors | None = None) -> U8:
        """(C, H, W, 3) RGB uint8: each camera c drawn from ego pose ``world_from_ego[c]`` (C, 4, 4) with the
        boxes at ``t_s`` (seconds since the clip's first ego pose)."""
        import cv2

        boxes = self._world_boxes(t_s, actors)
        cam_from_world = self._cam_from_world(world_from_ego)
        w, h = self.image_size
        out = np.empty((len(self.names), h, w, 3), np.uint8)
        for c in range(len(self.names)):
            s_now = self.path.project(np.asarray(world_from_ego[c][:2, 3], float))
            bgr = draw_view(self.path.pose_at_s, s_now, cam_from_world[c], self.intrinsics[c], boxes)
            cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB, dst=out[c])
        return out

    def box_corner_pixels(self, t_s: float, world_from_ego: F64) -> list[list[F64]]:
        """Per camera, the (8, 2) pixels at which :meth:`render` draws the corners of each box wholly in front
        of the camera and inside the image (quarter-pixel precision; ``render.box_corner_pixels`` of the
        generator)."""
        boxes = self._world_boxes(t_s, None)
        cam_from_world = self._cam_from_world(world_from_ego)
        out = []
        for c in range(len(self.names)):
            m = cam_from_world[c]
            out.append(corner_pixels([corners @ m[:3, :3].T + m[:3, 3] for corners, _ in boxes], self.intrinsics[c]))
        return out


def renderer_for_clip(clip: Clip) -> SyntheticCameraRenderer:
    """The :data:`~hipad_data.sim.cameras.RendererFactory` of ``hipad-sim run --cameras render``."""
    return SyntheticCameraRenderer(clip)
