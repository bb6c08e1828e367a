"""The configuration of the training loader: image augmentation, box / map filters, classes, commands.

Defaults are HiP-AD's (Bench2Drive stage 2, ``hipad_b2d_stage2.py``): training resize factor uniform in
[0.40, 0.47] then a 640 x 352 crop that keeps the bottom rows (SparseDrive ``ResizeCropFlipImage``, ``bot_pct_lim``
(0, 0)) with a random left edge; at test a resize of 0.40 and the crop (0, 8, 640, 360). Class lists default to
``None``: chosen by each clip's source (nuScenes / Bench2Drive, see :func:`map_classes_for`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from hipad_data._enums import ModeEnum, parse_mode
from hipad_data.categories import DETECTION_CLASSES
from hipad_data.errors import HipadInputError


class AugMatrix(ModeEnum):
    """How ``image_aug`` maps pixels. ``sparsedrive`` (default, the reference's quirk): ``diag(r, r)`` then minus
    the crop, flip ``u -> W - u``, although the image itself was resized to ``int(W r) x int(H r)`` with
    pixel-centre alignment and flipped ``u -> W - 1 - u`` (up to ~1.3 px off). ``exact``: the matrix of the pixels
    actually produced (OpenCV centre convention: integer coordinates at pixel centres)."""

    SPARSEDRIVE = "sparsedrive"
    EXACT = "exact"


class DepthMode(ModeEnum):
    """How lidar points become depth-map cells (see :mod:`hipad_data.loader.depth_targets`). ``sparsedrive``
    (default, the reference's ``MultiScaleDepthMapGenerator``): the cell of the pixel rounded first, points beyond
    ``depth_max_m`` clipped to it. ``exact``: the cell of the unrounded pixel, points beyond ``depth_max_m``
    dropped."""

    SPARSEDRIVE = "sparsedrive"
    EXACT = "exact"


class OnMissingImage(ModeEnum):
    """``error``: a missing / unreadable image raises, naming clip, frame, camera and path. ``black``: a black
    image and a counted warning."""

    ERROR = "error"
    BLACK = "black"


#: MapTR / VAD nuScenes vector-map classes, in order: (class name, cache ``kind[:subtype]`` selectors, closed).
NUSCENES_MAP_CLASSES: tuple[tuple[str, tuple[str, ...], bool], ...] = (
    ("divider", ("lane_divider", "road_divider"), False),
    ("ped_crossing", ("ped_crossing",), True),
    ("boundary", ("road_boundary",), False),
)
#: HiP-AD's Bench2Drive lane-line types (the cache's ``lane_line`` subtypes), in order.
BENCH2DRIVE_MAP_CLASSES: tuple[tuple[str, tuple[str, ...], bool], ...] = (
    ("Broken", ("lane_line:Broken",), False),
    ("Solid", ("lane_line:Solid",), False),
    ("SolidSolid", ("lane_line:SolidSolid",), False),
    ("Center", ("lane_line:Center",), False),
)
#: ImageNet RGB mean / std (mmdet ``img_norm_cfg``), 0..255 scale.
IMAGENET_MEAN = (123.675, 116.28, 103.53)
IMAGENET_STD = (58.395, 57.12, 57.375)


def _pair(value: tuple[float, float], name: str, *, positive: bool = False) -> tuple[float, float]:
    if len(value) != 2 or not all(isinstance(v, (int, float)) and math.isfinite(v) for v in value) or \
            value[0] > value[1] or (positive and value[0] <= 0):
        raise HipadInputError(f"must be a finite (low, high) pair with low <= high{' > 0' if positive else ''}, "
                              f"got {value!r}", field=name)
    return float(value[0]), float(value[1])


@dataclass(frozen=True)
class LoaderConfig:
    """Everything :func:`~hipad_data.loader.sample.build_sample` does to one keyframe.

    Images: ``final_wh`` (W, H) pixels of the network input; ``train`` draws the augmentation (test: the fixed
    ``test_resize`` and ``test_crop`` (x0, y0, x1, y1) pixels of the resized image). ``resize_range`` the train
    resize factor, ``bottom_pct_range`` SparseDrive's ``bot_pct_lim`` (rows cut from the bottom, fraction).
    ``flip``: random horizontal flip with probability 0.5 (train only); ``rotate_deg_range`` in-plane rotation
    (degrees, train only). ``photometric``: mmdet's PhotoMetricDistortion (train only). ``bev_rot_deg_range``,
    ``bev_scale_range``: a rotation about ego z (degrees) and a scale of the ego frame applied consistently to
    every target and to ``image_from_ego`` (train only; drawn once per sequence so temporal frames agree).
    ``image_dtype`` ``uint8`` (C, 3, H, W) in ``channel_order``, or ``float32`` normalised ``(x - mean) / std``.
    ``decode_reduced``: decode JPEGs at 1/2, 1/4 or 1/8 size when the resize factor allows.

    Targets: ``class_names`` (None: the unified detection classes), ``box_range_m`` a radius (circle) or
    (x_min, y_min, x_max, y_max) rectangle in the ego frame (metres), ``min_points`` on
    ``num_lidar_pts + num_radar_pts`` (boxes with unknown counts are kept), ``map_classes`` (None: by source),
    ``map_range_m`` (x_min, y_min, x_max, y_max), ``map_points`` per element, ``n_commands`` 3 or 6,
    ``sequence_group`` (None: keyframe rate / 2 Hz, i.e. 1 on nuScenes, 5 on Bench2Drive) interleaved sequences per
    clip, ``max_sequence_len`` pieces (None: whole sequences). ``image_root``: folder that relative image paths
    are relative to (the converted dataset's root; lidar files too). ``seed``: augmentation seed.
    ``clip_cache_size`` clips kept open per process; ``image_blocks`` shared-memory image blocks each
    ``DataLoader`` worker recycles (0: a fresh block per batch; see ``loader.image_blocks``);
    ``worker_malloc_tuning``: workers keep freed image buffers in the heap (glibc; ``loader.malloc_tuning``).

    Depth: ``depth_targets`` (default True) adds ``gt_depth_s4/s8/s16`` and ``focal_px`` to every sample whose
    keyframe has a lidar file (the cache's ``keyframes.extra["lidar_path"]``; samples of other clips never have
    them); ``depth_max_m`` the reference's 60 m limit, ``depth_mode`` its cell rules (:class:`DepthMode`).
    """

    final_wh: tuple[int, int] = (640, 352)
    train: bool = False
    resize_range: tuple[float, float] = (0.40, 0.47)
    bottom_pct_range: tuple[float, float] = (0.0, 0.0)
    test_resize: float = 0.40
    test_crop: tuple[int, int, int, int] = (0, 8, 640, 360)
    flip: bool = False
    rotate_deg_range: tuple[float, float] = (0.0, 0.0)
    photometric: bool = False
    bev_rot_deg_range: tuple[float, float] = (0.0, 0.0)
    bev_scale_range: tuple[float, float] = (1.0, 1.0)
    aug_matrix: AugMatrix = AugMatrix.SPARSEDRIVE
    load_images: bool = True
    image_dtype: str = "uint8"
    channel_order: str = "rgb"
    mean: tuple[float, float, float] = IMAGENET_MEAN
    std: tuple[float, float, float] = IMAGENET_STD
    decode_reduced: bool = True
    on_missing_image: OnMissingImage = OnMissingImage.ERROR
    image_root: str = ""
    class_names: tuple[str, ...] | None = None
    box_range_m: float | tuple[float, float, float, float] = (-51.2, -51.2, 51.2, 51.2)
    min_points: int = 1
    map_classes: tuple[tuple[str, tuple[str, ...], bool], ...] | None = None
    map_range_m: tuple[float, float, float, float] = (-30.0, -15.0, 30.0, 15.0)
    map_points: int = 20
    n_commands: int = 3
    sequence_group: int | None = None
    max_sequence_len: int | None = None
    clip_cache_size: int = 8
    image_blocks: int = 8
    worker_malloc_tuning: bool = True
    seed: int = 0
    depth_targets: bool = True
    depth_max_m: float = 60.0
    depth_mode: DepthMode = DepthMode.SPARSEDRIVE

    def __post_init__(self) -> None:
        """Check every field; raise :class:`HipadInputError` naming the first bad one."""
        put = object.__setattr__
        if len(self.final_wh) != 2 or min(self.final_wh) < 1:
            raise HipadInputError(f"must be (width, height) >= 1, got {self.final_wh!r}", field="final_wh")
        put(self, "resize_range", _pair(self.resize_range, "resize_range", positive=True))
        put(self, "bottom_pct_range", _pair(self.bottom_pct_range, "bottom_pct_range"))
        put(self, "rotate_deg_range", _pair(self.rotate_deg_range, "rotate_deg_range"))
        put(self, "bev_rot_deg_range", _pair(self.bev_rot_deg_range, "bev_rot_deg_range"))
        put(self, "bev_scale_range", _pair(self.bev_scale_range, "bev_scale_range", positive=True))
        if not (isinstance(self.test_resize, (int, float)) and self.test_resize > 0):
            raise HipadInputError(f"must be > 0, got {self.test_resize!r}", field="test_resize")
        x0, y0, x1, y1 = self.test_crop
        if x1 - x0 != self.final_wh[0] or y1 - y0 != self.final_wh[1]:
            raise HipadInputError(f"crop {self.test_crop} is not {self.final_wh[0]} x {self.final_wh[1]}",
                                  field="test_crop")
        put(self, "aug_matrix", parse_mode(AugMatrix, self.aug_matrix, "aug_matrix"))
        put(self, "on_missing_image", parse_mode(OnMissingImage, self.on_missing_image, "on_missing_image"))
        if self.image_dtype not in ("uint8", "float32"):
            raise HipadInputError(f"must be uint8 or float32, got {self.image_dtype!r}", field="image_dtype")
        if self.channel_order not in ("rgb", "bgr"):
            raise HipadInputError(f"must be rgb or bgr, got {self.channel_order!r}", field="channel_order")
        if self.n_commands not in (3, 6):
            raise HipadInputError(f"must be 3 or 6, got {self.n_commands!r}", field="n_commands")
        if self.map_points < 2:
            raise HipadInputError(f"must be >= 2, got {self.map_points!r}", field="map_points")
        mx0, my0, mx1, my1 = self.map_range_m
        if not (mx0 < mx1 and my0 < my1):
            raise HipadInputError(f"must be (x_min, y_min, x_max, y_max), got {self.map_range_m!r}",
                                  field="map_range_m")
        r = self.box_range_m
        if isinstance(r, (int, float)):
            if r <= 0:
                raise HipadInputError(f"a radius must be > 0, got {r!r}", field="box_range_m")
        elif len(r) != 4 or not (r[0] < r[2] and r[1] < r[3]):
            raise HipadInputError(f"must be a radius or (x_min, y_min, x_max, y_max), got {r!r}",
                                  field="box_range_m")
        for name in ("sequence_group", "max_sequence_len"):
            v = getattr(self, name)
            if v is not None and (not isinstance(v, int) or v < 1):
                raise HipadInputError(f"must be None or an integer >= 1, got {v!r}", field=name)
        put(self, "depth_mode", parse_mode(DepthMode, self.depth_mode, "depth_mode"))
        if not (isinstance(self.depth_max_m, (int, float)) and math.isfinite(self.depth_max_m)
                and self.depth_max_m > 0.1):
            raise HipadInputError(f"must be a finite number > 0.1 (metres), got {self.depth_max_m!r}",
                                  field="depth_max_m")
        if self.clip_cache_size < 1:
            raise HipadInputError(f"must be >= 1, got {self.clip_cache_size!r}", field="clip_cache_size")
        if not isinstance(self.image_blocks, int) or self.image_blocks < 0:
            raise HipadInputError(f"must be an integer >= 0, got {self.image_blocks!r}", field="image_blocks")

    @property
    def classes(self) -> tuple[str, ...]:
        """The detection class names that ``gt_labels`` index."""
        return self.class_names if self.class_names is not None else DETECTION_CLASSES


def map_classes_for(cfg: LoaderConfig, source: str) -> tuple[tuple[str, tuple[str, ...], bool], ...]:
    """The map classes of a clip from ``source``: the configured ones, else Bench2Drive's lane-line types for
    ``bench2drive`` and MapTR's nuScenes classes otherwise."""
    if cfg.map_classes is not None:
        return cfg.map_classes
    return BENCH2DRIVE_MAP_CLASSES if source == "bench2drive" else NUSCENES_MAP_CLASSES
