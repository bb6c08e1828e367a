"""Render a GLB written by ``hipad-data export-3d`` to a PNG, without a GPU or a window: trimesh loads the file,
every node's geometry is placed by its transform relative to the ``ego_frame`` root (so ``--y-up`` files render
the same), projected through a pinhole camera (OpenCV ``projectPoints``) and drawn with OpenCV: filled triangles
far to near (painter's algorithm) for meshes, lines for paths. Colours are the nodes' ``rgba`` extras.

    python scripts/render_glb.py scene.glb --out scene.png [--eye -16 0 26 --target 18 0 0 --size 960 600]

Needs the ``[3d]`` and ``[images]`` extras (trimesh, opencv-python-headless).
"""

from __future__ import annotations

import argparse
import io
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import trimesh

ROOT = "ego_frame"
BACKGROUND = (28, 28, 32)
NEAR_M = 0.5


def look_at(eye: np.ndarray, target: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(rvec, tvec) of OpenCV's camera (x right, y down, z forward) at ``eye`` looking at ``target``, z up."""
    fwd = (target - eye) / np.linalg.norm(target - eye)
    right = np.cross(fwd, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right)
    down = np.cross(fwd, right)
    r = np.stack([right, down, fwd])  # camera_from_ego rotation
    return cv2.Rodrigues(r)[0], -r @ eye


def _items(scene: Any) -> list[tuple[str, Any, np.ndarray, tuple[int, ...]]]:
    """(node name, geometry, ego_from_node, rgba) for every node with geometry."""
    out = []
    for node in scene.graph.nodes_geometry:
        m, geom = scene.graph.get(frame_to=node, frame_from=ROOT)
        extras = scene.graph.transforms.edge_data[(scene.graph.transforms.parents[node], node)].get("metadata", {})
        out.append((node, scene.geometry[geom], m, tuple(int(c) for c in extras.get("rgba", (200, 200, 200, 255)))))
    return out


def render(glb: bytes, size: tuple[int, int], eye: np.ndarray, target: np.ndarray) -> np.ndarray:
    """The BGR image (H, W, 3) of a GLB seen from ``eye`` towards ``target`` (ego frame, metres)."""
    scene = trimesh.load(io.BytesIO(glb), file_type="glb")
    w, h = size
    f = 0.9 * w
    k = np.array([[f, 0, w / 2], [0, f, h / 2], [0, 0, 1.0]])
    rvec, tvec = look_at(eye, target)
    r = cv2.Rodrigues(rvec)[0]
    img = np.zeros((h, w, 3), np.uint8)
    img[:] = BACKGROUND
    flat: list[tuple[np.ndarray, np.ndarray, tuple[int, ...]]] = []
    solid: list[tuple[np.ndarray, np.ndarray, tuple[int, ...]]] = []
    lines: list[tuple[np.ndarray, tuple[int, ...], int]] = []
    for node, geom, m, rgba in _items(scene):
        if isinstance(geom, trimesh.Trimesh):
            tri = trimesh.transform_points(geom.vertices, m)[geom.faces]  # (F, 3, 3)
            normal = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
            normal /= np.maximum(np.linalg.norm(normal, axis=1, keepdims=True), 1e-12)
            shade = 0.55 + 0.45 * np.abs(normal @ np.array([0.3, 0.2, 0.93]))
            (flat if node.startswith("map/") else solid).append((tri, shade, rgba))
        else:  # a Path3D loaded from GL_LINES: consecutive vertex pairs are segments
            v = trimesh.transform_points(np.asarray(geom.vertices), m)
            lines.append((v.reshape(-1, 2, 3), rgba, 2 if node.startswith("plan/") else 1))

    def project(p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        depth = (p.reshape(-1, 3) @ r.T + tvec)[:, 2].reshape(p.shape[:-1])
        uv = cv2.projectPoints(p.reshape(-1, 3).astype(np.float64), rvec, tvec, k, None)[0].reshape(*p.shape[:-1], 2)
        return uv, depth

    def fill(groups: list[tuple[np.ndarray, np.ndarray, tuple[int, ...]]], cull: bool) -> None:
        """Draw each group (one node's triangles) far to near; ``cull`` drops the faces turned away from the
        eye, which makes closed convex meshes (boxes, spheres) correct without a depth buffer."""
        keyed = []
        for tris, shade, rgba in groups:
            uv, depth = project(tris)
            keep = depth.min(axis=1) > NEAR_M
            if cull:
                normal = np.cross(tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0])
                keep &= np.einsum("ij,ij->i", normal, tris.mean(axis=1) - eye) < 0
            keyed.append((float(depth.mean()), uv[keep], depth[keep], shade[keep], rgba))
        for _, uv, depth, shade, rgba in sorted(keyed, key=lambda x: -x[0]):
            for i in np.argsort(-depth.mean(axis=1)):
                c = (np.array(rgba)[[2, 1, 0]] * shade[i]).tolist()
                pts = np.round(uv[i]).astype(np.int32)
                if rgba[3] < 255:  # translucent: blend this triangle only
                    layer = img.copy()
                    cv2.fillConvexPoly(layer, pts, c, cv2.LINE_AA)
                    cv2.addWeighted(layer, rgba[3] / 255, img, 1 - rgba[3] / 255, 0, dst=img)
                else:
                    cv2.fillConvexPoly(img, pts, c, cv2.LINE_AA)

    fill(flat, cull=False)
    for segs, rgba, width in sorted(lines, key=lambda x: x[2]):
        uv, depth = project(segs)
        for (a, b), (da, db) in zip(uv, depth, strict=True):
            if min(da, db) > NEAR_M:
                cv2.line(img, tuple(np.round(a).astype(int)), tuple(np.round(b).astype(int)),
                         (rgba[2], rgba[1], rgba[0]), width, cv2.LINE_AA)
    fill(solid, cull=True)
    meta = scene.metadata
    title = f"{meta.get('clip_id', '')}  frame {meta.get('frame_index', '')}  ({meta.get('source', '')})"
    cv2.putText(img, title, (12, 24), cv2.FONT_HERSHEY_SIMPLEX, 0.6, (235, 235, 235), 1, cv2.LINE_AA)
    return img


def main() -> None:
    """Command line: see the module docstring."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("glb", type=Path)
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--eye", type=float, nargs=3, default=(-16.0, 0.0, 26.0), help="camera position, ego frame, m")
    ap.add_argument("--target", type=float, nargs=3, default=(18.0, 0.0, 0.0), help="point looked at, ego frame, m")
    ap.add_argument("--size", type=int, nargs=2, default=(960, 600), help="width height, pixels")
    a = ap.parse_args()
    img = render(a.glb.read_bytes(), tuple(a.size), np.array(a.eye), np.array(a.target))
    ok, png = cv2.imencode(".png", img, [cv2.IMWRITE_PNG_COMPRESSION, 9])
    if not ok:
        raise SystemExit("PNG encoding failed")
    a.out.write_bytes(png.tobytes())
    print(f"wrote {a.out} ({len(png)} bytes)")


if __name__ == "__main__":
    main()
