"""``hipad-data export-3d``: one keyframe of a clip as a glTF 2.0 scene (GLB), built with trimesh (``[3d]`` extra).

Everything is in the keyframe's ego frame (x forward, y left, z up, metres) below one root node
(:data:`~hipad_data.export.gltf_style.ROOT_NODE`); node names and colours are in
:mod:`hipad_data.export.gltf_style` and the README.

Precision. glTF stores vertex positions as float32 (the specification allows no other type for ``POSITION``), but
node matrices are JSON numbers, written with all 17 digits of a double. So every box is a unit cube (vertices
+-0.5, exact in float32) under a node whose matrix is ``ego_from_box @ diag(length, width, height, 1)``: centre,
extents and yaw come back exactly. Waypoints are the same: one unit-free sphere per waypoint, placed by its node's
translation. Map lines, the ego's past path and the frustums are vertices (float32: about 4e-6 m at 60 m).
Each node also carries its values as ``extras`` (box centre, size, yaw, token; a layer's element ids).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import shapely
from numpy.typing import ArrayLike, NDArray

from hipad_data._atomic import atomic_write_bytes
from hipad_data._optional import require
from hipad_data.clip import Clip
from hipad_data.errors import HipadInputError
from hipad_data.export import gltf_style as st
from hipad_data.geometry import invert_rigid, matrix_from_pose, transform_points, wrap_angle
from hipad_data.version import __version__

F64 = NDArray[np.float64]
#: The z-up -> y-up rotation (glTF viewers' convention: +y up, -z forward): x stays, z becomes y, y becomes -z.
Y_UP_FROM_Z_UP: F64 = np.array([[1.0, 0, 0, 0], [0, 0, 1.0, 0], [0, -1.0, 0, 0], [0, 0, 0, 1.0]])


def trimesh_module(purpose: str = "export-3d (glTF scenes)", *, field: str = "") -> Any:
    """trimesh, from the ``[3d]`` extra, or a one-line :class:`~hipad_data.errors.MissingDependencyError`."""
    return require("trimesh", "3d", purpose, field=field)


@dataclass(frozen=True)
class SceneOptions:
    """What to draw besides boxes, map and plans.

    cameras: camera frustums from the clip's calibration. past_s: seconds of ego past (>= 0).
    y_up: the root node rotates the ego frame into glTF's y-up convention (children stay in the ego frame).
    frustum_depth_m, waypoint_radius_m: sizes in metres.
    """

    cameras: bool = False
    past_s: float = st.PAST_S
    y_up: bool = False
    frustum_depth_m: float = st.FRUSTUM_DEPTH_M
    waypoint_radius_m: float = st.WAYPOINT_RADIUS_M


def middle_frame(clip: Clip) -> int:
    """The default keyframe: ``n_frames // 2``."""
    return clip.n_frames // 2


def check_frame(clip: Clip, frame: int) -> None:
    """Raise a one-line :class:`HipadInputError` (field ``--frame``) unless ``0 <= frame < n_frames``."""
    if not 0 <= frame < clip.n_frames:
        raise HipadInputError(f"keyframe {frame} does not exist (the clip has {clip.n_frames}: 0..{clip.n_frames - 1})",
                              record=clip.clip_id, field="--frame")


def ego_from_world(clip: Clip, frame: int) -> F64:
    """(4, 4) ``ego_from_world`` at keyframe ``frame`` (the inverse of its ``world_from_ego`` pose)."""
    k = clip.keyframes
    return invert_rigid(matrix_from_pose(k.ego_translation_m[frame], k.ego_rotation_wxyz[frame]))


def _material(tm: Any, name: str, rgba: st.RGBA) -> Any:
    blend = rgba[3] < 255
    return tm.visual.material.PBRMaterial(name=name, baseColorFactor=rgba, metallicFactor=0.0, roughnessFactor=1.0,
                                          doubleSided=True, alphaMode="BLEND" if blend else "OPAQUE")


def _coloured(tm: Any, mesh: Any, name: str, rgba: st.RGBA) -> Any:
    mesh.visual = tm.visual.TextureVisuals(material=_material(tm, name, rgba))
    return mesh


def _lines(tm: Any, polylines: list[F64], rgba: st.RGBA) -> Any:
    """One Path3D of several polylines (each (n_i, 3), n_i >= 2), all of one colour."""
    from trimesh.path.entities import Line

    offsets = np.cumsum([0, *(len(p) for p in polylines)])
    entities = [Line(points=np.arange(offsets[i], offsets[i + 1]))  # type: ignore[no-untyped-call]
                for i in range(len(polylines))]
    path = tm.path.Path3D(entities=entities, vertices=np.concatenate(polylines), process=False,
                          colors=np.tile(np.asarray(rgba, np.uint8), (len(entities), 1)))
    return path


def _flat_polygons(tm: Any, outlines: list[F64]) -> Any | None:
    """Triangulated flat polygons (constrained Delaunay, shapely/GEOS, vectorised over the polygons), each at the
    mean height of its outline. Self-intersecting outlines are made valid first (a bow-tie becomes its two
    triangles); outlines without area are left out."""
    coords = np.concatenate(outlines)
    owner = np.repeat(np.arange(len(outlines)), [len(r) for r in outlines])
    polys = shapely.make_valid(shapely.polygons(shapely.linearrings(coords[:, :2], indices=owner)))
    parts, part_owner = shapely.get_parts(polys, return_index=True)
    is_area = shapely.get_type_id(parts) == 3  # Polygon: make_valid may also return lines or points
    tris, tri_part = shapely.get_parts(shapely.constrained_delaunay_triangles(parts[is_area]), return_index=True)
    if not len(tris):
        return None
    xy = shapely.get_coordinates(shapely.get_exterior_ring(tris)).reshape(-1, 4, 2)[:, :3]  # closed rings
    heights = np.array([r[:, 2].mean() for r in outlines])[part_owner[is_area][tri_part]]
    verts = np.concatenate([xy, np.broadcast_to(heights[:, None, None], (len(xy), 3, 1))], axis=2).reshape(-1, 3)
    return tm.Trimesh(vertices=verts, faces=np.arange(len(verts)).reshape(-1, 3), process=False)


def _frustum(intrinsics: F64, size: NDArray[np.int32], depth_m: float) -> F64:
    """(16, 3) points, camera frame (x right, y down, z forward): 8 segments, apex -> 4 corners and the 4 edges of
    the image rectangle at ``depth_m``. A size of 0 (unknown) falls back to twice the principal point."""
    w = float(size[0]) or 2 * float(intrinsics[0, 2])
    h = float(size[1]) or 2 * float(intrinsics[1, 2])
    uv1 = np.array([[0, 0, 1], [w, 0, 1], [w, h, 1], [0, h, 1]], np.float64)
    corners = (np.linalg.solve(intrinsics, uv1.T).T) * depth_m
    apex = np.zeros(3)
    segs = [(apex, c) for c in corners] + [(corners[i], corners[(i + 1) % 4]) for i in range(4)]
    return np.array([p for s in segs for p in s])


class _Builder:
    """Adds nodes to one trimesh Scene; geometry shared by name (one cube per colour, one sphere per plan)."""

    def __init__(self, tm: Any, root_matrix: F64) -> None:
        self.tm = tm
        self.scene = tm.Scene()
        self.scene.graph.update(frame_to=st.ROOT_NODE, frame_from=self.scene.graph.base_frame, matrix=root_matrix)
        for group in (st.BOXES_NODE, st.MAP_NODE, st.PLAN_NODE, st.CAMERAS_NODE):
            self.scene.graph.update(frame_to=group, frame_from=st.ROOT_NODE, matrix=np.eye(4))

        self.rgba: dict[str, st.RGBA] = {}

    def has(self, name: str) -> bool:
        return name in self.scene.geometry

    def geometry(self, name: str, rgba: st.RGBA, geometry: Any) -> str:
        self.scene.geometry[name] = geometry
        self.rgba[name] = rgba
        return name

    def cube(self, name: str, rgba: st.RGBA) -> str:
        """The shared unit cube (vertices +-0.5) of one colour."""
        if not self.has(name):
            self.geometry(name, rgba, _coloured(self.tm, self.tm.creation.box(extents=(1, 1, 1)), name, rgba))
        return name

    def node(self, name: str, parent: str, geometry: str, matrix: F64, metadata: dict[str, Any]) -> None:
        """A node with ``geometry``; its extras get ``metadata`` and the geometry's ``rgba`` (0-255), which the
        line primitives cannot carry as a material (trimesh writes their colour as COLOR_0 only)."""
        if name in self.scene.graph.transforms.node_data:
            raise HipadInputError("two scene nodes would have the same name", record=name)
        self.scene.graph.update(frame_to=name, frame_from=parent, matrix=matrix, geometry=geometry,
                                metadata={**metadata, "rgba": list(self.rgba[geometry])})


def _add_boxes(b: _Builder, clip: Clip, frame: int, e_from_w: F64) -> None:
    a, sl = clip.agents, clip.agents_at(frame)
    states = a.extra.get("state")
    mats = e_from_w @ matrix_from_pose(a.center_m[sl], a.rotation_wxyz[sl])  # (m, 4, 4) ego_from_box
    yaw = wrap_angle(np.arctan2(mats[:, 1, 0], mats[:, 0, 0]))
    for j, r in enumerate(range(sl.start, sl.stop)):
        cat = str(a.category[r])
        state = str(states[r]) if states is not None and cat == "traffic_light" else ""
        key = f"box/{cat}/{state}" if state in st.LIGHT_STATE_RGBA else f"box/{cat}"
        rgba = st.LIGHT_STATE_RGBA.get(state, st.CATEGORY_RGBA[cat])
        geom = b.cube(key, rgba)
        meta: dict[str, Any] = {"track_id": str(a.track_id[r]), "token": str(a.token[r]), "category": cat,
                                "source_category": str(a.source_category[r]),
                                "center_m": mats[j, :3, 3].tolist(), "size_m": a.size_m[r].tolist(),
                                "yaw_rad": float(yaw[j])}
        if state:
            meta["state"] = state
        b.node(st.box_node(cat, str(a.track_id[r])), st.BOXES_NODE, geom, mats[j] @ np.diag([*a.size_m[r], 1.0]),
               meta)


def _add_ego(b: _Builder) -> None:
    size = np.array(st.EGO_SIZE_M)
    geom = b.cube("box/ego", st.EGO_RGBA)
    m = np.diag([*size, 1.0])
    m[:3, 3] = (st.EGO_FORWARD_SHIFT_M, 0.0, size[2] / 2)
    b.node(st.EGO_NODE, st.ROOT_NODE, geom, m, {"size_m": size.tolist(), "center_m": m[:3, 3].tolist()})


def _add_map(b: _Builder, clip: Clip, e_from_w: F64) -> None:
    mp = clip.map
    if not len(mp):
        return
    pts = transform_points(e_from_w, mp.points_m)
    o = mp.point_offsets
    for kind in dict.fromkeys(mp.kind.tolist()):  # first-seen order
        rgba = st.MAP_RGBA.get(kind, st.MAP_DEFAULT_RGBA)
        rows = np.flatnonzero(mp.kind == kind)
        lines = [r for r in rows if not mp.is_polygon[r] and o[r + 1] - o[r] >= 2]
        polys = [r for r in rows if mp.is_polygon[r] and o[r + 1] - o[r] >= 3]
        name = st.map_node(kind)
        if lines:
            ids = [str(mp.element_id[r]) for r in lines]
            geom = b.geometry(name, rgba, _lines(b.tm, [pts[o[r]:o[r + 1]] for r in lines], rgba))
            b.node(name, st.MAP_NODE, geom, np.eye(4), {"kind": kind, "element_id": ids})
        if polys:
            mesh = _flat_polygons(b.tm, [pts[o[r]:o[r + 1]] for r in polys])
            if mesh is not None:
                area = name if not lines else f"{name}/area"
                ids = [str(mp.element_id[r]) for r in polys]
                geom = b.geometry(area, rgba, _coloured(b.tm, mesh, area, rgba))
                b.node(area, st.MAP_NODE, geom, np.eye(4), {"kind": kind, "element_id": ids})


def _add_past(b: _Builder, clip: Clip, frame: int, e_from_w: F64, past_s: float) -> None:
    t = int(clip.keyframes.timestamp_ns[frame])
    e = clip.ego
    keep = (e.timestamp_ns <= t) & (e.timestamp_ns >= t - round(past_s * 1e9))
    if keep.sum() < 2:
        return
    pts = transform_points(e_from_w, e.translation_m[keep])
    geom = b.geometry(st.EGO_PAST_NODE, st.EGO_PAST_RGBA, _lines(b.tm, [pts], st.EGO_PAST_RGBA))
    b.node(st.EGO_PAST_NODE, st.PLAN_NODE, geom, np.eye(4),
           {"timestamp_ns": e.timestamp_ns[keep].tolist(), "past_s": past_s})


def _add_plans(b: _Builder, plans: Mapping[str, ArrayLike], radius_m: float) -> None:
    counts = {"gt": 0, "pred": 0}
    for key, value in plans.items():
        xy = np.asarray(value, np.float64)
        if xy.ndim != 2 or xy.shape[1] not in (2, 3):
            raise HipadInputError(f"waypoints must be (n, 2) or (n, 3), got {xy.shape}", field=key)
        if not len(xy):  # every point masked: nothing to draw (no node)
            continue
        pts = np.column_stack([xy[:, :2], xy[:, 2] if xy.shape[1] == 3 else np.zeros(len(xy))])
        kind = "pred" if key.startswith("pred/") else "gt"
        rgba = st.plan_rgba(key, counts[kind])
        counts[kind] += 1
        name = st.plan_node(key)
        path = np.concatenate([np.zeros((1, 3)), pts])  # from the ego origin, as the planners' plots draw it
        geom = b.geometry(name, rgba, _lines(b.tm, [path], rgba))
        b.node(name, st.PLAN_NODE, geom, np.eye(4), {"waypoints_m": pts.tolist()})
        sphere = b.geometry(f"{name}/sphere", rgba, _coloured(
            b.tm, b.tm.creation.icosphere(subdivisions=1, radius=radius_m), f"{name}/sphere", rgba))
        for i, p in enumerate(pts):
            m = np.eye(4)
            m[:3, 3] = p
            b.node(f"{name}/{i}", name, sphere, m, {"index": i})


def _add_cameras(b: _Builder, clip: Clip, depth_m: float) -> None:
    rig = clip.cameras
    for c in range(rig.n_cameras):
        name = st.camera_node(str(rig.name[c]))
        pts = _frustum(rig.intrinsics[c], rig.image_size[c], depth_m)
        segments = [pts[i:i + 2] for i in range(0, len(pts), 2)]
        geom = b.geometry(name, st.CAMERA_RGBA, _lines(b.tm, segments, st.CAMERA_RGBA))
        b.node(name, st.CAMERAS_NODE, geom, rig.ego_from_camera[c], {"intrinsics": rig.intrinsics[c].tolist()})


def keyframe_scene(clip: Clip, frame: int, plans: Mapping[str, ArrayLike] | None = None,
                   options: SceneOptions = SceneOptions()) -> Any:
    """One keyframe as a ``trimesh.Scene`` in its ego frame (x forward, y left, z up, metres).

    clip: the clip. frame: keyframe index (``0 <= frame < n_frames``, else :class:`HipadInputError`).
    plans: {``"gt/<granularity>"`` or ``"pred/<granularity>"``: (n, 2) or (n, 3) waypoints in this keyframe's ego
    frame, metres}, drawn as a path from the ego origin and one sphere per waypoint. options: see
    :class:`SceneOptions`. ``scene.metadata`` (the glTF scene's ``extras``) holds the clip id, source, scene name,
    keyframe index, token, timestamp (ns) and the toolkit version.
    """
    tm = trimesh_module()
    check_frame(clip, frame)
    if not options.past_s >= 0:
        raise HipadInputError(f"must be >= 0, got {options.past_s}", field="--past-s")
    e_from_w = ego_from_world(clip, frame)
    b = _Builder(tm, Y_UP_FROM_Z_UP if options.y_up else np.eye(4))
    _add_ego(b)
    _add_boxes(b, clip, frame, e_from_w)
    _add_map(b, clip, e_from_w)
    _add_past(b, clip, frame, e_from_w, options.past_s)
    _add_plans(b, plans or {}, options.waypoint_radius_m)
    if options.cameras:
        _add_cameras(b, clip, options.frustum_depth_m)
    b.scene.metadata.update({
        "clip_id": clip.clip_id, "source": clip.provenance.source, "scene_name": clip.provenance.scene_name,
        "frame_index": int(frame), "token": str(clip.keyframes.token[frame]),
        "timestamp_ns": int(clip.keyframes.timestamp_ns[frame]), "toolkit": "hipad-data",
        "toolkit_version": __version__, "frame": "ego (x forward, y left, z up)", "units": "m",
        "up_axis": "y" if options.y_up else "z"})
    return b.scene


def glb_bytes(scene: Any) -> bytes:
    """The binary glTF (GLB) of a scene from :func:`keyframe_scene`."""
    data = scene.export(file_type="glb")
    return bytes(data)


def write_keyframe_glb(clip: Clip, frame: int, path: str | Path, plans: Mapping[str, ArrayLike] | None = None,
                       options: SceneOptions = SceneOptions()) -> Path:
    """Write :func:`keyframe_scene` of ``clip`` at ``frame`` to ``path`` (GLB, atomically); returns the path."""
    out = Path(path)
    atomic_write_bytes(out, glb_bytes(keyframe_scene(clip, frame, plans, options)))
    return out


def frame_file_name(clip_id: str, frame: int) -> str:
    """``<clip_id>-<frame:04d>.glb``, the file name of each keyframe in ``--all-frames``."""
    return f"{clip_id}-{frame:04d}.glb"


def write_all_frames(clip: Clip, out_dir: str | Path, plans_by_token: Mapping[str, Mapping[str, ArrayLike]],
                     options: SceneOptions = SceneOptions(),
                     progress: Callable[[int], None] | None = None) -> list[Path]:
    """One GLB per keyframe into ``out_dir`` (created), named by :func:`frame_file_name`; each written atomically.

    plans_by_token: keyframe token -> plans as :func:`keyframe_scene` takes them (tokens without plans get none).
    progress: called with 1 after each file. Returns the paths in keyframe order."""
    d = Path(out_dir)
    d.mkdir(parents=True, exist_ok=True)
    written = []
    for f in range(clip.n_frames):
        path = d / frame_file_name(clip.clip_id, f)
        written.append(write_keyframe_glb(clip, f, path, plans_by_token.get(str(clip.keyframes.token[f])), options))
        if progress is not None:
            progress(1)
    return written
