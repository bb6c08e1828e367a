"""Lidar depth targets: the synthetic sweep's ray casting, the ``.pcd.bin`` format, the converter's ``lidar_path``
column and the loader's depth maps (SparseDrive ``MultiScaleDepthMapGenerator`` rules), against analytic answers."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest

from hipad_data.cache import ClipStore
from hipad_data.converters import nuscenes
from hipad_data.converters.driver import run_conversion
from hipad_data.errors import HipadInputError
from hipad_data.loader.config import DepthMode, LoaderConfig
from hipad_data.loader.depth_targets import depth_maps, read_lidar_points
from hipad_data.loader.sample import SAMPLE_KEYS, build_sample
from hipad_data.testing.nuscenes.constants import CAMERA_MOUNTS
from hipad_data.testing.nuscenes.generator import SynthConfig, camera_intrinsic, generate
from hipad_data.testing.nuscenes.lidar import (
    HDL32E_ELEVATIONS_DEG,
    MAX_RANGE_M,
    cast_sweep,
    ray_box_distances,
    write_pcd_bin,
)

DEPTH_KEYS = ("gt_depth_s4", "gt_depth_s8", "gt_depth_s16")


def _unit(v: list[float]) -> np.ndarray:
    a = np.asarray(v, np.float64)
    return a / np.linalg.norm(a)


# --- ray casting -------------------------------------------------------------------------------------------------

@pytest.mark.parametrize(("origin", "direction", "center", "lwh", "yaw", "expected"), [
    ((0, 0, 1), (1, 0, 0), (10, 0, 1), (4, 2, 2), 0.0, 8.0),  # the rear face x = 8
    ((0, 0, 1), (10, 0.5, 0), (10, 0, 1), (4, 2, 2), 0.0, 8.0 * np.hypot(10, 0.5) / 10),  # same face, oblique
    ((0, 0, 1), (1, 0, 0), (10, 0, 1), (4, 2, 2), np.pi / 2, 9.0),  # turned: the side face at x = 10 - w / 2
    ((10, 0, 5), (0, 0, -1), (10, 0, 1), (4, 2, 2), 0.3, 3.0),  # the top face z = 2
    ((0, 0.2, 1), (1, 0, 0), (10, 0, 1), (2, 2, 2), np.pi / 4, 10 - np.sqrt(2) + 0.2),  # a 45-degree face
    ((0, 0, 1), (0, 1, 0), (10, 0, 1), (4, 2, 2), 0.0, np.inf),  # misses
    ((0, 0, 1), (-1, 0, 0), (10, 0, 1), (4, 2, 2), 0.0, np.inf),  # behind the origin
    ((10, 0, 1), (1, 0, 0), (10, 0, 1), (4, 2, 2), 0.0, np.inf),  # the origin inside the box
    ((0, 0, 3), (1, 0, 0), (10, 0, 1), (4, 2, 2), 0.0, np.inf),  # passes over it (z = 3 > 2)
], ids=["rear", "oblique", "turned", "top", "diamond", "miss", "behind", "inside", "over"])
def test_ray_box_distance_is_analytic(origin: Any, direction: Any, center: Any, lwh: Any, yaw: float,
                                      expected: float) -> None:
    t = ray_box_distances(np.array(origin, float), _unit(direction)[None], np.array([center], float),
                          np.array([lwh], float), np.array([yaw]))
    assert t.shape == (1, 1)
    if np.isinf(expected):
        assert np.isinf(t[0, 0])
    else:
        assert t[0, 0] == pytest.approx(expected, abs=1e-9)
        hit = np.array(origin, float) + t[0, 0] * _unit(direction)
        # the hit lies on the box's surface: in the box frame one coordinate is at +-half the extent
        c, s = np.cos(yaw), np.sin(yaw)
        rel = hit - np.array(center, float)
        local = np.array([c * rel[0] + s * rel[1], -s * rel[0] + c * rel[1], rel[2]])
        assert np.max(np.abs(local) - np.array(lwh) / 2) == pytest.approx(0.0, abs=1e-9)


def test_sweep_over_flat_ground_has_the_analytic_ranges() -> None:
    """No boxes, sensor level at height h: a beam of elevation e < 0 meets the ground at range h / sin(-e)."""
    h = 1.84
    pose = np.eye(4)
    pose[2, 3] = h
    pts = cast_sweep(pose, np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0), azimuth_step_deg=2.0)
    assert pts.dtype == np.float32 and pts.shape[1] == 5
    ring = pts[:, 4].astype(int)
    el = np.deg2rad(HDL32E_ELEVATIONS_DEG)
    expected_range = h / np.sin(-el[ring])
    np.testing.assert_allclose(np.linalg.norm(pts[:, :3].astype(np.float64), axis=1), expected_range, rtol=1e-6)
    np.testing.assert_allclose(pts[:, 2], -h, atol=1e-5)
    reach = (el < 0) & (h / np.sin(-np.minimum(el, -1e-9)) <= MAX_RANGE_M)
    counts = np.bincount(ring, minlength=32)
    assert (counts[reach] == 180).all() and (counts[~reach] == 0).all()  # 360 / 2 azimuths per ground beam


def test_sweep_sees_a_box_before_the_ground() -> None:
    pose = np.eye(4)
    pose[2, 3] = 1.84
    pts = cast_sweep(pose, np.array([[12.0, 0.0, 1.0]]), np.array([[4.0, 2.0, 2.0]]), np.array([0.0]),
                     azimuth_step_deg=1.0)
    forward = (np.abs(np.arctan2(pts[:, 1], pts[:, 0])) < 1e-6) & (pts[:, 4] > 10)  # azimuth 0, beams near level
    on_face = forward & (pts[:, 3] > 50)
    assert on_face.any()
    np.testing.assert_allclose(pts[on_face, 0], 10.0, atol=1e-5)  # the rear face x = 12 - 2


def test_pcd_bin_round_trip(tmp_path: Path) -> None:
    pts = np.random.default_rng(0).normal(size=(37, 5)).astype(np.float32)
    path = tmp_path / "samples" / "LIDAR_TOP" / "x.pcd.bin"
    write_pcd_bin(path, pts)
    assert path.stat().st_size == 37 * 5 * 4
    np.testing.assert_array_equal(np.fromfile(path, dtype="<f4").reshape(-1, 5), pts)  # what the devkit reads
    np.testing.assert_array_equal(read_lidar_points(path), pts)


def test_bad_lidar_file_is_one_line_naming_it(tmp_path: Path) -> None:
    bad = tmp_path / "bad.pcd.bin"
    bad.write_bytes(b"\0" * 21)
    with pytest.raises(HipadInputError, match="not a multiple of 20") as e:
        read_lidar_points(bad)
    assert str(bad) in str(e.value) and "\n" not in str(e.value)
    with pytest.raises(HipadInputError, match="unreadable lidar file") as e:
        read_lidar_points(tmp_path / "missing.pcd.bin")
    assert "missing.pcd.bin" in str(e.value)


# --- depth maps: the reference's rules on hand-worked points ----------------------------------------------------

def _maps(uvd: list[tuple[float, float, float]], mode: DepthMode = DepthMode.SPARSEDRIVE,
          wh: tuple[int, int] = (32, 16), strides: tuple[int, ...] = (4,)) -> list[np.ndarray]:
    """Depth maps of points given by pixel (u, v) and depth d, through an identity camera (u = x / z, ...)."""
    p = np.array([(u * d, v * d, d) for u, v, d in uvd], np.float64).reshape(-1, 3)
    return depth_maps(p, np.eye(4)[None], wh, strides, 60.0, mode)


def test_nearest_point_wins_its_cell() -> None:
    m = _maps([(5.0, 5.0, 30.0), (6.0, 6.0, 12.5), (7.0, 4.0, 20.0)])[0]
    assert m.shape == (1, 4, 8)
    assert m[0, 1, 1] == pytest.approx(12.5)
    assert np.count_nonzero(m) == 1


def test_sparsedrive_rounds_the_pixel_before_the_cell() -> None:
    # u = 3.6 rounds to 4: cell 1 at stride 4 in the reference, cell 0 in the exact mode
    assert _maps([(3.6, 1.0, 10.0)])[0][0, 0, 1] == pytest.approx(10.0)
    assert _maps([(3.6, 1.0, 10.0)], DepthMode.EXACT)[0][0, 0, 0] == pytest.approx(10.0)
    # u = -0.4 rounds to -0 and is kept; u = 31.6 rounds to 32 = W and is dropped
    assert _maps([(-0.4, 1.0, 10.0)])[0][0, 0, 0] == pytest.approx(10.0)
    assert not _maps([(-0.4, 1.0, 10.0)], DepthMode.EXACT)[0].any()
    assert not _maps([(31.6, 1.0, 10.0)])[0].any()
    assert _maps([(31.6, 1.0, 10.0)], DepthMode.EXACT)[0][0, 0, 7] == pytest.approx(10.0)
    # np.round is half to even: 4.5 -> 4 (cell 1), 3.5 -> 4 (cell 1), 2.5 -> 2 (cell 0)
    assert _maps([(4.5, 1.0, 10.0)])[0][0, 0, 1] == pytest.approx(10.0)
    assert _maps([(2.5, 1.0, 10.0)])[0][0, 0, 0] == pytest.approx(10.0)


def test_depth_limits() -> None:
    assert _maps([(1.0, 1.0, 0.1)])[0][0, 0, 0] == pytest.approx(0.1)  # >= 0.1 kept
    assert not _maps([(1.0, 1.0, 0.099)])[0].any()
    assert not _maps([(1.0, 1.0, -5.0)])[0].any()  # behind the camera
    assert _maps([(1.0, 1.0, 80.0)])[0][0, 0, 0] == pytest.approx(60.0)  # the reference clips far points
    assert not _maps([(1.0, 1.0, 80.0)], DepthMode.EXACT)[0].any()  # the exact mode drops them


def test_rows_beyond_a_whole_number_of_cells_are_dropped() -> None:
    # H = 18, stride 4: the map has 4 rows; v = 17 would be row 4 (the reference indexes past its map)
    m = _maps([(1.0, 17.0, 10.0), (1.0, 15.0, 11.0)], wh=(32, 18))[0]
    assert m.shape == (1, 4, 8) and m[0, 3, 0] == pytest.approx(11.0) and np.count_nonzero(m) == 1


def test_depth_maps_equal_a_per_point_loop() -> None:
    """Random points through two random cameras: the vectorised maps equal the rules applied point by point."""
    rng = np.random.default_rng(5)
    pts = rng.uniform([-30, -30, -2], [70, 30, 4], size=(3000, 3))
    cams = np.zeros((2, 4, 4))
    for c, yaw in enumerate((0.0, 0.5)):
        r = np.array([[np.sin(yaw), -np.cos(yaw), 0], [0, 0, -1], [np.cos(yaw), np.sin(yaw), 0]])  # ego -> optical
        k = np.array([[200.0, 0, 80], [0, 200, 44], [0, 0, 1]])
        cams[c, :3, :3] = k @ r
        cams[c, :3, 3] = k @ (-r @ np.array([1.5, 0, 1.5]))
        cams[c, 3, 3] = 1
    wh = (160, 90)
    for mode in DepthMode:
        maps = depth_maps(pts, cams, wh, (4, 8, 16), 60.0, mode)
        for s, m in zip((4, 8, 16), maps, strict=True):
            want = np.zeros((2, 90 // s, 160 // s), np.float32)
            for c in range(2):
                for p in pts:
                    x, y, d = cams[c, :3, :3] @ p + cams[c, :3, 3]
                    u, v = x / d, y / d
                    if mode == DepthMode.SPARSEDRIVE:
                        u, v = float(np.round(u)), float(np.round(v))
                    if not (0 <= u < 160 and 0 <= v < 90 and d >= 0.1) or (mode == DepthMode.EXACT and d > 60):
                        continue
                    i, j = int(v // s), int(u // s)
                    if i >= 90 // s or j >= 160 // s:
                        continue
                    d = min(d, 60.0)
                    if want[c, i, j] == 0 or d < want[c, i, j]:
                        want[c, i, j] = d
            np.testing.assert_allclose(m, want, rtol=1e-6)
            assert np.count_nonzero(m) > 20


# --- end to end: synthetic nuScenes with lidar -> cache -> samples ----------------------------------------------

@pytest.fixture(scope="module")
def lidar_cache(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, ClipStore]:
    root = tmp_path_factory.mktemp("nuscenes-lidar")
    generate(root / "data", SynthConfig(n_scenes=1, samples_per_scene=4, seed=7, tracks_per_scene=4,
                                        with_lidar=True))
    run_conversion(nuscenes.convert, nuscenes.list_units(root / "data", "v1.0-mini"), root / "cache",
                   executor="serial")
    return root / "data", ClipStore(root / "cache")


def test_converter_keeps_each_keyframe_lidar_file(lidar_cache: tuple[Path, ClipStore]) -> None:
    data, store = lidar_cache
    clip = store.open(store.clip_ids()[0])
    paths = clip.keyframes.extra["lidar_path"]
    assert paths.shape == (clip.n_frames,)
    for p in paths:
        assert str(p).startswith("samples/LIDAR_TOP/") and str(p).endswith(".pcd.bin")
        assert (data / str(p)).stat().st_size % 20 == 0


def _ground_band(v_cell: np.ndarray, s: int, fy: float, cy: float, height_m: float) -> tuple[np.ndarray,
                                                                                            np.ndarray]:
    """(low, high) ground depth of a cell row: rounded pixel rows cell*s .. cell*s + s - 1, i.e. unrounded
    rows within half a pixel of them; a level camera at ``height_m`` sees the ground at d = h fy / (v - cy)."""
    v_lo, v_hi = v_cell * s - 0.5, v_cell * s + s - 0.5
    with np.errstate(divide="ignore"):
        low = np.where(v_hi > cy, height_m * fy / (v_hi - cy), np.inf)
        high = np.where(v_lo > cy, height_m * fy / (v_lo - cy), np.inf)
    return np.minimum(low, 60.0), np.minimum(high, 60.0)


@pytest.mark.parametrize("train", [False, True], ids=["test-aug", "train-aug"])
def test_depth_maps_match_the_analytic_ground(lidar_cache: tuple[Path, ClipStore], train: bool) -> None:
    """Every target lies at or in front of the ground's analytic depth for its cell (boxes stand on the ground);
    most lie on it. The synthetic cameras are level (no pitch or roll) at their mount height above the ground
    z = 0 whatever the ego pose at the image time, so a ground cell's depth is h fy' / (v - cy') over the cell's
    pixel rows (fy', cy': the augmented intrinsics, r fy and r cy - y0). Tolerance: the cell's rows +- 0.5 px for
    the reference's rounding, and 1e-4 relative for float32 points."""
    data, store = lidar_cache
    clip = store.open(store.clip_ids()[0])
    cfg = LoaderConfig(image_root=str(data), load_images=False, train=train, flip=train,
                       resize_range=(0.3, 0.5) if train else (0.40, 0.47),
                       bev_rot_deg_range=(-20.0, 20.0) if train else (0.0, 0.0))
    n_ground = n_all = 0
    for frame in range(clip.n_frames):
        out = build_sample(clip, frame, config=cfg, epoch=3)
        for c, name in enumerate(clip.cameras.name):
            height = CAMERA_MOUNTS[str(name)][0][2]
            k = np.array(camera_intrinsic(str(name)))
            aug = out["image_aug"][c]
            r, y0 = aug[1, 1], -aug[1, 2]
            if not train:
                assert (r, y0) == (0.40, 8.0)
            assert out["focal_px"][c] == pytest.approx(r * k[0, 0], rel=1e-6)
            for s, key in zip((4, 8, 16), DEPTH_KEYS, strict=True):
                m = out[key][c]
                assert m.shape == (352 // s, 640 // s) and m.dtype == np.float32
                rows, cols = np.nonzero(m)
                low, high = _ground_band(rows, s, r * k[1, 1], r * k[1, 2] - y0, height)
                d = m[rows, cols]
                assert (d <= high * (1 + 1e-4)).all(), f"{name} s={s}: a target beyond the ground"
                on_ground = d >= low * (1 - 1e-4)
                n_ground += int(on_ground.sum())
                n_all += len(d)
    assert n_ground > 0.8 * n_all and n_ground > 1000


def test_depth_keys_are_documented_and_absent_without_lidar(lidar_cache: tuple[Path, ClipStore],
                                                            nuscenes_cache: ClipStore) -> None:
    for key in (*DEPTH_KEYS, "focal_px"):
        assert key in SAMPLE_KEYS
    readme = (Path(__file__).resolve().parents[1] / "README.md").read_text()
    assert all(f"`{key}`" in readme for key in (*DEPTH_KEYS, "focal_px"))
    old = nuscenes_cache.open(nuscenes_cache.clip_ids()[0])  # converted without lidar files
    assert "lidar_path" not in old.keyframes.extra
    out = build_sample(old, 0, config=LoaderConfig(load_images=False))
    assert not set(DEPTH_KEYS) & set(out) and "focal_px" not in out
    data, store = lidar_cache
    clip = store.open(store.clip_ids()[0])
    off = build_sample(clip, 0, config=LoaderConfig(image_root=str(data), load_images=False, depth_targets=False))
    assert not set(DEPTH_KEYS) & set(off)


def test_bad_lidar_file_in_a_sample_names_it(lidar_cache: tuple[Path, ClipStore], tmp_path: Path) -> None:
    data, store = lidar_cache
    clip = store.open(store.clip_ids()[0])
    ref = str(clip.keyframes.extra["lidar_path"][1])
    copy = tmp_path / "data"
    (copy / ref).parent.mkdir(parents=True)
    (copy / ref).write_bytes((data / ref).read_bytes()[:-3])
    with pytest.raises(HipadInputError, match="not a multiple of 20") as e:
        build_sample(clip, 1, config=LoaderConfig(image_root=str(copy), load_images=False))
    assert ref in str(e.value) and f"{clip.clip_id} keyframe 1" in str(e.value) and "\n" not in str(e.value)


def test_bev_augmentation_leaves_the_depth_maps_unchanged(lidar_cache: tuple[Path, ClipStore]) -> None:
    """A BEV rotation / scale moves the ego frame, not what the cameras see: the same image augmentation gives the
    same maps (the points follow the frame that ``image_from_ego`` expects)."""
    data, store = lidar_cache
    clip = store.open(store.clip_ids()[0])
    base = dict(image_root=str(data), load_images=False, train=True, flip=True, resize_range=(0.3, 0.5))
    plain = build_sample(clip, 2, config=LoaderConfig(**base), epoch=1)  # type: ignore[arg-type]
    rotated = build_sample(clip, 2, config=LoaderConfig(**base, bev_rot_deg_range=(25.0, 30.0),  # type: ignore[arg-type]
                                                        bev_scale_range=(1.05, 1.1)), epoch=1)
    assert not np.allclose(plain["image_from_ego"], rotated["image_from_ego"])
    for key in DEPTH_KEYS:
        a, b = plain[key], rotated[key]
        assert np.count_nonzero(a) > 500
        same = np.isclose(a, b, rtol=1e-5)
        assert same.mean() > 0.999  # a point exactly on a rounding boundary may move one cell


def test_cli_with_lidar_then_adding_the_files_reconverts(tmp_path: Path) -> None:
    """``synth nuscenes --with-lidar`` writes one file per keyframe; a cache converted before the files existed
    has no ``lidar_path`` and is re-converted (not skipped) once they do."""
    from typer.testing import CliRunner

    from hipad_data.cli.data_app import app

    data, cache = tmp_path / "data", tmp_path / "cache"
    generate(data, SynthConfig(n_scenes=1, samples_per_scene=2, seed=9, tracks_per_scene=2))
    first = run_conversion(nuscenes.convert, nuscenes.list_units(data, "v1.0-mini"), cache, executor="serial")
    store = ClipStore(cache)
    assert first.converted and "lidar_path" not in store.open(store.clip_ids()[0]).keyframes.extra
    again = tmp_path / "again"
    result = CliRunner().invoke(app, ["synth", "nuscenes", "--out", str(again), "--scenes", "1",
                                      "--samples-per-scene", "2", "--seed", "9", "--tracks-per-scene", "2",
                                      "--with-lidar"])
    assert result.exit_code == 0, result.output
    files = sorted((again / "samples" / "LIDAR_TOP").iterdir())
    assert len(files) == 2 and all(f.stat().st_size > 0 and f.stat().st_size % 20 == 0 for f in files)
    for f in files:  # the same dataset (same seed), now with its point clouds
        (data / "samples" / "LIDAR_TOP").mkdir(parents=True, exist_ok=True)
        (data / "samples" / "LIDAR_TOP" / f.name).write_bytes(f.read_bytes())
    second = run_conversion(nuscenes.convert, nuscenes.list_units(data, "v1.0-mini"), cache, executor="serial")
    assert second.converted and not second.skipped
    clip = ClipStore(cache).open(store.clip_ids()[0])
    assert [Path(str(p)).name for p in clip.keyframes.extra["lidar_path"]] == [f.name for f in files]
