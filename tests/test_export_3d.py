"""``hipad-data export-3d``: the GLB is loaded back with trimesh and compared with the clip, the GT file and the
predictions, each expected value computed here from the clip's world-frame arrays with scipy's rotations (not with
the exporter's geometry code).

Boxes and waypoints are placed by node matrices (JSON doubles): exact to 1e-6 (in practice 1e-12). Map lines and
paths are glTF float32 vertex positions (the format has no other type): compared to half a float32 ulp.
"""

from __future__ import annotations

import io
import json
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow.parquet as pq
import pytest
import shapely
from scipy.spatial.transform import Rotation
from typer.testing import CliRunner

from hipad_data.cache.store import ClipStore
from hipad_data.cli.data_app import app
from hipad_data.clip import Clip
from hipad_data.export import gltf_style as st
from hipad_data.version import __version__

trimesh = pytest.importorskip("trimesh")
runner = CliRunner()
ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def data(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    """A cache of one nuScenes scene and one Bench2Drive clip, its GT and constant-velocity predictions."""
    from hipad_data.converters.driver import run_conversion
    from hipad_data.converters.registry import CONVERTERS
    from hipad_data.gt import generate_gt, load_config
    from hipad_data.metrics.baselines import make_baseline
    from hipad_data.testing.bench2drive import generate as generate_b2d
    from hipad_data.testing.nuscenes.generator import SynthConfig, generate

    root = tmp_path_factory.mktemp("export3d")
    generate(root / "nus", SynthConfig(n_scenes=1, samples_per_scene=10, seed=0, with_images=False))
    nu, b2d = CONVERTERS["nuscenes"], CONVERTERS["bench2drive"]
    run_conversion(nu.convert, nu.list_units(root / "nus", "v1.0-mini"), root / "cache", executor="serial")
    generate_b2d(root / "b2d", root / "b2d" / "maps", n_frames=20, n_clips=1, images=False)
    run_conversion(b2d.convert, b2d.list_units(root / "b2d", maps=root / "b2d" / "maps"), root / "cache",
                   executor="serial")
    store = ClipStore(root / "cache")
    generate_gt(root / "cache", root / "GT.parquet", load_config(None), workers=1, with_agents=False)
    make_baseline("constant-velocity", root / "cache", root / "cv.json", str(root / "GT.parquet"))
    clips = {store.read(c).provenance.source: store.read(c) for c in store.clip_ids()}
    return {"root": root, "cache": root / "cache", "gt": root / "GT.parquet", "pred": root / "cv.json",
            "clips": clips}


def _export(data: dict[str, Any], clip: Clip, out: Path, *extra: str) -> Any:
    r = runner.invoke(app, ["export-3d", str(data["cache"]), "--clip", clip.clip_id, "--out", str(out), *extra])
    assert r.exit_code == 0, r.output
    return trimesh.load(io.BytesIO(out.read_bytes()), file_type="glb")


def _ego_from_world(clip: Clip, frame: int) -> tuple[Rotation, np.ndarray]:
    """(rotation, translation) of ego_from_world: p_ego = R.apply(p_world) + t."""
    q = clip.keyframes.ego_rotation_wxyz[frame]
    r_we = Rotation.from_quat([q[1], q[2], q[3], q[0]])
    r = r_we.inv()
    return r, -r.apply(np.array(clip.keyframes.ego_translation_m[frame]))


def _node(scene: Any, name: str) -> tuple[np.ndarray, Any, dict[str, Any]]:
    """(ego_from_node matrix, geometry, extras) of one node, relative to the root node."""
    m, geom = scene.graph.get(frame_to=name, frame_from=st.ROOT_NODE)
    tf = scene.graph.transforms
    return m, scene.geometry.get(geom), tf.edge_data[(tf.parents[name], name)].get("metadata", {})


def _children(scene: Any, parent: str) -> list[str]:
    return list(scene.graph.transforms.children.get(parent, []))


def _f32_close(got: np.ndarray, want: np.ndarray) -> None:
    """Equal to float32 rounding: half an ulp of the largest magnitude (plus double noise)."""
    tol = float(np.spacing(np.float32(np.abs(want).max()))) if want.size else 0.0
    np.testing.assert_allclose(got, want, rtol=0, atol=tol)


@pytest.mark.parametrize("source", ["nuscenes", "bench2drive"])
def test_boxes_match_the_clip(data: dict[str, Any], source: str, tmp_path: Path) -> None:
    clip = data["clips"][source]
    frame = clip.n_frames // 2  # the default
    scene = _export(data, clip, tmp_path / "s.glb")
    assert scene.metadata["frame_index"] == frame
    a, sl = clip.agents, clip.agents_at(frame)
    names = _children(scene, st.BOXES_NODE)
    assert len(names) == sl.stop - sl.start > 0
    r_ew, t_ew = _ego_from_world(clip, frame)
    q = a.rotation_wxyz[sl]
    r_eb = r_ew * Rotation.from_quat(np.array(q[:, [1, 2, 3, 0]]))
    want_centre = r_ew.apply(np.array(a.center_m[sl])) + t_ew
    want_yaw = r_eb.as_euler("ZYX")[:, 0]
    for j, r in enumerate(range(sl.start, sl.stop)):
        name = f"{a.category[r]}/{a.track_id[r]}"
        m, mesh, extras = _node(scene, name)
        np.testing.assert_array_equal(mesh.bounds, [[-0.5] * 3, [0.5] * 3])  # a unit cube placed by the node
        extents = np.linalg.norm(m[:3, :3], axis=0) * mesh.extents
        np.testing.assert_allclose(m[:3, 3], want_centre[j], atol=1e-6, err_msg=name)
        np.testing.assert_allclose(extents, a.size_m[r], atol=1e-6, err_msg=name)
        dyaw = (np.arctan2(m[1, 0], m[0, 0]) - want_yaw[j] + np.pi) % (2 * np.pi) - np.pi
        assert abs(dyaw) < 1e-6, name
        assert extras["track_id"] == a.track_id[r] and extras["token"] == a.token[r]
        np.testing.assert_allclose(extras["center_m"], want_centre[j], atol=1e-6)
        np.testing.assert_allclose(extras["size_m"], a.size_m[r], atol=0)
        assert abs((extras["yaw_rad"] - want_yaw[j] + np.pi) % (2 * np.pi) - np.pi) < 1e-6
        state = str(a.extra["state"][r]) if "state" in a.extra else ""
        want_rgba = st.LIGHT_STATE_RGBA.get(state, st.CATEGORY_RGBA[str(a.category[r])]) if (
            a.category[r] == "traffic_light") else st.CATEGORY_RGBA[str(a.category[r])]
        np.testing.assert_array_equal(mesh.visual.material.baseColorFactor, want_rgba)
    if source == "bench2drive":  # the source has traffic lights and signs
        assert any(n.startswith("traffic_light/") for n in names) and any(n.startswith("traffic_sign/")
                                                                          for n in names)
    m, mesh, _ = _node(scene, st.EGO_NODE)
    np.testing.assert_allclose(np.linalg.norm(m[:3, :3], axis=0), st.EGO_SIZE_M, atol=1e-12)


@pytest.mark.parametrize("source", ["nuscenes", "bench2drive"])
def test_map_layers_match_the_clip(data: dict[str, Any], source: str, tmp_path: Path) -> None:
    clip = data["clips"][source]
    frame = 3
    scene = _export(data, clip, tmp_path / "s.glb", "--frame", "3")
    mp = clip.map
    r_ew, t_ew = _ego_from_world(clip, frame)
    assert {n.split("/")[1] for n in _children(scene, st.MAP_NODE)} == set(mp.kind.tolist())
    for kind in set(mp.kind.tolist()):
        rows = np.flatnonzero(mp.kind == kind)
        lines = [r for r in rows if not mp.is_polygon[r]]
        polys = [r for r in rows if mp.is_polygon[r]]
        if lines:
            _, path, extras = _node(scene, f"map/{kind}")
            assert extras["element_id"] == [str(mp.element_id[r]) for r in lines]
            want = []
            for r in lines:
                p = r_ew.apply(np.array(mp.points(r))) + t_ew
                want.append(np.stack([p[:-1], p[1:]], axis=1))  # GL_LINES: one vertex pair per segment
            _f32_close(np.asarray(path.vertices).reshape(-1, 2, 3), np.concatenate(want))
        if polys:
            _, mesh, _ = _node(scene, f"map/{kind}" if not lines else f"map/{kind}/area")
            want_area = sum(shapely.Polygon((r_ew.apply(np.array(mp.points(r))) + t_ew)[:, :2]).area for r in polys)
            assert mesh.area == pytest.approx(want_area, rel=1e-5)  # flat triangles cover the outline once
            # each polygon is flat at its own outline's mean height (several polygons of a kind may differ)
            z = np.asarray(mesh.vertices)[:, 2].reshape(-1, 3)
            assert np.ptp(z, axis=1).max() < 1e-3 * max(1.0, float(np.abs(z).max()))
            assert len(np.unique(np.round(z, 6))) <= len(polys)


def _gt_points(gt: Path, token: str) -> dict[str, np.ndarray]:
    t = pq.read_table(gt).to_pylist()
    (row,) = [r for r in t if r["token"] == token]
    names = [k for k in row if f"{k}_valid" in row]
    return {n: np.asarray(row[n], float).reshape(-1, 2)[np.asarray(row[f"{n}_valid"], bool)] for n in names}


@pytest.mark.parametrize("source", ["nuscenes", "bench2drive"])
def test_waypoints_and_past_path(data: dict[str, Any], source: str, tmp_path: Path) -> None:
    clip = data["clips"][source]
    frame = 4
    scene = _export(data, clip, tmp_path / "s.glb", "--frame", "4", "--gt", str(data["gt"]), "--pred",
                    str(data["pred"]))
    token = str(clip.keyframes.token[frame])
    gt = _gt_points(data["gt"], token)
    pred = json.loads(data["pred"].read_text())["results"][token]["plan"]
    assert set(gt) == {"temporal_2hz", "temporal_5hz", "spatial_2m", "spatial_5m"}
    want = {f"plan/gt/{k}": v for k, v in gt.items()} | {f"plan/pred/{k}": np.asarray(v, float)
                                                        for k, v in pred.items()}
    got_paths = [n for n in _children(scene, st.PLAN_NODE) if n != st.EGO_PAST_NODE]
    assert sorted(got_paths) == sorted(want)
    for name, pts in want.items():
        spheres = _children(scene, name)
        assert len(spheres) == len(pts), name
        for i, p in enumerate(pts):
            m, _, _ = _node(scene, f"{name}/{i}")
            np.testing.assert_allclose(m[:3, 3], [p[0], p[1], 0.0], atol=1e-9, err_msg=f"{name}/{i}")
        _, path, _ = _node(scene, name)
        poly = np.concatenate([np.zeros((1, 3)), np.column_stack([pts, np.zeros(len(pts))])])
        _f32_close(np.asarray(path.vertices).reshape(-1, 2, 3), np.stack([poly[:-1], poly[1:]], axis=1))
    # The ego's past: the dense poses of the last 3 s up to the keyframe, in its ego frame.
    e = clip.ego
    t = clip.keyframes.timestamp_ns[frame]
    keep = (e.timestamp_ns <= t) & (e.timestamp_ns >= t - 3_000_000_000)
    r_ew, t_ew = _ego_from_world(clip, frame)
    p = r_ew.apply(np.array(e.translation_m[keep])) + t_ew
    _, past, _ = _node(scene, st.EGO_PAST_NODE)
    _f32_close(np.asarray(past.vertices).reshape(-1, 2, 3), np.stack([p[:-1], p[1:]], axis=1))
    np.testing.assert_allclose(p[-1], 0.0, atol=1e-6)  # it ends at the ego


def test_scene_extras_cameras_and_y_up(data: dict[str, Any], tmp_path: Path) -> None:
    clip = data["clips"]["nuscenes"]
    scene = _export(data, clip, tmp_path / "s.glb", "--frame", "2", "--cameras", "--y-up")
    md = scene.metadata
    assert md["clip_id"] == clip.clip_id and md["token"] == clip.keyframes.token[2]
    assert md["timestamp_ns"] == int(clip.keyframes.timestamp_ns[2]) and md["toolkit_version"] == __version__
    assert md["up_axis"] == "y"
    root, _ = scene.graph.get(frame_to=st.ROOT_NODE)
    # glTF's y-up: the ego's z (up) is the viewer's y, the ego's x (forward) stays x.
    np.testing.assert_allclose(root[:3, :3] @ [0, 0, 1], [0, 1, 0], atol=1e-15)
    np.testing.assert_allclose(root[:3, :3] @ [1, 0, 0], [1, 0, 0], atol=1e-15)
    rig = clip.cameras
    assert sorted(_children(scene, st.CAMERAS_NODE)) == sorted(f"cameras/{n}" for n in rig.name)
    for c in range(rig.n_cameras):
        m, path, _ = _node(scene, f"cameras/{rig.name[c]}")
        np.testing.assert_allclose(m, rig.ego_from_camera[c], atol=1e-12)
        segs = np.asarray(path.vertices).reshape(-1, 2, 3)
        np.testing.assert_allclose(segs[:4, 0], 0.0)  # apex at the camera centre
        uvw = segs[:4, 1] @ rig.intrinsics[c].T  # the far corners project onto the image corners
        w, h = rig.image_size[c]
        np.testing.assert_allclose(uvw[:, :2] / uvw[:, 2:], [[0, 0], [w, 0], [w, h], [0, h]], atol=1e-3)
        np.testing.assert_allclose(segs[:4, 1, 2], st.FRUSTUM_DEPTH_M, rtol=1e-6)


def test_all_frames_writes_one_glb_per_keyframe(data: dict[str, Any], tmp_path: Path) -> None:
    clip = data["clips"]["bench2drive"]
    out = tmp_path / "frames"
    r = runner.invoke(app, ["export-3d", str(data["cache"]), "--clip", clip.clip_id, "--all-frames", str(out),
                            "--gt", str(data["gt"])])
    assert r.exit_code == 0, r.output
    files = sorted(out.glob("*.glb"))
    assert [f.name for f in files] == [f"{clip.clip_id}-{k:04d}.glb" for k in range(clip.n_frames)]
    for k in (0, clip.n_frames - 1):
        scene = trimesh.load(io.BytesIO(files[k].read_bytes()), file_type="glb")
        assert scene.metadata["frame_index"] == k and scene.metadata["token"] == clip.keyframes.token[k]
        assert len(_children(scene, st.BOXES_NODE)) == len(range(*clip.agents_at(k).indices(len(clip.agents))))
    assert not [p for p in out.iterdir() if p.name.startswith(".")]  # no temp files left


@pytest.mark.parametrize(("args", "message"), [
    (["--clip", "nope", "--out", "{tmp}/x.glb"], "record nope: no clip 'nope' in the index"),
    (["--clip", "{nus}", "--frame", "99", "--out", "{tmp}/x.glb"], "field --frame: keyframe 99 does not exist"),
    (["--clip", "{nus}", "--frame", "-1", "--out", "{tmp}/x.glb"], "field --frame: keyframe -1 does not exist"),
    (["--clip", "{b2d}", "--pred", "{pred}", "--out", "{tmp}/x.glb"], "field --pred: has no entry for keyframe"),
    (["--clip", "{nus}"], "give exactly one of --out FILE.glb and --all-frames DIR"),
    (["--clip", "{nus}", "--out", "{tmp}/x.glb", "--all-frames", "{tmp}/d"], "give exactly one of"),
    (["--clip", "{nus}", "--out", "{tmp}/missing/x.glb"], "field --out: folder"),
], ids=["clip", "frame", "negative-frame", "pred-token", "no-output", "both-outputs", "out-folder"])
def test_bad_input_is_one_line_and_exit_2(data: dict[str, Any], tmp_path: Path, args: list[str],
                                          message: str) -> None:
    # The constant-velocity baseline covers only the nuScenes clip (--source nuscenes is not given, but
    # Bench2Drive frames have no GT future at the end): use a preds file restricted to nuScenes tokens.
    preds = tmp_path / "nus-only.json"
    doc = json.loads(data["pred"].read_text())
    nus_tokens = set(data["clips"]["nuscenes"].keyframes.token.tolist())
    doc["results"] = {t: v for t, v in doc["results"].items() if t in nus_tokens}
    preds.write_text(json.dumps(doc))
    fill = {"tmp": str(tmp_path), "nus": data["clips"]["nuscenes"].clip_id, "b2d": data["clips"]["bench2drive"].clip_id,
            "pred": str(preds)}
    r = runner.invoke(app, ["export-3d", str(data["cache"]), *(a.format(**fill) for a in args)])
    assert r.exit_code == 2, r.output
    lines = [ln for ln in r.output.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("error: ") and message in lines[0], r.output
    assert not list(tmp_path.glob("*.glb")) and not list(tmp_path.glob(".*"))


def test_without_trimesh_one_line_names_the_extra(data: dict[str, Any], tmp_path: Path,
                                                  monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(sys.modules, "trimesh", None)  # `import trimesh` now raises ImportError
    out = tmp_path / "x.glb"
    r = runner.invoke(app, ["export-3d", str(data["cache"]), "--clip", data["clips"]["nuscenes"].clip_id,
                            "--out", str(out)])
    assert r.exit_code == 2, r.output
    assert r.output.strip().splitlines() == [
        "error: field --out: export-3d (glTF scenes) needs trimesh (pip install 'hipad-data[3d]')"], r.output
    assert not out.exists()


def test_render_script_draws_the_scene(data: dict[str, Any], tmp_path: Path) -> None:
    pytest.importorskip("cv2")
    glb, png = tmp_path / "s.glb", tmp_path / "s.png"
    _export(data, data["clips"]["nuscenes"], glb, "--gt", str(data["gt"]))
    r = subprocess.run([sys.executable, str(ROOT / "scripts" / "render_glb.py"), str(glb), "--out", str(png),
                        "--size", "320", "200"], capture_output=True, text=True, check=False)
    assert r.returncode == 0, r.stderr
    import cv2

    img = cv2.imread(str(png))
    assert img.shape == (200, 320, 3)
    hue = img.astype(float) / np.maximum(img.max(axis=2, keepdims=True), 1)
    for rgba in (st.EGO_RGBA, st.GT_RGBA[0]):  # the ego box is always in view, and the GT path ahead of it
        bgr = np.array(rgba[:3][::-1], float)  # shaded faces are darker versions of the colour
        assert (np.abs(hue - bgr / bgr.max()).max(axis=2) < 0.03).sum() > 20, rgba


def test_readme_documents_every_colour() -> None:
    text = (ROOT / "README.md").read_text()
    section = text[text.index("## 3-D scenes"):]
    for name, rgba in [*st.CATEGORY_RGBA.items(), *st.LIGHT_STATE_RGBA.items(), *st.MAP_RGBA.items()]:
        assert f"`{name}`" in section and str(tuple(rgba)) in section, name


def test_python_api_edge_cases() -> None:
    """A made-up clip: a bow-tie polygon (self-intersecting: made valid, two triangles of area 1 each), a
    two-point polygon (skipped), a one-point line (skipped), an unknown kind (default colour), an all-masked plan
    (no node) and a (n, 3) plan."""
    import dataclasses

    from hipad_data._arrays import strings
    from hipad_data.clip import MapElements
    from hipad_data.export.gltf import glb_bytes, keyframe_scene
    from hipad_data.testing.clips import make_clip

    clip = make_clip(1)
    k = clip.keyframes
    q = k.ego_rotation_wxyz[0]
    r_we = Rotation.from_quat([q[1], q[2], q[3], q[0]])
    local = np.array([[0, 0, 0], [2, 2, 0], [2, 0, 0], [0, 2, 0],  # bow-tie
                      [5, 5, 0], [6, 5, 0],  # two-point polygon
                      [9, 9, 0],  # one-point line
                      [1, -3, 0], [4, -3, 0]], float)  # a line of an unknown kind
    world = r_we.apply(local) + k.ego_translation_m[0]
    mp = MapElements(strings(["bow", "two", "one", "odd"]), strings(["ped_crossing", "ped_crossing", "lane_divider",
                                                                     "mystery"]),
                     strings(["", "", "", ""]), np.array([True, True, False, False]),
                     np.array([0, 4, 6, 7, 9], np.int64), world)
    clip = dataclasses.replace(clip, map=mp)
    scene = keyframe_scene(clip, 0, {"gt/empty": np.zeros((0, 2)), "pred/xyz": [[1.0, 2.0, 3.0]]})
    back = trimesh.load(io.BytesIO(glb_bytes(scene)), file_type="glb")
    assert sorted(_children(back, st.MAP_NODE)) == ["map/mystery", "map/ped_crossing"]
    _, mesh, extras = _node(back, "map/ped_crossing")
    assert extras["element_id"] == ["bow"] and mesh.area == pytest.approx(2.0, rel=1e-6)
    _, path, extras = _node(back, "map/mystery")
    assert extras["rgba"] == list(st.MAP_DEFAULT_RGBA)
    _f32_close(np.asarray(path.vertices), local[7:9])
    assert sorted(_children(back, st.PLAN_NODE)) == [st.EGO_PAST_NODE, "plan/pred/xyz"]
    m, _, _ = _node(back, "plan/pred/xyz/0")
    np.testing.assert_allclose(m[:3, 3], [1, 2, 3], atol=1e-12)


def test_glb_is_valid_gltf_2(data: dict[str, Any], tmp_path: Path) -> None:
    """The GLB container (magic, version 2, total length, a JSON and a BIN chunk) and its JSON against Khronos'
    glTF 2.0 JSON schema (the copy trimesh ships, checked with jsonschema)."""
    import struct

    pytest.importorskip("jsonschema")
    from trimesh.exchange.gltf import validate

    glb = tmp_path / "s.glb"
    _export(data, data["clips"]["bench2drive"], glb, "--cameras", "--gt", str(data["gt"]), "--y-up")
    raw = glb.read_bytes()
    magic, version, length = struct.unpack("<4sII", raw[:12])
    assert (magic, version, length) == (b"glTF", 2, len(raw))
    json_len, json_type = struct.unpack("<II", raw[12:20])
    assert json_type == 0x4E4F534A  # "JSON"
    header = json.loads(raw[20:20 + json_len])
    bin_len, bin_type = struct.unpack("<II", raw[20 + json_len:28 + json_len])
    assert bin_type == 0x004E4942 and 28 + json_len + bin_len == len(raw)  # "BIN\0"
    validate(header)  # raises on any schema violation
    assert header["asset"]["version"] == "2.0"
    assert all(len(n.get("matrix", [0] * 16)) == 16 for n in header["nodes"])
