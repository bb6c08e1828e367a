"""Augmentation parameters and their matrices: SparseDrive's ``ResizeCropFlipImage`` per camera, and a BEV
rotation / scale of the ego frame per sequence.

Pixel coordinates (u right, v down). The image side follows SparseDrive's ``get_augmentation`` (its
``NuScenes3DDataset``): train resize r uniform in ``resize_range``; the resized image is ``int(W r) x int(H r)``;
the crop keeps ``bottom_pct`` of rows below it (``crop_h = int((1 - bot_pct) * newH) - fH``) and its left edge is
``int(uniform(0, newW - fW))``; flip with probability 0.5; rotation uniform in ``rotate_deg_range``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from hipad_data.loader.config import AugMatrix, LoaderConfig

F64 = NDArray[np.float64]


@dataclass(frozen=True)
class PhotoParams:
    """mmdet / BEVFormer ``PhotoMetricDistortionMultiViewImage`` draws for one image (None = step skipped):
    brightness delta (0..255 units), contrast factor, contrast before (True) or after the HSV steps, saturation
    factor, hue delta (degrees), channel permutation."""

    brightness: float | None
    contrast: float | None
    contrast_first: bool
    saturation: float | None
    hue: float | None
    permutation: tuple[int, int, int] | None


@dataclass(frozen=True)
class ImageAug:
    """One camera's image augmentation: ``resize`` factor, ``crop`` (x0, y0, x1, y1) pixels of the resized image,
    horizontal ``flip``, ``rotate_deg`` (counter-clockwise on screen, about the crop's centre), ``photo``."""

    resize: float
    crop: tuple[int, int, int, int]
    flip: bool
    rotate_deg: float
    photo: PhotoParams | None = None

    def resized_wh(self, width: int, height: int) -> tuple[int, int]:
        """(int(W r), int(H r)): the size SparseDrive resizes a (W, H) image to."""
        return int(width * self.resize), int(height * self.resize)


def draw_photo(rng: np.random.Generator) -> PhotoParams:
    """One image's photometric draws (brightness +-32, contrast and saturation x[0.5, 1.5], hue +-18 degrees,
    each with probability 0.5; contrast before or after HSV; channel swap with probability 0.5)."""
    def maybe(lo: float, hi: float) -> float | None:
        """uniform(lo, hi) with probability 0.5, else None."""
        return float(rng.uniform(lo, hi)) if rng.integers(2) else None

    brightness = maybe(-32.0, 32.0)
    contrast_first = bool(rng.integers(2))
    contrast = maybe(0.5, 1.5)
    saturation = maybe(0.5, 1.5)
    hue = maybe(-18.0, 18.0)
    perm = tuple(int(i) for i in rng.permutation(3)) if rng.integers(2) else None
    return PhotoParams(brightness, contrast, contrast_first, saturation, hue, perm)  # type: ignore[arg-type]


def draw_image_aug(cfg: LoaderConfig, width: int, height: int, rng: np.random.Generator | None,
                   photo_rng: np.random.Generator | None = None) -> ImageAug:
    """The augmentation of one (width x height) image: random in training (``rng``), fixed at test. The
    photometric draws come from ``photo_rng`` (default ``rng``), so that switching them on need not change the
    geometry."""
    fw, fh = cfg.final_wh
    if not cfg.train or rng is None:
        return ImageAug(float(cfg.test_resize), tuple(cfg.test_crop), False, 0.0)  # type: ignore[arg-type]
    r = float(rng.uniform(*cfg.resize_range))
    new_w, new_h = int(width * r), int(height * r)
    crop_h = int((1 - rng.uniform(*cfg.bottom_pct_range)) * new_h) - fh
    crop_w = int(rng.uniform(0, max(0, new_w - fw)))
    flip = bool(cfg.flip and rng.integers(2))
    rot = float(rng.uniform(*cfg.rotate_deg_range))
    photo = draw_photo(photo_rng if photo_rng is not None else rng) if cfg.photometric else None
    return ImageAug(r, (crop_w, crop_h, crop_w + fw, crop_h + fh), flip, rot, photo)


def _rotation_about(rotate_deg: float, centre: tuple[float, float]) -> F64:
    a = math.radians(rotate_deg)
    m = np.array([[math.cos(a), math.sin(a), 0.0], [-math.sin(a), math.cos(a), 0.0], [0.0, 0.0, 1.0]])
    c = np.array(centre)
    m[:2, 2] = -m[:2, :2] @ c + c
    return m


def exact_matrix(aug: ImageAug, width: int, height: int) -> F64:
    """(3, 3): a full-resolution pixel (OpenCV convention, integer = pixel centre) -> the output pixel that the
    loader's image holds there: resize to ``int(W r) x int(H r)`` with pixel-centre alignment, crop, flip
    ``u -> w - 1 - u``, rotate about the crop's centre pixel."""
    new_w, new_h = aug.resized_wh(width, height)
    sx, sy = new_w / width, new_h / height
    x0, y0, x1, y1 = aug.crop
    m = np.array([[sx, 0.0, 0.5 * sx - 0.5 - x0], [0.0, sy, 0.5 * sy - 0.5 - y0], [0.0, 0.0, 1.0]])
    cw, ch = x1 - x0, y1 - y0
    if aug.flip:
        m = np.array([[-1.0, 0.0, cw - 1.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]) @ m
    if aug.rotate_deg:
        m = _rotation_about(aug.rotate_deg, ((cw - 1) / 2, (ch - 1) / 2)) @ m
    return m


def sparsedrive_matrix(aug: ImageAug) -> F64:
    """(3, 3) SparseDrive's ``_img_transform`` matrix: ``diag(r, r)``, minus the crop's corner, flip
    ``u -> cw - u``, rotation about (cw / 2, ch / 2). It ignores that the image is resized to integer sizes with
    pixel-centre alignment and flipped ``u -> cw - 1 - u`` (the quirk, up to ~1.3 px)."""
    x0, y0, x1, y1 = aug.crop
    r = aug.resize
    cw, ch = x1 - x0, y1 - y0
    if aug.flip:  # [[-1, 0, cw], [0, 1, 0]] @ [[r, 0, -x0], [0, r, -y0]]
        m = np.array([[-r, 0.0, cw + x0], [0.0, r, -y0], [0.0, 0.0, 1.0]])
    else:
        m = np.array([[r, 0.0, -x0], [0.0, r, -y0], [0.0, 0.0, 1.0]])
    # the reference multiplies by its rotation matrix always; at 0 degrees that matrix is the identity exactly
    return _rotation_about(aug.rotate_deg, (cw / 2, ch / 2)) @ m if aug.rotate_deg else m


def image_aug_matrix(aug: ImageAug, width: int, height: int, mode: AugMatrix) -> F64:
    """(3, 3) the reported ``image_aug`` of one camera under ``mode`` (see :class:`AugMatrix`)."""
    return sparsedrive_matrix(aug) if mode == AugMatrix.SPARSEDRIVE else exact_matrix(aug, width, height)


@dataclass(frozen=True)
class BevAug:
    """A rotation ``rot_rad`` about ego z (counter-clockwise seen from above) and a ``scale`` of the ego frame."""

    rot_rad: float = 0.0
    scale: float = 1.0

    @property
    def identity(self) -> bool:
        """True when the augmentation changes nothing."""
        return self.rot_rad == 0.0 and self.scale == 1.0

    def matrix(self) -> F64:
        """(4, 4): augmented ego <- ego (``scale * Rz(rot)``, x, y and z scaled alike)."""
        c, s = math.cos(self.rot_rad), math.sin(self.rot_rad)
        m = np.eye(4)
        m[:3, :3] = self.scale * np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        return m

    def apply_xy(self, xy: F64) -> F64:
        """(..., 2) points (metres) in the ego frame -> the augmented frame."""
        c, s = math.cos(self.rot_rad), math.sin(self.rot_rad)
        r = self.scale * np.array([[c, -s], [s, c]])
        return np.asarray(xy @ r.T)


def draw_bev_aug(cfg: LoaderConfig, rng: np.random.Generator | None) -> BevAug:
    """The BEV augmentation of one sequence (identity at test or when the ranges are (0, 0) / (1, 1))."""
    if not cfg.train or rng is None or (cfg.bev_rot_deg_range == (0.0, 0.0) and cfg.bev_scale_range == (1.0, 1.0)):
        return BevAug()
    return BevAug(math.radians(float(rng.uniform(*cfg.bev_rot_deg_range))), float(rng.uniform(*cfg.bev_scale_range)))


def sample_rng(seed: int, epoch: int, *key: int) -> np.random.Generator:
    """A generator determined by the seed, the epoch and ``key`` (the sample or sequence index), so that a
    sample's augmentation does not depend on which worker draws it."""
    return np.random.default_rng(np.random.SeedSequence([seed & 0xFFFFFFFF, epoch, *key]))
