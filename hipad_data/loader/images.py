"""Camera images of one keyframe: read (files, or log messages ``<file>#<topic>@<ns>`` of MCAP files, ROS 1 bags
and rosbag2 folders), decoded at reduced size when the resize allows (``cv2.IMREAD_REDUCED_COLOR_2/4/8``), then
resized, cropped, flipped and rotated in one ``cv2.warpAffine`` straight into the network's W x H (no full-size
intermediate), photometric distortion, channel order and normalisation.

Decoding at 1/f: libjpeg's scaled IDCT gives decoded pixel ``(x + 0.5) / f - 0.5`` for full-resolution pixel x
(pixel centres at integers), the convention the warp uses, so the image matches
:func:`~hipad_data.loader.augment.exact_matrix`.
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from hipad_data.errors import HipadInputError
from hipad_data.loader.augment import ImageAug, PhotoParams, exact_matrix
from hipad_data.loader.config import LoaderConfig, OnMissingImage

log = logging.getLogger(__name__)
F64 = NDArray[np.float64]
U8 = NDArray[np.uint8]


def _cv2() -> Any:
    from hipad_data._optional import require

    return require("cv2", "images", "decoding camera images")


def reduction_for(resize: float, enabled: bool = True) -> int:
    """The largest JPEG decode reduction f in {1, 2, 4, 8} with ``resize * f <= 1`` (never upsample after a
    reduced decode)."""
    if not enabled:
        return 1
    for f in (8, 4, 2):
        if resize * f <= 1.0:
            return f
    return 1


def _flag(cv2: Any, f: int) -> int:
    return int({1: cv2.IMREAD_COLOR, 2: cv2.IMREAD_REDUCED_COLOR_2, 4: cv2.IMREAD_REDUCED_COLOR_4,
            8: cv2.IMREAD_REDUCED_COLOR_8}[f])


class ImageReader:
    """Reads image bytes: files under ``root`` (or absolute), and messages of logs (MCAP files, ROS 1 bags,
    rosbag2 folders) with one open reader per log, kept for the life of the reader (one reader per worker).
    ``missing`` counts images replaced by black."""

    def __init__(self, root: str | Path = "") -> None:
        """``root``: the folder that relative image paths in the cache are relative to."""
        self.root = Path(root) if root else None
        self.missing = 0
        self._logs: dict[str, Any] = {}

    def path_of(self, ref: str) -> Path:
        """The file a cache reference names (the log file for MCAP references)."""
        file = ref.rpartition("#")[0] if "#" in ref else ref
        p = Path(file)
        return p if p.is_absolute() or self.root is None else self.root / p

    def read_bytes(self, ref: str) -> bytes:
        """The encoded image that ``ref`` names; raises OSError / KeyError when it is absent."""
        if "#" not in ref:
            return self.path_of(ref).read_bytes()
        from hipad_data.converters.mcap.images import parse_ref

        _, topic, ns = parse_ref(ref)
        return self._log(str(self.path_of(ref))).message(topic, ns)

    def _log(self, path: str) -> _McapLog | _RosLog:
        log_ = self._logs.get(path)
        if log_ is None:
            # ROS 1 bags and rosbag2 folders through rosbags; MCAP files (protobuf or ROS 2 CDR) through mcap
            is_mcap_file = path.endswith(".mcap") and not Path(path).is_dir()
            log_ = self._logs[path] = _McapLog(path) if is_mcap_file else _RosLog(path)
        return log_

    def close(self) -> None:
        """Close every open log."""
        for lg in self._logs.values():
            lg.close()
        self._logs.clear()

    def __getstate__(self) -> dict[str, Any]:
        # Open files do not travel to worker processes: each worker opens its own.
        return {"root": self.root, "missing": 0, "_logs": {}}


class _McapLog:
    """One open MCAP file; messages looked up by (topic, log time) through the file's index."""

    def __init__(self, path: str) -> None:
        from mcap.reader import make_reader

        self._f = open(path, "rb")
        self._reader = make_reader(self._f)

    def message(self, topic: str, ns: int) -> bytes:
        """The compressed image of the message on ``topic`` logged at ``ns``; KeyError when there is none."""
        for _, channel, msg in self._reader.iter_messages(topics=[topic], starting_at=ns, ending_at=ns):
            if msg.log_time == ns:
                return _image_payload(channel.message_encoding, msg.data)
        raise KeyError(f"no message on {topic} at {ns}")

    def close(self) -> None:
        """Close the file."""
        self._f.close()


class _RosLog:
    """One open ROS log read through ``rosbags``: a ROS 1 ``.bag`` or a rosbag2 folder (sqlite3 or mcap storage);
    messages looked up by (topic, log time) through the log's index."""

    def __init__(self, path: str) -> None:
        from rosbags.highlevel import AnyReader

        from hipad_data.converters.mcap.ros import typestore

        self._reader = AnyReader([Path(path)], default_typestore=typestore(path.endswith(".bag")))
        try:
            self._reader.open()
        except Exception as e:  # rosbags raises its own error types for a file that is not a log
            raise OSError(f"not a readable ROS log ({type(e).__name__}: {e})") from e

    def message(self, topic: str, ns: int) -> bytes:
        """The compressed image of the message on ``topic`` logged at ``ns``; KeyError when there is none."""
        conns = [c for c in self._reader.connections if c.topic == topic]
        for conn, t, raw in self._reader.messages(connections=conns, start=ns, stop=ns + 1):
            if t == ns:
                msg: Any = self._reader.deserialize(raw, conn.msgtype)
                return bytes(np.asarray(msg.data, np.uint8).tobytes())
        raise KeyError(f"no message on {topic} at {ns}")

    def close(self) -> None:
        """Close the log."""
        self._reader.close()


def _image_payload(encoding: str, data: bytes) -> bytes:
    """The compressed image inside a foxglove.CompressedImage (protobuf) or sensor_msgs/CompressedImage (CDR)."""
    if encoding == "protobuf":
        from foxglove_schemas_protobuf.CompressedImage_pb2 import CompressedImage

        msg = CompressedImage()
        msg.ParseFromString(data)
        return bytes(msg.data)
    from hipad_data.converters.mcap.ros import typestore

    ros: Any = typestore(False).deserialize_cdr(data, "sensor_msgs/msg/CompressedImage")
    return bytes(np.asarray(ros.data, np.uint8).tobytes())


def decode(data: bytes, reduction: int) -> U8 | None:
    """(h, w, 3) BGR uint8 decoded at 1/``reduction`` size, or None when the bytes are not an image."""
    cv2 = _cv2()
    buf = np.frombuffer(data, np.uint8)
    img = cv2.imdecode(buf, _flag(cv2, reduction)) if buf.size else None
    return img if img is not None and img.ndim == 3 else None


def warp(img: U8, aug: ImageAug, width: int, height: int, reduction: int, final_wh: tuple[int, int]) -> U8:
    """(final H, final W, 3): resize, crop, flip, rotate of a full-size (width x height) image decoded at
    1/``reduction``; pixels outside the source are 0. Without rotation: one ``cv2.resize`` (bilinear, pixel-centre
    aligned) of the decoded image to int(W r) x int(H r), the crop as a view and ``cv2.flip``; with rotation one
    ``cv2.warpAffine`` of the same matrix. Both give the geometry of :func:`exact_matrix`."""
    cv2 = _cv2()
    if aug.rotate_deg == 0:
        new_w, new_h = aug.resized_wh(width, height)
        resized = img if (img.shape[1], img.shape[0]) == (new_w, new_h) else \
            cv2.resize(img, (new_w, new_h), interpolation=cv2.INTER_LINEAR)
        x0, y0, x1, y1 = aug.crop
        if 0 <= x0 and 0 <= y0 and x1 <= new_w and y1 <= new_h:
            out = resized[y0:y1, x0:x1]
        else:  # the crop reaches outside the resized image: zeros there (PIL's crop pads so)
            out = np.zeros((y1 - y0, x1 - x0, 3), np.uint8)
            sx0, sy0, sx1, sy1 = max(x0, 0), max(y0, 0), min(x1, new_w), min(y1, new_h)
            if sx1 > sx0 and sy1 > sy0:
                out[sy0 - y0:sy1 - y0, sx0 - x0:sx1 - x0] = resized[sy0:sy1, sx0:sx1]
        return np.asarray(cv2.flip(out, 1)) if aug.flip else out
    f = float(reduction)
    full_from_decoded = np.array([[f, 0.0, 0.5 * f - 0.5], [0.0, f, 0.5 * f - 0.5], [0.0, 0.0, 1.0]])
    m = exact_matrix(aug, width, height) @ full_from_decoded
    return np.asarray(cv2.warpAffine(img, m[:2], tuple(final_wh), flags=cv2.INTER_LINEAR,
                                     borderMode=cv2.BORDER_CONSTANT, borderValue=0))


def photometric(img: NDArray[np.float32], p: PhotoParams) -> NDArray[np.float32]:
    """BEVFormer's ``PhotoMetricDistortionMultiViewImage`` on a float32 BGR image (0..255, not clipped, as the
    reference): brightness, contrast (before or after), saturation and hue in HSV (mmcv's bgr2hsv: H in
    degrees), contrast, channel permutation."""
    cv2 = _cv2()
    if p.brightness is not None:
        img = img + np.float32(p.brightness)
    if p.contrast_first and p.contrast is not None:
        img = img * np.float32(p.contrast)
    if p.saturation is not None or p.hue is not None:
        hsv = cv2.cvtColor(img, cv2.COLOR_BGR2HSV)
        if p.saturation is not None:
            hsv[..., 1] *= np.float32(p.saturation)
        if p.hue is not None:
            h = hsv[..., 0] + np.float32(p.hue)
            hsv[..., 0] = np.where(h > 360, h - 360, np.where(h < 0, h + 360, h))
        img = cv2.cvtColor(hsv, cv2.COLOR_HSV2BGR)
    if not p.contrast_first and p.contrast is not None:
        img = img * np.float32(p.contrast)
    if p.permutation is not None:
        img = img[..., list(p.permutation)]
    return np.asarray(img, np.float32)


def load_images(refs: list[str], valid: NDArray[np.bool_], sizes: NDArray[np.int32], augs: list[ImageAug],
                cfg: LoaderConfig, reader: ImageReader, where: tuple[str, int, list[str]],
                out: NDArray[Any] | None = None) -> NDArray[Any]:
    """(C, 3, H, W) images of one keyframe: uint8 in ``cfg.channel_order``, or float32 normalised.

    refs: (C,) cache references; valid: (C,) image present; sizes: (C, 2) full width, height (0: from the
    file); augs: one per camera; where: (clip id, frame index, camera names) for errors. A missing or
    unreadable image raises :class:`HipadInputError` naming clip, frame, camera and path, or, with
    ``on_missing_image = "black"``, gives zeros and counts ``reader.missing`` with a warning. out: an array of
    that shape and dtype to write into (e.g. a slice of a shared-memory batch), or None for a new one.
    """
    fw, fh = cfg.final_wh
    shape, dtype = (len(refs), 3, fh, fw), np.dtype(np.float32 if cfg.image_dtype == "float32" else np.uint8)
    if out is None:
        out = np.empty(shape, dtype)
    elif out.shape != shape or out.dtype != dtype:
        raise ValueError(f"images out array {out.shape} {out.dtype}, expected {shape} {dtype}")
    clip_id, frame, cams = where
    for c, ref in enumerate(refs):
        img, problem = None, ""
        if not valid[c] or not ref:
            problem = "no image in the cache"
        else:
            w, h = int(sizes[c, 0]), int(sizes[c, 1])
            f = reduction_for(augs[c].resize, cfg.decode_reduced) if w and h else 1
            try:
                data = reader.read_bytes(ref)
            except (OSError, KeyError, ValueError) as e:
                problem = f"unreadable image ({type(e).__name__}: {e})"
            else:
                dec = decode(data, f)
                if dec is None:
                    problem = "corrupt image (not decodable)"
                else:
                    if not (w and h):
                        w, h = dec.shape[1] * f, dec.shape[0] * f
                    img = warp(dec, augs[c], w, h, f, cfg.final_wh)
        if img is None:
            msg = f"{problem}: {reader.path_of(ref) if ref else '(none)'}"
            if cfg.on_missing_image == OnMissingImage.ERROR:
                raise HipadInputError(msg, file=str(reader.path_of(ref)) if ref else "",
                                      record=f"{clip_id} frame {frame}", field=f"camera {cams[c]}")
            out[c] = 0
            reader.missing += 1
            log.warning("black image for %s frame %d camera %s (%s); %d so far", clip_id, frame, cams[c], msg,
                        reader.missing)
            continue
        finish_image(img, augs[c], cfg, out[c])
    return out


def finish_image(img: U8, aug: ImageAug, cfg: LoaderConfig, out: NDArray[Any]) -> None:
    """Write (3, H, W) ``out`` from an (H, W, 3) BGR uint8 image: photometric, channel order, dtype /
    normalisation (uint8 planes are written by ``cv2.split`` straight into ``out``, much faster than a strided
    transpose)."""
    if aug.photo is not None:
        f = photometric(img.astype(np.float32), aug.photo)
        if cfg.image_dtype == "float32":
            out[:] = _normalise(f, cfg)
            return
        img = np.clip(np.rint(f), 0, 255).astype(np.uint8)
    if cfg.image_dtype == "float32":
        out[:] = _normalise(img.astype(np.float32), cfg)
        return
    planes = [out[2], out[1], out[0]] if cfg.channel_order == "rgb" else [out[0], out[1], out[2]]
    written = _cv2().split(img, planes)  # straight into the output planes (contiguous (H, W) views)
    for plane, got in zip(planes, written, strict=True):
        if got is not plane and not np.shares_memory(got, plane):  # an OpenCV that allocated anyway
            plane[:] = got


def _normalise(bgr: NDArray[np.float32], cfg: LoaderConfig) -> NDArray[np.float32]:
    x = bgr[..., ::-1] if cfg.channel_order == "rgb" else bgr
    mean = np.asarray(cfg.mean, np.float32)
    std = np.asarray(cfg.std, np.float32)
    return np.ascontiguousarray(((x - mean) / std).transpose(2, 0, 1), dtype=np.float32)
