"""Shared synthetic data for the loader tests: a nuScenes cache with rendered images, a Bench2Drive cache."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from hipad_data.cache import ClipStore
from hipad_data.converters import bench2drive, nuscenes
from hipad_data.converters.driver import run_conversion


def nuscenes_with_images(root: Path, n_scenes: int = 2, samples: int = 8, seed: int = 4) -> tuple[Path, ClipStore]:
    """(dataroot, cache) of a small synthetic nuScenes set with rendered camera images."""
    return root / "data", synthetic_nuscenes(root, n_scenes, samples, seed)[1]


def synthetic_nuscenes(root: Path, n_scenes: int, samples: int, seed: int, tracks: int = 12) -> tuple[list[Any],
                                                                                                 ClipStore]:
    """(the generator's scene specs, the cache) of a synthetic nuScenes set with rendered camera images, written
    to ``root / "data"`` and converted to ``root / "cache"``."""
    from hipad_data.testing.nuscenes.generator import SynthConfig, generate

    specs = generate(root / "data", SynthConfig(n_scenes=n_scenes, samples_per_scene=samples, seed=seed,
                                                with_images=True, tracks_per_scene=tracks))
    run_conversion(nuscenes.convert, nuscenes.list_units(root / "data", "v1.0-mini"), root / "cache",
                   executor="serial")
    return list(specs), ClipStore(root / "cache")


def bench2drive_cache(root: Path, n_frames: int = 31, n_clips: int = 2) -> tuple[Path, ClipStore]:
    """(dataroot, cache) of synthetic Bench2Drive clips at 10 Hz, without images."""
    from hipad_data.testing.bench2drive import generate

    generate(root / "data", root / "maps", n_frames=n_frames, seed=2, images=False, n_clips=n_clips)
    run_conversion(bench2drive.convert, bench2drive.list_units(root / "data", maps=root / "maps"), root / "cache",
                   executor="serial")
    return root / "data", ClipStore(root / "cache")


def quat_matrix_loop(q: np.ndarray) -> np.ndarray:
    """(3, 3) rotation of a unit quaternion (w, x, y, z), written out (independent of hipad_data.geometry)."""
    w, x, y, z = (float(v) for v in q)
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ])


def pose_loop(t: np.ndarray, q: np.ndarray) -> np.ndarray:
    """(4, 4) from a translation and a quaternion."""
    m = np.eye(4)
    m[:3, :3] = quat_matrix_loop(q)
    m[:3, 3] = t
    return m


def box_corners_ego(boxes: np.ndarray) -> np.ndarray:
    """(N, 8, 3) corners of ``x, y, z, l, w, h, yaw`` boxes in the synthetic renderer's corner order."""
    sx = np.array([1, 1, -1, -1, 1, 1, -1, -1]) / 2
    sy = np.array([1, -1, -1, 1, 1, -1, -1, 1]) / 2
    sz = np.array([1, 1, 1, 1, -1, -1, -1, -1]) / 2
    out = np.zeros((len(boxes), 8, 3))
    for i, b in enumerate(boxes.astype(np.float64)):
        x, y, z, length, width, height, yaw = b[:7]
        dx, dy = sx * length, sy * width
        out[i, :, 0] = x + np.cos(yaw) * dx - np.sin(yaw) * dy
        out[i, :, 1] = y + np.sin(yaw) * dx + np.cos(yaw) * dy
        out[i, :, 2] = z + sz * height
    return out
