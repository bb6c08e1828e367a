"""The unified data model: a :class:`Clip` is one scene / route / log, as frozen dataclasses of numpy arrays.

Frames and units (see DESIGN.md): the world frame is the source's global frame made right-handed, z up, metres;
the ego frame is x forward, y left, z up. Poses are ``world_from_ego`` as a translation (metres) and a unit
quaternion (w, x, y, z). Timestamps are int64 nanoseconds. Strings are numpy unicode arrays.

Every class validates itself on construction and raises :class:`~hipad_data.errors.ClipValidationError` naming
the field. ``problems()`` returns every violation instead (``hipad-data validate`` reports them all), and
``unchecked()`` builds an instance without validating, which is only for reading possibly corrupt caches.
"""

from __future__ import annotations

import re
import weakref
from collections.abc import Mapping
from dataclasses import dataclass, field, fields
from typing import Any, TypeVar

import numpy as np
from numpy.typing import NDArray

from hipad_data._arrays import (
    Problem,
    check_array,
    check_extra,
    check_increasing,
    check_unit_quaternion,
    row_name,
    strings,
)
from hipad_data.categories import UNIFIED_CATEGORIES
from hipad_data.errors import ClipValidationError
from hipad_data.geometry import is_rigid, wrap_angle, yaw_from_quat

F64 = NDArray[np.float64]
I64 = NDArray[np.int64]
I32 = NDArray[np.int32]
STR = NDArray[np.str_]
BOOL = NDArray[np.bool_]

CLIP_ID_PATTERN = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._-]{0,199}$")
_UNIFIED_SORTED = np.array(sorted(UNIFIED_CATEGORIES))
#: Tolerance between ``yaw_rad`` and the heading of ``rotation_wxyz`` for agents.
YAW_CONSISTENCY_TOL_RAD = 1e-5

T = TypeVar("T")
#: The parts that passed their own validation when they were built. A Clip made of them checks only what spans
#: parts (frame counts, index ranges) instead of validating every part a second time (on a 68k-box clip the second
#: pass cost 14 ms of every conversion). Parts built with ``unchecked()`` are not in it, so a Clip built from them
#: still validates them; ``Clip.problems()`` (``hipad-data validate``) always checks everything.
_VALIDATED: weakref.WeakSet[_Part] = weakref.WeakSet()


class _Part:
    """Shared behaviour of the data-model classes (validation on construction, unchecked construction)."""

    __slots__ = ("__weakref__",)  # for _VALIDATED

    def problems(self) -> list[Problem]:  # pragma: no cover - overridden
        raise NotImplementedError

    def __post_init__(self) -> None:
        found = self.problems()
        if found:
            p = found[0]
            raise ClipValidationError(p.message, field=f"{type(self).__name__}.{p.field}")
        _VALIDATED.add(self)

    @classmethod
    def unchecked(cls: type[T], **values: Any) -> T:
        """Build without validation (for inspecting a possibly corrupt cache; never for converters)."""
        obj = object.__new__(cls)
        for name in _field_names(cls):
            object.__setattr__(obj, name, values[name])
        return obj


_FIELD_NAMES: dict[type[Any], tuple[str, ...]] = {}


def _field_names(cls: type[Any]) -> tuple[str, ...]:
    """The dataclass field names of ``cls``, kept per class (``dataclasses.fields`` rebuilds its tuple on every
    call)."""
    names = _FIELD_NAMES.get(cls)
    if names is None:
        names = _FIELD_NAMES[cls] = tuple(f.name for f in fields(cls))
    return names


@dataclass(frozen=True, slots=True, eq=False)
class Keyframes(_Part):
    """N annotated frames (nuScenes samples at 2 Hz, Bench2Drive frames at 10 Hz, ...).

    timestamp_ns: (N,) int64, strictly increasing. token: (N,) source token of each frame.
    ego_translation_m: (N, 3) and ego_rotation_wxyz: (N, 4): ``world_from_ego`` at the frame time.
    extra: named per-frame columns (leading axis N), e.g. CAN-bus values or commands, where a source has them.
    """

    timestamp_ns: I64
    token: STR
    ego_translation_m: F64
    ego_rotation_wxyz: F64
    extra: Mapping[str, NDArray[Any]] = field(default_factory=dict)

    def __len__(self) -> int:
        return int(self.timestamp_ns.shape[0])

    def problems(self) -> list[Problem]:
        """Every violation of the data model in this part (dtype, shape, finiteness, ranges); empty when valid."""
        out: list[Problem] = []
        if not check_array(out, "timestamp_ns", self.timestamp_ns, "i8", (None,)):
            return out
        n = len(self)
        check_increasing(out, "timestamp_ns", self.timestamp_ns, self.token)
        check_array(out, "token", self.token, "U", (n,))
        check_array(out, "ego_translation_m", self.ego_translation_m, "f8", (n, 3), finite=True)
        if check_array(out, "ego_rotation_wxyz", self.ego_rotation_wxyz, "f8", (n, 4), finite=True):
            check_unit_quaternion(out, "ego_rotation_wxyz", self.ego_rotation_wxyz)
        check_extra(out, "keyframes", self.extra, n)
        return out


@dataclass(frozen=True, slots=True, eq=False)
class EgoTrack(_Part):
    """The dense ego track: every pose the source has (20 Hz LIDAR_TOP poses on nuScenes).

    timestamp_ns: (T,) strictly increasing. token: (T,) source token of each pose.
    translation_m: (T, 3), rotation_wxyz: (T, 4): ``world_from_ego``, finite.
    velocity_mps, acceleration_mps2: (T, 3) in the world frame; yaw_rate_radps: (T,). NaN where unknown.
    """

    timestamp_ns: I64
    token: STR
    translation_m: F64
    rotation_wxyz: F64
    velocity_mps: F64
    acceleration_mps2: F64
    yaw_rate_radps: F64

    def __len__(self) -> int:
        return int(self.timestamp_ns.shape[0])

    def problems(self) -> list[Problem]:
        """Every violation of the data model in this part (dtype, shape, finiteness, ranges); empty when valid."""
        out: list[Problem] = []
        if not check_array(out, "timestamp_ns", self.timestamp_ns, "i8", (None,)):
            return out
        n = len(self)
        check_increasing(out, "timestamp_ns", self.timestamp_ns, self.token)
        check_array(out, "token", self.token, "U", (n,))
        check_array(out, "translation_m", self.translation_m, "f8", (n, 3), finite=True)
        if check_array(out, "rotation_wxyz", self.rotation_wxyz, "f8", (n, 4), finite=True):
            check_unit_quaternion(out, "rotation_wxyz", self.rotation_wxyz)
        check_array(out, "velocity_mps", self.velocity_mps, "f8", (n, 3))
        check_array(out, "acceleration_mps2", self.acceleration_mps2, "f8", (n, 3))
        check_array(out, "yaw_rate_radps", self.yaw_rate_radps, "f8", (n,))
        return out


@dataclass(frozen=True, slots=True, eq=False)
class Agents(_Part):
    """M boxes: one row per object per keyframe, sorted by ``frame_index``, in the world frame.

    frame_index: (M,) int32 into the keyframes. track_id: (M,) stable across frames (nuScenes instance token).
    token: (M,) source token of the box ('' if none). category: (M,) unified class (see ``categories``).
    source_category: (M,) raw label. center_m: (M, 3). size_m: (M, 3) full length, width, height.
    yaw_rad: (M,) heading of ``rotation_wxyz`` (M, 4). velocity_mps: (M, 2) world vx, vy, NaN where unknown.
    num_lidar_pts, num_radar_pts: (M,) int32, -1 where unknown. attribute, visibility: (M,) str, '' if none.
    """

    frame_index: I32
    track_id: STR
    token: STR
    category: STR
    source_category: STR
    center_m: F64
    size_m: F64
    yaw_rad: F64
    rotation_wxyz: F64
    velocity_mps: F64
    num_lidar_pts: I32
    num_radar_pts: I32
    attribute: STR
    visibility: STR
    extra: Mapping[str, NDArray[Any]] = field(default_factory=dict)

    def __len__(self) -> int:
        return int(self.frame_index.shape[0])

    @classmethod
    def empty(cls) -> Agents:
        """No boxes (M = 0), every column with its dtype and trailing shape."""
        e = strings([])
        return cls(np.zeros(0, np.int32), e, e, e, e, np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0),
                   np.zeros((0, 4)), np.zeros((0, 2)), np.zeros(0, np.int32), np.zeros(0, np.int32), e, e)

    def problems(self) -> list[Problem]:
        """Every violation of the data model in this part (dtype, shape, finiteness, ranges); empty when valid."""
        out: list[Problem] = []
        if not check_array(out, "frame_index", self.frame_index, "i4", (None,)):
            return out
        m = len(self)
        if m and (np.diff(self.frame_index) < 0).any():
            out.append(Problem("clip.order", "frame_index", "agents must be sorted by frame_index"))
        for name in ("track_id", "token", "category", "source_category", "attribute", "visibility"):
            check_array(out, name, getattr(self, name), "U", (m,))
        check_array(out, "center_m", self.center_m, "f8", (m, 3), finite=True)
        if check_array(out, "size_m", self.size_m, "f8", (m, 3), finite=True) and (self.size_m < 0).any():
            i = int(np.argmax((self.size_m < 0).any(axis=1)))
            out.append(Problem("clip.range", "size_m", f"box sizes must be >= 0, got {self.size_m[i].tolist()} at "
                                                       f"{row_name(i, self.token)}"))
        yaw_ok = check_array(out, "yaw_rad", self.yaw_rad, "f8", (m,), finite=True)
        if check_array(out, "rotation_wxyz", self.rotation_wxyz, "f8", (m, 4), finite=True):
            check_unit_quaternion(out, "rotation_wxyz", self.rotation_wxyz)
            if yaw_ok and m:
                dev = np.abs(wrap_angle(self.yaw_rad - yaw_from_quat(self.rotation_wxyz)))
                if (dev > YAW_CONSISTENCY_TOL_RAD).any():
                    i = int(np.argmax(dev > YAW_CONSISTENCY_TOL_RAD))
                    out.append(Problem("clip.yaw", "yaw_rad", f"row {i} disagrees with rotation_wxyz"))
        check_array(out, "velocity_mps", self.velocity_mps, "f8", (m, 2))
        check_array(out, "num_lidar_pts", self.num_lidar_pts, "i4", (m,))
        check_array(out, "num_radar_pts", self.num_radar_pts, "i4", (m,))
        if not out and m:
            # Membership by binary search in the sorted allowed names (np.unique over every row is 5x slower).
            pos = np.minimum(np.searchsorted(_UNIFIED_SORTED, self.category), len(_UNIFIED_SORTED) - 1)
            unknown = _UNIFIED_SORTED[pos] != self.category
            bad = sorted(set(np.unique(self.category[unknown]).tolist())) if unknown.any() else []
            if bad:
                out.append(Problem("clip.category", "category", f"unknown unified categories {bad}"))
            order = np.lexsort((self.track_id, self.frame_index))
            fi, tid = self.frame_index[order], self.track_id[order]
            same = (fi[1:] == fi[:-1]) & (tid[1:] == tid[:-1])
            if same.any():
                i = int(np.argmax(same))
                out.append(Problem("clip.duplicate", "track_id", f"frame {fi[i]} track {tid[i]} appears twice"))
        check_extra(out, "agents", self.extra, m)
        return out


@dataclass(frozen=True, slots=True, eq=False)
class MapElements(_Part):
    """K map elements in the world frame: polylines (lane dividers, centre lines) or polygon outlines.

    element_id: (K,) unique. kind: (K,) e.g. lane_divider, road_divider, ped_crossing, road_boundary,
    lane_centerline. subtype: (K,) e.g. Broken / Solid on Bench2Drive ('' if none). is_polygon: (K,) bool.
    point_offsets: (K + 1,) int64, element k owns ``points_m[point_offsets[k]:point_offsets[k + 1]]``.
    points_m: (P, 3).
    """

    element_id: STR
    kind: STR
    subtype: STR
    is_polygon: BOOL
    point_offsets: I64
    points_m: F64

    def __len__(self) -> int:
        return int(self.element_id.shape[0])

    @classmethod
    def empty(cls) -> MapElements:
        """No map elements (``point_offsets`` = [0])."""
        e = strings([])
        return cls(e, e, e, np.zeros(0, bool), np.zeros(1, np.int64), np.zeros((0, 3)))

    def points(self, k: int) -> F64:
        """(n_k, 3) points of element k."""
        return self.points_m[self.point_offsets[k]:self.point_offsets[k + 1]]

    def problems(self) -> list[Problem]:
        """Every violation of the data model in this part (dtype, shape, finiteness, ranges); empty when valid."""
        out: list[Problem] = []
        if not check_array(out, "element_id", self.element_id, "U", (None,)):
            return out
        k = len(self)
        check_array(out, "kind", self.kind, "U", (k,))
        check_array(out, "subtype", self.subtype, "U", (k,))
        check_array(out, "is_polygon", self.is_polygon, "b", (k,))
        pts_ok = check_array(out, "points_m", self.points_m, "f8", (None, 3), finite=True)
        if check_array(out, "point_offsets", self.point_offsets, "i8", (k + 1,)) and pts_ok:
            o = self.point_offsets
            if o[0] != 0 or o[-1] != self.points_m.shape[0] or (np.diff(o) < 0).any():
                out.append(Problem("clip.offsets", "point_offsets",
                                   "offsets must start at 0, not decrease, and end at len(points_m)"))
        if not out and np.unique(self.element_id).shape[0] != k:
            out.append(Problem("clip.duplicate", "element_id", "element ids must be unique"))
        return out


@dataclass(frozen=True, slots=True, eq=False)
class CameraRig(_Part):
    """C cameras and their images at each of the N keyframes.

    name: (C,) unique channel names. intrinsics: (C, 3, 3). ego_from_camera: (C, 4, 4) rigid.
    image_size: (C, 2) int32 width, height in pixels (0 where unknown).
    image_path: (N, C) path relative to the source root ('' where missing). image_timestamp_ns: (N, C).
    image_valid: (N, C) bool. image_ego_translation_m: (N, C, 3) and image_ego_rotation_wxyz: (N, C, 4):
    ``world_from_ego`` at the image timestamp, which exact projection of world points into the image needs.
    """

    name: STR
    intrinsics: F64
    ego_from_camera: F64
    image_size: I32
    image_path: STR
    image_timestamp_ns: I64
    image_valid: BOOL
    image_ego_translation_m: F64
    image_ego_rotation_wxyz: F64

    @property
    def n_cameras(self) -> int:
        """C, the number of cameras."""
        return int(self.name.shape[0])

    @classmethod
    def empty(cls, n_frames: int) -> CameraRig:
        """No cameras (C = 0) for a clip of ``n_frames`` keyframes: per-keyframe arrays are (n_frames, 0, ...)."""
        return cls(strings([]), np.zeros((0, 3, 3)), np.zeros((0, 4, 4)), np.zeros((0, 2), np.int32),
                   np.zeros((n_frames, 0), dtype="<U1"), np.zeros((n_frames, 0), np.int64),
                   np.zeros((n_frames, 0), bool), np.zeros((n_frames, 0, 3)), np.zeros((n_frames, 0, 4)))

    def problems(self) -> list[Problem]:
        """Every violation of the data model in this part (dtype, shape, finiteness, ranges); empty when valid."""
        out: list[Problem] = []
        if not check_array(out, "name", self.name, "U", (None,)):
            return out
        c = self.n_cameras
        if np.unique(self.name).shape[0] != c:
            out.append(Problem("clip.duplicate", "name", "camera names must be unique"))
        check_array(out, "intrinsics", self.intrinsics, "f8", (c, 3, 3), finite=True)
        if check_array(out, "ego_from_camera", self.ego_from_camera, "f8", (c, 4, 4), finite=True) and c:
            if not is_rigid(self.ego_from_camera):
                out.append(Problem("clip.rigid", "ego_from_camera", "not a rigid transform"))
        check_array(out, "image_size", self.image_size, "i4", (c, 2))
        if not check_array(out, "image_path", self.image_path, "U", (None, c)):
            return out
        n = self.image_path.shape[0]
        check_array(out, "image_timestamp_ns", self.image_timestamp_ns, "i8", (n, c))
        check_array(out, "image_valid", self.image_valid, "b", (n, c))
        check_array(out, "image_ego_translation_m", self.image_ego_translation_m, "f8", (n, c, 3), finite=True)
        if check_array(out, "image_ego_rotation_wxyz", self.image_ego_rotation_wxyz, "f8", (n, c, 4),
                       finite=True) and self.image_valid.shape == (n, c):
            check_unit_quaternion(out, "image_ego_rotation_wxyz", self.image_ego_rotation_wxyz[self.image_valid])
        return out


@dataclass(frozen=True, slots=True, eq=False)
class Provenance(_Part):
    """Where a clip comes from. ``attributes`` holds source-specific strings (scenario type, weather, ...)."""

    source: str
    source_version: str
    scene_name: str
    location: str
    converter_version: str
    split: str = ""
    attributes: Mapping[str, str] = field(default_factory=dict)

    def problems(self) -> list[Problem]:
        """Every violation of the data model in this part (dtype, shape, finiteness, ranges); empty when valid."""
        out: list[Problem] = []
        for f in ("source", "source_version", "scene_name", "location", "converter_version", "split"):
            if not isinstance(getattr(self, f), str):
                out.append(Problem("clip.dtype", f, "expected str"))
        if not self.source:
            out.append(Problem("clip.empty", "source", "must not be empty"))
        if not isinstance(self.attributes, dict) or not all(
                isinstance(k, str) and isinstance(v, str) for k, v in self.attributes.items()):
            out.append(Problem("clip.dtype", "attributes", "expected a dict of str -> str"))
        return out


@dataclass(frozen=True, slots=True, eq=False)
class Clip(_Part):
    """One scene, route or log, with everything needed for ground truth, evaluation and training.

    ``ego_from_lidar`` is the (4, 4) lidar calibration where the source has one (nuScenes LIDAR_TOP), else None.
    """

    clip_id: str
    provenance: Provenance
    keyframes: Keyframes
    ego: EgoTrack
    agents: Agents
    map: MapElements
    cameras: CameraRig
    ego_from_lidar: F64 | None = None

    @property
    def n_frames(self) -> int:
        """K, the number of keyframes."""
        return len(self.keyframes)

    def agents_at(self, frame_index: int) -> slice:
        """Row slice of the agents of one keyframe (agents are sorted by frame)."""
        fi = self.agents.frame_index
        lo, hi = np.searchsorted(fi, [frame_index, frame_index + 1])
        return slice(int(lo), int(hi))

    def problems(self, *, trust_validated_parts: bool = False) -> list[Problem]:
        """Every violation, parts included; ``trust_validated_parts`` skips parts that validated themselves when
        they were built (what construction does)."""
        out: list[Problem] = []
        if not isinstance(self.clip_id, str) or not CLIP_ID_PATTERN.match(self.clip_id):
            out.append(Problem("clip.name", "clip_id", f"{self.clip_id!r} must match {CLIP_ID_PATTERN.pattern}"))
        parts: list[tuple[str, _Part]] = [("provenance", self.provenance), ("keyframes", self.keyframes),
                                          ("ego", self.ego), ("agents", self.agents), ("map", self.map),
                                          ("cameras", self.cameras)]
        for name, part in parts:
            if trust_validated_parts and part in _VALIDATED:
                continue
            out.extend(Problem(p.rule, f"{name}.{p.field}", p.message) for p in part.problems())
        if out:
            return out
        n = self.n_frames
        if n == 0:
            out.append(Problem("clip.empty", "keyframes", "a clip needs at least one keyframe"))
        fi = self.agents.frame_index
        if fi.size and (fi.min() < 0 or fi.max() >= n):
            out.append(Problem("clip.range", "agents.frame_index", f"must lie in [0, {n})"))
        if self.cameras.image_path.shape[0] != n:
            out.append(Problem("clip.shape", "cameras.image_path",
                               f"expected {n} rows (one per keyframe), got {self.cameras.image_path.shape[0]}"))
        if self.ego_from_lidar is not None:
            lid: list[Problem] = []
            if check_array(lid, "ego_from_lidar", self.ego_from_lidar, "f8", (4, 4), finite=True) and not is_rigid(
                    self.ego_from_lidar):
                lid.append(Problem("clip.rigid", "ego_from_lidar", "not a rigid transform"))
            out.extend(lid)
        return out

    def __post_init__(self) -> None:
        found = self.problems(trust_validated_parts=True)
        if found:
            p = found[0]
            raise ClipValidationError(p.message, record=str(self.clip_id), field=p.field)
        _VALIDATED.add(self)


def clip_differences(a: Clip, b: Clip) -> list[str]:
    """Names of the fields that differ between two clips (empty when equal)."""
    diffs: list[str] = []

    def cmp(name: str, x: object, y: object) -> None:
        if isinstance(x, np.ndarray) or isinstance(y, np.ndarray):
            if not (isinstance(x, np.ndarray) and isinstance(y, np.ndarray)) or x.shape != y.shape or (
                    x.dtype.kind != y.dtype.kind) or (x.dtype.kind != "U" and x.dtype != y.dtype):
                diffs.append(name)
            elif not np.array_equal(x, y, equal_nan=x.dtype.kind == "f"):
                diffs.append(name)
        elif isinstance(x, dict) and isinstance(y, dict):
            if x.keys() != y.keys():
                diffs.append(name)
            for k in x.keys() & y.keys():
                cmp(f"{name}[{k!r}]", x[k], y[k])
        elif isinstance(x, _Part) and isinstance(y, _Part):
            for f in fields(x):  # type: ignore[arg-type]
                cmp(f"{name}.{f.name}" if name else f.name, getattr(x, f.name), getattr(y, f.name))
        elif x != y:
            diffs.append(name)

    cmp("", a, b)
    return diffs
